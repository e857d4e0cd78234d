"""The constrained solver's data: its settings (``SolverConfig``), the per-problem outcome (``Status``,
``Solution``) and the multipliers carried from one solve to the next (``Multipliers``).

``ttjax.optim.constrained`` documents the method and re-exports these names; they live here so that the
modules of the iteration (``lagrangian``, ``evaluation``, ``iteration``) can read the configuration
without importing the driver.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

__all__ = [
    "Status",
    "SolverConfig",
    "HESSIANS",
    "Multipliers",
    "Solution",
    "Objective",
    "Constraint",
    "Hessian",
    "Part",
]

Objective = Callable[[jax.Array, Any], jax.Array]
"""f(x, args) → scalar."""
Constraint = Callable[[jax.Array, Any], jax.Array]
"""c(x, args) → vector (equalities, inequalities or least-squares residuals)."""
Hessian = Callable[[jax.Array, Any, jax.Array, jax.Array], jax.Array]
"""H(x, args, w_eq, w_in) → (n, n): the exact Hessian ∇²ₓ[f + ½‖r‖² + w_eqᵀc_eq + w_inᵀc_in] of a problem's
Lagrangian at x with the weights w (``ttjax.optim.evaluation.evaluate_supplied``)."""


@dataclasses.dataclass(frozen=True)
class Part:
    """One vector of a function that computes a problem's residuals, equalities and inequalities together,
    ``vectors(x, args) → (r, c_eq, c_in)``: pass ``Part(vectors, 0)``, ``Part(vectors, 1)`` and
    ``Part(vectors, 2)`` as ``residuals``, ``eq`` and ``ineq`` and the solver calls ``vectors`` once per
    evaluation, so the three share their work (e.g. one return flight for a penalty and a constraint; XLA
    does not merge the loops of separate calls). Called alone, a part is its vector (a ``Constraint``)."""

    vectors: Callable[[jax.Array, Any], tuple]
    index: int

    def __call__(self, x: jax.Array, args: Any) -> jax.Array:
        return self.vectors(x, args)[self.index]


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
        step's linearised KKT system, λ + ρ(c + J s) (stabilised SQP), without waiting for an inner solve,
        and raise ρ towards the inverse of the KKT residual (``lagrangian.local_penalty_cap``), so that the
        local iteration converges superlinearly. Much faster on the strike problems (curved,
        rank-deficient racket constraints).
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
      compact_branches: under ``vmap``, take the iteration's rare second trust-region solves (on a face of
        the box; on the model piece a step lands on) only for the problems that need them, gathered
        (``ttjax.optim.compact.lane_cond``: chunks of 8 on the CPU, one quarter-width batch on an
        accelerator), instead of for every problem of the batch (a batched ``lax.cond`` is a select: each
        solve one more eigendecomposition per problem). Same iteration per problem; its rounding then
        depends on the batch it is in (where in a chunk it is computed), so a problem's result is equal to
        that of another batch only to rounding. Off by default; the planners turn it on
        (``PlannerConfig.solver``).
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
    compact_branches: bool = False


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
