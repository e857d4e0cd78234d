"""Robust separable nonlinear least squares: many blocks of nuisance unknowns z_i that share global unknowns θ.

The problem (e.g. [K18] App. A: per trial the ball's initial state and spin, shared ball parameters)::

    min over z_1..z_n, θ   Σ_i Σ_j w_ij ‖e_ij(z_i, θ)‖² / σ²  +  Σ_i Σ_k (z_ik / s_k)²     (l ≤ θ ≤ u)

with e_ij the D-dimensional residual of observation j of block i, robust weights w from a loss (Cauchy,
Huber or L2) on the residual norms scaled by a robust σ (median), and an optional zero-mean Gaussian prior of
std s_k on nuisance coordinates. Solved by iteratively reweighted Levenberg–Marquardt; each step eliminates
the per-block p×p systems by the *Schur complement*, so it costs O(n · p³ + K³).

:func:`least_squares` returns a :class:`Solution` with a status code (:class:`Status`), iteration
statistics and the Gauss–Newton covariance ingredients (the reduced Hessian of θ at the solution, with every
nuisance coordinate eliminated and, optionally, with only the leading ones eliminated and the rest known).
Knows nothing about table tennis.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "CHI3_MEDIAN",
    "LOSSES",
    "NormalBlocks",
    "Options",
    "Solution",
    "Status",
    "least_squares",
    "normal_blocks",
    "reduced_hessian",
    "robust_weights",
]

CHI3_MEDIAN = 1.5382
"""Median of ‖e‖/σ for a 3-D standard Gaussian e: the robust σ is median(‖e‖) / CHI3_MEDIAN."""

LOSSES = ("cauchy", "huber", "l2")
"""The robust losses :func:`robust_weights` knows."""


class Status:
    """Result codes of :attr:`Solution.result`."""

    SUCCESSFUL = 0
    """The last iteration of the last reweighting round changed the cost by less than ``Options.rtol`` (relative)."""
    MAX_STEPS_REACHED = 1
    """All ``outer × inner`` iterations ran and the cost was still moving."""
    NONFINITE = 2
    """The cost at the solution is not finite."""


@dataclasses.dataclass(frozen=True)
class Options:
    """Solver settings (static under ``jit``, so hashable).

    Attributes:
      loss: "cauchy" (redescending: gross outliers get ≈ 0 weight), "huber" or "l2".
      loss_scale: c of the loss, in robust σ of the residual norm.
      outer: reweighting rounds; inner: Levenberg–Marquardt iterations per round.
      min_sigma: floor of the robust residual σ.
      prior_std: per nuisance coordinate, the std s_k of its zero-mean Gaussian prior (``math.inf``: none);
        empty: no prior at all.
      partial: if > 0, also return the reduced Hessian with only the first ``partial`` nuisance coordinates
        eliminated (the rest held known): the variance inflation by the others.
      rtol: relative cost change of the last iteration (under the last round's weights) below which the
        status is ``SUCCESSFUL`` (needs ``inner`` ≥ 3, else ``MAX_STEPS_REACHED``).
    """

    loss: str = "cauchy"
    loss_scale: float = 3.0
    outer: int = 4
    inner: int = 6
    min_sigma: float = 1e-4
    prior_std: tuple[float, ...] = ()
    partial: int = 0
    rtol: float = 1e-6


class NormalBlocks(NamedTuple):
    """Gauss–Newton normal equations of the blocks: per block A (p, p), B (p, K), C (K, K), a (p,), c (K,)
    (with a leading block axis when batched): JᵀJ = [[A, B], [Bᵀ, C]] and Jᵀr = [a, c]."""

    a_mat: Any
    b_mat: Any
    c_mat: Any
    a_vec: Any
    c_vec: Any


class Solution(NamedTuple):
    """Result of :func:`least_squares`.

    Attributes:
      z: (n, p) nuisance per block; theta: (K,) globals; residuals: (n, L, D) at the solution.
      weights: (n, L) robust weights (0 where masked); sigma: () robust residual σ.
      cost: () final cost; history: (outer · inner,) best cost after each iteration.
      result: () status code (:class:`Status`); accepted: () number of accepted steps;
      grad_norm: () ‖Jᵀr‖ of the weighted problem at the solution (free globals only).
      hessian: (K, K) reduced Gauss–Newton Hessian of θ (nuisance eliminated, λ = 0; its inverse is the
        covariance of θ up to the residual variance); hessian_partial: (K, K) the same with only the first
        ``Options.partial`` nuisance coordinates eliminated (zeros where ``partial`` is 0);
      blocks: the :class:`NormalBlocks` at the solution.
    """

    z: Any
    theta: Any
    residuals: Any
    weights: Any
    sigma: Any
    cost: Any
    history: Any
    result: Any
    accepted: Any
    grad_norm: Any
    hessian: Any
    hessian_partial: Any
    blocks: NormalBlocks


def robust_weights(d, mask, options: Options):
    """Robust weights (…,) of residual norms ``d`` (…,) where ``mask``, and the robust σ (): median(d)/χ₃
    median (at least ``options.min_sigma``); Cauchy 1/(1 + (s/c)²), Huber min(1, c/s) or 1, s = d/σ."""
    dm = jnp.where(mask, d, jnp.nan)
    sigma = jnp.maximum(jnp.nanmedian(dm) / CHI3_MEDIAN, options.min_sigma)
    s = d / sigma
    c = options.loss_scale
    if options.loss == "cauchy":
        w = 1.0 / (1.0 + (s / c) ** 2)
    elif options.loss == "huber":
        w = jnp.minimum(1.0, c / jnp.maximum(s, 1e-12))
    else:
        w = jnp.ones_like(s)
    return jnp.where(mask, w, 0.0), sigma


def _prior(p: int, options: Options, dtype):
    """The prior's rows: indices of the coordinates with a prior and their 1/s."""
    idx = [k for k, s in enumerate(options.prior_std[:p]) if math.isfinite(s)]
    return idx, jnp.asarray([options.prior_std[k] for k in idx], dtype)


def normal_blocks(e, jac, w, sigma, z, free, options: Options) -> NormalBlocks:
    """Normal-equation blocks of one block from residuals e (L, D) and their Jacobian (L, D, p + K) w.r.t.
    (z, θ), weights w (L,), σ (), nuisance z (p,) (for the prior) and ``free`` (K,) 1 for the estimated θ."""
    p = z.shape[0]
    sw = jnp.sqrt(w)
    r = (sw[:, None] * e / sigma).reshape(-1)
    jr = (sw[:, None, None] * jac / sigma).reshape(-1, jac.shape[-1])
    jz, jg = jr[:, :p], jr[:, p:] * free
    a_mat, a_vec = jz.T @ jz, jz.T @ r
    idx, std = _prior(p, options, e.dtype)
    if idx:
        pz = jnp.zeros((len(idx), p), e.dtype).at[jnp.arange(len(idx)), jnp.asarray(idx)].set(1.0 / std)
        rp = z[jnp.asarray(idx)] / std
        a_mat, a_vec = a_mat + pz.T @ pz, a_vec + pz.T @ rp
    return NormalBlocks(a_mat, jz.T @ jg, jg.T @ jg, a_vec, jg.T @ r)


def reduced_hessian(blocks: NormalBlocks, eliminate: int | None = None):
    """The Schur complement Σ C − Σ Bᵀ A⁻¹ B (K, K) of batched ``blocks``, eliminating all nuisance
    coordinates or only the first ``eliminate`` (the others held known)."""
    a_mat, b_mat, c_mat = blocks.a_mat, blocks.b_mat, blocks.c_mat
    if eliminate is not None:
        a_mat, b_mat = a_mat[:, :eliminate, :eliminate], b_mat[:, :eliminate]
    eye = jnp.eye(a_mat.shape[-1], dtype=a_mat.dtype)
    ainv_b = jnp.linalg.solve(a_mat + 1e-9 * eye, b_mat)
    return jnp.sum(c_mat, 0) - jnp.einsum("nij,nik->jk", b_mat, ainv_b)


def _step(bl: NormalBlocks, lam, free):
    """One damped Gauss–Newton step (dz (n, p), dθ (K,)) by the Schur complement over the blocks."""
    a_mat, b_mat, c_mat, a_vec, c_vec = bl
    dtype, p, k_glob = a_mat.dtype, a_mat.shape[-1], c_mat.shape[-1]
    eye_p = jnp.eye(p, dtype=dtype)
    a_d = a_mat + lam * jnp.diagonal(a_mat, axis1=1, axis2=2)[..., None] * eye_p + 1e-9 * eye_p
    c_sum = jnp.sum(c_mat, 0)
    c_d = c_sum + lam * jnp.diag(jnp.diag(c_sum)) + jnp.diag(1.0 - free) + 1e-12 * jnp.eye(k_glob, dtype=dtype)
    ainv_b = jnp.linalg.solve(a_d, b_mat)
    ainv_a = jnp.linalg.solve(a_d, a_vec[..., None])[..., 0]
    schur = c_d - jnp.einsum("nij,nik->jk", b_mat, ainv_b)
    rhs = -(jnp.sum(c_vec, 0) - jnp.einsum("nij,ni->j", b_mat, ainv_a))
    dg = jnp.linalg.solve(schur, rhs) * free
    dz = -ainv_a - jnp.einsum("nij,j->ni", ainv_b, dg)
    return dz, dg


@functools.partial(jax.jit, static_argnames=("fn", "options"))
def least_squares(
    fn: Callable,
    z0,
    theta0,
    obs,
    mask,
    data,
    args,
    *,
    free,
    options: Options = Options(),
    lower=None,
    upper=None,
    weights0=None,
    sigma0=None,
    reweight=True,
) -> Solution:
    """Robust Levenberg–Marquardt over all blocks with the Schur complement over the per-block systems.

    Args:
      fn: ``fn(z, theta, obs, data, args) -> (e, jac)``, the forward model of one block (static, so hashable:
        a module-level function or a frozen dataclass): residuals e (L, D) of its observations ``obs`` and
        their Jacobian (L, D, p + K) w.r.t. (z, θ).
      z0: (n, p) start of the nuisance; theta0: (K,) start of the globals.
      obs: (n, L, D) observations; mask: (n, L) which are real (padding: False).
      data: the model's per-block input, a pytree with a leading block axis (vmapped with z and obs).
      args: shared input of the model (a pytree, not vmapped), e.g. base parameters.
      free: (K,) 1 for the estimated globals, 0 for the fixed ones.
      options: :class:`Options` (loss, rounds, prior, …).
      lower, upper: (K,) box of θ (default unbounded); each step is clipped into it.
      weights0, sigma0: the robust weights (n, L) and σ () of the first round where ``reweight`` (a traced
        bool) is False; else they are computed at the start (pass arrays to both calls of a staged fit so
        that they share one program). ``sigma0`` (default 1) also scales the cost of the start point.
    Returns: a :class:`Solution`.
    """
    dtype = obs.dtype
    k_glob = theta0.shape[0]
    p = z0.shape[1]
    lo = jnp.full(k_glob, -jnp.inf, dtype) if lower is None else jnp.asarray(lower, dtype)
    hi = jnp.full(k_glob, jnp.inf, dtype) if upper is None else jnp.asarray(upper, dtype)
    prior_idx, prior_std = _prior(p, options, dtype)

    def evaluate(z, theta):
        return jax.vmap(lambda zi, oi, di: fn(zi, theta, oi, di, args))(z, obs, data)

    def cost_of(e, z, w, sigma):
        cost = jnp.sum(w * jnp.sum(e * e, axis=-1)) / sigma**2
        if prior_idx:
            cost = cost + jnp.sum((z[:, jnp.asarray(prior_idx)] / prior_std) ** 2)
        return cost

    def blocks(e, jac, w, sigma, z):
        sig = sigma * jnp.ones(e.shape[0], dtype)
        return jax.vmap(lambda *a: normal_blocks(*a, free, options))(e, jac, w, sig, z)

    e0 = jnp.zeros(obs.shape, dtype)
    jac0 = jnp.zeros((*obs.shape, p + k_glob), dtype)
    w0 = mask.astype(dtype) if weights0 is None else jnp.where(mask, weights0, 0.0).astype(dtype)
    s0 = jnp.asarray(1.0 if sigma0 is None else sigma0, dtype)
    n_iter = options.outer * options.inner

    def body(carry, k):
        z_b, th_b, e_b, jac_b, cost_b, z_t, th_t, w, sigma, lam, accepted = carry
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
        accepted = accepted + better.astype(accepted.dtype)
        lam = jnp.where(better, jnp.maximum(lam * 0.3, 1e-9), lam * 10.0)
        # New robust weights at the start of each round, at the best point so far.
        renew = ((k == 0) & reweight) | ((k + 1) % options.inner == 0)
        w_new, s_new = robust_weights(jnp.linalg.norm(e_b, axis=-1), mask, options)
        w, sigma = jnp.where(renew, w_new, w), jnp.where(renew, s_new, sigma)
        cost_b = jnp.where(renew, cost_of(e_b, z_b, w, sigma), cost_b)
        dz, dg = _step(blocks(e_b, jac_b, w, sigma, z_b), lam, free)
        z_t = z_b + dz
        th_t = jnp.clip(th_b + dg, lo, hi)
        return (z_b, th_b, e_b, jac_b, cost_b, z_t, th_t, w, sigma, lam, accepted), cost_b

    inf = jnp.asarray(jnp.inf, dtype)
    carry = (z0, theta0, e0, jac0, inf, z0, theta0, w0, s0, jnp.asarray(1e-3, dtype), jnp.zeros((), jnp.int32))
    carry, history = jax.lax.scan(body, carry, jnp.arange(n_iter))
    z, theta, e, jac, cost, _, _, w, sigma, _, accepted = carry

    # Covariance ingredients: the reduced Gauss–Newton Hessian at λ = 0.
    bl = blocks(e, jac, w, sigma, z)
    hess = reduced_hessian(bl)
    hess_partial = reduced_hessian(bl, options.partial) if options.partial > 0 else jnp.zeros_like(hess)
    grad_norm = jnp.sqrt(jnp.sum(bl.a_vec**2) + jnp.sum(jnp.sum(bl.c_vec, 0) ** 2))
    if options.inner >= 3:  # the last step of the last round (its weights fixed; the final renewal excluded)
        prev, last = history[n_iter - 3], history[n_iter - 2]
        moving = jnp.abs(prev - last) > options.rtol * jnp.abs(last)
    else:
        moving = jnp.asarray(True)
    result = jnp.where(
        ~jnp.isfinite(cost), Status.NONFINITE, jnp.where(moving, Status.MAX_STEPS_REACHED, Status.SUCCESSFUL)
    )
    return Solution(z, theta, e, w, sigma, cost, history, result, accepted, grad_norm, hess, hess_partial, bl)
