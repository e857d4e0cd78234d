"""Ball state estimation: an extended Kalman filter and an extended Rauch–Tung–Striebel smoother.

The filter of [K18] §3.1 (eq. 17) and App. B, on the ball state x = (b, ḃ) ∈ R⁶ with the transition
of ``ttjax.physics.transition``: flight (9) with drag and Magnus force, spin ω a *parameter* (constant, estimated at
initialisation), and the table rebound (10–13) applied *inside* the prediction step at the crossing of the
table-top plane, so that the prediction and its Jacobian stay smooth functions of the state.

* Initialisation (App. B): from the observations of the first 0.2 s (at least 6; [K18]'s N = 12 at 60 Hz,
  ``FilterConfig.init_window``, ``init_min``) a joint least-squares fit of the initial
  state and the spin by a few robust Gauss–Newton steps through the differentiable flight
  (``ttjax.estimation.init_fit.fit_initial``); its covariance comes from the Gauss–Newton Hessian.
* Outliers: an observation whose Mahalanobis distance from the predicted observation exceeds the gate is
  rejected (App. B: "more than 2σ"). The gate is given in σ of a 1-D Gaussian and converted to the χ²₃ quantile
  of the same tail probability (2σ ↔ 95.45 %, d² ≤ 8.03), so that a correct filter rejects ≈ 4.5 % of good
  observations rather than the 26 % that ‖·‖ ≤ 2 would in three dimensions.
* Reset (App. B): an observation arriving more than ``reset_gap`` (0.5 s) after the last accepted one starts a
  new ball: position from the observation, velocity unknown (large covariance).
* Batching: :func:`run_filter` vmaps one ``lax.scan`` over padded trials; a masked (unobserved) sample is a
  pure prediction step. Every output is finite; per-sample and per-trial status codes say what happened.

Shapes: one trial has L samples; ``(n, L, 6)`` etc. for batches. Units SI, frame docs/frame.md; see docs/estimation.md.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.data.batching import pad_batch
from ttjax.estimation.filter_config import FilterConfig, config_data, gate_accepts, obs_sigma
from ttjax.estimation.init_fit import InitFit, fit_initial, init_count
from ttjax.params import Params
from ttjax.physics.transition import transition

__all__ = [
    "FilterConfig",
    "DEFAULT_CONFIG",
    "FilterState",
    "StepInfo",
    "FilterResult",
    "SmoothResult",
    "Status",
    "TrialStatus",
    "init_state",
    "filter_step",
    "run_filter",
    "filter_batch",
    "gate_accepts",
    "config_data",
    "obs_sigma",
    "smooth",
    "predict_rest",
    "start_samples",
]


DEFAULT_CONFIG = FilterConfig()
"""The default configuration ([K18] App. B with the 0.2 s start window; docs/estimation.md#ekf)."""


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
    t: jax.Array, pos: jax.Array, mask: jax.Array | None, params: Params, config: FilterConfig = DEFAULT_CONFIG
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
    config: FilterConfig = DEFAULT_CONFIG,
    observed: jax.Array | bool = True,
) -> tuple[FilterState, StepInfo]:
    """One EKF step to time ``t``: predict (flight + in-step bounce), gate, update; jittable, vmappable.

    Args:
      state: the estimate at ``state.t``; obs: observed position (3,) m at ``t``; observed: whether ``obs``
        is real (False: pure prediction). params; config (data: may be traced).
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
    sig = obs_sigma(config, dtype)
    r = jnp.diag(sig**2)
    s = pcov[:3, :3] + r
    innov = obs - pred[:3]
    sinv_innov = jnp.linalg.solve(s, innov)
    nis = innov @ sinv_innov
    observed = jnp.asarray(observed)
    accept = observed & gate_accepts(nis, config.gate)
    gain = jnp.linalg.solve(s, pcov[:3, :]).T  # P Hᵀ S⁻¹, (6, 3)
    upd_mean = pred + gain @ innov
    ikh = jnp.eye(6, dtype=dtype) - gain @ jnp.eye(3, 6, dtype=dtype)
    upd_cov = ikh @ pcov @ ikh.T + gain @ r @ gain.T  # Joseph form
    mean = jnp.where(accept, upd_mean, pred)
    cov = jnp.where(accept, upd_cov, pcov)

    reset = observed & (t - state.t_seen > config.reset_gap)
    reset_mean = jnp.concatenate([obs, jnp.zeros(3, dtype)])
    reset_cov = jnp.diag(jnp.concatenate([sig**2, jnp.full(3, config.reset_vel_std**2)]))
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


def _run_one(t, pos, mask, params, config: FilterConfig, n_init: int) -> FilterResult:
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


def run_filter(trials, params: Params, config: FilterConfig = DEFAULT_CONFIG, *, mask=None) -> FilterResult:
    """Filter every trial of a padded batch (``ttjax.data.trials.Trials`` or anything with ``t``, ``pos``, ``mask``).

    The observations of the start window (the first ``config.init_window`` s, at least ``config.init_min``
    of them: ``ttjax.estimation.init_fit.init_mask``) initialise the filter (:func:`fit_initial`); each later
    sample is a predict/gate/update step (a pure prediction where the mask is False). vmapped over trials
    and jitted with ``config`` as data (one program for every noise, gate, window and prior; the window's
    static length comes from the data, ``init_count``); the batch is padded to bucketed sizes internally
    and the result cut back.

    Args: trials; params; config; mask: (n, L) bool overriding ``trials.mask`` (e.g. to hide samples).
    Returns: :class:`FilterResult` with (NumPy) arrays of shape (n, L, ...).
    """
    n, length = np.shape(trials.t)
    mask = trials.mask if mask is None else mask
    t, pos, m = pad_batch(trials.t, trials.pos, mask)
    params = jax.tree.map(jnp.asarray, params)
    n_init = init_count(t, m, config)
    config = config_data(config, jnp.asarray(pos).dtype)
    res = filter_batch(jnp.asarray(t), jnp.asarray(pos), jnp.asarray(m), params, config, n_init)
    # cut back on the host: eager slices of device arrays would compile a small program per shape
    cut = lambda a: a[:n, :length] if a.ndim >= 2 and a.shape[1] == t.shape[1] else a[:n]
    return jax.tree.map(lambda a: cut(np.asarray(a)), res)


@functools.partial(jax.jit, static_argnames="n_init")
def filter_batch(t, pos, mask, params, config: FilterConfig, n_init: int) -> FilterResult:
    """The compiled filter of :func:`run_filter` (use that): one trial's filter vmapped over padded trials (n, L),
    ``config`` as data (``config_data``), the start window's static length ``n_init``. One program per padded
    shape, ``n_init`` and static config field (``FilterConfig``'s meta fields); count its traces with
    ``ttjax.compilation.count_compilations`` (``traces_of(filter_batch)``)."""
    return jax.vmap(lambda a, b, c: _run_one(a, b, c, params, config, n_init))(t, pos, mask)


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


def predict_rest(trials, params: Params, k, config: FilterConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Prediction error of each trial's remaining observations from its first ``k`` samples ([K18] Fig. 10).

    The filter sees samples 0..k−1 (initialising on those of its start window); later samples are pure
    predictions. ``k``: an int or (n,) per trial (e.g. ``start_samples``). Returns (n,) mean Euclidean
    distance, m, between predicted and observed positions of the observed samples after k (NaN-free: 0 for
    trials with none).
    """
    mask = np.asarray(trials.mask, bool)
    idx = np.arange(mask.shape[1])
    k = np.broadcast_to(np.asarray(k), mask.shape[:1])[:, None]
    res = run_filter(trials, params, config, mask=mask & (idx < k))
    rest = mask & (idx >= k)
    err = np.linalg.norm(np.asarray(res.mean[..., :3]) - np.asarray(trials.pos), axis=-1)
    return np.sum(np.where(rest, err, 0.0), axis=1) / np.maximum(np.sum(rest, axis=1), 1)


def start_samples(trials, config: FilterConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(n,) samples up to the end of each trial's start window (``ttjax.estimation.init_fit.init_mask``): the
    ``k`` of :func:`predict_rest` for "predict from the start"."""
    from ttjax.estimation.init_fit import init_mask

    inside = np.asarray(init_mask(np.asarray(trials.t, float), np.asarray(trials.mask, bool), config))
    return np.max(np.where(inside, np.arange(inside.shape[1]) + 1, 0), axis=1)
