"""Parameter estimation from recorded ball trials ([K18] App. A), by joint robust nonlinear least squares.

One problem over all trials at once, fitted to the *raw* observations through the differentiable model of
``ttjax.estimation.ekf.transition`` (flight (9), table rebound (10–13) and racket contact (14–16) inside the steps):

* unknowns: per trial the initial state (b₀, ḃ₀) and a constant spin ω (nuisance, 9 each), and global
  parameters: flight C_D, table μ_t, ε_t, z_T, racket κ, ε_r (g and C_L optional, fixed by default);
* racket strikes (A.4): the strike sample is the racket–ball minimum distance; the contact itself is the
  crossing of nᵀ(b − r) = r_B inside the step, the racket moving with its recorded velocity;
* loss: Cauchy (default), Huber or L2 on each observation's 3-D residual norm, scaled by a robust residual
  σ (median); solved by iteratively reweighted Levenberg–Marquardt with the *Schur complement* over the
  per-trial 9×9 blocks, so a step costs O(n_trials · 9³ + n_globals³);
* standard errors: the global block of the inverse Gauss–Newton Hessian, scaled by the robust residual
  variance; identifiability flags from relative SEs, near-null eigenvectors of the (correlation-scaled)
  reduced Hessian, the variance inflation by the per-trial spin block (reduced Hessian with the spins
  eliminated vs with them known, ``VIF_LIMIT``) and estimates outside a physical range (``PLAUSIBLE``).

Identifiability: the Magnus term only sees C_L ω, so C_L and the spin magnitude are confounded in flight; by
default C_L is *fixed* (at the base value) and ω is free per trial with a weak Gaussian prior (σ_ω = 500 rad/s)
that removes the component of ω along ḃ that the flight cannot see. Ask for ``estimate=(..., "lift")`` to
free C_L anyway; the flags then report the confounding. g is known physics (−9.80 m/s² to 0.1 %) and fixed
by default too: with spin free per trial, the Magnus term C_L ω × ḃ of a launcher's strong topspin is nearly
a constant vertical acceleration per trial and trades off against g (on recorded launcher data a free g
came out at −8.2 m/s²). Add it with ``estimate=("+ball.gravity",)``. μ_t is unidentifiable when the bounce rolls (α at its
2/5 cap, e.g. under strong topspin) and is flagged as such.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.data.batching import pad_batch
from ttjax.estimation.ekf import FilterConfig
from ttjax.estimation.init_fit import fit_initial
from ttjax.params import Params
from ttjax.physics.transition import RacketSample, trajectory_jac

__all__ = [
    "GLOBALS",
    "MODELS",
    "PLAUSIBLE",
    "VIF_LIMIT",
    "FitConfig",
    "FitResult",
    "fit",
    "plausibility_flags",
    "racket_arrays",
    "simulate_trials",
    "spin_inflation",
]

GLOBALS: tuple[tuple[str, str, str], ...] = (
    ("ball", "drag", "C_D"),
    ("ball", "lift", "C_L"),
    ("ball", "gravity", "g"),
    ("ball", "table_friction", "mu_t"),
    ("ball", "table_restitution", "eps_t"),
    ("table", "z", "z_T"),
    ("ball", "racket_friction", "kappa"),
    ("ball", "racket_restitution", "eps_r"),
)
"""The global parameters the fit knows: (section, field, symbol)."""

NAMES = tuple(f"{s}.{f}" for s, f, _ in GLOBALS)
MODELS: dict[str, tuple[str, ...]] = {
    "flight": ("ball.drag",),
    "bounce": ("ball.table_friction", "ball.table_restitution", "table.z"),
    "racket": ("ball.racket_friction", "ball.racket_restitution"),
    "all": (
        "ball.drag",
        "ball.table_friction",
        "ball.table_restitution",
        "table.z",
        "ball.racket_friction",
        "ball.racket_restitution",
    ),
}
"""The parameter sets of the models. g is known physics (−9.80 m/s² to 0.1 %) and is *not* estimated by any
model: with a free spin per trial the Magnus term trades off against it (on launcher data with strong topspin
a free g lands far from −9.8). Add it with ``estimate=("+ball.gravity",)`` to test the data against it."""

PLAUSIBLE: dict[str, tuple[float, float]] = {
    "ball.drag": (0.05, 0.3),
    "ball.lift": (0.0, 0.01),
    "ball.gravity": (-9.9, -9.7),
    "ball.table_friction": (0.0, 0.5),
    "ball.table_restitution": (0.6, 1.0),
    "table.z": (-0.1, 0.1),
    "ball.racket_friction": (0.0, 0.5),
    "ball.racket_restitution": (0.5, 1.0),
}
"""Physically plausible range of each global (C_D in 1/m, C_L in 1/rad, g in m/s²); ``table.z`` is relative
to the base value (within 0.1 m of it). An estimate outside it is flagged: it is absorbing model error or is
confounded with something free (typically the per-trial spin)."""

VIF_LIMIT = 10.0
"""Flag a global whose variance grows more than this factor when the per-trial spins are free rather than
known (the variance inflation factor of the spin block, from the Schur-complement reduced Hessians)."""

_RACKET = ("ball.racket_friction", "ball.racket_restitution")
_LOWER = np.array([0.0, 0.0, -30.0, 0.0, 0.0, -np.inf, 0.0, 0.0])
_UPPER = np.array([2.0, 0.1, -0.5, 2.0, 1.0, np.inf, 1.0, 1.0])
_CHI3_MEDIAN = 1.5382  # median of ‖e‖/σ for a 3-D standard Gaussian e
_LOSSES = ("cauchy", "huber", "l2")


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """Solver configuration (static under ``jit``).

    Attributes:
      loss: "cauchy" (default, redescending: gross outliers get ≈ 0 weight), "huber" or "l2".
      loss_scale: c of the loss, in robust σ of the 3-D residual norm.
      outer: reweighting rounds; inner: Levenberg–Marquardt iterations per round.
      spin_prior_std: σ_ω of the zero-mean spin prior, rad/s.
      init: filter configuration of the per-trial initial fit (first ``n_init`` samples).
      substeps, integrator: integration per sample interval.
      min_sigma: floor of the robust residual σ, m.
      strike_distance: a racket–ball minimum distance above this means "no strike in this trial", m.
    """

    loss: str = "cauchy"
    loss_scale: float = 3.0
    outer: int = 4
    inner: int = 6
    spin_prior_std: float = 500.0
    init: FilterConfig = FilterConfig(obs_noise=0.005)
    substeps: int = 1
    integrator: str = "rk4"
    min_sigma: float = 1e-4
    strike_distance: float = 0.25


class FitResult(NamedTuple):
    """Result of :func:`fit`.

    Attributes:
      params: the fitted ``Params`` (fixed parameters keep the base values); write with ``save_params``.
      names: dotted names of the global parameters (``GLOBALS`` order); free: which were estimated.
      estimate, stderr, base: (8,) values, standard errors (NaN where fixed or unidentifiable) and base values.
      flags: per name, a list of reasons it is poorly identified (empty: fine).
      correlation: (8, 8) correlation of the estimated globals (0 on fixed ones).
      vif: (8,) variance inflation of each estimated global by the free per-trial spins (variance with the
        spins free / with them known; NaN where fixed); above ``VIF_LIMIT`` it is flagged.
      state0: (n, 6) fitted initial (b, ḃ) per trial; spin: (n, 3) rad/s; fitted: (n, L, 3) positions.
      weights: (n, L) robust weights (≈ 0 for outliers); rms: (n,) weighted residual RMS per trial, m.
      sigma: robust residual σ per coordinate, m; cost: final cost; history: (iterations,) cost.
      strike: (n,) strike sample index (−1: none); trial_status: (n,) 0 ok, 1 too few observations.
      model: the model name; n_obs: observations used.
    """

    params: Params
    names: tuple[str, ...]
    free: np.ndarray
    estimate: np.ndarray
    stderr: np.ndarray
    base: np.ndarray
    flags: dict[str, list[str]]
    correlation: np.ndarray
    vif: np.ndarray
    state0: np.ndarray
    spin: np.ndarray
    fitted: np.ndarray
    weights: np.ndarray
    rms: np.ndarray
    sigma: float
    cost: float
    history: np.ndarray
    strike: np.ndarray
    trial_status: np.ndarray
    model: str
    n_obs: int

    def spin_prior(self) -> tuple[np.ndarray, float]:
        """The fitted trials' typical spin: per-axis median ω (3,) rad/s and a robust spread (the largest
        per-axis 1.4826 · MAD, at least 10 rad/s). A launcher's spin is a property of the setup, like C_D."""
        ok = self.trial_status == 0
        spin = self.spin[ok] if ok.any() else self.spin
        med = np.median(spin, axis=0)
        spread = 1.4826 * np.median(np.abs(spin - med), axis=0)
        return med, float(max(np.max(spread), 10.0))

    def filter_config(self, config: FilterConfig | None = None) -> FilterConfig:
        """``config`` (default ``FitConfig().init``) with the fitted observation noise σ and the spin prior of
        the initial fit set to :meth:`spin_prior`: the filter's 12-sample initialisation then starts from the setup's spin instead
        of ω = 0 ± 500 rad/s, which 0.2 s of flight cannot resolve (the Magnus term is small over it)."""
        config = FitConfig().init if config is None else config
        med, std = self.spin_prior()
        spin = tuple(float(v) for v in med)
        return dataclasses.replace(config, spin_prior=spin, spin_prior_std=std, obs_noise=float(self.sigma))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (no arrays of per-sample size)."""
        sym = {f"{s}.{f}": k for s, f, k in GLOBALS}
        fin = lambda x: float(x) if np.isfinite(x) else None
        return {
            "model": self.model,
            "n_trials": int(len(self.rms)),
            "n_obs": self.n_obs,
            "sigma_m": self.sigma,
            "cost": self.cost,
            "parameters": {
                n: {
                    "symbol": sym[n],
                    "free": bool(f),
                    "estimate": float(e),
                    "stderr": fin(se),
                    "base": float(b),
                    "flags": self.flags.get(n, []),
                    "spin_vif": fin(v),
                }
                for n, f, e, se, b, v in zip(
                    self.names, self.free, self.estimate, self.stderr, self.base, self.vif, strict=True
                )
            },
            "trials": {
                "rms_m": [float(r) for r in self.rms],
                "spin_rad_s": self.spin.tolist(),
                "strike_index": [int(s) for s in self.strike],
                "status": [int(s) for s in self.trial_status],
                "outliers": [int(c) for c in np.sum(self.weights < 0.1, axis=1)],
            },
            "spin_prior": {"mean_rad_s": self.spin_prior()[0].tolist(), "std_rad_s": self.spin_prior()[1]},
            "history": [float(c) for c in self.history],
        }


def _get(params: Params, name: str):
    section, field = name.split(".")
    return getattr(getattr(params, section), field)


def _with_globals(params: Params, theta: jax.Array) -> Params:
    """``params`` with the eight ``GLOBALS`` replaced by ``theta`` (8,)."""
    ball = {f: theta[i] for i, (s, f, _) in enumerate(GLOBALS) if s == "ball"}
    table = {f: theta[i] for i, (s, f, _) in enumerate(GLOBALS) if s == "table"}
    return dataclasses.replace(
        params, ball=dataclasses.replace(params.ball, **ball), table=dataclasses.replace(params.table, **table)
    )


# Racket data -----------------------------------------------------------------------------------------


def racket_arrays(trials, params: Params, strike_distance: float = 0.25):
    """Per-sample racket position, velocity, unit normal (n, L, 3), the strike window (n, L) bool and the
    strike sample (n,) (−1: none) from ``trials.extra``: columns rx..rz, rvx..rvz, rnx..rnz, or joint angles
    q1..q7 (with qd1..qd7, else finite differences) through ``ttjax.physics.kinematics.racket_state``.

    The strike sample is argmin_j ‖b_j − r_j‖ over samples with both recorded ([K18] A.4); the contact may
    happen in the interval before or after it. Normals are oriented towards the incoming ball.
    """
    t, pos, mask = np.asarray(trials.t), np.asarray(trials.pos), np.asarray(trials.mask, bool)
    n, length = t.shape
    ex, exm = trials.extra, trials.extra_mask
    cols = lambda names: np.stack([np.asarray(ex[c], float) for c in names], axis=-1)
    have = lambda names: all(c in ex for c in names)
    zeros = np.zeros((n, length, 3))
    if have(("rx", "ry", "rz", "rvx", "rvy", "rvz", "rnx", "rny", "rnz")):
        rpos, rvel, rn = cols(("rx", "ry", "rz")), cols(("rvx", "rvy", "rvz")), cols(("rnx", "rny", "rnz"))
        rec = np.all([np.asarray(exm[c], bool) for c in ("rx", "ry", "rz", "rnx", "rny", "rnz")], axis=0)
    elif have(tuple(f"q{i}" for i in range(1, 8))):
        from ttjax.physics.kinematics import racket_state

        q = cols(tuple(f"q{i}" for i in range(1, 8)))
        if have(tuple(f"qd{i}" for i in range(1, 8))):
            qd = cols(tuple(f"qd{i}" for i in range(1, 8)))
        else:
            qd = np.gradient(q, axis=1) / np.gradient(t, axis=1)[..., None]
        st = racket_state(jnp.asarray(q), jnp.asarray(qd), params.wam)
        rpos, rvel, rn = np.asarray(st.pos), np.asarray(st.vel), np.asarray(st.normal)
        rec = np.all([np.asarray(exm[f"q{i}"], bool) for i in range(1, 8)], axis=0)
    else:
        return zeros, zeros, zeros + np.array([0.0, 0.0, 1.0]), np.zeros((n, length), bool), np.full(n, -1)
    rn = rn / np.maximum(np.linalg.norm(rn, axis=-1, keepdims=True), 1e-12)
    dist = np.where(rec & mask, np.linalg.norm(pos - rpos, axis=-1), np.inf)
    strike = np.argmin(dist, axis=1)
    ok = np.min(dist, axis=1) < strike_distance
    strike = np.where(ok, strike, -1)
    idx = np.arange(length)
    window = ok[:, None] & ((idx == strike[:, None] - 1) | (idx == strike[:, None]))
    pre = np.clip(strike - 1, 0, length - 1)
    rows = np.arange(n)
    side = np.sign(np.sum(rn[rows, pre] * (pos[rows, pre] - rpos[rows, pre]), axis=-1))
    rn = rn * np.where(side == 0, 1.0, side)[:, None, None]
    return rpos, rvel, rn, window, strike


# Solver ----------------------------------------------------------------------------------------------


def _weights(d, mask, config: FitConfig):
    dm = jnp.where(mask, d, jnp.nan)
    sigma = jnp.maximum(jnp.nanmedian(dm) / _CHI3_MEDIAN, config.min_sigma)
    s = d / sigma
    c = config.loss_scale
    if config.loss == "cauchy":
        w = 1.0 / (1.0 + (s / c) ** 2)
    elif config.loss == "huber":
        w = jnp.minimum(1.0, c / jnp.maximum(s, 1e-12))
    else:
        w = jnp.ones_like(s)
    return jnp.where(mask, w, 0.0), sigma


def _blocks(e, jac, w, sigma, z, free, prior_std):
    """Normal-equation blocks of one trial from residuals e (L, 3) and their Jacobian (L, 3, 9 + K) w.r.t.
    (b₀, ḃ₀, ω, θ): A (9, 9), B (9, K), C (K, K), a (9,), c (K,)."""
    sw = jnp.sqrt(w)
    r = (sw[:, None] * e / sigma).reshape(-1)
    jr = (sw[:, None, None] * jac / sigma).reshape(-1, jac.shape[-1])
    jz, jg = jr[:, :9], jr[:, 9:] * free
    pz = jnp.zeros((3, 9), e.dtype).at[:, 6:].set(jnp.eye(3, dtype=e.dtype) / prior_std)
    rp = z[6:] / prior_std
    a_mat = jz.T @ jz + pz.T @ pz
    return a_mat, jz.T @ jg, jg.T @ jg, jz.T @ r + pz.T @ rp, jg.T @ r


def _evaluate(z, theta, t, pos, racket, params, config: FitConfig):
    """The direct forward model of one trial: residuals e (L, 3) of the model positions at the sample times
    and their Jacobian (L, 3, 17) w.r.t. (b₀, ḃ₀, ω, θ), through ``ttjax.estimation.ekf.trajectory_jac``."""
    build = lambda pv: (pv[:3], _with_globals(params, pv[3:]))
    xs, jac = trajectory_jac(
        z[:6],
        jnp.concatenate([z[6:], theta]),
        t,
        build,
        substeps=config.substeps,
        integrator=config.integrator,
        racket=racket,
    )
    return xs[:, :3] - pos, jac[:, :3]


@functools.partial(jax.jit, static_argnames="config")
def _initial(t, pos, mask, params, config: FitConfig):
    """Per-trial start z₀ = (b₀, ḃ₀, ω) (n, 9) from ``ttjax.estimation.ekf.fit_initial`` on the first
    ``config.init.n_init`` samples (the first position at rest where that fails) and whether it worked (n,)."""
    k = config.init.n_init
    init = jax.vmap(lambda a, b, c: fit_initial(a, b, c, params, config.init))(t[:, :k], pos[:, :k], mask[:, :k])
    z0 = jnp.where(init.ok[:, None], init.z, jnp.concatenate([pos[:, 0], jnp.zeros_like(pos[:, 0]), init.z[:, 6:]], 1))
    return z0, init.ok


@functools.partial(jax.jit, static_argnames=("model", "config"))
def _solve(
    model, t, pos, mask, data, params, z0, theta0, free, config: FitConfig, weights0=None, sigma0=None, reweight=True
):
    """Robust Levenberg–Marquardt over all trials with the Schur complement over the per-trial blocks.

    ``model(z, theta, t, pos, data, params, config) -> (e, jac)`` is the per-trial forward model (static, so
    hashable: a module-level function or a frozen dataclass): residuals e (L, 3) of one trial's model
    positions at its sample times ``t`` (L,) against ``pos`` (L, 3) and their Jacobian (L, 3, 9 + K) w.r.t.
    the nuisance z = (b₀, ḃ₀, ω) at t[0] and the globals θ (K,) (``GLOBALS`` order). ``data`` is the
    model's per-trial input (a pytree with a leading trial axis), ``params`` the base parameters; z0 (n, 9)
    and θ0 (K,) the start, ``free`` (K,) 1 for the estimated globals. ``weights0`` (n, L) and ``sigma0`` ()
    are the robust weights and σ of the first round where ``reweight`` (a traced bool) is False; else they
    are computed at the start (pass arrays to both calls of a staged fit so that they share one program).

    Returns (z, θ, e, w, σ, cost, history, reduced Hessian, reduced Hessian with the spins known).
    """
    dtype = pos.dtype
    k_glob = theta0.shape[0]
    lo, hi = jnp.asarray(_LOWER, dtype), jnp.asarray(_UPPER, dtype)
    prior_std = config.spin_prior_std

    def evaluate(z, theta):
        return jax.vmap(lambda zi, ti, pi, di: model(zi, theta, ti, pi, di, params, config))(z, t, pos, data)

    def cost_of(e, z, w, sigma):
        return jnp.sum(w * jnp.sum(e * e, axis=-1)) / sigma**2 + jnp.sum((z[:, 6:] / prior_std) ** 2)

    def blocks(e, jac, w, sigma, z):
        return jax.vmap(lambda *a: _blocks(*a, free, prior_std))(e, jac, w, sigma * jnp.ones(e.shape[0], dtype), z)

    def step(bl, lam):
        a_mat, b_mat, c_mat, a_vec, c_vec = bl
        eye9 = jnp.eye(9, dtype=dtype)
        a_d = a_mat + lam * jnp.diagonal(a_mat, axis1=1, axis2=2)[..., None] * eye9 + 1e-9 * eye9
        c_sum = jnp.sum(c_mat, 0)
        c_d = c_sum + lam * jnp.diag(jnp.diag(c_sum)) + jnp.diag(1.0 - free) + 1e-12 * jnp.eye(k_glob, dtype=dtype)
        ainv_b = jnp.linalg.solve(a_d, b_mat)
        ainv_a = jnp.linalg.solve(a_d, a_vec[..., None])[..., 0]
        schur = c_d - jnp.einsum("nij,nik->jk", b_mat, ainv_b)
        rhs = -(jnp.sum(c_vec, 0) - jnp.einsum("nij,ni->j", b_mat, ainv_a))
        dg = jnp.linalg.solve(schur, rhs) * free
        dz = -ainv_a - jnp.einsum("nij,j->ni", ainv_b, dg)
        return dz, dg

    e0 = jnp.zeros_like(pos)
    jac0 = jnp.zeros((*pos.shape[:2], 3, 9 + k_glob), dtype)
    w0 = mask.astype(dtype) if weights0 is None else jnp.where(mask, weights0, 0.0).astype(dtype)
    s0 = jnp.asarray(config.init.obs_noise if sigma0 is None else sigma0, dtype)
    n_iter = config.outer * config.inner

    def body(carry, k):
        z_b, th_b, e_b, jac_b, cost_b, z_t, th_t, w, sigma, lam = carry
        e, jac = evaluate(z_t, th_t)
        cost = cost_of(e, z_t, w, sigma)
        better = jnp.isfinite(cost) & (cost < cost_b)
        pick = lambda a, b: jnp.where(better, a, b)
        z_b, th_b, e_b, jac_b, cost_b = (
            pick(z_t, z_b),
            pick(th_t, th_b),
            pick(e, e_b),
            pick(jac, jac_b),
            pick(cost, cost_b),
        )
        lam = jnp.where(better, jnp.maximum(lam * 0.3, 1e-9), lam * 10.0)
        # New robust weights at the start of each round, at the best point so far.
        renew = ((k == 0) & reweight) | ((k + 1) % config.inner == 0)
        w_new, s_new = _weights(jnp.linalg.norm(e_b, axis=-1), mask, config)
        w, sigma = jnp.where(renew, w_new, w), jnp.where(renew, s_new, sigma)
        cost_b = jnp.where(renew, cost_of(e_b, z_b, w, sigma), cost_b)
        dz, dg = step(blocks(e_b, jac_b, w, sigma, z_b), lam)
        z_t = z_b + dz
        th_t = jnp.clip(th_b + dg, lo, hi)
        return (z_b, th_b, e_b, jac_b, cost_b, z_t, th_t, w, sigma, lam), cost_b

    carry = (z0, theta0, e0, jac0, jnp.asarray(jnp.inf, dtype), z0, theta0, w0, s0, jnp.asarray(1e-3, dtype))
    carry, history = jax.lax.scan(body, carry, jnp.arange(n_iter))
    z, theta, e, jac, cost, _, _, w, sigma, _ = carry

    # Standard errors: global block of the inverse Gauss–Newton Hessian (Schur complement at λ = 0).
    a_mat, b_mat, c_mat, _, _ = blocks(e, jac, w, sigma, z)
    eye9 = jnp.eye(9, dtype=dtype)
    ainv_b = jnp.linalg.solve(a_mat + 1e-9 * eye9, b_mat)
    schur = jnp.sum(c_mat, 0) - jnp.einsum("nij,nik->jk", b_mat, ainv_b)
    # The same with the spins known (only b₀, ḃ₀ eliminated): the variance inflation due to the spin block.
    ainv_bs = jnp.linalg.solve(a_mat[:, :6, :6] + 1e-9 * jnp.eye(6, dtype=dtype), b_mat[:, :6])
    schur_known = jnp.sum(c_mat, 0) - jnp.einsum("nij,nik->jk", b_mat[:, :6], ainv_bs)
    return z, theta, e, w, sigma, cost, history, schur, schur_known


def fit(
    trials,
    *,
    model: str = "all",
    params: Params | None = None,
    config: FitConfig = FitConfig(),
    estimate: Sequence[str] | None = None,
) -> FitResult:
    """Estimate ball-model parameters from recorded trials by joint robust nonlinear least squares.

    Args:
      trials: ``ttjax.data.trials.Trials`` (positions in the ttjax frame; racket columns or joint angles optional).
      model: which globals to estimate: "flight" (C_D), "bounce" (μ_t, ε_t, z_T), "racket" (κ, ε_r) or
        "all" (all of them; κ, ε_r only where racket data show a strike). g and C_L stay at the base values.
      params: base parameters (start values and values of the fixed ones); ``Params()`` if None.
      config: solver settings.
      estimate: dotted names (``GLOBALS``) replacing the model's set, or, all prefixed with "+", added to it
        (e.g. ``("+ball.gravity",)`` to free g as well).
    Returns: a :class:`FitResult`; ``result.params`` is a ``Params`` with the estimates.
    """
    if model not in MODELS:
        raise ValueError(f"model: unknown {model!r} (expected one of {sorted(MODELS)})")
    if config.loss not in _LOSSES:
        raise ValueError(f"loss: unknown {config.loss!r} (expected one of {_LOSSES})")
    params = Params() if params is None else params
    names = _resolve(model, estimate)
    n_trials, length = np.shape(trials.t)
    rpos, rvel, rn, window, strike = racket_arrays(trials, params, config.strike_distance)
    has_strike = bool(np.any(strike >= 0))
    free = np.array([n in names and (n not in _RACKET or has_strike) for n in NAMES], float)
    t, pos, mask, rpos, rvel, rn, window = pad_batch(trials.t, trials.pos, trials.mask, rpos, rvel, rn, window)
    window = window.astype(bool) & (np.arange(t.shape[1]) < length)
    racket = RacketSample(jnp.asarray(rpos), jnp.asarray(rvel), jnp.asarray(rn), jnp.asarray(window))
    jparams = jax.tree.map(lambda a: jnp.asarray(a, jnp.asarray(pos).dtype), params)
    base = np.array([float(_get(params, n)) for n in NAMES])
    t, pos, mask = jnp.asarray(t), jnp.asarray(pos), jnp.asarray(mask)
    z0, init_ok = _initial(t, pos, mask, jparams, config)
    solved = _solve(_evaluate, t, pos, mask, racket, jparams, z0, jnp.asarray(base), jnp.asarray(free), config)
    return _result(
        trials, solved, init_ok, params=params, names=names, free=free, base=base, strike=strike, model=model
    )


def _result(trials, solved, init_ok, *, params: Params, names, free, base, strike, model: str) -> FitResult:
    """A :class:`FitResult` from the (padded) output of :func:`_solve`: standard errors from the reduced
    Hessian scaled by the robust residual variance, identifiability flags, fitted positions, weights."""
    z, theta, e, w, sigma, cost, history, schur, schur_known = solved
    n_trials, length = np.shape(trials.t)
    z, e, w = (np.asarray(a)[:n_trials] for a in (z, e, w))
    theta = np.asarray(theta)
    sigma, schur, schur_known = float(sigma), np.asarray(schur), np.asarray(schur_known)
    mask_n = np.asarray(trials.mask, bool)
    w = w[:, :length]
    e = e[:, :length]
    n_obs = int(mask_n.sum())
    n_free = int(free.sum())
    dof = max(3 * n_obs - 9 * n_trials - n_free, 1)
    s2 = float(np.sum(w * np.sum(e * e, axis=-1)) / sigma**2 / dof)
    stderr, corr, flags, vif = _uncertainty(schur, free.astype(bool), theta, s2, schur_known, base)
    for n, f in zip(NAMES, free, strict=True):
        if n in names and not f:
            flags.setdefault(n, []).append("no racket strike in the data: kept fixed")
    rms = np.sqrt(np.sum(w * np.sum(e * e, -1), 1) / np.maximum(np.sum(w, 1), 1e-12))
    fitted = np.asarray(trials.pos) + e
    out_params = _with_globals(params, [float(v) for v in theta])
    return FitResult(
        params=out_params,
        names=NAMES,
        free=free.astype(bool),
        estimate=theta,
        stderr=stderr,
        base=base,
        flags=flags,
        correlation=corr,
        vif=vif,
        state0=z[:, :6],
        spin=z[:, 6:],
        fitted=fitted,
        weights=w,
        rms=rms,
        sigma=sigma,
        cost=float(cost),
        history=np.asarray(history),
        strike=strike,
        trial_status=np.where(np.asarray(init_ok)[:n_trials], 0, 1),
        model=model,
        n_obs=n_obs,
    )


def _resolve(model: str, estimate: Sequence[str] | None) -> tuple[str, ...]:
    """The names to estimate: the model's set, replaced by ``estimate``, or extended by its "+name" entries."""
    if estimate is None:
        return tuple(MODELS[model])
    estimate = [n.strip() for n in estimate if n.strip()]
    if any(n.startswith("+") for n in estimate):
        if not all(n.startswith("+") for n in estimate):
            raise ValueError("estimate: either all names start with '+' (add to the model's set) or none")
        estimate = list(MODELS[model]) + [n[1:] for n in estimate if n[1:] not in MODELS[model]]
    for n in estimate:
        if n not in NAMES:
            raise ValueError(f"estimate: unknown parameter {n!r} (known: {', '.join(NAMES)})")
    return tuple(estimate)


def plausibility_flags(theta, base, free) -> dict[str, list[str]]:
    """Flags for free globals whose estimate lies outside ``PLAUSIBLE`` (``table.z``: relative to its base)."""
    flags: dict[str, list[str]] = {}
    for j, name in enumerate(NAMES):
        if not free[j]:
            continue
        lo, hi = PLAUSIBLE[name]
        if name == "table.z":
            lo, hi = lo + base[j], hi + base[j]
        if not lo <= theta[j] <= hi:
            flags.setdefault(name, []).append(
                f"{theta[j]:.4g} outside the plausible range [{lo:.4g}, {hi:.4g}]: absorbing model error or confounded"
            )
    return flags


def spin_inflation(schur: np.ndarray, schur_known: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(8,) variance inflation of each free global by the per-trial spins: diag of the inverse reduced Hessian
    with the spins eliminated over the same with the spins known (NaN where fixed or dead)."""
    vif = np.full(len(free), np.nan)
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return vif
    h, hk = (0.5 * (m + m.T) for m in (schur[np.ix_(idx, idx)], schur_known[np.ix_(idx, idx)]))
    d = np.sqrt(np.maximum(np.diag(hk), 0.0))
    live = d > 1e-12 * max(d.max(), 1e-300)
    if not live.any():
        return vif
    sc = np.outer(d[live], d[live])
    cov = np.linalg.pinv(h[np.ix_(live, live)] / sc, rcond=1e-12, hermitian=True)
    cov_k = np.linalg.pinv(hk[np.ix_(live, live)] / sc, rcond=1e-12, hermitian=True)
    vif[idx[live]] = np.diag(cov) / np.maximum(np.diag(cov_k), 1e-300)
    return vif


def _uncertainty(
    schur: np.ndarray,
    free: np.ndarray,
    theta: np.ndarray,
    s2: float,
    schur_known: np.ndarray | None = None,
    base: np.ndarray | None = None,
):
    """Standard errors, correlations, identifiability flags and spin VIFs from the reduced Hessians."""
    k = len(theta)
    stderr = np.full(k, np.nan)
    corr = np.zeros((k, k))
    flags: dict[str, list[str]] = {}
    vif = np.full(k, np.nan)
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return stderr, corr, flags, vif
    h = schur[np.ix_(idx, idx)]
    h = 0.5 * (h + h.T)
    d = np.sqrt(np.maximum(np.diag(h), 0.0))
    dead = d <= 1e-12 * max(d.max(), 1e-300)
    dn = np.where(dead, 1.0, d)
    hn = h / dn[:, None] / dn[None, :]
    vals, vecs = np.linalg.eigh(hn)
    for j in np.flatnonzero(dead):
        flags.setdefault(NAMES[idx[j]], []).append("the data do not depend on it (zero gradient)")
    small = vals < 1e-6 * max(vals.max(), 1e-300)
    for v in vecs[:, small].T:
        for j in np.flatnonzero(np.abs(v) > 0.3):
            if not dead[j]:
                others = [NAMES[idx[i]] for i in np.flatnonzero(np.abs(v) > 0.3) if i != j]
                flags.setdefault(NAMES[idx[j]], []).append(
                    "near-null direction of the Hessian" + (f" with {', '.join(others)}" if others else "")
                )
    live = ~dead
    if live.any():
        hl = hn[np.ix_(live, live)]
        cov_n = np.linalg.pinv(hl, rcond=1e-12)
        sd = np.sqrt(np.maximum(np.diag(cov_n), 0.0))
        sub = idx[live]
        stderr[sub] = np.sqrt(s2) * sd / dn[live]
        c = cov_n / np.outer(np.where(sd > 0, sd, 1), np.where(sd > 0, sd, 1))
        corr[np.ix_(sub, sub)] = c
    for j in idx:
        if np.isfinite(stderr[j]) and abs(theta[j]) > 0 and stderr[j] > 0.5 * abs(theta[j]):
            flags.setdefault(NAMES[j], []).append(f"relative standard error {stderr[j] / abs(theta[j]):.0%} > 50%")
    if schur_known is not None:
        vif = spin_inflation(schur, schur_known, free)
        for j in idx:
            if vif[j] > VIF_LIMIT:
                flags.setdefault(NAMES[j], []).append(
                    f"confounded with the per-trial spins (variance inflation ×{vif[j]:.0f} > {VIF_LIMIT:g})"
                )
    if base is not None:
        for name, f in plausibility_flags(theta, base, free).items():
            flags.setdefault(name, []).extend(f)
    return stderr, corr, flags, vif


# Synthetic data ----------------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames="dt")
def _fine_flight(pos, vel, spin, params, dt):
    from ttjax.physics.predict import predict

    return predict(pos, vel, spin, params, dt=dt, horizon=1.2, integrator="rk4")


def simulate_trials(
    n: int,
    params: Params | None = None,
    *,
    seed: int = 0,
    rate: float = 60.0,
    noise: float = 0.005,
    outliers: float = 0.03,
    duration: tuple[float, float] = (0.8, 1.0),
    racket: bool = False,
    spin_x: tuple[float, float] = (-30.0, 30.0),
):
    """Synthetic launcher trials flown by ``ttjax.physics.ball.predict`` (RK4 at rate/10 steps) with known parameters.

    Balls start near (0, −4.1, −0.7) with v ≈ (·, 4–5, 3–3.8) m/s and spin ω_x ∈ ``spin_x`` (mild, so that the bounce slides and μ_t is identifiable); each bounces
    on the robot's court. Samples at ``rate`` Hz for a duration drawn from ``duration``; Gaussian ``noise``
    (m) per coordinate and a fraction ``outliers`` of samples displaced by 0.1–0.5 m. With ``racket``, a
    racket (normal tilted at random, moving at 1.5–3 m/s) strikes each ball when it reaches y = −1.0 m after
    the bounce (durations grow by 0.2 s, at most 1.2 s; trials without 0.15 s of flight after it are redrawn); columns rx..rz (the racket centre), rvx..rvz, rnx..rnz are added per sample.

    Returns: (``ttjax.data.trials.Trials``, a dict of truths: "pos0", "vel0", "spin", "outlier" masks and noise-free "clean" positions per trial).
    """
    from ttjax.data.trials import make_trials
    from ttjax.physics.ball import racket_contact

    params = Params() if params is None else params
    rng = np.random.default_rng(seed)
    sub = 10
    dt = 1.0 / (rate * sub)
    times, positions, extras, truth = [], [], [], {"pos0": [], "vel0": [], "spin": [], "outlier": [], "clean": []}
    for _attempt in range(20):
        if len(times) >= n:
            break
        m = 8 * n
        x = rng.uniform(-0.3, 0.3, m)
        p0 = np.stack([x, np.full(m, -4.1), np.full(m, -0.7)], 1) + rng.normal(0, 0.02, (m, 3))
        v0 = np.stack([-0.8 * x + rng.normal(0, 0.2, m), rng.uniform(4.0, 5.0, m), rng.uniform(3.0, 3.8, m)], 1)
        w = np.stack([rng.uniform(*spin_x, m), rng.normal(0, 20, m), rng.normal(0, 20, m)], 1)
        pred = _fine_flight(jnp.asarray(p0), jnp.asarray(v0), jnp.asarray(w), params, dt)
        good = np.asarray(pred.bounced) & (np.asarray(pred.table.pos)[:, 1] > params.table.y_net)
        good &= np.asarray(pred.bounces) == 1
        path = np.asarray(pred.pos)
        vel = np.asarray(pred.vel)
        extend = 0.2 if racket else 0.0  # a strike needs flight after it
        steps_all = np.round(np.minimum(rng.uniform(*duration, m) + extend, 1.2) * rate).astype(int) * sub
        if racket:
            fine_t = np.arange(path.shape[1]) * dt
            after = (fine_t[None] > np.asarray(pred.table.time)[:, None]) & (path[:, :, 1] > -1.0)
            kc_all = np.where(after.any(1), np.argmax(after, 1), path.shape[1] - 1)
            good &= after.any(1) & (kc_all * dt < steps_all * dt - 0.15)
            nrm_all = np.stack([rng.uniform(-0.6, 0.6, m), -np.ones(m), rng.uniform(0.3, 1.0, m)], 1)
            nrm_all /= np.linalg.norm(nrm_all, axis=1, keepdims=True)
            rv_all = np.stack([rng.uniform(-1, 1, m), -rng.uniform(1.5, 3.0, m), rng.uniform(0.0, 1.5, m)], 1)
            rows = np.arange(m)
            bc, vc = path[rows, kc_all], vel[rows, kc_all]
            out = racket_contact(
                jnp.asarray(vc), jnp.asarray(w), jnp.asarray(rv_all), jnp.asarray(nrm_all), params.ball
            )
            rest = np.asarray(_fine_flight(jnp.asarray(bc), out, jnp.asarray(w), params, dt).pos)
            u_all = rng.normal(0, 0.02, (m, 3))
        for i in np.flatnonzero(good):
            if len(times) == n:
                break
            steps = int(steps_all[i])
            xs, ex = path[i, : steps + 1 : sub].copy(), {}
            if racket:
                kc, nrm, rv, u = int(kc_all[i]), nrm_all[i], rv_all[i], u_all[i]
                tc = kc * dt
                full = np.concatenate([path[i, :kc], rest[i]])[: steps + 1]
                xs = full[::sub].copy()
                rc = path[i, kc] - params.ball.ball_radius * nrm + (u - (u @ nrm) * nrm)
                tk = np.arange(len(xs)) / rate
                rp = rc + np.outer(tk - tc, rv)
                ex = {c: rp[:, j] for j, c in enumerate(("rx", "ry", "rz"))}
                ex |= {c: np.full(len(tk), rv[j]) for j, c in enumerate(("rvx", "rvy", "rvz"))}
                ex |= {c: np.full(len(tk), nrm[j]) for j, c in enumerate(("rnx", "rny", "rnz"))}
            k = len(xs)
            obs = xs + rng.normal(0, noise, xs.shape)
            bad = rng.random(k) < outliers
            bad[0] = False
            d = rng.normal(size=(k, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            obs[bad] += d[bad] * rng.uniform(0.1, 0.5, (int(bad.sum()), 1))
            times.append(np.arange(k) / rate)
            positions.append(obs)
            extras.append(ex)
            truth["pos0"].append(p0[i])
            truth["vel0"].append(v0[i])
            truth["spin"].append(w[i])
            truth["outlier"].append(bad)
            truth["clean"].append(xs)
    if len(times) < n:
        raise RuntimeError("simulate_trials: could not draw enough trials for these settings (longer duration?)")
    trials = make_trials(times, positions, extra=extras if racket else None, source="<synthetic>")
    return trials, truth
