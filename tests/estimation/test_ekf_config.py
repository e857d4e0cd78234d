"""The EKF's start as a time window (any camera rate) and its configuration as data (one compiled filter for
every noise, gate and prior), on synthetic launcher trials with known parameters."""

import dataclasses

import jax
import numpy as np
import pytest

from ttjax.compilation import count_compilations
from ttjax.estimation import ekf as F
from ttjax.estimation.init_fit import init_mask
from ttjax.estimation.synthetic import simulate_trials
from ttjax.params import Params

CONFIG = F.FilterConfig(obs_noise=0.005)  # as tests/estimation/test_ekf.py: its compiled filter is shared


@pytest.fixture(scope="module")
def sixty():
    """tests/estimation/test_ekf.py's trials (8 at 60 Hz) and config: the compiled filter is shared."""
    return simulate_trials(8, Params(), seed=3)[0]


def _start(t, mask, config=CONFIG):
    inside = np.asarray(init_mask(t, mask, config))
    last = np.max(np.where(inside, np.arange(inside.shape[-1]), 0), axis=-1)
    return np.take_along_axis(t, last[..., None], -1)[..., 0] - t[..., 0], inside.sum(-1)


@pytest.mark.parametrize("rate, count", [(60.0, 13), (178.0, 36), (180.0, 37), (20.0, 6)])
def test_start_window_has_the_same_duration_at_any_rate(rate, count):
    """0.2 s of flight at any rate (12 intervals at 60 Hz, as [K18]'s N = 12), at least 6 observations (at
    20 Hz the window holds 5, so the minimum count rules); dropped frames shorten the count, not the time."""
    t = np.arange(int(rate))[None] / rate
    mask = np.ones_like(t, bool)
    duration, n = _start(t, mask)
    assert n[0] == count
    if rate > 30:
        assert duration[0] == pytest.approx(0.2, abs=1.0 / rate)
        mask[0, 3:9] = False  # 6 dropped frames inside the window
        duration2, n2 = _start(t, mask)
        assert duration2[0] == pytest.approx(duration[0]) and n2[0] == count - 6
    jittered = t + np.random.default_rng(0).uniform(-0.2, 0.2, t.shape) / rate
    d = _start(jittered - jittered[:, :1], mask)[0][0]
    assert 0.2 - 1.4 / rate <= d <= 0.2 + 1e-9 or rate < 30  # the last frame inside 0.2 s (jitter ±0.2 frame)


@pytest.mark.slow
def test_prediction_from_the_start_is_comparable_at_60_and_180_hz():
    """The same 8 flights seen at 180 Hz and (every third frame) at 60 Hz, each predicted from its start
    window: at 180 Hz at least as good as at 60 Hz (up to 30 %); with the former N = 12 samples (67 ms at
    180 Hz) at least 1.5× worse."""
    t180, _ = simulate_trials(8, Params(), seed=3, rate=180.0, outliers=0.0)
    keep = np.zeros(t180.max_len, bool)
    keep[::3] = True
    t60 = dataclasses.replace(
        t180, t=t180.t[:, keep], pos=t180.pos[:, keep], mask=t180.mask[:, keep], lengths=(t180.lengths + 2) // 3
    )
    err = {}
    for name, trials, cfg in (("60", t60, CONFIG), ("180", t180, CONFIG), ("180, N=12", t180, None)):
        cfg = dataclasses.replace(CONFIG, n_init=12) if cfg is None else cfg
        k = F.start_samples(trials, cfg)
        err[name] = float(np.mean(F.predict_rest(trials, Params(), k, cfg)))
    assert err["180"] < 1.3 * err["60"], err
    assert err["180, N=12"] > 1.5 * err["180"], err


def test_configs_are_data_one_compiled_filter(sixty):
    """Different noise, gate, window and spin prior run through one compiled program: no new trace of the
    filter (``ttjax.compilation`` counts them from JAX's monitoring events)."""
    trials = sixty
    F.run_filter(trials, Params(), CONFIG)
    other = dataclasses.replace(
        CONFIG, obs_noise=(0.004, 0.006, 0.005), gate=3.0, process_noise=0.3, init_window=0.15, spin_prior=(-50.0, 0, 0)
    )
    with count_compilations() as seen:
        res = F.run_filter(trials, Params(), other)
    assert seen.traces_of(F.filter_batch) == 0, seen.traces
    assert sum(seen.compiles.values()) == 0, seen.compiles  # not even a small eager program (the cut is on the host)
    base = F.run_filter(trials, Params(), CONFIG)
    assert not np.allclose(np.asarray(res.mean), np.asarray(base.mean))  # the settings took effect


def test_gate_matches_the_chi2_quantile():
    """The traced gate accepts exactly up to the χ²₃ quantile of the 2σ two-sided tail (d² = 8.0249)."""
    d2 = F.FilterConfig().gate_d2
    assert d2 == pytest.approx(8.0249, abs=1e-3)
    nis = np.array([d2 * (1 - 1e-9), d2 * (1 + 1e-9)])
    traced = jax.jit(F.gate_accepts)(nis, 2.0)  # the filter's path: the gate is data
    assert np.asarray(traced).tolist() == [True, False]
    assert np.asarray(F.gate_accepts(nis, 2.0)).tolist() == [True, False]  # a constant gate (the closed loop)


def test_compilation_counter_sees_a_static_argument_retrace():
    """The counter the test above relies on: a new static value traces (and compiles) the function again, a
    new traced value does not."""
    scale = jax.jit(lambda x, k: x * k, static_argnames="k")
    scale(1.0, k=2)
    with count_compilations() as seen:
        scale(3.0, k=2)  # same program
    assert seen.traces_of(scale) == 0
    with count_compilations() as seen:
        scale(3.0, k=5)  # a new static value: a new program
    assert seen.traces_of(scale) == 1 and seen.compiles["jit(<lambda>)"] == 1, (seen.traces, seen.compiles)
