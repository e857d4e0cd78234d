"""Gradients of a constrained solve by the implicit-function theorem at its KKT point (docs/gradients.md).

``solve`` is ``ttjax.optim.constrained.solve`` with a ``jax.custom_vjp``: ``jax.grad`` / ``jax.vjp`` of its
``Solution.x`` (and ``Solution.cost``) with respect to the problem's data ``args`` and the box ``bounds``
never differentiate the solver's iterations. At the solution x*(θ) with the multipliers (λ, μ) the solver
returned, the KKT conditions of the active set

    G(x, ν; θ) = ( ∇ₓ[F + λᵀc_eq + μ_Aᵀc_A](x; θ) + Eᵀν_B ,  c_eq(x; θ) ,  c_A(x; θ) ,  x_B − b_B(θ) ) = 0

(F = f + ½‖r‖²; A: the inequalities with μ > 0 or c ≥ −``active_tol``; B: the variables at a bound,
rows E of the identity) define x*(θ) implicitly, so dz/dθ = −K⁻¹ ∂G/∂θ with the KKT matrix

    K = [ H  Aᵀ ]     H = ∇²ₓ(F + λᵀc_eq + μ_Aᵀc_A)  (exact: forward-over-reverse autodiff, or the
        [ A  0  ]         problem's ``lagrangian_hessian``),  A = (∇c_eq; ∇c_A; E).

The reverse rule solves one linear system, Kᵀ(u, v) = (x̄ + c̄ ∇F, 0), and returns
θ̄ = −(∂G/∂θ)ᵀ(u, v) + c̄ ∂F/∂θ (one ``jax.vjp`` of G). K is solved in the least-squares sense (SVD,
relative cut-off ``RCOND``): a rank-deficient constraint Jacobian (the Focused Player's 3-vector racket
normal constrains 2 directions) leaves the multipliers' part ambiguous, not x's derivative.

Only what is defined at a regular KKT point is differentiated: the cotangents of ``Solution.x`` and
``Solution.cost``; the violations, multipliers and counters are constants. Where the solve did not converge
(``Status`` other than CONVERGED), or the linear system gave non-finite numbers, the cotangents of ``args``
and ``bounds`` are zero — the caller sees that from ``Solution.status``. Active-set changes are kinks of
x*(θ): there the gradient is the one-sided derivative of the active set the solver stopped at.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from ttjax.optim import constrained
from ttjax.optim.constrained import Multipliers, Solution, SolverConfig, Status

__all__ = ["solve", "ActiveSet", "active_set", "kkt_adjoint", "RCOND", "ACTIVE_TOL"]

RCOND = 1e-10
"""Singular values of the KKT matrix below this fraction of the largest are treated as zero."""

ACTIVE_TOL = 1e-8
"""An inequality with μ = 0 counts as active where c ≥ −ACTIVE_TOL; a variable sits at a bound within
ACTIVE_TOL·(1 + |bound|) (the solver projects onto the box, so it sits there exactly)."""


class _Problem(NamedTuple):
    """The static half of a solve: the callables and the configuration (hashable)."""

    objective: Any
    eq: Any
    ineq: Any
    residuals: Any
    lagrangian_hessian: Any
    config: SolverConfig
    active_tol: float


class ActiveSet(NamedTuple):
    """Which constraints hold with equality at a solution (boolean masks)."""

    ineq: jax.Array  # (m_in,)
    lower: jax.Array  # (n,) at the lower bound
    upper: jax.Array  # (n,) at the upper bound


def _vector(fn, x, args):
    return jnp.zeros(0, x.dtype) if fn is None else jnp.atleast_1d(jnp.asarray(fn(x, args), x.dtype))


def _total_objective(prob: _Problem, x, args):
    """F = f + ½‖r‖², the objective the solver minimises (``Solution.cost``)."""
    r = _vector(prob.residuals, x, args)
    return jnp.asarray(prob.objective(x, args), x.dtype) + 0.5 * jnp.dot(r, r)


def active_set(sol: Solution, ineq_values: jax.Array, lower, upper, tol: float = ACTIVE_TOL) -> ActiveSet:
    """The active set at ``sol``: inequalities with μ > 0 or c ≥ −tol; variables at a finite bound."""
    x = sol.x
    at = lambda b: jnp.isfinite(b) & (jnp.abs(x - b) <= tol * (1.0 + jnp.abs(jnp.where(jnp.isfinite(b), b, 0.0))))
    ineq = (sol.multipliers.ineq > 0.0) | (ineq_values >= -tol)
    at_lo = at(lower)
    return ActiveSet(ineq=ineq, lower=at_lo, upper=at(upper) & ~at_lo)


def kkt_adjoint(prob: _Problem, sol: Solution, args, lower, upper, x_bar, cost_bar):
    """Cotangents of (args, lower, upper) for the cotangents (x̄, c̄) of (x*, F(x*)) (module doc)."""
    x = sol.x
    n, dtype = x.shape[0], x.dtype
    lam = sol.multipliers.eq.astype(dtype)
    g0 = _vector(prob.ineq, x, args)
    act = active_set(sol, g0, lower, upper, prob.active_tol)
    mu = jnp.where(act.ineq, sol.multipliers.ineq, 0.0).astype(dtype)
    m_ineq = act.ineq.astype(dtype)
    fixed = act.lower | act.upper
    m_bound = fixed.astype(dtype)

    def lagrangian(x, args):
        return (
            _total_objective(prob, x, args)
            + jnp.dot(lam, _vector(prob.eq, x, args))
            + jnp.dot(mu, _vector(prob.ineq, x, args))
        )

    grad_l = jax.grad(lagrangian)

    def kkt_residual(x, args, lower, upper):
        """G without the bound multipliers' term Eᵀν_B (constant in θ); inactive rows are zero."""
        bound = jnp.where(act.lower, lower, jnp.where(act.upper, upper, 0.0))
        return (
            grad_l(x, args),
            _vector(prob.eq, x, args),
            m_ineq * _vector(prob.ineq, x, args),
            m_bound * (x - jnp.where(fixed, bound, x)),
        )

    if prob.lagrangian_hessian is None:
        hess = jax.jacfwd(grad_l)(x, args)
    else:  # the problem's own exact Hessian (the same matrix, cheaper): weights λ and the active μ
        hess = jnp.asarray(prob.lagrangian_hessian(x, args, lam, mu), dtype)
    hess = 0.5 * (hess + hess.T)
    j_eq = jax.jacfwd(lambda x: _vector(prob.eq, x, args))(x).reshape(-1, n)
    j_in = jax.jacfwd(lambda x: _vector(prob.ineq, x, args))(x).reshape(-1, n) * m_ineq[:, None]
    j_b = jnp.eye(n, dtype=dtype) * m_bound[:, None]
    a = jnp.concatenate([j_eq, j_in, j_b], axis=0)
    m = a.shape[0]
    # Inactive rows get a 1 on the multipliers' diagonal: their multiplier decouples (and comes out 0).
    decouple = jnp.concatenate([jnp.zeros(j_eq.shape[0], dtype), 1.0 - m_ineq, 1.0 - m_bound])
    kkt = jnp.block([[hess, a.T], [a, jnp.diag(decouple)]])
    x_total = x_bar + cost_bar * jax.grad(_total_objective, argnums=1)(prob, x, args)
    rhs = jnp.concatenate([x_total, jnp.zeros(m, dtype)])
    uv = jnp.linalg.lstsq(kkt, rhs, rcond=RCOND)[0]  # K is symmetric: Kᵀ = K
    u, v = uv[:n], uv[n:]
    v_eq, v_in, v_b = jnp.split(v, [j_eq.shape[0], j_eq.shape[0] + j_in.shape[0]])
    _, vjp = jax.vjp(lambda a_, lo, hi: kkt_residual(x, a_, lo, hi), args, lower, upper)
    args_bar, lower_bar, upper_bar = vjp((-u, -v_eq, -v_in, -v_b))
    _, vjp_f = jax.vjp(lambda a_: _total_objective(prob, x, a_), args)
    (direct,) = vjp_f(cost_bar)
    args_bar = jax.tree.map(_add_cotangent, args_bar, direct)
    ok = (sol.status == Status.CONVERGED) & jnp.all(jnp.isfinite(uv))
    gate = lambda t: jax.tree.map(lambda c: _where_cotangent(ok, c), t)
    return gate(args_bar), gate(lower_bar), gate(upper_bar)


def _add_cotangent(a, b):
    if a.dtype == jax.dtypes.float0:
        return a
    return a + b


def _where_cotangent(ok, c):
    if c.dtype == jax.dtypes.float0:
        return c
    return jnp.where(ok, c, jnp.zeros_like(c))


@partial(jax.custom_vjp, nondiff_argnums=(0,))
def _solve(prob: _Problem, x0, args, lower, upper, multipliers, valid) -> Solution:
    return constrained.solve(
        prob.objective,
        x0,
        args,
        eq=prob.eq,
        ineq=prob.ineq,
        residuals=prob.residuals,
        lagrangian_hessian=prob.lagrangian_hessian,
        bounds=(lower, upper),
        config=prob.config,
        multipliers=multipliers,
        valid=valid,
    )


def _solve_fwd(prob, x0, args, lower, upper, multipliers, valid):
    sol = _solve(prob, x0, args, lower, upper, multipliers, valid)
    return sol, (sol, args, lower, upper)


def _solve_bwd(prob, residual, ct):
    sol, args, lower, upper = residual
    x_bar = jnp.asarray(ct.x, sol.x.dtype)
    cost_bar = jnp.asarray(ct.cost, sol.x.dtype) if ct.cost.dtype != jax.dtypes.float0 else jnp.zeros((), sol.x.dtype)
    args_bar, lower_bar, upper_bar = kkt_adjoint(prob, sol, args, lower, upper, x_bar, cost_bar)
    return None, args_bar, lower_bar, upper_bar, None, None


_solve.defvjp(_solve_fwd, _solve_bwd)


def solve(
    objective,
    x0: ArrayLike,
    args: Any = None,
    *,
    eq=None,
    ineq=None,
    residuals=None,
    lagrangian_hessian=None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    multipliers: Multipliers | None = None,
    valid: ArrayLike = True,
    active_tol: float = ACTIVE_TOL,
) -> Solution:
    """``ttjax.optim.constrained.solve`` (same arguments and result) whose ``Solution.x`` and ``.cost`` are
    differentiable in ``args`` and ``bounds`` by the implicit-function theorem (module doc).

    Reverse mode only (``jax.grad``, ``jax.vjp``, ``jax.jacrev``); x0 and ``multipliers`` get zero cotangents
    (the solution does not depend on where the solve started). Where ``Solution.status`` is not CONVERGED
    the gradient is zero. Vmaps like ``constrained.solve``.
    """
    x0 = jnp.asarray(x0)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(float)
    n = x0.shape[-1] if x0.ndim else 0
    if bounds is None:
        lower, upper = jnp.full(n, -jnp.inf, x0.dtype), jnp.full(n, jnp.inf, x0.dtype)
    else:
        lower = jnp.broadcast_to(jnp.asarray(bounds[0], x0.dtype), (n,))
        upper = jnp.broadcast_to(jnp.asarray(bounds[1], x0.dtype), (n,))
    prob = _Problem(objective, eq, ineq, residuals, lagrangian_hessian, config, float(active_tol))
    return _solve(prob, x0, args, lower, upper, multipliers, jnp.asarray(valid, bool))
