"""The trust-region subproblem of ``ttjax.optim.constrained`` and the second-order correction of a step.

``trust_region_step`` minimises the quadratic model gᵀp + ½ pᵀHp over the ball ‖p‖ ≤ Δ exactly
(Moré–Sorensen): the Newton step from a Cholesky factorisation when H is positive definite and the step
lies in the region, otherwise from one symmetric eigendecomposition, with some variables held at zero
(those at a bound of the box); ``second_order_correction`` is the minimum-norm step that removes the constraints' second-order
error of a rejected step (the Maratos effect).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ttjax.optim.lagrangian import mm

__all__ = ["trust_region_step", "second_order_correction"]


def trust_region_step(hess, grad, radius, free, iterations: int = 8, cond=lax.cond):
    """Minimise gᵀp + ½ pᵀHp over ‖p‖ ≤ radius, p = 0 on the held variables (Moré–Sorensen).

    First a Cholesky factorisation H = LLᵀ: if it exists and the Newton step p = −H⁻¹g lies in the region,
    that is the subproblem's solution (H positive definite: the unconstrained minimiser is feasible) and
    no eigendecomposition is needed. That holds for 44 % of the Focused Player's subproblems (ball-gun
    balls; the region is inactive near the solution). On the CPU a 15 × 15 ``eigh`` costs ≈ 23 µs in the
    solver's loop, ``cholesky`` with its two triangular solves ≈ 8 µs, so the FP solve is ≈ 4 % faster and
    the Defensive Player's (whose time is its evaluation) the same (2026-12-22, core 0).

    Otherwise (``_eigen_step``) one symmetric eigendecomposition H = QΛQᵀ gives p(ν) = −Q (Λ + ν)⁻¹ Qᵀg for
    every ν, so the secular equation 1/‖p(ν)‖ = 1/radius is solved by a few scalar Newton steps (started
    left of the root, where they converge monotonically) without refactorising. Indefinite H: ν > −λ_min;
    the "hard case" (g ⟂ the lowest eigenvector) is completed along that eigenvector. Both give −H⁻¹g where
    the Newton step is taken, the same step to rounding (the iteration counts and statuses of the bench's
    balls are unchanged).

    ``cond``: ``lax.cond``, or ``compact.lane_cond`` so that a batch computes the eigendecomposition only
    for the problems that need it. Returns the step p, (n,).
    """
    both = free[:, None] & free[None, :]
    h = jnp.where(both, hess, 0.0) + jnp.diag(jnp.where(free, 0.0, 1.0))
    g = jnp.where(free, grad, 0.0)
    chol = jnp.linalg.cholesky(h)  # NaN where H is not positive definite
    p_newton = -jax.scipy.linalg.cho_solve((chol, True), g)
    inside = jnp.all(jnp.isfinite(p_newton)) & (mm(p_newton, p_newton) <= radius**2)
    p = cond(~inside, lambda op: _eigen_step(*op, iterations), lambda op: op[-1], (h, g, radius, p_newton))
    return jnp.where(free, p, 0.0)


def _eigen_step(h, g, radius, _, iterations: int):
    """``trust_region_step`` from the eigendecomposition of h (held variables already masked)."""
    dtype = g.dtype
    lam, q = jnp.linalg.eigh(h)
    c = mm(q.T, g)
    scale = 1.0 + jnp.max(jnp.abs(lam))
    tiny = jnp.finfo(dtype).eps * scale
    nu_lo = jnp.maximum(0.0, -lam[0])
    # A PD Hessian gets the Newton step if it is short enough; otherwise ν moves right of the pole.
    nu = jnp.where(lam[0] > tiny, 0.0, nu_lo + tiny)

    def norms(nu):
        den = jnp.maximum(lam + nu, tiny)
        return jnp.sum((c / den) ** 2), jnp.sum(c**2 / den**3)

    def newton(_, nu):
        p2, q2 = norms(nu)
        pn = jnp.sqrt(p2)
        nu_next = nu + p2 / jnp.maximum(q2, jnp.finfo(dtype).tiny) * (pn - radius) / radius
        return jnp.where(pn > radius, jnp.maximum(nu_next, nu), nu)

    for i in range(iterations):  # unrolled: on a GPU a loop would cost a host round trip per step
        nu = newton(i, nu)
    den = jnp.maximum(lam + nu, tiny)
    p = -mm(q, c / den)
    # Hard case: inside the region with an indefinite H — go to the boundary along the lowest curvature.
    pn2 = mm(p, p)
    hard = (lam[0] < -tiny) & (pn2 < radius**2)
    return p + jnp.where(hard, jnp.sqrt(jnp.maximum(radius**2 - pn2, 0.0)), 0.0) * q[:, 0]


def second_order_correction(p, trial, s, free, active):
    """Minimum-norm step s_c with J s_c = −(c(x + s) − c(x) − J s) on the equalities and model-active
    inequalities (regularised least squares over the free variables), (n,). p, trial: the current and the
    trial ``evaluation.Point``; s: the step between them."""
    dtype = p.x.dtype
    jac = jnp.concatenate([p.jh, p.jg * active[:, None].astype(dtype)]) * free[None, :].astype(dtype)
    err = jnp.concatenate([trial.h - p.h - mm(p.jh, s), jnp.where(active, trial.g - p.g - mm(p.jg, s), 0.0)])
    a = mm(jac.T, jac)
    delta = jnp.sqrt(jnp.finfo(dtype).eps) * (1.0 + jnp.max(jnp.abs(jnp.diag(a)), initial=0.0))
    a = a + delta * jnp.eye(a.shape[0], dtype=dtype)
    chol = jnp.linalg.cholesky(a)
    sc = -jax.scipy.linalg.cho_solve((chol, True), mm(jac.T, err))
    return jnp.where(free, sc, 0.0)
