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
