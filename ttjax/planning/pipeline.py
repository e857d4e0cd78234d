"""The per-ball pipeline of the optimising players (Focused and Defensive, [K18] §4.1–4.2); all of it jittable.

1. predict the incoming ball over ``horizon`` (``predict.predict``: RK4 of (9) every 10 ms, the table bounce
   (10–13) split inside the step);
2. find the admissible hitting window (after a legal bounce on the robot's court, ball within reach);
3. compute the desired racket quantities over the window (BVP (21) and inverted contact model (16));
4. initialise by IK at the guessed hitting time, moved towards the window's end
   (``PlannerConfig.start_fraction``, per player), or from a previous ``Plan`` (online corrections);
5. solve the player's constrained problem with ``ttjax.optim.constrained`` (augmented Lagrangian);
6. check the joint limits densely along strike and return and set the per-ball status.

With a ball-state covariance (``cov``, a robust plan: ``ttjax.planning.robust``) step 1 also predicts its
sigma points and step 5 adds the expected racket–ball offset over them to the Focused Player's objective.

Steps 1–4 are ``prepare``, 5–6 ``solve_prepared`` (``solver_call`` + ``finish``): ``ttjax.planning.planner``
compiles them as stages for batches, and solves large batches in refilled lanes (``ttjax.optim.batch``). ``plan_one`` is both, the ``PlanFn`` of the registry's "focused" and "defensive" players.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim import constrained
from ttjax.params import Params
from ttjax.physics import predict as predictmod
from ttjax.planning import limits, robust, targets
from ttjax.planning import strike as strikemod
from ttjax.planning.players import defensive, focused
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus, StrikeRequest

__all__ = [
    "PREDICTION_UNROLL",
    "predict_path",
    "PROBLEMS",
    "ROBUST_PROBLEMS",
    "Prepared",
    "SolverCall",
    "prepare",
    "solver_call",
    "finish",
    "solve_prepared",
    "plan_one",
]

PROBLEMS = {
    "focused": (focused.objective, None, focused.equalities, focused.inequalities, focused.lagrangian_hessian),
    "defensive": (
        defensive.objective,
        constrained.Part(defensive.vectors, 0),  # residuals, equalities, inequalities: one flight for all three
        constrained.Part(defensive.vectors, 1),
        constrained.Part(defensive.vectors, 2),
        defensive.lagrangian_hessian,
    ),
}
"""The optimising players' problems: (objective, least-squares residuals or None, equalities, inequalities,
the exact Hessian of the Lagrangian from the problem's structure (``constrained.solve``'s
``lagrangian_hessian``) or None)."""

ROBUST_PROBLEMS = {
    "focused": (focused.objective, robust.residuals, focused.equalities, focused.inequalities, None),
}
"""The players with a robust plan (``ttjax.planning.robust``): the Focused Player with the expected squared
racket–ball offset over the sigma points as least-squares residuals added to its effort (its exact Hessian
by the dense forward-over-reverse pass)."""


PREDICTION_UNROLL = 4
"""Integration steps per loop iteration of the prediction (``predict.predict``'s ``unroll``): the same path,
a quarter of the sequential loop iterations (each costs µs on XLA:CPU): 0.30 → 0.26 ms for the 160 steps of
one ball on one core (2 steps: 0.26, 8: 0.28, 16: 0.35 ms; 2026-12-22)."""


class Prepared(NamedTuple):
    """Everything the solver stage needs for one ball (output of ``prepare``)."""

    problem: strikemod.StrikeProblem
    x0: jax.Array
    valid: jax.Array
    multipliers: object
    inputs_ok: jax.Array  # False: an input other than the ball is bad (status INVALID_INPUT)


def predict_path(ball_pos, ball_vel, spin, params: Params, config: PlannerConfig) -> predictmod.Prediction:
    """Step 1 for one ball: its flight over ``config.horizon`` by RK4 of (9) on the ``config.path_dt`` grid with
    the table bounce (10–13) inside the step, ``PREDICTION_UNROLL`` steps per loop iteration."""
    return predictmod.predict(
        ball_pos,
        ball_vel,
        spin,
        params,
        dt=config.path_dt,
        horizon=config.horizon,
        integrator="rk4",
        events="table",
        unroll=PREDICTION_UNROLL,
    )


def prepare(
    request: StrikeRequest,
    params: Params,
    config: PlannerConfig = PlannerConfig(),  # noqa: B008 (frozen, hashable)
    init: Plan | None = None,
    cov: jax.Array | None = None,
    player: str = "focused",
) -> Prepared:
    """Steps 1–4 of the pipeline for one ball: prediction, hitting window, desired racket quantities, x₀.

    The prediction is RK4 of (9) on the ``config.path_dt`` grid with the table bounce (10–13) inside the
    step; the racket table (21, 16) is solved on ``config.table_samples`` samples from the window's start
    and ``t_hi`` is cut to the solved span; the IK start (64) solves both racket faces in one batch.

    Non-finite inputs are replaced by harmless values and flagged (``valid`` False; ``inputs_ok`` False where
    the bad input is not the ball's state), so nothing downstream sees a NaN.

    ``cov``: the ball state's covariance (6, 6) for a robust plan (checked by the caller,
    ``robust.check_covariance``): its sigma points are predicted on the same grid
    (``robust.propagate``) into ``problem.sigma``; None: the mean-state plan (``problem.sigma`` None).

    ``player``: the optimising player ("focused" or "defensive") whose cold start this is: its hitting time
    starts ``config.start_fraction(player)`` of the way from the window's guess to its end.
    """
    request, ball_ok, inputs_ok = strikemod.sanitize_request(request, params, config.t_land)
    q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest = request
    dtype = q0.dtype

    pred = predict_path(ball_pos, ball_vel, spin, params, config)
    window = strikemod.hitting_window(pred, q0, params)
    table, t_max = targets.hit_table_window(pred, spin, goal, t_land, params, window.t_lo, config.table_samples)
    t_hi = jnp.maximum(jnp.minimum(window.t_hi, t_max), window.t_lo)
    t_guess = jnp.minimum(window.t_guess, t_hi)
    t_guess = t_guess + config.start_fraction(player) * (t_hi - t_guess)  # late in the window: nearer the optimum
    x_ik, face_ik, _ = strikemod.initial_guess(table, q0, t_guess, params, comfort=q_rest)

    if init is not None:
        x_init = strikemod.join(init.q_f, init.qd_f, init.T)
        unset = (init.status == PlanStatus.INVALID_BALL) | (init.status == PlanStatus.INVALID_INPUT)
        use_init = jnp.all(jnp.isfinite(x_init)) & ~unset
        x0 = jnp.where(use_init, x_init, x_ik)
        face = jnp.where(use_init, init.face, face_ik)
        multipliers = init.multipliers
    else:
        x0, face, multipliers = x_ik, face_ik, None

    problem = strikemod.StrikeProblem(
        q0=q0,
        qd0=qd0,
        q_rest=q_rest,
        T_rest=jnp.asarray(config.t_rest, dtype),
        table=table,
        spin=spin,
        t_lo=window.t_lo,
        t_hi=t_hi,
        face=face,
        weights=jnp.ones(7, dtype),
        params=params,
        margins=jnp.asarray(config.defensive_margins, dtype),
    )
    if cov is not None:
        cov = jnp.asarray(cov, dtype)
        cov_ok = jnp.all(jnp.isfinite(cov))
        inputs_ok = inputs_ok & cov_ok  # a non-finite covariance is a bad input (INVALID_INPUT)
        sigma = robust.propagate(
            ball_pos,
            ball_vel,
            spin,
            jnp.where(cov_ok, cov, 0.0),
            params,
            dt=config.path_dt,
            horizon=config.horizon,
            penalty=config.robust_weight,
        )
        problem = problem._replace(sigma=sigma)
    lo, hi = strikemod.bounds(problem)
    return Prepared(problem, jnp.clip(x0, lo, hi), ball_ok & inputs_ok & window.valid, multipliers, inputs_ok)


class SolverCall(NamedTuple):
    """The static half of step 5 for a player: the problem's callables and the solver's configuration."""

    objective: object
    residuals: object
    eq: object
    ineq: object
    lagrangian_hessian: object
    config: constrained.SolverConfig


def solver_call(player: str, config: PlannerConfig, robust_plan: bool = False) -> SolverCall:
    """The player's problem ("focused" or "defensive", ``PROBLEMS``; with ``robust_plan``
    ``ROBUST_PROBLEMS``) and its solver settings."""
    objective, residuals, eq, ineq, hessian = (ROBUST_PROBLEMS if robust_plan else PROBLEMS)[player]
    solver_config = dataclasses.replace(config.solver, hessian=config.focused_hessian)
    if player == "defensive":
        solver_config = dataclasses.replace(
            config.solver, max_iterations=config.defensive_iterations, hessian=config.defensive_hessian
        )
    if robust_plan:
        solver_config = dataclasses.replace(solver_config, max_iterations=config.robust_iterations)
    return SolverCall(objective, residuals, eq, ineq, hessian, solver_config)


def finish(prep: Prepared, sol: constrained.Solution, config: PlannerConfig) -> Plan:
    """Step 6 for one ball: the ``Plan`` of a solution, its status set by the solver's status and the dense
    limit check along strike and return: ``limits.within_limits`` (``config.limit_tolerance``) at every
    instant, from the segments' closed-form extrema (38–40; ``limits.extrema_within_limits``), which fails
    wherever ``config.limit_samples`` samples would."""
    problem = prep.problem
    x, x_finite = strikemod.sanitize(sol.x, prep.x0)
    q_f, qd_f, T = strikemod.split(x)
    finite_or_inf = lambda a: jnp.where(jnp.isfinite(a), a, jnp.inf)
    result = Plan(
        q0=problem.q0,
        qd0=problem.qd0,
        q_f=q_f,
        qd_f=qd_f,
        T=T,
        q_rest=problem.q_rest,
        T_rest=problem.T_rest,
        face=problem.face,
        status=jnp.asarray(PlanStatus.CONVERGED, jnp.int32),
        cost=finite_or_inf(sol.cost),
        eq_violation=finite_or_inf(sol.eq_violation),
        ineq_violation=finite_or_inf(sol.ineq_violation),
        iterations=jnp.asarray(sol.iterations, jnp.int32),
        multipliers=sol.multipliers,
    )
    strike, ret = result.segments()
    both = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), strike, ret)  # one batch of two segments
    limits_ok = jnp.all(limits.extrema_within_limits(both, problem.params.wam, config.limit_tolerance))
    failed = (
        ~x_finite
        | ~limits_ok
        | (sol.status == constrained.Status.INFEASIBLE)
        | (sol.status == constrained.Status.INVALID)
    )
    status = jnp.where(
        ~prep.inputs_ok,
        PlanStatus.INVALID_INPUT,
        jnp.where(
            ~prep.valid,
            PlanStatus.INVALID_BALL,
            jnp.where(
                failed,
                PlanStatus.INFEASIBLE,
                jnp.where(sol.status == constrained.Status.CONVERGED, PlanStatus.CONVERGED, PlanStatus.MAX_ITERATIONS),
            ),
        ),
    )
    return result._replace(status=status.astype(jnp.int32))


def solve_prepared(
    prep: Prepared,
    player: str = "focused",
    config: PlannerConfig = PlannerConfig(),  # noqa: B008
    *,
    solve=constrained.solve,
) -> Plan:
    """Steps 5–6 for one ball: solve the player's problem (``solver_call``) and ``finish`` the plan.

    ``solve``: the solver, ``constrained.solve`` or one with its signature (``ttjax.optim.implicit.solve``:
    the same solve, differentiable by the implicit-function theorem)."""
    call = solver_call(player, config, robust_plan=prep.problem.sigma is not None)
    sol = solve(
        call.objective,
        prep.x0,
        prep.problem,
        eq=call.eq,
        ineq=call.ineq,
        residuals=call.residuals,
        lagrangian_hessian=call.lagrangian_hessian,
        bounds=strikemod.bounds(prep.problem),
        config=call.config,
        multipliers=prep.multipliers,
        valid=prep.valid,
    )
    return finish(prep, sol, config)


def plan_one(
    request: StrikeRequest,
    params: Params,
    config: PlannerConfig = PlannerConfig(),  # noqa: B008
    init: Plan | None = None,
    *,
    player: str = "focused",
    cov: jax.Array | None = None,
) -> Plan:
    """Plan one strike of an optimising player (unbatched, jittable; ``vmap`` it for batches).

    ``request`` of one ball: q0, qd0, q_rest (7,); ball_pos, ball_vel, spin, goal (3,); t_land (). Units SI.
    ``init``: a previous ``Plan`` whose (q_f, q̇_f, T, face, multipliers) start the solver (T measured
    from this plan's start: shift it by the time elapsed since the previous plan was made).
    """
    return solve_prepared(prepare(request, params, config, init, player=player), player, config)
