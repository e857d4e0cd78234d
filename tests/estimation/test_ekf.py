"""EKF and smoother on synthetic trials flown by ttjax.physics.ball with known parameters (5 mm noise, 3 % outliers)."""

import numpy as np
import pytest

from ttjax.estimation import ekf as F
from ttjax.estimation.synthetic import simulate_trials
from ttjax.params import Params

CONFIG = F.FilterConfig(obs_noise=0.005)  # the noise of the data; the same config as FitConfig().init


@pytest.fixture(scope="module")
def synthetic():
    trials, truth = simulate_trials(8, Params(), seed=3)
    return trials, truth, F.run_filter(trials, Params(), CONFIG)


def _after_init(trials, res):
    status = np.asarray(res.sample_status)
    return np.asarray(trials.mask) & (status != F.Status.INIT)


def test_nis_consistent(synthetic):
    """Mean NIS of the one-step predictions of good observations ≈ 3 (the observation dimension).

    The filter's model equals the generator's, so the only slack is the process noise Q (which covers the
    initial spin error); the tolerance is 3 standard errors of a χ²₃ mean over M samples, sqrt(6/M), plus
    0.3 for the gate (rejected good observations make later predictions slightly broader) and Q.
    """
    trials, truth, res = synthetic
    out = np.zeros(np.shape(trials.mask), bool)
    for i, bad in enumerate(truth["outlier"]):
        out[i, : len(bad)] = bad
    use = _after_init(trials, res) & ~out
    nis = np.asarray(res.nis)[use]
    tol = 3 * np.sqrt(6 / nis.size) + 0.3
    assert abs(nis.mean() - 3.0) < tol, (nis.mean(), tol)
    assert np.all(np.asarray(res.status) == F.TrialStatus.OK)


def test_outliers_rejected_by_gate(synthetic):
    trials, truth, res = synthetic
    after = _after_init(trials, res)
    out = np.zeros(after.shape, bool)
    for i, bad in enumerate(truth["outlier"]):
        out[i, : len(bad)] = bad
    acc = np.asarray(res.accepted)
    assert (out & after).sum() >= 3
    assert not np.any(acc[out & after]), "a gross outlier passed the gate"
    good = after & ~out
    # 2σ gate ↔ 4.55 % of good observations expected outside; allow for sampling (M ≈ 300).
    assert 1 - acc[good].mean() < 0.1


def test_vmap_equals_single_trial_runs(synthetic):
    trials, _, res = synthetic
    assert len(set(np.asarray(trials.lengths).tolist())) > 1
    for i in (0, 5):
        one = F.run_filter(trials.select([i]), Params(), CONFIG)
        m = int(trials.lengths[i])
        np.testing.assert_allclose(np.asarray(one.mean[0, :m]), np.asarray(res.mean[i, :m]), atol=1e-9)
        np.testing.assert_array_equal(np.asarray(one.accepted[0, :m]), np.asarray(res.accepted[i, :m]))


def test_smoother_beats_filter_and_observations(synthetic):
    trials, truth, res = synthetic
    sm = F.smooth(res)
    after = _after_init(trials, res)
    err_f, err_s, err_o = [], [], []
    for i, clean in enumerate(truth["clean"]):
        m = len(clean)
        keep = after[i, :m]
        err_f.append(np.linalg.norm(np.asarray(res.mean[i, :m, :3]) - clean, axis=1)[keep])
        err_s.append(np.linalg.norm(np.asarray(sm.mean[i, :m, :3]) - clean, axis=1)[keep])
        err_o.append(np.linalg.norm(np.asarray(trials.pos[i, :m]) - clean, axis=1)[keep])
    f, s, o = (np.median(np.concatenate(e)) for e in (err_f, err_s, err_o))
    assert s < f < o, (s, f, o)
    assert np.all(np.isfinite(np.asarray(sm.cov)))


def test_masked_samples_are_predictions_and_gap_resets(synthetic):
    trials, _, _ = synthetic
    mask = np.asarray(trials.mask).copy()
    mask[:, 15:50] = False  # 35 samples ≈ 0.58 s unseen: longer than the 0.5 s reset gap
    res = F.run_filter(trials, Params(), CONFIG, mask=mask)
    status = np.asarray(res.sample_status)
    assert np.all(status[:, 15:50] == F.Status.PREDICTED)
    long = np.asarray(trials.lengths) > 50
    assert long.sum() >= 3
    assert np.all(status[long, 50] == F.Status.RESET)
    for leaf in (res.mean, res.cov, res.nis, res.innovation):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_too_few_observations_is_a_status_not_nan(synthetic):
    trials, _, _ = synthetic
    mask = np.asarray(trials.mask).copy()
    mask[0, 2:] = False
    res = F.run_filter(trials, Params(), CONFIG, mask=mask)
    assert int(res.status[0]) == F.TrialStatus.TOO_FEW
    assert int(res.status[1]) == F.TrialStatus.OK
    assert np.all(np.isfinite(np.asarray(res.mean)))
