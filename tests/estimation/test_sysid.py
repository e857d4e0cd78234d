"""Parameter estimation on synthetic trials with known parameters, 5 mm noise and 3 % gross outliers at 60 Hz."""

import dataclasses

import numpy as np
import pytest

import ttjax
from ttjax.estimation import sysid
from ttjax.estimation.parameters import MODELS, NAMES, VIF_LIMIT, get, resolve
from ttjax.estimation.report import plausibility_flags, uncertainty
from ttjax.estimation.synthetic import simulate_trials
from ttjax.params import Params, load_params, save_params

TRUTH = dataclasses.replace(Params(), table=dataclasses.replace(Params().table, z=-0.94))
BASE = Params()  # starts 3 cm off in z_T


@pytest.fixture(scope="module")
def racket_fit():
    trials, truth = simulate_trials(8, TRUTH, seed=1, racket=True, duration=(0.75, 0.85))
    return trials, truth, sysid.fit(trials, model="all", params=BASE)


def test_recovers_parameters_within_2_percent_and_3_se(racket_fit):
    _, _, res = racket_fit
    assert res.free.sum() == 6  # g is known physics: fixed unless asked for
    assert res.estimate[res.names.index("ball.gravity")] == pytest.approx(BASE.ball.gravity)
    assert not any("per-trial spins" in f or "plausible" in f for fl in res.flags.values() for f in fl)
    assert np.all(res.vif[res.free] < VIF_LIMIT)
    for name, est, se, free in zip(res.names, res.estimate, res.stderr, res.free, strict=True):
        if not free:
            continue
        true = float(get(TRUTH, name))
        assert np.isfinite(se) and se > 0, name
        assert abs(est - true) < 3 * se, (name, est, true, se)
        if name != "ball.racket_friction":
            assert abs(est - true) < 0.02 * abs(true), (name, est, true)
    # κ = 0.02 changes the tangential velocity by 2 %: 8 strikes pin it only to ≈ 15 %, and the fit says so.
    k = res.names.index("ball.racket_friction")
    assert res.stderr[k] < 0.5 * res.estimate[k]


def test_outliers_downweighted(racket_fit):
    trials, truth, res = racket_fit
    out = np.concatenate(truth["outlier"])
    w = np.concatenate([res.weights[i, :m] for i, m in enumerate(np.asarray(trials.lengths))])
    assert out.sum() >= 5
    assert np.all(w[out] < 0.1)
    # Cauchy weight 1/(1 + (s/c)²) at the median inlier s = median of χ₃ (σ is defined by it), c = 3.
    assert abs(np.median(w[~out]) - 1 / (1 + (1.5382 / 3.0) ** 2)) < 0.05
    assert abs(res.sigma - 0.005) < 0.001  # robust residual σ ≈ the noise


def test_params_roundtrip(racket_fit, tmp_path):
    _, _, res = racket_fit
    path = save_params(res.params, tmp_path / "params.toml")
    loaded = load_params(path)
    assert loaded.table.z == pytest.approx(float(res.estimate[res.names.index("table.z")]))
    assert loaded.ball.drag == pytest.approx(float(res.estimate[0]))
    assert ttjax.fit is sysid.fit


def test_no_racket_data_keeps_racket_fixed_and_flags():
    trials, _ = simulate_trials(8, TRUTH, seed=2)
    res = sysid.fit(trials, model="all", params=BASE)
    k = res.names.index("ball.racket_restitution")
    assert not res.free[k] and res.estimate[k] == BASE.ball.racket_restitution
    assert any("no racket strike" in f for f in res.flags["ball.racket_restitution"])
    assert abs(res.estimate[res.names.index("table.z")] + 0.94) < 0.02 * 0.94
    assert np.all(np.isfinite(res.rms)) and np.all(res.trial_status == 0)


def test_g_fixed_by_default_and_plus_adds():
    assert "ball.gravity" not in MODELS["all"] and "ball.gravity" not in MODELS["flight"]
    assert resolve("all", ["+ball.gravity"]) == (*MODELS["all"], "ball.gravity")
    assert resolve("all", ["ball.drag", "ball.gravity"]) == ("ball.drag", "ball.gravity")
    with pytest.raises(ValueError, match="unknown parameter"):
        resolve("all", ["+ball.gravty"])
    with pytest.raises(ValueError, match="'\\+'"):
        resolve("all", ["+ball.gravity", "ball.drag"])


def test_flags_implausible_and_spin_confounded():
    """g traded against the Magnus term of free spins: its variance explodes once the spins are free, and the
    estimate leaves the physical range; C_D, seen by the data independently of the spins, is not flagged."""
    names = NAMES
    free = np.array([n in ("ball.drag", "ball.gravity", "table.z") for n in names])
    base = np.array([float(get(Params(), n)) for n in names])
    theta = base.copy()
    theta[names.index("ball.gravity")] = -8.19
    theta[names.index("table.z")] = base[names.index("table.z")] - 0.04  # 4 cm low: plausible
    i, g, z = (names.index(n) for n in ("ball.drag", "ball.gravity", "table.z"))
    known = np.eye(8) * 1e-3
    known[i, i], known[g, g], known[z, z] = 4.0, 1.0, 9.0
    known[i, g] = known[g, i] = 0.5
    # Spins free: g's information is almost all explained by the spin block (Schur complement removes it).
    free_h = known.copy()
    free_h[g, g], free_h[i, g], free_h[g, i] = 0.07, 0.05, 0.05
    stderr, _, flags, vif = uncertainty(free_h, free, theta, 1e-4, known, base)
    assert vif[g] > VIF_LIMIT and vif[i] < 2 and vif[z] == pytest.approx(1.0)
    assert np.isnan(vif[names.index("ball.table_friction")])
    assert any("per-trial spins" in f for f in flags["ball.gravity"])
    assert any("plausible range" in f for f in flags["ball.gravity"])
    assert "ball.drag" not in flags and "table.z" not in flags
    assert plausibility_flags(theta + 0.2 * np.eye(8)[z], base, free)["table.z"]
    assert stderr[g] > stderr[i]
