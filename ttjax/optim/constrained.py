"""Batched constrained optimisation of small problems: the engine of the ttjax planners.

    minimise f(x, args)  subject to  c_eq(x, args) = 0,  c_in(x, args) ≤ 0,  lower ≤ x ≤ upper

for x of a dozen or two variables and a few dozen constraints, e.g. the Focused Player's (q_f, q̇_f, T)
with the racket equalities and the joint-limit inequalities of [K18] (30–35, 38–40). One call solves one
problem with a fixed iteration budget; ``jax.vmap`` over it solves thousands of balls, each with its own
status, and no NaN ever leaves the solver.

Method: augmented Lagrangian (Powell–Hestenes–Rockafellar) with a trust-region Newton inner solver.

* The general constraints go into
      L_A(x) = f + λᵀc_eq + ρ/2 ‖c_eq‖² + 1/(2ρ) Σ (max(0, μ + ρ c_in)² − μ²),
  the shifted-penalty form of the inequalities, which is C¹ with a piecewise-smooth Hessian.
  Simple bounds stay in the subproblem (as in LANCELOT / ALGENCAN) and are enforced by projection, so every
  iterate lies in the box: the objective is never evaluated outside its domain (T > 0, say).
* Each iteration takes one trust-region Newton step on L_A with its exact Hessian
  ∇²f + Σ wᵢ∇²cᵢ + ρ J_eqᵀJ_eq + ρ J_actᵀJ_act (forward-over-reverse autodiff: for n ≈ 15 about n
  gradients, in one batched pass that also yields f, c and their Jacobians). The trust-region subproblem
  is solved exactly (Moré–Sorensen) from one symmetric eigendecomposition, so indefinite Hessians far from
  the solution and zero-curvature directions need no refactorisation or damping search. Steps are accepted
  on the ratio of actual to predicted decrease of L_A and the radius follows the usual rules, so over-long
  steps and non-finite trial points are just rejected steps; near the solution the region is inactive and
  the steps are plain Newton steps (quadratic convergence of the inner solve).
* The model of L_A is piecewise quadratic: an inequality's shifted penalty switches on where
  μ + ρ(c + ∇c s) > 0. The step is solved on the piece at s = 0 and, when it lands on another, once more
  on the piece it lands on (the better of the two by the exact piecewise model, which also gives the
  predicted decrease), which keeps large penalties from shrinking the region to a crawl along nearly
  active constraints (the Defensive Player's landing and net sets). Optionally, a rejected Newton step is
  retried once with a second-order correction of the constraints (``SolverConfig.second_order_correction``),
  for strongly curved constraints.
* Bounds (projected Newton): variables at a bound whose gradient points outwards are held; variables the
  step would carry across a bound are pinned there and the step is re-solved on that face (a second
  eigendecomposition), and a projected Cauchy step guarantees descent when projection still spoils it.
* The multipliers are updated (λ ← λ + ρ c_eq, μ ← max(0, μ + ρ c_in)) as soon as the inner stationarity
  has dropped by ``inner_rtol`` since the last update, or after ``max_inner`` steps; the penalty grows by
  ``penalty_growth`` when, after a real inner solve, the violation did not shrink by
  ``feasibility_decrease``. In addition, every accepted interior Newton step moves the multipliers to
  those of its linearised KKT system, λ + ρ(c_eq + J_eq s) (the stabilised-SQP update), so near the
  solution the iteration is a primal-dual Newton method with superlinear convergence at moderate ρ, also
  when the equality Jacobian is rank-deficient (a 3-vector racket normal for a 2-dof direction). Updates
  are folded into the next step (the constraint-curvature part of the Hessian is one step old there; if
  that step fails, the point is re-evaluated rather than the region shrunk), so an iteration costs one
  derivative evaluation and one or two n × n eigendecompositions.

Why this and not SQP or an interior-point method: the cost of an iteration is fixed and small (no QP
subproblem, no active-set changes, no (n + m)-sized KKT system with inertia correction), nonconvex and
temporarily infeasible problems are handled by the penalty, the multipliers make an exact warm start for
the next re-plan of the same ball (online corrections at 25–50 Hz), and the same code runs per ball under
``vmap`` on a GPU. Exact Hessians keep the iteration count low (≈ 15 for a synthetic strike problem with 15
variables, 9 equalities and 28 inequalities; ≈ 20–40 for the Focused Player's problems from ball-gun
balls; 10–60 for the Hock–Schittkowski tests), which is what the latency budget depends on.

Loop: ``lax.while_loop`` with a per-problem ``done`` flag. Alone (the single-ball latency case) it stops as
soon as the problem converges; under ``vmap`` JAX runs it until every element is done, freezing the finished
ones, so a batch costs what its slowest element costs — never more than a ``fori_loop`` over the budget.

Status per problem (``Status``): CONVERGED (KKT conditions within tolerance), MAX_ITERATIONS (budget spent,
or the trust region collapsed at rounding level, with the constraints met), INFEASIBLE (the same, with a
violation above ``feasibility_tol``), INVALID (non-finite x0,
multipliers, NaN in args, non-finite objective or derivatives at x0, or ``valid=False`` from the caller:
nothing is iterated and the finite part of the input is returned).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.typing import ArrayLike

__all__ = [
    "Status",
    "SolverConfig",
    "Multipliers",
    "Solution",
    "SolverState",
    "solve",
    "init",
    "run",
    "result",
    "finished",
]

Objective = Callable[[jax.Array, Any], jax.Array]
Constraint = Callable[[jax.Array, Any], jax.Array]


class Status(enum.IntEnum):
    """Outcome of one solve. Stable integer codes (they are stored in result files)."""

    CONVERGED = 0  # first-order optimality and feasibility within tolerance
    MAX_ITERATIONS = 1  # iteration budget spent; constraints met within tolerance
    INFEASIBLE = 2  # iteration budget spent with a constraint violation above tolerance
    INVALID = 3  # non-finite input, objective or derivatives at x0, or marked invalid by the caller


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static solver settings (hashable: a ``jit`` static argument, or a pytree without leaves).

    Tolerances are absolute, in the units of the problem: scale f and the constraints to O(1). The defaults
    suit float64; in float32 use about ``grad_tol=1e-3, feasibility_tol=1e-5`` (the stationarity test
    sees ρ times the rounding of the constraints), and on a GPU set ``jax_default_matmul_precision`` to
    "highest" so that the objective and constraints are not evaluated with TF32 products (the solver's
    own products always run at full precision).

    Attributes:
      max_iterations: budget of Newton steps (= derivative evaluations = factorisations) per solve.
      grad_tol: tolerance on ‖∇f + J_eqᵀλ + J_inᵀμ‖∞ (projected on the box).
      feasibility_tol: tolerance on max |c_eq|, max(0, c_in) and the complementarity |min(−c_in, μ)|.
      penalty: initial penalty ρ (also the smallest one a warm start restarts from).
      penalty_growth: factor applied to ρ when the violation did not decrease enough.
      penalty_max: cap on ρ (also capped at 1/√eps of the dtype: 6.7e7 in float64, 2.9e3 in float32).
      feasibility_decrease: required ratio of the violation at successive multiplier updates.
      inner_rtol: update the multipliers once the stationarity of L_A fell by this factor since the last
        update (a loose inner solve: the multipliers are what is wrong early on).
      max_inner: update the multipliers after at most this many Newton steps anyway.
      trust_radius: initial trust-region radius, in the units of x (Euclidean norm).
      max_radius: largest trust-region radius.
      step_tol: stop (not converged) once the trust region has shrunk below step_tol·(1 + ‖x‖∞), or
        100 eps of the dtype if larger: the problem cannot be solved more accurately at this precision.
      warm_penalty_factor: a warm start restarts from ρ = warm_penalty_factor × the previous final ρ (at
        least ``penalty``): the last ρ was grown for the last digits and makes the new problem stiff.
      multiplier_max: safeguard |λ|, μ ≤ multiplier_max.
      check_args: a NaN anywhere in the floating-point leaves of ``args`` makes the problem INVALID (turn
        off for args that legitimately hold NaN, e.g. as padding).
      newton_multipliers: after an accepted interior Newton step, move the multipliers to those of the
        step's linearised KKT system, λ + ρ(c + J s) (stabilised SQP), without waiting for an inner solve.
        Much faster on the strike problems (curved, rank-deficient racket constraints).
      hessian: curvature of the subproblem. "exact": ∇²(f + ½‖r‖² + wᵀc) by forward-over-reverse autodiff
        (about n gradients per iteration). "structured": the objective's own Hessian ∇²f exactly (it is
        cheap: the strike effort is a quadratic), the Gauss–Newton term J_rᵀJ_r of the least-squares
        residuals, and the constraints' curvature Σ wᵢ∇²cᵢ by a symmetric rank-one secant update from the
        change of the weighted constraint gradients between iterates (structured quasi-Newton, as in SQP
        methods); derivatives of r and c by one forward-mode pass. Several times cheaper per iteration
        when c involves kinematics or a flight, at the price of a few more iterations.
      second_order_correction: when a Newton step is rejected, try it once more with the minimum-norm
        correction −J⁺(c(x + s) − c(x) − J s) of the constraints' second-order error (J: the equalities and
        the inequalities active in the model), judged on L_A by values alone; if accepted, the next
        iteration evaluates the derivatives there. Cures the Maratos effect: along strongly curved
        constraints at a large penalty ρ, a step of length s along them costs ρ‖c(x + s)‖² ≈ ρκ²s⁴, so
        without it the trust region shrinks to crawl along the constraints. Off by default: on the strike
        problems, with the piecewise model, it changes few outcomes and costs an evaluation of the
        constraints per rejected step (measured on 30 gun balls, 2-core CPU: Defensive Player 1.21 vs
        1.47 ms per iteration, 27 vs 26 converged; Focused Player 17 vs 17.5 median iterations).
    """

    max_iterations: int = 50
    grad_tol: float = 1e-6
    feasibility_tol: float = 1e-6
    penalty: float = 10.0
    penalty_growth: float = 10.0
    penalty_max: float = 1e8
    feasibility_decrease: float = 0.1
    inner_rtol: float = 0.1
    max_inner: int = 6
    trust_radius: float = 1.0
    max_radius: float = 1e3
    step_tol: float = 1e-12
    warm_penalty_factor: float = 0.01
    multiplier_max: float = 1e10
    check_args: bool = True
    newton_multipliers: bool = True
    hessian: str = "exact"
    second_order_correction: bool = False


HESSIANS = ("exact", "structured")


# A pytree without leaves, so a config can also travel through jit as an ordinary argument.
jax.tree_util.register_dataclass(
    SolverConfig, data_fields=[], meta_fields=[f.name for f in dataclasses.fields(SolverConfig)]
)


class Multipliers(NamedTuple):
    """Augmented-Lagrangian state carried from one solve to the next (warm start).

    Attributes:
      eq: Lagrange multipliers λ of the equalities, (m_eq,).
      ineq: multipliers μ ≥ 0 of the inequalities, (m_in,).
      penalty: penalty parameter ρ, ().
    """

    eq: jax.Array
    ineq: jax.Array
    penalty: jax.Array


class Solution(NamedTuple):
    """Result of ``solve`` (for a vmapped solve every leaf gains the batch dimensions).

    Attributes:
      x: the solution, or the last finite iterate, (n,); always finite and inside the bounds.
      status: ``Status`` code, int32.
      cost: f(x, args) (inf if non-finite).
      eq_violation: max |c_eq(x, args)|.
      ineq_violation: max(0, max c_in(x, args)).
      iterations: Newton steps taken, int32.
      multipliers: ``Multipliers`` at x, to warm-start a later solve.
    """

    x: jax.Array
    status: jax.Array
    cost: jax.Array
    eq_violation: jax.Array
    ineq_violation: jax.Array
    iterations: jax.Array
    multipliers: Multipliers


# Internals ---------------------------------------------------------------------------------------------


class _Point(NamedTuple):
    """Everything known at one point: values, first derivatives and the Lagrangian's Hessian."""

    x: jax.Array  # (n,)
    f: jax.Array  # ()
    h: jax.Array  # (m_eq,)
    g: jax.Array  # (m_in,)
    df: jax.Array  # (n,)
    jh: jax.Array  # (m_eq, n)
    jg: jax.Array  # (m_in, n)
    hess: jax.Array  # (n, n): ∇²(f + ½‖r‖² + w_eqᵀc_eq + w_inᵀc_in) with the multipliers then current
    # ("exact"), or ∇²f + J_rᵀJ_r ("structured": the constraint curvature is the state's secant matrix)


class _State(NamedTuple):
    point: _Point
    lam: jax.Array
    mu: jax.Array
    rho: jax.Array
    radius: jax.Array  # trust-region radius (Euclidean norm in x)
    stat: jax.Array  # stationarity of L_A at the point, with the current multipliers
    inner: jax.Array  # Newton steps since the last multiplier update
    stat_ref: jax.Array  # stationarity right after the last multiplier update
    viol_ref: jax.Array  # violation measure at the last multiplier update
    k: jax.Array  # loop iterations; the first only evaluates x0, so Newton steps = k − 1
    stale: jax.Array  # the point's Hessian predates a multiplier update whose step was rejected
    curv: jax.Array  # (n, n) secant estimate of Σ wᵢ∇²cᵢ ("structured"; zeros for "exact")
    done: jax.Array
    ok: jax.Array  # False: INVALID


def _penalty_cap(config: SolverConfig, dtype) -> float:
    """ρ ≤ min(penalty_max, 1/√eps): beyond, ρ·(rounding of c) swamps the stationarity test."""
    return min(config.penalty_max, float(jnp.finfo(dtype).eps) ** -0.5)


def _mm(a, b):
    """Matrix/vector product at full precision (GPUs would otherwise use TF32 for float32)."""
    return jnp.matmul(a, b, precision=lax.Precision.HIGHEST)


def _weights(h, g, lam, mu, rho):
    """Multipliers after a first-order update at (h, g): λ + ρ c_eq and max(0, μ + ρ c_in)."""
    return lam + rho * h, jnp.maximum(mu + rho * g, 0.0)


def _merit(f, h, g, lam, mu, rho):
    """The augmented Lagrangian L_A at a point with values (f, h, g)."""
    shifted = jnp.maximum(mu + rho * g, 0.0)
    return f + _mm(lam, h) + 0.5 * rho * _mm(h, h) + (_mm(shifted, shifted) - _mm(mu, mu)) / (2.0 * rho)


def _evaluate(fc, x, lam, mu, rho) -> _Point:
    """Values, Jacobians and the Hessian of f + ½‖r‖² + wᵀc at x, with w the AL weights at x (one jacfwd pass)."""

    def total(x):
        f, r, h, g = fc(x)
        return f + 0.5 * _mm(r, r), h, g

    def grad_lagrangian(x):
        (f, h, g), vjp = jax.vjp(total, x)
        w_h, w_g = jax.lax.stop_gradient(_weights(h, g, lam, mu, rho))
        (grad,) = vjp((jnp.ones_like(f), w_h, w_g))
        out = (grad, f, h, g)
        return out, out

    (hess, df, jh, jg), (_, f, h, g) = jax.jacfwd(grad_lagrangian, has_aux=True)(x)
    return _Point(x=x, f=f, h=h, g=g, df=df, jh=jh, jg=jg, hess=0.5 * (hess + hess.T))


def _evaluate_structured(fobj, fres, x) -> _Point:
    """f with its exact gradient and Hessian; r, c_eq, c_in with their Jacobians by one forward-mode pass.

    The stored curvature is ∇²f + J_rᵀJ_r (Gauss–Newton for ½‖r‖²); the constraints' curvature is the
    solver state's secant matrix.
    """
    (f, df), hess_f = _value_grad_hessian(fobj, x)
    (r, h, g), (jr, jh, jg) = _values_and_jacobians(fres, x)
    return _Point(
        x=x,
        f=f + 0.5 * _mm(r, r),
        h=h,
        g=g,
        df=df + _mm(jr.T, r),
        jh=jh,
        jg=jg,
        hess=0.5 * (hess_f + hess_f.T) + _mm(jr.T, jr),
    )


def _value_grad_hessian(fobj, x):
    def grad_aux(x):
        f, grad = jax.value_and_grad(fobj)(x)
        return grad, (f, grad)

    hess, (f, grad) = jax.jacfwd(grad_aux, has_aux=True)(x)
    return (f, grad), hess


def _values_and_jacobians(fres, x):
    def with_aux(x):
        out = fres(x)
        return out, out

    jac, out = jax.jacfwd(with_aux, has_aux=True)(x)
    return out, jac


def _secant_update(curv, s, y, skip: float = 1e-8):
    """Symmetric rank-one update of B ≈ Σ wᵢ∇²cᵢ so that B s = y, skipped when ill-defined (|vᵀs| small)."""
    v = y - _mm(curv, s)
    vs = _mm(v, s)
    ok = jnp.abs(vs) > skip * jnp.sqrt(_mm(s, s) * _mm(v, v)) + jnp.finfo(s.dtype).tiny
    upd = jnp.outer(v, v) / jnp.where(ok, vs, 1.0)
    new = curv + jnp.where(ok, upd, 0.0)
    return jnp.where(jnp.all(jnp.isfinite(new)), new, curv)


def _point_finite(p: _Point) -> jax.Array:
    return jnp.all(jnp.asarray([jnp.all(jnp.isfinite(leaf)) for leaf in p]))


def _model(p: _Point, lam, mu, rho, curv=None, active=None):
    """Gradient and Hessian of L_A at p (the Lagrangian's curvature as stored in p, plus ``curv``).

    ``active``: the inequalities whose quadratic piece ρ/2 (μ/ρ + g + ∇g s)² the model takes (default:
    those active at p, μ + ρg > 0, i.e. the piece at s = 0); another choice gives the quadratic that is
    exact on another piece of the piecewise-quadratic L_A model.
    """
    w_h, w_g = _weights(p.h, p.g, lam, mu, rho)
    if active is None:
        active = mu + rho * p.g > 0.0
    w_g = jnp.where(active, mu + rho * p.g, 0.0)
    grad = p.df + _mm(p.jh.T, w_h) + _mm(p.jg.T, w_g)
    active = active.astype(p.x.dtype)
    hess = p.hess + rho * (_mm(p.jh.T, p.jh) + _mm((p.jg * active[:, None]).T, p.jg))
    if curv is not None:
        hess = hess + curv
    return grad, hess


def _kkt(p: _Point, grad, lam, mu, rho, lower, upper):
    """(stationarity, violation, complementarity) of x with the updated multipliers."""
    _, w_g = _weights(p.h, p.g, lam, mu, rho)
    stat = jnp.max(jnp.abs(p.x - jnp.clip(p.x - grad, lower, upper)), initial=0.0)
    viol = jnp.maximum(jnp.max(jnp.abs(p.h), initial=0.0), jnp.max(p.g, initial=0.0))
    compl = jnp.max(jnp.abs(jnp.minimum(-p.g, w_g)), initial=0.0)
    return stat, viol, compl


def _args_have_nan(args) -> jax.Array:
    leaves = [jnp.asarray(a) for a in jax.tree_util.tree_leaves(args)]
    bad = [jnp.any(jnp.isnan(a)) for a in leaves if jnp.issubdtype(a.dtype, jnp.inexact)]
    return jnp.any(jnp.asarray(bad)) if bad else jnp.asarray(False)


def _trust_region_step(hess, grad, radius, free, iterations: int = 8):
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
    c = _mm(q.T, g)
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
    p = -_mm(q, c / den)
    # Hard case: inside the region with an indefinite H — go to the boundary along the lowest curvature.
    pn2 = _mm(p, p)
    hard = (lam[0] < -tiny) & (pn2 < radius**2)
    p = p + jnp.where(hard, jnp.sqrt(jnp.maximum(radius**2 - pn2, 0.0)), 0.0) * q[:, 0]
    return jnp.where(free, p, 0.0)


def _second_order_correction(p: _Point, trial: _Point, s, free, active):
    """Minimum-norm step s_c with J s_c = −(c(x + s) − c(x) − J s) on the equalities and model-active
    inequalities (regularised least squares over the free variables), (n,)."""
    dtype = p.x.dtype
    jac = jnp.concatenate([p.jh, p.jg * active[:, None].astype(dtype)]) * free[None, :].astype(dtype)
    err = jnp.concatenate([trial.h - p.h - _mm(p.jh, s), jnp.where(active, trial.g - p.g - _mm(p.jg, s), 0.0)])
    a = _mm(jac.T, jac)
    delta = jnp.sqrt(jnp.finfo(dtype).eps) * (1.0 + jnp.max(jnp.abs(jnp.diag(a)), initial=0.0))
    a = a + delta * jnp.eye(a.shape[0], dtype=dtype)
    chol = jnp.linalg.cholesky(a)
    sc = -jax.scipy.linalg.cho_solve((chol, True), _mm(jac.T, err))
    return jnp.where(free, sc, 0.0)


def _step(state: _State, evaluate, lower, upper, config: SolverConfig, values=None) -> _State:
    """One iteration: maybe update the multipliers, take one projected trust-region Newton step, test KKT.

    The very first iteration (k = 0) only evaluates the starting point (stored in ``state.point.x``), so
    the derivative code appears once in the compiled loop.
    """
    p, lam, mu, rho = state.point, state.lam, state.mu, state.rho
    first = state.k == 0
    # Re-evaluate the current point instead of stepping (as at k = 0) when the step taken with the
    # one-step-old curvature right after a multiplier update failed: the stale model, not the radius, was
    # the problem, and repeating it would only shrink the region.
    refresh = first | state.stale
    dtype = p.x.dtype
    eps = jnp.finfo(dtype).eps

    # Multiplier update, folded into this step.
    solved = state.stat <= jnp.maximum(config.grad_tol, config.inner_rtol * state.stat_ref)
    update = (solved | (state.inner >= config.max_inner)) & ~refresh
    w_h, w_g = _weights(p.h, p.g, lam, mu, rho)
    viol = jnp.maximum(jnp.max(jnp.abs(p.h), initial=0.0), jnp.max(jnp.abs(jnp.maximum(p.g, -mu / rho)), initial=0.0))
    # Grow the penalty only after a real inner solve: a forced update says nothing about ρ being too small.
    # ... and only while the violation is above the tolerance: a larger ρ then buys nothing and makes the
    # tangential steps fail (a step along the curved constraints of length s costs ρ‖c(x + s)‖² ~ ρκ²s⁴).
    grow = solved & (viol > config.feasibility_decrease * state.viol_ref) & (viol > 0.1 * config.feasibility_tol)
    lam = jnp.where(update, jnp.clip(w_h, -config.multiplier_max, config.multiplier_max), lam)
    mu = jnp.where(update, jnp.minimum(w_g, config.multiplier_max), mu)
    rho = jnp.where(update & grow, jnp.minimum(rho * config.penalty_growth, _penalty_cap(config, dtype)), rho)
    viol_ref = jnp.where(update, viol, state.viol_ref)
    inner = jnp.where(update, 0, state.inner)

    # Projected trust-region Newton step on L_A with the (possibly new) multipliers.
    grad, hess = _model(p, lam, mu, rho, state.curv)
    stat_new, _, _ = _kkt(p, grad, lam, mu, rho, lower, upper)
    stat_ref = jnp.where(update, stat_new, state.stat_ref)
    # Projected Newton: variables at a bound are held if the gradient pushes them out. Variables that the
    # step would carry out of the box are pinned at the bound they hit (or stay, if already there) and the
    # step is re-solved on the remaining face (a second pass, only when needed), so projection does not
    # spoil the Newton step.
    at_lower, at_upper = p.x <= lower, p.x >= upper
    held0 = (at_lower & (grad > 0.0)) | (at_upper & (grad < 0.0))

    def face_step(grad, hess):
        def solve_on_face(carry):
            held, s_pinned, k, _, _ = carry
            d = _trust_region_step(hess, grad + _mm(hess, s_pinned), state.radius, ~held)
            pinned = ~held & ((p.x + d <= lower) | (p.x + d >= upper))
            s_next = jnp.where(pinned, jnp.clip(p.x + d, lower, upper) - p.x, s_pinned)
            stop = ~jnp.any(pinned) | (k >= 1)
            return (
                jnp.where(stop, held, held | pinned),
                jnp.where(stop, s_pinned, s_next),
                k + 1,
                jnp.where(stop, d, jnp.zeros_like(d)),
                stop,
            )

        zeros = jnp.zeros_like(p.x)
        held, s_pinned, _, d, _ = lax.while_loop(
            lambda c: ~c[-1], solve_on_face, (held0, zeros, jnp.asarray(0), zeros, jnp.asarray(False))
        )
        d_ok = jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(s_pinned))
        return jnp.clip(p.x + jnp.where(d_ok, d + s_pinned, 0.0), lower, upper) - p.x, d_ok, held

    def model_decrease(s):
        """m(0) − m(s) of the piecewise-quadratic model of L_A: the Lagrangian's curvature, the equality
        penalty, and each inequality's shifted penalty max(0, μ + ρ(g + ∇g s))² / 2ρ, exactly."""
        hl = p.hess + state.curv
        h_lin, g_lin = p.h + _mm(p.jh, s), p.g + _mm(p.jg, s)

        def pen(h, g):
            shifted = jnp.maximum(mu + rho * g, 0.0)
            return _mm(lam, h) + 0.5 * rho * _mm(h, h) + _mm(shifted, shifted) / (2.0 * rho)

        return -(_mm(p.df, s) + 0.5 * _mm(_mm(s, hl), s) + pen(h_lin, g_lin) - pen(p.h, p.g))

    s_newton, d_ok, held = face_step(grad, hess)
    # The model is piecewise quadratic (an inequality's penalty switches on where μ + ρ(g + ∇g s) > 0).
    # When the step lands on another piece than s = 0's, solve once more with that piece's quadratic and
    # keep the better step: otherwise a step that activates a nearly active constraint is mispredicted
    # by ρ/2 (g + ∇g s)², rejected, and the region shrinks to crawl along the constraint.
    active0 = mu + rho * p.g > 0.0
    active1 = mu + rho * (p.g + _mm(p.jg, s_newton)) > 0.0
    switched = d_ok & jnp.any(active1 != active0)

    def second_piece(_):
        g2, h2 = _model(p, lam, mu, rho, state.curv, active=active1)
        return face_step(g2, h2)

    s2, ok2, held2 = lax.cond(switched, second_piece, lambda _: (s_newton, d_ok, held), None)
    better = switched & ok2 & (model_decrease(s2) > model_decrease(s_newton))
    s_newton = jnp.where(better, s2, s_newton)
    held = jnp.where(better, held2, held)
    # Safeguard: the projected Cauchy step (steepest descent, model-optimal length, inside the region).
    g_free = jnp.where(held0, 0.0, grad)
    gg, ghg = _mm(g_free, g_free), _mm(_mm(g_free, hess), g_free)
    t_cauchy = state.radius / jnp.maximum(jnp.sqrt(gg), jnp.finfo(dtype).tiny)
    t_cauchy = jnp.where(ghg > 0.0, jnp.minimum(t_cauchy, gg / jnp.where(ghg > 0.0, ghg, 1.0)), t_cauchy)
    s_cauchy = jnp.clip(p.x - t_cauchy * g_free, lower, upper) - p.x

    use_newton = d_ok & (model_decrease(s_newton) >= 0.5 * model_decrease(s_cauchy))
    s = jnp.where(use_newton, s_newton, s_cauchy)
    x_trial = jnp.where(refresh, p.x, p.x + s)
    s = x_trial - p.x
    s_norm = jnp.sqrt(_mm(s, s))
    predicted = model_decrease(s)

    trial = evaluate(x_trial, lam, mu, rho)
    trial_ok = _point_finite(trial)
    merit = _merit(p.f, p.h, p.g, lam, mu, rho)
    merit_trial = jnp.where(trial_ok, _merit(trial.f, trial.h, trial.g, lam, mu, rho), jnp.inf)
    actual = merit - merit_trial
    ratio = jnp.where(predicted > 0.0, actual / jnp.where(predicted > 0.0, predicted, 1.0), -jnp.inf)
    noise = 100.0 * eps * (1.0 + jnp.abs(merit))  # below this, decreases are rounding
    accept = trial_ok & (s_norm > 0.0) & ((ratio > 1e-4) | ((predicted <= noise) & (actual >= -noise)))
    accept = jnp.where(refresh, trial_ok, accept)
    radius = jnp.where(
        ratio < 0.25,
        0.25 * jnp.where(s_norm > 0.0, s_norm, state.radius),
        jnp.where((ratio > 0.75) & (s_norm > 0.99 * state.radius), 2.0 * state.radius, state.radius),
    )
    radius = jnp.where(refresh | update | ((predicted <= noise) & accept), state.radius, radius)
    x_scale = 1.0 + jnp.max(jnp.abs(p.x))
    radius = jnp.clip(radius, eps * x_scale, config.max_radius)
    stall = jnp.maximum(config.step_tol, 100.0 * eps) * x_scale  # no progress possible at this precision
    point = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), trial, p)
    corrected = jnp.asarray(False)
    if values is not None and config.second_order_correction:
        try_soc = ~refresh & trial_ok & ~accept & use_newton & (s_norm > 0.0)
        active_in = mu + rho * p.g > 0.0

        def soc(_):
            sc = _second_order_correction(p, trial, s, ~held, active_in)
            x_soc = jnp.clip(x_trial + jnp.where(jnp.all(jnp.isfinite(sc)), sc, 0.0), lower, upper)
            f_s, h_s, g_s = values(x_soc)
            m_s = _merit(f_s, h_s, g_s, lam, mu, rho)
            ok_s = jnp.isfinite(m_s) & jnp.all(jnp.isfinite(h_s)) & jnp.all(jnp.isfinite(g_s))
            good = ok_s & ((merit - m_s) > 1e-4 * predicted) & (predicted > 0.0)
            return good, x_soc, f_s, h_s, g_s

        def no_soc(_):
            return jnp.asarray(False), p.x, p.f, p.h, p.g

        corrected, x_soc, f_s, h_s, g_s = lax.cond(try_soc, soc, no_soc, None)
        corrected = corrected & try_soc
        # values at the corrected point; its derivatives are evaluated by the next iteration (stale)
        soc_point = p._replace(x=x_soc, f=f_s, h=h_s, g=g_s)
        point = jax.tree_util.tree_map(lambda a, b: jnp.where(corrected, a, b), soc_point, point)
        radius = jnp.where(corrected, state.radius, radius)
    # Local phase: after a successful interior Newton step, take the multipliers of the step's linearised
    # KKT system, λ + ρ(c + J s) (the stabilised-SQP update), instead of waiting for an inner solve.
    newton_step = accept & ~refresh & use_newton & (s_norm < 0.99 * state.radius) & (ratio > 0.5)
    newton_step = newton_step & config.newton_multipliers
    lam_lin = jnp.clip(lam + rho * (p.h + _mm(p.jh, s)), -config.multiplier_max, config.multiplier_max)
    mu_lin = jnp.minimum(jnp.maximum(mu + rho * (p.g + _mm(p.jg, s)), 0.0), config.multiplier_max)
    lam = jnp.where(newton_step, lam_lin, lam)
    mu = jnp.where(newton_step, mu_lin, mu)

    curv = state.curv
    if config.hessian == "structured":
        # Secant pair of the constraints' curvature: the change of Σ wᵢ∇cᵢ along the accepted step, with
        # the weights w at the new point.
        w_h, w_g = _weights(trial.h, trial.g, lam, mu, rho)
        y = _mm((trial.jh - p.jh).T, w_h) + _mm((trial.jg - p.jg).T, w_g)
        curv = jnp.where(accept & ~refresh & (s_norm > 0.0), _secant_update(curv, s, y), curv)
    grad, _ = _model(point, lam, mu, rho, curv)
    stat, viol_kkt, compl = _kkt(point, grad, lam, mu, rho, lower, upper)
    converged = (stat <= config.grad_tol) & (viol_kkt <= config.feasibility_tol) & (compl <= config.feasibility_tol)
    converged = converged & ~corrected  # the corrected point's derivatives are not known yet
    bad_start = first & ~trial_ok  # non-finite objective or derivatives at x0: INVALID
    return _State(
        point=point,
        lam=lam,
        mu=mu,
        rho=rho,
        radius=radius,
        stat=stat,
        inner=jnp.where(first, 0, inner + ((accept & ~refresh) | corrected).astype(inner.dtype)),
        stat_ref=jnp.where(first, stat, stat_ref),
        viol_ref=viol_ref,
        k=state.k + 1,
        stale=(update & ~accept) | corrected,
        curv=curv,
        done=converged | bad_start | (radius <= stall),
        ok=state.ok & ~bad_start,
    )


# Public API --------------------------------------------------------------------------------------------


class SolverState(NamedTuple):
    """A solve in progress (``init`` → ``run`` → ``result``), so that a driver can interrupt and resume it
    (``solve_many``). For a batch every leaf gains the batch dimensions.

    Attributes:
      args: the problem's data (the ``args`` of the callables).
      lower, upper: the box, (n,).
      iterate: the iteration's internal state (point, multipliers, penalty, radius, counters).
    """

    args: Any
    lower: jax.Array
    upper: jax.Array
    iterate: _State


def _callables(objective, eq, ineq, residuals, args, dtype):
    """f, (r, c_eq, c_in), their union and the merit's values, for the problem's ``args``."""

    def fobj(x):
        f = jnp.asarray(objective(x, args), dtype)
        if f.shape != ():
            raise ValueError(f"objective: must return a scalar, got shape {f.shape}")
        return f

    def fres(x):
        vec = lambda fn: jnp.zeros(0, dtype) if fn is None else jnp.atleast_1d(jnp.asarray(fn(x, args), dtype))
        r, h, g = vec(residuals), vec(eq), vec(ineq)
        if r.ndim != 1 or h.ndim != 1 or g.ndim != 1:
            raise ValueError(f"residuals/eq/ineq: must return vectors, got shapes {r.shape}, {h.shape}, {g.shape}")
        return r, h, g

    def fc(x):
        return (fobj(x), *fres(x))

    def values(x):
        f, r, h, g = fc(x)
        return f + 0.5 * _mm(r, r), h, g

    return fobj, fres, fc, values


def init(
    objective: Objective,
    x0: ArrayLike,
    args: Any = None,
    *,
    eq: Constraint | None = None,
    ineq: Constraint | None = None,
    residuals: Constraint | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    multipliers: Multipliers | None = None,
    valid: ArrayLike = True,
) -> SolverState:
    """The state of a solve before its first iteration (arguments as for ``solve``); nothing is evaluated
    yet except the constraints' shapes."""
    x0 = jnp.asarray(x0)
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(float)
    if x0.ndim != 1:
        raise ValueError(f"x0: expected a vector of shape (n,), got shape {x0.shape}; vmap solve for batches")
    dtype, n = x0.dtype, x0.shape[0]
    if config.hessian not in HESSIANS:
        raise ValueError(f"config.hessian: expected one of {', '.join(HESSIANS)}, got {config.hessian!r}")
    _, _, fc, _ = _callables(objective, eq, ineq, residuals, args, dtype)

    if bounds is None:
        lower, upper = jnp.full(n, -jnp.inf, dtype), jnp.full(n, jnp.inf, dtype)
    else:
        lower = jnp.broadcast_to(jnp.asarray(bounds[0], dtype), (n,))
        upper = jnp.broadcast_to(jnp.asarray(bounds[1], dtype), (n,))

    shapes = jax.eval_shape(fc, x0)
    m_eq, m_in = shapes[2].shape[0], shapes[3].shape[0]
    if multipliers is None:
        lam, mu, rho = jnp.zeros(m_eq, dtype), jnp.zeros(m_in, dtype), jnp.asarray(config.penalty, dtype)
        mult_ok = jnp.asarray(True)
    else:
        lam = jnp.asarray(multipliers.eq, dtype).reshape(m_eq)
        mu = jnp.asarray(multipliers.ineq, dtype).reshape(m_in)
        rho = jnp.asarray(multipliers.penalty, dtype).reshape(())
        mult_ok = jnp.all(jnp.isfinite(lam)) & jnp.all(jnp.isfinite(mu)) & jnp.isfinite(rho)
        lam = jnp.where(jnp.isfinite(lam), lam, 0.0)
        mu = jnp.where(jnp.isfinite(mu), jnp.maximum(mu, 0.0), 0.0)
        rho = jnp.where(jnp.isfinite(rho), config.warm_penalty_factor * rho, config.penalty)
        rho = jnp.clip(rho, config.penalty, _penalty_cap(config, dtype))

    x_ok = jnp.all(jnp.isfinite(x0))
    x_start = jnp.clip(jnp.where(jnp.isfinite(x0), x0, 0.0), lower, upper)
    x_start = jnp.where(jnp.isfinite(x_start), x_start, 0.0)  # empty box sides (lower > upper) or ±inf
    ok = jnp.asarray(valid, bool) & x_ok & mult_ok
    if config.check_args:
        ok = ok & ~_args_have_nan(args)
    placeholder = _Point(  # replaced by the evaluation at x_start in the first iteration
        x=x_start,
        f=jnp.full((), jnp.inf, dtype),
        h=jnp.zeros(m_eq, dtype),
        g=jnp.zeros(m_in, dtype),
        df=jnp.zeros(n, dtype),
        jh=jnp.zeros((m_eq, n), dtype),
        jg=jnp.zeros((m_in, n), dtype),
        hess=jnp.zeros((n, n), dtype),
    )
    state = _State(
        point=placeholder,
        lam=lam,
        mu=mu,
        rho=rho,
        radius=jnp.asarray(config.trust_radius, dtype),
        stat=jnp.asarray(jnp.inf, dtype),
        inner=jnp.asarray(0, jnp.int32),
        stat_ref=jnp.asarray(jnp.inf, dtype),
        viol_ref=jnp.asarray(jnp.inf, dtype),
        k=jnp.asarray(0, jnp.int32),
        stale=jnp.asarray(False),
        curv=jnp.zeros((n, n), dtype),
        done=~ok,
        ok=ok,
    )
    return SolverState(args=args, lower=lower, upper=upper, iterate=state)


def finished(state: SolverState, config: SolverConfig) -> jax.Array:
    """Whether a solve has stopped: converged, failed for good, or its budget is spent."""
    return state.iterate.done | (state.iterate.k > config.max_iterations)


def run(
    objective: Objective,
    state: SolverState,
    *,
    eq: Constraint | None = None,
    ineq: Constraint | None = None,
    residuals: Constraint | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    steps: int | None = None,
) -> SolverState:
    """Iterate a solve until it is ``finished``, or for at most ``steps`` more iterations."""
    dtype = state.lower.dtype
    fobj, fres, fc, values = _callables(objective, eq, ineq, residuals, state.args, dtype)
    if config.hessian == "exact":
        evaluate = partial(_evaluate, fc)
    else:
        evaluate = lambda x, lam, mu, rho: _evaluate_structured(fobj, fres, x)
    k_stop = state.iterate.k + (config.max_iterations + 1 if steps is None else steps)
    it = lax.while_loop(
        lambda s: ~s.done & (s.k <= config.max_iterations) & (s.k < k_stop),
        lambda s: _step(s, evaluate, state.lower, state.upper, config, values),
        state.iterate,
    )
    return state._replace(iterate=it)


def result(state: SolverState, config: SolverConfig = SolverConfig()) -> Solution:  # noqa: B008
    """The ``Solution`` of a finished solve (of an unfinished one: its status as if the budget were spent)."""
    it, lower, upper = state.iterate, state.lower, state.upper
    ok = it.ok
    p = it.point
    dtype = p.x.dtype
    grad, _ = _model(p, it.lam, it.mu, it.rho, it.curv)
    stat, viol, compl = _kkt(p, grad, it.lam, it.mu, it.rho, lower, upper)
    converged = (stat <= config.grad_tol) & (viol <= config.feasibility_tol) & (compl <= config.feasibility_tol)
    w_h, w_g = _weights(p.h, p.g, it.lam, it.mu, it.rho)
    status = jnp.where(
        ~ok,
        Status.INVALID,
        jnp.where(
            converged,
            Status.CONVERGED,
            jnp.where(viol > config.feasibility_tol, Status.INFEASIBLE, Status.MAX_ITERATIONS),
        ),
    ).astype(jnp.int32)

    def finite_or_inf(v):
        return jnp.where(jnp.isfinite(v), v, jnp.inf)

    mult = Multipliers(
        eq=jnp.where(ok, jnp.clip(w_h, -config.multiplier_max, config.multiplier_max), 0.0),
        ineq=jnp.where(ok, jnp.minimum(w_g, config.multiplier_max), 0.0),
        penalty=jnp.where(ok, it.rho, config.penalty).astype(dtype),
    )
    inf = jnp.asarray(jnp.inf, dtype)
    return Solution(
        x=p.x,
        status=status,
        cost=jnp.where(ok, finite_or_inf(p.f), inf),
        eq_violation=jnp.where(ok, finite_or_inf(jnp.max(jnp.abs(p.h), initial=0.0)), inf),
        ineq_violation=jnp.where(ok, finite_or_inf(jnp.maximum(jnp.max(p.g, initial=0.0), 0.0)), inf),
        iterations=jnp.maximum(it.k - 1, 0),
        multipliers=mult,
    )


@partial(jax.jit, static_argnames=("objective", "eq", "ineq", "residuals", "config"))
def solve(
    objective: Objective,
    x0: ArrayLike,
    args: Any = None,
    *,
    eq: Constraint | None = None,
    ineq: Constraint | None = None,
    residuals: Constraint | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    multipliers: Multipliers | None = None,
    valid: ArrayLike = True,
) -> Solution:
    """Minimise objective(x, args) + ½‖residuals(x, args)‖² subject to eq(x, args) = 0, ineq(x, args) ≤ 0
    and bounds on x.

    One problem per call; ``jax.vmap`` it over a batch (x0, args, bounds, multipliers, valid may all be
    batched), or use ``solve_many`` for large batches of problems whose iteration counts differ. The
    callables are static: pass the same function objects across calls to reuse the compilation.

    Args:
      objective: f(x, args) → scalar.
      x0: initial guess, (n,); clipped into the bounds.
      args: any pytree of data passed to the callables (e.g. the ball's strike problem).
      eq: c_eq(x, args) → (m_eq,), or None.
      ineq: c_in(x, args) → (m_in,), ≤ 0 when satisfied, or None.
      residuals: r(x, args) → (m_r,), least-squares terms added to the objective as ½‖r‖², or None. With
        ``config.hessian="structured"`` they get Gauss–Newton curvature: put the expensive, nearly
        zero-residual penalty terms here and keep ``objective`` cheap to differentiate twice.
      bounds: (lower, upper), each (n,) (±inf allowed), or None.
      config: ``SolverConfig``.
      multipliers: ``Multipliers`` of a previous solve of a similar problem (warm start), or None.
      valid: False marks the problem invalid (status INVALID, no iterations), e.g. a ball out of reach.

    Returns:
      ``Solution``; every leaf is finite, except that an INVALID problem reports cost and violations as inf
      (x is then the finite part of x0, clipped into the bounds, and the multipliers are zero).
    """
    fns = dict(eq=eq, ineq=ineq, residuals=residuals)
    state = init(objective, x0, args, **fns, bounds=bounds, config=config, multipliers=multipliers, valid=valid)
    return result(run(objective, state, **fns, config=config), config)
