"""Honest fit reports on synthetic trials: parameters the data cannot see are withheld (base value written),
cluster-robust standard errors cover the trial-to-trial spread that Gauss–Newton ones miss, the observation
noise comes from the residuals and sets the EKF's gate, and the [filter] section round-trips."""

import dataclasses

import numpy as np
import pytest

import ttjax
from ttjax.data.trials import concat_trials
from ttjax.estimation import ekf as F
from ttjax.estimation.clustered import cluster_stderr, noise_per_axis
from ttjax.estimation.filter_file import load_filter, load_spin_prior, save_filter
from ttjax.estimation.parameters import LOWER, NAMES
from ttjax.estimation.problem import FitConfig
from ttjax.estimation.report import FitResult
from ttjax.estimation.synthetic import simulate_trials
from ttjax.estimation.validity import at_bound, withheld
from ttjax.optim.least_squares import NormalBlocks
from ttjax.params import Params, load_params

# 8 trials of 0.8–1.0 s at 60 Hz, as tests/estimation/test_sysid.py: one compiled fit for all of them.
N = 8


def _hetero(seed, drag_std, noise=0.002):
    """N trials, each flown with its own C_D = 0.141 · (1 + drag_std · z), z ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    parts = []
    for i in range(N):
        p = Params()
        p = dataclasses.replace(p, ball=dataclasses.replace(p.ball, drag=0.141 * (1 + drag_std * rng.normal())))
        tr, _ = simulate_trials(1, p, seed=1000 * seed + i, noise=noise, outliers=0.0)
        parts.append(dataclasses.replace(tr, names=(f"{seed}-{i}",)))
    return concat_trials(parts)


@pytest.fixture(scope="module")
def clean2mm():
    """Fits of four sessions (seeds 3–6) of N trials with 2 mm noise, no outliers."""
    out = []
    for seed in (3, 4, 5, 6):
        trials, _ = simulate_trials(N, Params(), seed=seed, noise=0.002, outliers=0.0)
        out.append((trials, ttjax.fit(trials, model="all")))
    return out


@pytest.mark.slow
def test_noise_per_axis_within_20_percent(clean2mm):
    """Each session's σ per axis within 20 % of the true 2 mm (the spread of a MAD over ≈ 450 residuals per
    axis is ≈ 8 %), their mean within 10 %. (Seed 2, not used here, gives +21 % on y: its raw noise MAD is
    +5 % and its fit adds the rest.)"""
    noise = np.array([res.noise for _, res in clean2mm])
    assert np.all(np.abs(noise / 0.002 - 1) < 0.2), noise
    assert np.all(np.abs(noise.mean(0) / 0.002 - 1) < 0.1), noise


@pytest.mark.slow
def test_flight_only_data_withhold_the_bounce(clean2mm):
    """``--model all`` on data that end before the bounce: μ_t, ε_t, z_T have zero gradient and are withheld;
    the written params keep their defaults (never ε_t = 0)."""
    trials, _ = clean2mm[0]
    y = np.asarray(trials.pos)[..., 1]
    before = np.asarray(trials.mask) & (y < -2.6)  # the bounce is on the robot's court (y > y_net = -2.53 m)
    flight = dataclasses.replace(trials, mask=before)
    res = ttjax.fit(flight, model="all")
    for name in ("ball.table_friction", "ball.table_restitution", "table.z"):
        assert name in res.withheld and "unidentifiable" in res.withheld[name], res.withheld
    assert res.params.ball.table_restitution == Params().ball.table_restitution
    assert res.params.ball.table_friction == Params().ball.table_friction
    assert "ball.drag" not in res.withheld and res.params.ball.drag == pytest.approx(res.estimate[0])


def test_withheld_rules():
    free = np.zeros(8, bool)
    mu, eps, cd = (NAMES.index(n) for n in ("ball.table_friction", "ball.table_restitution", "ball.drag"))
    free[[mu, eps, cd]] = True
    theta = np.array([0.14, 0.001, -9.8, LOWER[mu] + 1e-4, 0.9, -0.9, 0.02, 0.78])
    se = np.array([0.01, np.nan, np.nan, 0.0015, np.nan, np.nan, np.nan, np.nan])
    out = withheld(theta, se, free, {}, rolling=(0, 10))
    assert "lower fitting bound" in out["ball.table_friction"]
    assert "no finite standard error" in out["ball.table_restitution"]
    assert "ball.drag" not in out
    theta[mu] = 0.1
    assert "rolls" in withheld(theta, se, free, {}, rolling=(9, 10))["ball.table_friction"]
    assert "ball.table_friction" not in withheld(theta, se, free, {}, rolling=(5, 10))
    assert at_bound(theta, free) == {}
    # flight-only data (no fitted bounce with samples after it): the rebound globals are not seen
    se[eps] = 0.01
    none = withheld(theta, se, free, {}, rolling=(0, 0))
    assert set(none) == {"ball.table_friction", "ball.table_restitution"} and "no fitted flight" in none[NAMES[eps]]
    # ε_t = 0.12 ± 0.16 (as on a real flight-only session): ± 2 SE spans its plausible range [0.6, 1]
    theta[eps], se[eps] = 0.12, 0.16
    assert "plausible range" in withheld(theta, se, free, {}, rolling=(0, 10))["ball.table_restitution"]


def test_cluster_stderr_closed_form():
    """A linear model y_ij = a_i + θ x_ij + e_ij (cluster intercepts a_i the nuisance): the sandwich SE equals
    the textbook CR1 estimator on the within-transformed data."""
    rng = np.random.default_rng(0)
    n, m = 12, 9
    x = rng.normal(size=(n, m))
    u = rng.normal(size=n)  # a per-cluster slope error: residuals correlated within a cluster
    e = rng.normal(size=(n, m)) * 0.1 + 0.3 * u[:, None] * x
    xc = x - x.mean(1, keepdims=True)
    ec = e - e.mean(1, keepdims=True)
    ec = ec - xc * (np.sum(xc * ec) / np.sum(xc * xc))  # residuals at the least-squares solution
    # the blocks at the solution: J = [1, x] per cluster, r = the residuals
    a = np.full((n, 1, 1), float(m))
    b = x.sum(1)[:, None, None]
    c = (x * x).sum(1)[:, None, None]
    a_vec = ec.sum(1)[:, None]
    c_vec = (x * ec).sum(1)[:, None]
    blocks = NormalBlocks(a, b, c, a_vec, c_vec)
    hess = np.array([[np.sum(c) - np.sum(b[:, 0, 0] ** 2 / m)]])
    se = cluster_stderr(blocks, hess, np.array([True]), n)[0]
    sxx = np.sum(xc * xc)
    meat = n / (n - 1) * np.sum(np.sum(xc * ec, 1) ** 2)
    assert se == pytest.approx(np.sqrt(meat) / sxx, rel=1e-9)


@pytest.mark.slow
def test_cluster_se_covers_the_spread_of_heterogeneous_trials():
    """A per-trial random drag offset (8 %): over re-draws of the session the C_D estimates spread several
    Gauss–Newton SEs, while the cluster-robust SE is of the size of the spread."""
    est, gn, cl = [], [], []
    for seed in range(6):
        res = ttjax.fit(_hetero(seed, 0.08), model="flight")
        est.append(res.estimate[0])
        gn.append(res.stderr[0])
        cl.append(res.stderr_cluster[0])
    spread = np.std(est, ddof=1)
    assert np.median(gn) < 0.5 * spread, (gn, spread)
    assert 0.5 * spread < np.median(cl) < 2.0 * spread, (cl, spread)


@pytest.mark.slow
def test_fitted_noise_sets_the_gate_at_8mm():
    """8 mm noise: the initial fit's 5 mm (FitConfig().init) gates out a large share of good observations;
    with the noise fitted from the residuals the 2σ gate rejects about its nominal 4.5 %."""
    trials, _ = simulate_trials(N, Params(), seed=2, noise=0.008, outliers=0.0)
    res = ttjax.fit(trials, model="all")
    cfg0 = FitConfig().init
    rej = {}
    for name, cfg in (("default", cfg0), ("fitted", res.filter_config(cfg0))):
        out = F.run_filter(trials, res.params, cfg)
        st = np.asarray(out.sample_status)[np.asarray(trials.mask)]
        rej[name] = np.mean(st[st != F.Status.INIT] == F.Status.REJECTED)
    assert rej["default"] > 0.15 and rej["fitted"] < 0.09, rej
    assert np.all(np.abs(res.noise / 0.008 - 1) < 0.2), res.noise


def test_filter_section_round_trip(tmp_path):
    """params.toml with the [filter] section: load_params still reads the physics, load_filter the EKF's
    noise and spin prior, and the planners' spin from it; a bad value names the field."""
    params = Params()
    params = dataclasses.replace(params, ball=dataclasses.replace(params.ball, drag=0.17))
    cfg = F.FilterConfig(obs_noise=(0.004, 0.007, 0.005), spin_prior=(-180.0, 3.5, -10.0), spin_prior_std=42.0)
    path = ttjax.save_params(params, tmp_path / "params.toml")
    save_filter(cfg, path)
    assert load_params(path) == params
    back = load_filter(path)
    assert back == cfg
    assert load_spin_prior(path) == ((-180.0, 3.5, -10.0), 42.0)
    from ttjax.cli.plan import spin_option

    assert spin_option(str(path)) == [-180.0, 3.5, -10.0]  # ttjax plan --spin fit/params.toml
    assert load_filter(ttjax.save_params(params, tmp_path / "plain.toml")) == F.FilterConfig()
    bad = tmp_path / "bad.toml"
    bad.write_text("[filter]\nobs_noise = -1.0\n")
    with pytest.raises(ttjax.ParamsError, match="filter.obs_noise"):
        load_filter(bad)


def test_noise_per_axis_is_robust():
    """MAD σ per axis of Gaussian residuals (2, 4, 8 mm) with 5 % gross outliers of either sign: the closed
    form of the MAD under that contamination, σ Φ⁻¹(½ + ¼/(1 − ε)) / Φ⁻¹(¾) (+6 %), to 3 % (n = 16000)."""
    from scipy.stats import norm

    rng = np.random.default_rng(1)
    sig = np.array([0.002, 0.004, 0.008])
    e = rng.normal(size=(20, 1000, 3)) * sig
    bad = rng.random((20, 1000)) < 0.05
    e[bad] += 0.3 * rng.choice([-1.0, 1.0], size=(int(bad.sum()), 3))
    mask = np.ones((20, 1000), bool)
    mask[:, 800:] = False
    e[:, 800:] = 5.0  # padding: ignored
    expect = sig * norm.ppf(0.5 + 0.25 / (1 - 0.05)) / norm.ppf(0.75)
    np.testing.assert_allclose(noise_per_axis(e, mask, 0), expect, rtol=0.03)


@pytest.mark.slow
def test_fit_writes_noise_and_spin_for_the_filter(clean2mm):
    _, res = clean2mm[0]
    cfg = res.filter_config()
    assert cfg.obs_noise == pytest.approx(tuple(res.noise))
    assert cfg.spin_prior == pytest.approx(tuple(res.spin_prior()[0]))


def test_outliers_count_recorded_samples_not_padding():
    """fit.json's ``outliers`` (``FitResult.to_dict``): recorded samples with a robust weight below 0.1; the
    padding of a shorter trial has weight 0 but is no sample (it was counted: 15–20 per trial on real data)."""
    n, length = 2, 10
    mask = np.ones((n, length), bool)
    mask[1, 6:] = False  # trial 1: 6 samples and 4 of padding
    weights = np.where(mask, 0.9, 0.0)
    weights[0, 3] = 0.01  # one outlier in trial 0
    res = FitResult(
        params=Params(),
        names=NAMES,
        free=np.zeros(8, bool),
        estimate=np.zeros(8),
        stderr=np.full(8, np.nan),
        base=np.zeros(8),
        flags={},
        correlation=np.zeros((8, 8)),
        vif=np.full(8, np.nan),
        state0=np.zeros((n, 6)),
        spin=np.zeros((n, 3)),
        fitted=np.zeros((n, length, 3)),
        weights=weights,
        rms=np.zeros(n),
        sigma=0.005,
        cost=0.0,
        history=np.zeros(1),
        strike=np.full(n, -1),
        trial_status=np.zeros(n, int),
        model="all",
        n_obs=int(mask.sum()),
        mask=mask,
    )
    assert res.to_dict()["trials"]["outliers"] == [1, 0]
    assert res.outliers(threshold=0.95) == [10, 6]
