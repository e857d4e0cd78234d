"""The filter's initialisation ([K18] App. B): a joint robust least-squares fit of the initial ball state
and the spin on the first N observations.

From the observations of the first ``FilterConfig.init_window`` s (0.2 s, at least ``init_min`` = 6 of them;
[K18]'s N = 12 at 60 Hz) a joint least-squares fit of the initial state and the spin by a few
robust Gauss–Newton steps through the differentiable flight (``ttjax.physics.transition``); its covariance
comes from the Gauss–Newton Hessian. Used by the EKF (``ttjax.estimation.ekf``) and the direct parameter fit
(``ttjax.estimation.sysid``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.estimation.filter_config import FilterConfig, obs_sigma
from ttjax.params import Params
from ttjax.physics.transition import trajectory_jac

__all__ = ["InitFit", "fit_initial", "init_count", "init_mask"]

INIT_BUCKET = 8
"""The static length of the start window is rounded up to a power of two, at least this (so that windows
of 0.1–0.25 s at 60 Hz, or 0.2 s at 60–75 Hz, share one compiled filter)."""


def init_count(t, mask, config: FilterConfig) -> int:
    """The static number of leading samples that holds every trial's start window (:func:`init_mask`),
    bucketed (``INIT_BUCKET``), at most the trials' width; ``config.n_init`` where that is set.

    Args: t (n, L) s, mask (n, L) bool, numpy (concrete: this fixes a shape)."""
    t, mask = np.asarray(t, float), np.asarray(mask, bool)
    width = t.shape[-1]
    if config.n_init is not None:
        return int(min(config.n_init, width))
    inside = np.asarray(init_mask(t, mask, config))
    last = np.max(np.where(inside, np.arange(width), -1), axis=-1, initial=-1)
    count = max(int(np.max(last, initial=-1)) + 1, INIT_BUCKET)
    return int(min(2 ** math.ceil(math.log2(count)), width))


def init_mask(t, mask, config: FilterConfig):
    """(…, L) the observations of the start window: the observed samples within ``config.init_window`` s of a
    trial's first observation, or among its first ``config.init_min`` observations (traced in both; the
    first ``config.n_init`` samples where that is set)."""
    xp = jnp if isinstance(t, jax.Array) or isinstance(config.init_window, jax.Array) else np
    if config.n_init is not None:
        return mask & (xp.arange(mask.shape[-1]) < config.n_init)
    first = xp.argmax(mask, axis=-1)
    t0 = xp.take_along_axis(t, first[..., None], axis=-1)
    rank = xp.cumsum(mask, axis=-1) - 1
    near = (t - t0 <= config.init_window + 1e-9) | (rank < config.init_min)
    return mask & near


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

    Only the observations of the start window (:func:`init_mask`) enter.

    Args: t (N,) s; pos (N, 3) observations; mask (N,) bool; params; config.
    """
    dtype = pos.dtype
    mask = init_mask(t, mask, config)
    sigma = obs_sigma(config, dtype)
    c = config.robust_scale
    prior = jnp.asarray(config.spin_prior, dtype)
    prior_std = jnp.where(config.estimate_spin, config.spin_prior_std, 1e-6)
    p0, v0 = _ballistic_guess(t, pos, mask, params.ball.gravity)
    w_obs = mask.astype(dtype)
    build = lambda spin: (spin, params)

    def evaluate(z):
        xs, jac = trajectory_jac(z[:6], z[6:], t, build, substeps=config.substeps, integrator=config.integrator)
        e = (xs[:, :3] - pos) / sigma
        s = jnp.sqrt(jnp.sum(e * e, axis=-1) + 1e-30)
        w = w_obs * jnp.minimum(1.0, c / s)
        cost = jnp.sum(w_obs * _huber(s, c)) + jnp.sum(((z[6:] - prior) / prior_std) ** 2)
        jr = jnp.sqrt(w)[:, None, None] * jac[:, :3, :] / sigma[:, None]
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
