"""Ball state estimation: an extended Kalman filter and an extended Rauch–Tung–Striebel smoother.

The filter of [K18] §3.1 (eq. 17) and App. B, on the ball state x = (b, ḃ) ∈ R⁶ with the models of
``ttjax.physics.ball``: flight (9) with drag and Magnus force, spin ω a *parameter* (constant, estimated at
initialisation), and the table rebound (10–13) applied *inside* the prediction step at the crossing of the
table-top plane, so that the prediction and its Jacobian stay smooth functions of the state.

* Initialisation (App. B): from the first N observations (N = 12) a joint least-squares fit of the initial
  state and the spin by a few robust Gauss–Newton steps through the differentiable flight
  (:func:`fit_initial`); its covariance comes from the Gauss–Newton Hessian.
* Outliers: an observation whose Mahalanobis distance from the predicted observation exceeds the gate is
  rejected (App. B: "more than 2σ"). The gate is given in σ of a 1-D Gaussian and converted to the χ²₃ quantile
  of the same tail probability (2σ ↔ 95.45 %, d² ≤ 8.03), so that a correct filter rejects ≈ 4.5 % of good
  observations rather than the 26 % that ‖·‖ ≤ 2 would in three dimensions.
* Reset (App. B): an observation arriving more than ``reset_gap`` (0.5 s) after the last accepted one starts a
  new ball: position from the observation, velocity unknown (large covariance).
* Batching: :func:`run_filter` vmaps one ``lax.scan`` over padded trials; a masked (unobserved) sample is a
  pure prediction step. Every output is finite; per-sample and per-trial status codes say what happened.

Shapes: one trial has L samples; ``(n, L, 6)`` etc. for batches. Units SI, frame SCIENCE.md §1.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics.ball import on_table, racket_contact, step_rk4, step_symplectic, table_rebound

__all__ = [
    "FilterConfig",
    "FilterState",
    "StepInfo",
    "InitFit",
    "FilterResult",
    "SmoothResult",
    "RacketSample",
    "Status",
    "TrialStatus",
    "transition",
    "trajectory",
    "trajectory_jac",
    "fit_initial",
    "init_state",
    "filter_step",
    "run_filter",
    "smooth",
    "predict_rest",
    "pad_batch",
]


class Status:
    """Per-sample status codes of :class:`FilterResult` (``sample_status``)."""

    INIT = 0  # inside the initialisation window: estimate from the least-squares fit
    UPDATED = 1  # observation accepted, Kalman update done
    REJECTED = 2  # observation rejected by the gate (pure prediction)
    PREDICTED = 3  # no observation (masked / padding): pure prediction
    RESET = 4  # observation after a long gap: filter restarted on it


class TrialStatus:
    """Per-trial status codes of :class:`FilterResult` (``status``)."""

    OK = 0
    TOO_FEW = 1  # fewer than 3 observations in the initialisation window
    NONFINITE = 2  # the estimate became non-finite and was replaced by finite fillers


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """Configuration of the EKF (static under ``jit``); defaults follow [K18] App. B.

    Attributes:
      n_init: N, observations used by the initial least-squares fit (12 in [K18]).
      init_iterations: Gauss–Newton iterations of that fit.
      obs_noise: σ of each observed coordinate, m (R = σ² I).
      process_noise: spectral density q of a white-noise acceleration, m²/s³ (Q of a constant-velocity
        model over each interval); covers model error (spin, bounce).
      gate: rejection gate in σ of a 1-D Gaussian (None: accept all); see the module docstring.
      reset_gap: restart on an observation more than this long after the last accepted one, s.
      spin_prior, spin_prior_std: Gaussian prior on the spin ω in the initial fit, rad/s; it removes the
        component of ω along ḃ that the flight cannot see.
      estimate_spin: fit ω at initialisation (else ω = ``spin_prior``).
      reset_vel_std: velocity standard deviation after a reset, m/s.
      substeps: integration steps per sample interval; integrator: "rk4" or "symplectic".
      robust_scale: Huber threshold of the initial fit, in σ of the 3-D residual norm.
    """

    n_init: int = 12
    init_iterations: int = 6
    obs_noise: float = 0.01
    process_noise: float = 1.0
    gate: float | None = 2.0
    reset_gap: float = 0.5
    spin_prior: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spin_prior_std: float = 500.0
    estimate_spin: bool = True
    reset_vel_std: float = 10.0
    substeps: int = 1
    integrator: str = "rk4"
    robust_scale: float = 3.0

    @property
    def gate_d2(self) -> float:
        """Squared Mahalanobis gate: the χ²₃ quantile with the two-sided tail of ``gate`` σ."""
        if self.gate is None:
            return math.inf
        from scipy.stats import chi2

        return float(chi2.ppf(math.erf(self.gate / math.sqrt(2.0)), 3))


# Transition model --------------------------------------------------------------------------------------


class RacketSample(NamedTuple):
    """Racket state at the start of a sample interval (moving linearly over it) and whether it may strike.

    Attributes: pos (3,) m, vel (3,) m/s, normal (3,) unit, active () bool.
    """

    pos: jax.Array
    vel: jax.Array
    normal: jax.Array
    active: jax.Array


# The cubic Hermite interpolant of a step and a never-zero denominator, shared with ttjax.physics.ball's events.
_hermite, _hermite_slope, _nonzero = ballmod._hermite, ballmod._hermite_slope, ballmod._safe


def _root(f0, f1, m0, m1):
    """τ ∈ [0, 1] where the cubic Hermite interpolant (values f0, f1, slopes m0, m1 per unit τ) vanishes:
    the secant root refined by one Newton step, smooth in the step's end states (few operations on purpose:
    XLA compile time grows with the operation count)."""
    tau = jnp.clip(f0 / _nonzero(f0 - f1), 0.0, 1.0)
    return jnp.clip(tau - _hermite(f0, f1, m0, m1, tau) / _nonzero(_hermite_slope(f0, f1, m0, m1, tau)), 0.0, 1.0)


def _at(x0, v0, x1, v1, h, tau):
    return _hermite(x0, x1, v0 * h, v1 * h, tau), v0 + tau * (v1 - v0)


def _substep(x0, v0, spin, h, params: Params, step, racket: RacketSample | None, s0):
    """One integration step of length h with table (10–13) and racket (14–16) contacts inside it."""
    ball, table = params.ball, params.table
    x1, v1 = step(x0, v0, spin, h, ball)
    top = table.z + ball.ball_radius
    f0, f1 = x0[2] - top, x1[2] - top
    tau = _root(f0, f1, v0[2] * h, v1[2] * h)
    xc, vc = _at(x0, v0, x1, v1, h, tau)
    hit = (f0 > 0) & (f1 <= 0) & on_table(xc, table)
    xb, vb = step(xc, table_rebound(vc, spin, ball), spin, (1.0 - tau) * h, ball)
    x1, v1 = jnp.where(hit, xb, x1), jnp.where(hit, vb, v1)
    if racket is not None:
        n = racket.normal
        r0 = racket.pos + racket.vel * s0
        r1 = r0 + racket.vel * h
        g0 = jnp.dot(n, x0 - r0) - ball.ball_radius
        g1 = jnp.dot(n, x1 - r1) - ball.ball_radius
        sig = jnp.dot(n, v0 - racket.vel) * h, jnp.dot(n, v1 - racket.vel) * h
        tr = _root(g0, g1, *sig)
        xr, vr = _at(x0, v0, x1, v1, h, tr)
        strike = racket.active & (g0 > 0) & (g1 <= 0) & ~hit
        out = racket_contact(vr, spin, racket.vel, n, ball)
        xs, vs = step(xr, out, spin, (1.0 - tr) * h, ball)
        x1, v1 = jnp.where(strike, xs, x1), jnp.where(strike, vs, v1)
    return x1, v1


def transition(
    pos: jax.Array,
    vel: jax.Array,
    spin: jax.Array,
    dt: jax.Array | float,
    params: Params,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Ball state after ``dt`` seconds: flight (9) with the table bounce (10–13) and, if ``racket`` is
    given and active, a racket contact (14–16) found inside the step (crossing of nᵀ(b − r) = r_B).

    Args: pos, vel, spin (3,); dt () s (traced); params; substeps (static) integration steps over dt.
    Returns: (pos, vel) (3,) each.
    """
    step = {"rk4": step_rk4, "symplectic": step_symplectic}[integrator]
    h = jnp.asarray(dt) / substeps
    for i in range(substeps):
        pos, vel = _substep(pos, vel, spin, h, params, step, racket, i * h)
    return pos, vel


def trajectory(
    pos0: jax.Array,
    vel0: jax.Array,
    spin: jax.Array,
    t: jax.Array,
    params: Params,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Ball positions and velocities (L, 3) at sample times ``t`` (L,) from the state at ``t[0]``.

    ``racket`` (optional) holds per-interval racket samples with leading axis L (the last is unused).
    """
    dts = jnp.diff(t)

    def body(carry, inp):
        x, v = carry
        dt, rk = inp
        x, v = transition(x, v, spin, dt, params, substeps=substeps, integrator=integrator, racket=rk)
        return (x, v), (x, v)

    rk = None if racket is None else jax.tree.map(lambda a: a[:-1], racket)
    _, (xs, vs) = jax.lax.scan(body, (pos0, vel0), (dts, rk))
    return jnp.concatenate([pos0[None], xs]), jnp.concatenate([vel0[None], vs])


# Initialisation ----------------------------------------------------------------------------------------


def trajectory_jac(
    x0: jax.Array,
    pvec: jax.Array,
    t: jax.Array,
    build,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """States (L, 6) at sample times ``t`` (L,) and their Jacobians (L, 6, 6 + P) with respect to the initial
    state ``x0`` (6,) and a parameter vector ``pvec`` (P,), by the chain rule along the samples.

    ``build(pvec) -> (spin, params)`` maps the parameter vector to the model (e.g. spin and fitted globals).
    One Jacobian of :func:`transition` per interval (forward mode), so the compiled program stays small.
    """

    def f(x, pv, dt, rk):
        spin, params = build(pv)
        p, v = transition(x[:3], x[3:], spin, dt, params, substeps=substeps, integrator=integrator, racket=rk)
        out = jnp.concatenate([p, v])
        return out, out

    n_p = pvec.shape[0]
    s0 = jnp.concatenate([jnp.eye(6, dtype=x0.dtype), jnp.zeros((6, n_p), x0.dtype)], axis=1)

    def body(carry, inp):
        x, sens = carry
        dt, rk = inp
        (jx, jp), xn = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(x, pvec, dt, rk)
        sens = jx @ sens + jnp.concatenate([jnp.zeros((6, 6), x0.dtype), jp], axis=1)
        return (xn, sens), (xn, sens)

    rk = None if racket is None else jax.tree.map(lambda a: a[:-1], racket)
    _, (xs, ss) = jax.lax.scan(body, (x0, s0), (jnp.diff(t), rk))
    return jnp.concatenate([x0[None], xs]), jnp.concatenate([s0[None], ss])


class InitFit(NamedTuple):
    """Result of the initial least-squares fit on one window of N samples.

    Attributes:
      z: (9,) fitted (b, ḃ, ω) at the window's first sample time.
      pos, vel: (N, 3) fitted states at the window's sample times; cov: (N, 6, 6) their covariances.
      last: index of the last observed sample of the window; count: number of observed samples.
      weights: (N,) robust weights of the samples (0 for unobserved).
      ok: bool, enough observations and a finite result.
    """

    z: jax.Array
    pos: jax.Array
    vel: jax.Array
    cov: jax.Array
    last: jax.Array
    count: jax.Array
    weights: jax.Array
    ok: jax.Array


def _ballistic_guess(t, pos, mask, gravity):
    """Weighted least-squares (b₀, ḃ₀) of b = b₀ + ḃ₀τ + ½gτ² e_z, a start for Gauss–Newton."""
    tau = t - t[0]
    w = mask.astype(pos.dtype)
    target = pos - 0.5 * gravity * (tau**2)[:, None] * jnp.array([0.0, 0.0, 1.0], pos.dtype)
    a = jnp.stack([jnp.ones_like(tau), tau], axis=1)
    ata = (a * w[:, None]).T @ a + 1e-9 * jnp.eye(2, dtype=pos.dtype)
    coef = jnp.linalg.solve(ata, (a * w[:, None]).T @ target)
    return coef[0], coef[1]


def _huber(s, c):
    return jnp.where(s <= c, s * s, 2.0 * c * s - c * c)


def fit_initial(t: jax.Array, pos: jax.Array, mask: jax.Array, params: Params, config: FilterConfig) -> InitFit:
    """Joint robust least-squares fit of initial state and spin on N samples ([K18] App. B).

    Minimises Σ ρ(‖b(t_j; z) − y_j‖/σ) + ‖(ω − ω̄)/σ_ω‖² over z = (b₀, ḃ₀, ω) (ρ Huber) with
    Levenberg–Marquardt-damped Gauss–Newton steps through the differentiable flight, started from a
    ballistic least-squares fit. Each iteration evaluates the model and its Jacobian once.

    Args: t (N,) s; pos (N, 3) observations; mask (N,) bool; params; config.
    """
    dtype = pos.dtype
    sigma, c = config.obs_noise, config.robust_scale
    prior = jnp.asarray(config.spin_prior, dtype)
    prior_std = config.spin_prior_std if config.estimate_spin else 1e-6
    p0, v0 = _ballistic_guess(t, pos, mask, params.ball.gravity)
    w_obs = mask.astype(dtype)
    build = lambda spin: (spin, params)

    def evaluate(z):
        xs, jac = trajectory_jac(z[:6], z[6:], t, build, substeps=config.substeps, integrator=config.integrator)
        e = (xs[:, :3] - pos) / sigma
        s = jnp.sqrt(jnp.sum(e * e, axis=-1) + 1e-30)
        w = w_obs * jnp.minimum(1.0, c / s)
        cost = jnp.sum(w_obs * _huber(s, c)) + jnp.sum(((z[6:] - prior) / prior_std) ** 2)
        jr = jnp.sqrt(w)[:, None, None] * jac[:, :3, :] / sigma
        r = jnp.sqrt(w)[:, None] * e
        jp = jnp.concatenate([jnp.zeros((3, 6), dtype), jnp.eye(3, dtype=dtype) / prior_std], axis=1)
        jr = jnp.concatenate([jr.reshape(-1, 9), jp])
        r = jnp.concatenate([r.reshape(-1), (z[6:] - prior) / prior_std])
        return cost, jr.T @ jr, jr.T @ r, xs, jac, w

    def lm(carry, _):
        z_best, cost_best, h, g, xs_b, jac_b, w_b, z_try, lam = carry
        cost, h_t, g_t, xs, jac, w = evaluate(z_try)
        better = jnp.isfinite(cost) & (cost < cost_best)
        pick = lambda a, b: jnp.where(better, a, b)
        z_best, cost_best, h, g = pick(z_try, z_best), pick(cost, cost_best), pick(h_t, h), pick(g_t, g)
        xs_b, jac_b, w_b = pick(xs, xs_b), pick(jac, jac_b), pick(w, w_b)
        lam = jnp.where(better, lam * 0.3, lam * 10.0)
        damped = h + lam * jnp.diag(jnp.diag(h)) + 1e-12 * jnp.eye(9, dtype=dtype)
        z_try = z_best + jnp.linalg.solve(damped, -g)
        return (z_best, cost_best, h, g, xs_b, jac_b, w_b, z_try, lam), None

    z0 = jnp.concatenate([p0, v0, prior])
    n = t.shape[0]
    init = (
        z0,
        jnp.asarray(jnp.inf, dtype),
        jnp.eye(9, dtype=dtype),
        jnp.zeros(9, dtype),
        jnp.zeros((n, 6), dtype),
        jnp.zeros((n, 6, 9), dtype),
        w_obs,
        z0,
        jnp.asarray(1e-3, dtype),
    )
    (z, _, h, _, xs, jac, w, _, _), _ = jax.lax.scan(lm, init, None, length=config.init_iterations + 1)
    cov_z = jnp.linalg.inv(h + 1e-12 * jnp.eye(9, dtype=dtype))
    cov = jnp.einsum("nij,jk,nlk->nil", jac, cov_z, jac)
    count = jnp.sum(mask)
    last = jnp.max(jnp.where(mask, jnp.arange(n), 0))
    ok = (count >= 3) & jnp.all(jnp.isfinite(z)) & jnp.all(jnp.isfinite(cov))
    return InitFit(z, xs[:, :3], xs[:, 3:], cov, last, count, w, ok)


# Filter ------------------------------------------------------------------------------------------------


class FilterState(NamedTuple):
    """EKF state of one ball: mean (6,) = (b, ḃ), cov (6, 6), spin (3,), time t of the estimate, time of the
    last accepted observation ``t_seen`` (s)."""

    mean: jax.Array
    cov: jax.Array
    spin: jax.Array
    t: jax.Array
    t_seen: jax.Array


class StepInfo(NamedTuple):
    """What one :func:`filter_step` did: innovation (3,), NIS (), accepted (), status () int, the predicted
    mean (6,) and covariance (6, 6), and the transition Jacobian (6, 6)."""

    innovation: jax.Array
    nis: jax.Array
    accepted: jax.Array
    status: jax.Array
    pred_mean: jax.Array
    pred_cov: jax.Array
    jac: jax.Array


def _process_noise(dt, q, dtype):
    i3 = jnp.eye(3, dtype=dtype)
    top = jnp.concatenate([dt**3 / 3 * i3, dt**2 / 2 * i3], axis=1)
    bottom = jnp.concatenate([dt**2 / 2 * i3, dt * i3], axis=1)
    return q * jnp.concatenate([top, bottom], axis=0)


def init_state(
    t: jax.Array, pos: jax.Array, mask: jax.Array | None, params: Params, config: FilterConfig = FilterConfig()
) -> tuple[FilterState, InitFit]:
    """Initial filter state from the first N observations (:func:`fit_initial`), at the last observed one.

    Args: t (N,), pos (N, 3), mask (N,) or None (all observed).
    """
    mask = jnp.ones(t.shape, bool) if mask is None else mask
    fit = fit_initial(t, pos, mask, params, config)
    mean = jnp.concatenate([fit.pos[fit.last], fit.vel[fit.last]])
    cov = fit.cov[fit.last]
    cov = 0.5 * (cov + cov.T) + 1e-12 * jnp.eye(6, dtype=pos.dtype)
    state = FilterState(mean, cov, fit.z[6:], t[fit.last], t[fit.last])
    return _finite_state(state), fit


def _finite_state(state: FilterState) -> FilterState:
    good = jnp.all(jnp.isfinite(state.mean)) & jnp.all(jnp.isfinite(state.cov)) & jnp.all(jnp.isfinite(state.spin))
    eye = jnp.eye(6, dtype=state.mean.dtype)
    return FilterState(
        jnp.where(good, state.mean, 0.0),
        jnp.where(good, state.cov, eye),
        jnp.where(good, state.spin, 0.0),
        state.t,
        state.t_seen,
    )


def filter_step(
    state: FilterState,
    obs: jax.Array,
    t: jax.Array,
    params: Params,
    config: FilterConfig = FilterConfig(),
    observed: jax.Array | bool = True,
) -> tuple[FilterState, StepInfo]:
    """One EKF step to time ``t``: predict (flight + in-step bounce), gate, update; jittable, vmappable.

    Args:
      state: the estimate at ``state.t``; obs: observed position (3,) m at ``t``; observed: whether ``obs``
        is real (False: pure prediction). params; config (static).
    Returns: (new state, :class:`StepInfo`).
    """
    dtype = state.mean.dtype
    dt = t - state.t

    def f(x):
        p, v = transition(x[:3], x[3:], state.spin, dt, params, substeps=config.substeps, integrator=config.integrator)
        return jnp.concatenate([p, v])

    pred = f(state.mean)
    jac = jax.jacfwd(f)(state.mean)
    pcov = jac @ state.cov @ jac.T + _process_noise(dt, config.process_noise, dtype)
    pcov = 0.5 * (pcov + pcov.T)
    r = config.obs_noise**2 * jnp.eye(3, dtype=dtype)
    s = pcov[:3, :3] + r
    innov = obs - pred[:3]
    sinv_innov = jnp.linalg.solve(s, innov)
    nis = innov @ sinv_innov
    observed = jnp.asarray(observed)
    accept = observed & (nis <= config.gate_d2)
    gain = jnp.linalg.solve(s, pcov[:3, :]).T  # P Hᵀ S⁻¹, (6, 3)
    upd_mean = pred + gain @ innov
    ikh = jnp.eye(6, dtype=dtype) - gain @ jnp.eye(3, 6, dtype=dtype)
    upd_cov = ikh @ pcov @ ikh.T + gain @ r @ gain.T  # Joseph form
    mean = jnp.where(accept, upd_mean, pred)
    cov = jnp.where(accept, upd_cov, pcov)

    reset = observed & (t - state.t_seen > config.reset_gap)
    reset_mean = jnp.concatenate([obs, jnp.zeros(3, dtype)])
    reset_cov = jnp.diag(jnp.concatenate([jnp.full(3, config.obs_noise**2), jnp.full(3, config.reset_vel_std**2)]))
    mean = jnp.where(reset, reset_mean, mean)
    cov = jnp.where(reset, reset_cov.astype(dtype), cov)
    spin = jnp.where(reset, jnp.asarray(config.spin_prior, dtype), state.spin)
    accepted = accept | reset
    status = jnp.where(
        reset, Status.RESET, jnp.where(accept, Status.UPDATED, jnp.where(observed, Status.REJECTED, Status.PREDICTED))
    )
    new = FilterState(mean, 0.5 * (cov + cov.T), spin, jnp.asarray(t, dtype), jnp.where(accepted, t, state.t_seen))
    info = StepInfo(
        jnp.where(observed, innov, 0.0),
        jnp.where(observed, nis, 0.0),
        accepted,
        status.astype(jnp.int32),
        pred,
        pcov,
        jac,
    )
    return _finite_state(new), info


class FilterResult(NamedTuple):
    """Filtered estimates of a batch of trials (n trials, L samples).

    Attributes:
      mean: (n, L, 6) filtered (b, ḃ); cov: (n, L, 6, 6).
      innovation: (n, L, 3) observation minus prediction (0 where not observed or in the init window).
      nis: (n, L) normalised innovation squared yᵀS⁻¹y (0 where undefined).
      accepted: (n, L) bool, observation used. sample_status: (n, L) int (:class:`Status`).
      status: (n,) int (:class:`TrialStatus`). spin: (n, 3) spin estimate, rad/s.
      pred_mean, pred_cov, jac: one-step predictions and transition Jacobians (for :func:`smooth`).
      link: (n, L) bool, whether sample k is linked to k−1 by the transition (False at the start and resets).
    """

    mean: jax.Array
    cov: jax.Array
    innovation: jax.Array
    nis: jax.Array
    accepted: jax.Array
    sample_status: jax.Array
    status: jax.Array
    spin: jax.Array
    pred_mean: jax.Array
    pred_cov: jax.Array
    jac: jax.Array
    link: jax.Array


def _run_one(t, pos, mask, params, config: FilterConfig) -> FilterResult:
    n_init = min(config.n_init, t.shape[0])
    state0, fit = init_state(t[:n_init], pos[:n_init], mask[:n_init], params, config)
    length = t.shape[0]
    pad = length - n_init
    win_pos = jnp.concatenate([fit.pos, jnp.zeros((pad, 3), pos.dtype)])
    win_vel = jnp.concatenate([fit.vel, jnp.zeros((pad, 3), pos.dtype)])
    win_cov = jnp.concatenate([fit.cov, jnp.zeros((pad, 6, 6), pos.dtype)])
    eye = jnp.eye(6, dtype=pos.dtype)

    def body(state, k):
        new, info = filter_step(state, pos[k], t[k], params, config, observed=mask[k])
        in_window = k <= fit.last
        state_out = jax.tree.map(lambda a, b: jnp.where(in_window, a, b), state, new)
        mean = jnp.where(in_window, jnp.concatenate([win_pos[k], win_vel[k]]), new.mean)
        cov = jnp.where(in_window, win_cov[k], new.cov)
        link = ~in_window & (info.status != Status.RESET)
        out = (
            mean,
            cov,
            jnp.where(in_window, 0.0, info.innovation),
            jnp.where(in_window, 0.0, info.nis),
            jnp.where(in_window, (fit.weights[jnp.minimum(k, n_init - 1)] > 0) & mask[k], info.accepted),
            jnp.where(in_window, Status.INIT, info.status),
            jnp.where(in_window, mean, info.pred_mean),
            jnp.where(in_window, cov, info.pred_cov),
            jnp.where(in_window, eye, info.jac),
            link,
        )
        return state_out, out

    _, outs = jax.lax.scan(body, state0, jnp.arange(length))
    mean, cov, innov, nis, acc, sstat, pm, pc, jac, link = outs
    finite = jnp.all(jnp.isfinite(mean)) & jnp.all(jnp.isfinite(cov))
    status = jnp.where(~fit.ok, TrialStatus.TOO_FEW, jnp.where(finite, TrialStatus.OK, TrialStatus.NONFINITE))
    clean = lambda a, fill=0.0: jnp.where(jnp.isfinite(a), a, fill)
    return FilterResult(
        clean(mean),
        clean(cov),
        clean(innov),
        clean(nis),
        acc,
        sstat.astype(jnp.int32),
        status.astype(jnp.int32),
        clean(state0.spin),
        clean(pm),
        clean(pc),
        clean(jac),
        link,
    )


def _bucket(n: int, minimum: int, multiple: bool) -> int:
    if multiple:
        return max(minimum, -(-n // minimum) * minimum)
    return max(minimum, 1 << (max(n, 1) - 1).bit_length())


def pad_batch(t, pos, mask, *extra):
    """Pad arrays of a padded batch to bucketed sizes (trials: a power of two ≥ 8; samples: a multiple of 32)
    so that batches of similar size share one compiled program. Extra trials repeat the first with an
    all-False mask; extra samples continue the last time step. Returns the padded arrays (numpy)."""
    t, pos, mask = np.asarray(t, float), np.asarray(pos, float), np.asarray(mask, bool)
    n, length = t.shape
    nb, lb = _bucket(n, 8, False), _bucket(length, 32, True)
    step = t[:, -1:] - t[:, -2:-1] if length > 1 else np.full((n, 1), 1 / 60)
    step = np.where(step > 0, step, 1 / 60)
    t = np.concatenate([t, t[:, -1:] + step * np.arange(1, lb - length + 1)], axis=1)
    grow = lambda a: np.concatenate([a, np.repeat(a[:, -1:], lb - length, axis=1)], axis=1)
    pos, extra = grow(pos), [grow(np.asarray(e)) for e in extra]
    mask = np.concatenate([mask, np.zeros((n, lb - length), bool)], axis=1)
    more = lambda a: np.concatenate([a, np.repeat(a[:1], nb - n, axis=0)], axis=0)
    t, pos, extra = more(t), more(pos), [more(e) for e in extra]
    mask = np.concatenate([mask, np.zeros((nb - n, lb), bool)], axis=0)
    return (t, pos, mask, *extra)


def run_filter(trials, params: Params, config: FilterConfig = FilterConfig(), *, mask=None) -> FilterResult:
    """Filter every trial of a padded batch (``ttjax.data.trials.Trials`` or anything with ``t``, ``pos``, ``mask``).

    The first ``config.n_init`` samples initialise the filter (:func:`fit_initial`); each later sample is a
    predict/gate/update step (a pure prediction where the mask is False). vmapped over trials and jitted
    (``config`` static); the batch is padded to bucketed sizes internally and the result cut back.

    Args: trials; params; config; mask: (n, L) bool overriding ``trials.mask`` (e.g. to hide samples).
    Returns: :class:`FilterResult` with arrays of shape (n, L, ...).
    """
    n, length = np.shape(trials.t)
    mask = trials.mask if mask is None else mask
    t, pos, m = pad_batch(trials.t, trials.pos, mask)
    params = jax.tree.map(jnp.asarray, params)
    res = _run_batch(jnp.asarray(t), jnp.asarray(pos), jnp.asarray(m), params, config)
    return jax.tree.map(lambda a: a[:n, :length] if a.ndim >= 2 and a.shape[1] == t.shape[1] else a[:n], res)


@functools.partial(jax.jit, static_argnames="config")
def _run_batch(t, pos, mask, params, config):
    return jax.vmap(lambda a, b, c: _run_one(a, b, c, params, config))(t, pos, mask)


class SmoothResult(NamedTuple):
    """Smoothed estimates: mean (n, L, 6) and cov (n, L, 6, 6)."""

    mean: jax.Array
    cov: jax.Array


def _smooth_one(mean, cov, pm, pc, jac, link):
    def body(carry, inp):
        ms_next, ps_next = carry
        m, p, pm_next, pc_next, f_next, link_next = inp
        gain = jnp.linalg.solve(pc_next, f_next @ p).T  # C = P Fᵀ (P⁻)⁻¹ (P⁻ symmetric)
        ms = m + gain @ (ms_next - pm_next)
        ps = p + gain @ (ps_next - pc_next) @ gain.T
        ms, ps = jnp.where(link_next, ms, m), jnp.where(link_next, 0.5 * (ps + ps.T), p)
        return (ms, ps), (ms, ps)

    inputs = (mean[:-1], cov[:-1], pm[1:], pc[1:], jac[1:], link[1:])
    _, (ms, ps) = jax.lax.scan(body, (mean[-1], cov[-1]), inputs, reverse=True)
    return jnp.concatenate([ms, mean[-1:]]), jnp.concatenate([ps, cov[-1:]])


@jax.jit
def smooth(result: FilterResult) -> SmoothResult:
    """Extended Rauch–Tung–Striebel smoother over a :class:`FilterResult` (the backward pass reuses the
    filter's linearisations, bounce included). Samples of the initialisation window keep the least-squares
    estimate; the chain restarts at resets."""
    ms, ps = jax.vmap(_smooth_one)(result.mean, result.cov, result.pred_mean, result.pred_cov, result.jac, result.link)
    ms = jnp.where(jnp.isfinite(ms), ms, result.mean)
    ps = jnp.where(jnp.isfinite(ps), ps, result.cov)
    return SmoothResult(ms, ps)


def predict_rest(trials, params: Params, k: int, config: FilterConfig = FilterConfig()) -> np.ndarray:
    """Prediction error of each trial's remaining observations from its first ``k`` samples ([K18] Fig. 10).

    The filter sees samples 0..k−1 (initialising on the first min(k, N)); later samples are pure
    predictions. Returns (n,) mean Euclidean distance, m, between predicted and observed positions of the
    observed samples after k (NaN-free: 0 for trials with none).
    """
    mask = np.asarray(trials.mask, bool)
    idx = np.arange(mask.shape[1])
    res = run_filter(trials, params, config, mask=mask & (idx < k))
    rest = mask & (idx >= k)
    err = np.linalg.norm(np.asarray(res.mean[..., :3]) - np.asarray(trials.pos), axis=-1)
    return np.sum(np.where(rest, err, 0.0), axis=1) / np.maximum(np.sum(rest, axis=1), 1)
