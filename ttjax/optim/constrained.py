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
  active constraints (the Defensive Player's landing and net sets). When even that step loses to the
  projected Cauchy step on the piecewise model, the region is halved to the Newton step's length: the
  quadratic it was solved on does not hold out to the radius. Optionally, a rejected Newton step is
  retried once with a second-order correction of the constraints (``SolverConfig.second_order_correction``),
  for strongly curved constraints.
* Bounds (projected Newton): variables at a bound whose gradient points outwards are held; variables the
  step would carry across a bound are pinned there and the step is re-solved on that face (a second
  eigendecomposition), and a projected Cauchy step guarantees descent when projection still spoils it.
* The multipliers are updated (λ ← λ + ρ c_eq, μ ← max(0, μ + ρ c_in)) as soon as the inner stationarity
  has dropped by ``inner_rtol`` since the last update, or after ``max_inner`` steps; the penalty grows by
  ``penalty_growth`` when, after a real inner solve, the violation did not shrink by
  ``feasibility_decrease`` and is still above ``feasibility_tol``. In addition, every accepted interior
  Newton step moves the multipliers to those of its linearised KKT system, λ + ρ(c_eq + J_eq s) (the
  stabilised-SQP update, regularisation δ = 1/ρ), and raises ρ towards 1/r, r the KKT residual at the new
  point (at most ``penalty_growth``× a step, at most grad_tol/√eps: ``lagrangian.local_penalty_cap``), so
  near the solution the iteration is a primal-dual Newton method with δ ~ r and converges superlinearly,
  also when the equality Jacobian is rank-deficient (a 3-vector racket normal for a 2-dof direction); at a
  fixed δ it converges only linearly. Updates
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

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.typing import ArrayLike

from ttjax.optim.config import (
    HESSIANS,
    Constraint,
    Hessian,
    Multipliers,
    Objective,
    Part,
    Solution,
    SolverConfig,
    Status,
)
from ttjax.optim.evaluation import (
    Point,
    args_have_nan,
    evaluate,
    evaluate_structured,
    evaluate_supplied,
    problem_functions,
)
from ttjax.optim.iteration import State, step
from ttjax.optim.lagrangian import kkt, model, penalty_cap, weights

__all__ = [
    "Status",
    "SolverConfig",
    "Multipliers",
    "Solution",
    "SolverState",
    "Objective",
    "Constraint",
    "Hessian",
    "Part",
    "solve",
    "init",
    "run",
    "result",
    "finished",
]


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
    iterate: State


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
    _, _, fc, _ = problem_functions(objective, eq, ineq, residuals, args, dtype)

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
        rho = jnp.clip(rho, config.penalty, penalty_cap(config, dtype))

    x_ok = jnp.all(jnp.isfinite(x0))
    x_start = jnp.clip(jnp.where(jnp.isfinite(x0), x0, 0.0), lower, upper)
    x_start = jnp.where(jnp.isfinite(x_start), x_start, 0.0)  # empty box sides (lower > upper) or ±inf
    ok = jnp.asarray(valid, bool) & x_ok & mult_ok
    if config.check_args:
        ok = ok & ~args_have_nan(args)
    placeholder = Point(  # replaced by the evaluation at x_start in the first iteration
        x=x_start,
        f=jnp.full((), jnp.inf, dtype),
        h=jnp.zeros(m_eq, dtype),
        g=jnp.zeros(m_in, dtype),
        df=jnp.zeros(n, dtype),
        jh=jnp.zeros((m_eq, n), dtype),
        jg=jnp.zeros((m_in, n), dtype),
        hess=jnp.zeros((n, n), dtype),
    )
    state = State(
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
    lagrangian_hessian: Hessian | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    steps: int | None = None,
) -> SolverState:
    """Iterate a solve until it is ``finished``, or for at most ``steps`` more iterations (arguments as for
    ``solve``)."""
    dtype = state.lower.dtype
    fobj, fres, fc, values = problem_functions(objective, eq, ineq, residuals, state.args, dtype)
    if config.hessian == "structured":
        at = lambda x, lam, mu, rho: evaluate_structured(fobj, fres, x)
    elif lagrangian_hessian is None:
        at = partial(evaluate, fc)
    else:
        at = partial(evaluate_supplied, fc, lagrangian_hessian, state.args)
    k_stop = state.iterate.k + (config.max_iterations + 1 if steps is None else steps)
    it = lax.while_loop(
        lambda s: ~s.done & (s.k <= config.max_iterations) & (s.k < k_stop),
        lambda s: step(s, at, state.lower, state.upper, config, values),
        state.iterate,
    )
    return state._replace(iterate=it)


def result(state: SolverState, config: SolverConfig = SolverConfig()) -> Solution:  # noqa: B008
    """The ``Solution`` of a finished solve (of an unfinished one: its status as if the budget were spent)."""
    it, lower, upper = state.iterate, state.lower, state.upper
    ok = it.ok
    p = it.point
    dtype = p.x.dtype
    grad, _ = model(p, it.lam, it.mu, it.rho, it.curv)
    stat, viol, compl = kkt(p, grad, it.lam, it.mu, it.rho, lower, upper)
    converged = (stat <= config.grad_tol) & (viol <= config.feasibility_tol) & (compl <= config.feasibility_tol)
    w_h, w_g = weights(p.h, p.g, it.lam, it.mu, it.rho)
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


@partial(jax.jit, static_argnames=("objective", "eq", "ineq", "residuals", "lagrangian_hessian", "config"))
def solve(
    objective: Objective,
    x0: ArrayLike,
    args: Any = None,
    *,
    eq: Constraint | None = None,
    ineq: Constraint | None = None,
    residuals: Constraint | None = None,
    lagrangian_hessian: Hessian | None = None,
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
      residuals: r(x, args) → (m_r,), least-squares terms added to the objective as ½‖r‖², or None.
        (residuals, eq and ineq may be ``Part``s of one function that computes all three at once.) With
        ``config.hessian="structured"`` they get Gauss–Newton curvature: put the expensive, nearly
        zero-residual penalty terms here and keep ``objective`` cheap to differentiate twice.
      lagrangian_hessian: H(x, args, w_eq, w_in) → (n, n), the exact Hessian ∇²ₓ[f + ½‖r‖² + w_eqᵀc_eq +
        w_inᵀc_in] at x for any weights, from a problem that knows its structure (separable, block-sparse,
        affine in some variables); used with ``config.hessian="exact"`` in place of the forward-over-reverse
        pass over the whole problem, which stays the default (None). It must be the same matrix to
        rounding: the iterates are then those of the default.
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
    return result(run(objective, state, **fns, lagrangian_hessian=lagrangian_hessian, config=config), config)
