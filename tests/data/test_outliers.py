"""Tests of ttjax.data.outliers."""

from __future__ import annotations

import numpy as np
import pytest
from trialfiles import example_trials

import ttjax.data as ttdata

example = pytest.fixture(example_trials, name="example")


def test_isolated_jumps_are_kept_but_flagged(tmp_path, example):
    assert not ttdata.flag_outliers(example, 0.05).any()  # a bounce is not an outlier
    pos = example.pos.copy()
    pos[1, 20, 0] += 0.3
    pos[3, 0, 2] -= 0.3  # at the start of a trial, only the one-sided fit after it applies
    jumped = ttdata.make_trials([tr.t for tr in example], [p[:m] for p, m in zip(pos, example.lengths, strict=True)])
    loaded = ttdata.load_trials(ttdata.save_trials(jumped, tmp_path / "jumped.csv"))
    flags = ttdata.flag_outliers(loaded, 0.05)
    assert sorted(map(tuple, np.argwhere(flags).tolist())) == [(1, 20), (3, 0)]


def test_outlier_counts_leave_padding_out(example):
    """fit.json's ``outliers`` once counted the padding (weight 0) of every shorter trial as outliers."""
    n, width = example.t.shape
    padding = width - np.asarray(example.lengths)
    assert padding.max() >= 5  # the example's trials differ in length
    weights = np.where(example.mask, 1.0, 0.0)
    weights = np.pad(weights, ((0, 3), (0, 32 - width % 32)))  # a bucketed batch is wider still
    weights[1, 7] = weights[4, 0] = 0.02  # two real outliers
    assert ttdata.count_outliers(weights, example.mask) == [0, 1, 0, 0, 1]
    old = np.sum(weights[:n, :width] < 0.1, axis=1)  # the old count
    assert old.tolist() == (padding + [0, 1, 0, 0, 1]).tolist() != ttdata.count_outliers(weights, example.mask)
