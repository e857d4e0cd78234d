"""Tests of ttjax.data.resample (for experiments only: loaders keep the recorded times)."""

from __future__ import annotations

import numpy as np
import pytest

import ttjax.data as ttdata
from ttjax.params import BallParams


def test_resample_to_180_hz_interpolates_between_recorded_samples():
    g = BallParams().gravity
    t = np.delete(np.arange(30), [7, 8]) / 60 + 0.01  # a dropped pair: the gap is interpolated
    pos = np.stack([0.2 + 0 * t, -3.5 + 4 * t, -0.5 + 2 * t + 0.5 * g * t**2], axis=-1)
    racket = np.where(np.arange(len(t)) == 10, np.nan, 1.0 + t)  # one value missing
    trials = ttdata.make_trials([t], [pos], extra=[{"rx": racket}])
    out = ttdata.resample(trials, 180.0)
    tr = out.trial(0)
    np.testing.assert_allclose(np.diff(tr.t), 1 / 180, atol=1e-12)
    assert tr.t[0] == t[0] and tr.t[-1] == pytest.approx(t[-1]) and len(tr.t) == 3 * 29 + 1
    exact = np.stack([0.2 + 0 * tr.t, -3.5 + 4 * tr.t, -0.5 + 2 * tr.t + 0.5 * g * tr.t**2], axis=-1)
    np.testing.assert_allclose(tr.pos[:, :2], exact[:, :2], atol=1e-12)  # linear motion: exact
    gap = (tr.t > t[6]) & (tr.t < t[7])  # chord error of the parabola: |g| Δt² / 8 at most
    err = np.abs(tr.pos[:, 2] - exact[:, 2])
    assert err[~gap].max() <= -g * (1 / 60) ** 2 / 8 + 1e-12 and err[gap].max() <= -g * (3 / 60) ** 2 / 8 + 1e-12
    assert err[~gap].max() > 0.5 * -g * (1 / 60) ** 2 / 8  # it is interpolation, not the model
    missing = (tr.t > t[9]) & (tr.t < t[11])
    assert not tr.extra_mask["rx"][missing].any() and tr.extra_mask["rx"][~missing].all()
    np.testing.assert_allclose(tr.extra["rx"][~missing], 1.0 + tr.t[~missing], atol=1e-12)
    with pytest.raises(ValueError, match="rate must be positive"):
        ttdata.resample(trials, 0.0)
