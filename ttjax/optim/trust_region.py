"""The trust-region subproblem of ``ttjax.optim.constrained`` and the second-order correction of a step.

``trust_region_step`` minimises the quadratic model gᵀp + ½ pᵀHp over the ball ‖p‖ ≤ Δ exactly
(Moré–Sorensen) from one symmetric eigendecomposition, with some variables held at zero (those at a bound
of the box); ``second_order_correction`` is the minimum-norm step that removes the constraints' second-order
error of a rejected step (the Maratos effect).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.optim.lagrangian import mm

__all__ = ["trust_region_step", "second_order_correction"]


def trust_region_step(hess, grad, radius, free, iterations: int = 8):
    """Minimise gᵀp + ½ pᵀHp over ‖p‖ ≤ radius, p = 0 on the held variables (Moré–Sorensen).

    One symmetric eigendecomposition H = QΛQᵀ gives p(ν) = −Q (Λ + ν)⁻¹ Qᵀg for every ν, so the secular
    equation 1/‖p(ν)‖ = 1/radius is solved by a few scalar Newton steps (started left of the root, where
    they converge monotonically) without refactorising. Indefinite H: ν > −λ_min; the "hard case" (g ⟂ the
    lowest eigenvector) is completed along that eigenvector. Returns the step p, (n,).
    """
    dtype = grad.dtype
    both = free[:, None] & free[None, :]
    h = jnp.where(both, hess, 0.0) + jnp.diag(jnp.where(free, 0.0, 1.0))
    g = jnp.where(free, grad, 0.0)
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
    p = p + jnp.where(hard, jnp.sqrt(jnp.maximum(radius**2 - pn2, 0.0)), 0.0) * q[:, 0]
    return jnp.where(free, p, 0.0)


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
