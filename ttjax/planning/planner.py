"""``ttjax.plan``: strike planning for one ball or ten thousand, with the Focused and Defensive Players.

Pipeline for one ball (all of it jittable; batches are ``vmap`` of it):

1. predict the incoming ball over ``horizon`` (``ball.predict``: RK4 of (9) every 10 ms, the table bounce
   (10–13) split inside the step);
2. find the admissible hitting window (after a legal bounce on the robot's court, ball within reach);
3. compute the desired racket quantities over the window (BVP (21) and inverted contact model (16));
4. initialise by IK at the guessed hitting time (or from a previous ``Plan``: online corrections);
5. solve the player's constrained problem with ``ttjax.optim.constrained`` (augmented Lagrangian);
6. check the joint limits densely along strike and return and set the per-ball status.

Ahead-of-time compilation for a robot loop: ``compile_planner(batch, player=...)`` returns a compiled function
for fixed shapes, so the first call in the control loop does not compile (see README).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim import constrained
from ttjax.params import Params
from ttjax.physics import predict as predictmod
from ttjax.planning import strike as strikemod
from ttjax.planning import targets
from ttjax.planning.players import defensive, focused
from ttjax.planning.types import Plan, PlanStatus

__all__ = ["PlannerConfig", "plan", "plan_one", "compile_planner", "Plan", "PlanStatus", "PLAYERS"]

Player = Literal["focused", "defensive", "vhp"]
PLAYERS = ("focused", "defensive", "vhp")


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static configuration of the planner (hashable: passed to ``jit`` as a static argument).

    Attributes:
      horizon: prediction horizon from the planning instant, s. The MPI ball gun's balls need ≈ 1.4 s from
        launch to the robot, so 1.6 s covers planning from any instant after launch.
      dt: step of the papers' 2 ms symplectic-Euler prediction ([K18] eq. 1), s (the VHP player's).
      path_dt: prediction step of the Focused and Defensive Players, s: RK4 of (9) with the table bounce
        (10–13) split inside the step and no other event (``ball.predict(..., integrator="rk4",
        events="table")``), within 0.1 mm and 1e-8 s (bounce) of RK4 at 2 ms. The same 10 ms grid carries
        the desired racket quantities, interpolated in T.
      table_samples: samples of that grid on which the desired racket quantities (21, 16) are solved, from
        the hitting window's start on (``targets.hit_table_window``); 64 × 10 ms covers the ball-gun windows
        (≤ 0.6 s). A longer window is cut to the solved span.
      t_rest: duration of the return to the rest posture, s ([K18]: 1.0).
      t_land: default T_land of the Focused Player, s.
      limit_samples: points per segment of the dense joint-limit check.
      limit_tolerance: violation allowed by the dense check, as a fraction of each limit (positions: rad).
      defensive_iterations: iteration budget of the Defensive Player, whose landing constraints through the
        return flight need about twice the Focused Player's iterations (measured: 50–150 vs 25–50).
      focused_hessian, defensive_hessian: the solver's curvature per player (``constrained.SolverConfig.hessian``):
        "exact" or "structured" (exact effort Hessian, Gauss–Newton penalties, secant constraint curvature).
        Measured on a 2-core CPU (float64, 30 gun balls): the Focused Player's structured iteration costs
        84 µs against 245 µs exact but needs twice the iterations (median 37 vs 19), so exact is its default;
        the Defensive Player's exact Hessian differentiates the return flight twice (≈ 5 ms an iteration
        against ≈ 0.8 ms), so structured is its default.
      solver: the augmented-Lagrangian configuration (``max_iterations`` is the Focused Player's budget). Tolerance 1e-4: 0.1 mm on the racket position,
        1 mm/s on its velocity, 1e-4 of a limit — far inside what the ball can tell apart.
    """

    horizon: float = 1.6
    dt: float = 0.002
    path_dt: float = 0.01
    table_samples: int = 64
    t_rest: float = 1.0
    t_land: float = 0.6
    limit_samples: int = 100
    limit_tolerance: float = 1e-3
    solver: constrained.SolverConfig = dataclasses.field(
        default_factory=lambda: constrained.SolverConfig(max_iterations=80, grad_tol=1e-4, feasibility_tol=1e-4)
    )
    defensive_iterations: int = 150
    focused_hessian: str = "exact"
    defensive_hessian: str = "structured"


_PROBLEMS = {
    "focused": (focused.objective, None, focused.equalities, focused.inequalities),
    "defensive": (defensive.objective, defensive.residuals, defensive.equalities, defensive.inequalities),
}


def _check_type(name: str, value, kind: type, hint: str) -> None:
    """TypeError naming the argument unless ``value`` is None or a ``kind``."""
    if value is not None and not isinstance(value, kind):
        raise TypeError(f"{name}: expected {hint} or None, got {type(value).__name__}")


def _check_player(player: str, optimising: bool = False) -> None:
    if not isinstance(player, str):
        raise TypeError(f"player: expected one of {', '.join(PLAYERS)}, got {type(player).__name__}")
    if player not in PLAYERS:
        raise ValueError(f"player: unknown {player!r} (expected one of {', '.join(PLAYERS)})")
    if optimising and player not in _PROBLEMS:
        raise ValueError(f"player: {player!r} is solved in closed form; use ttjax.planning.players.vhp for it")


def _dense_limits_ok(plan: Plan, params: Params, samples: int, tol: float) -> jax.Array:
    """Joint positions, speeds and accelerations within limits at ``samples`` points of each segment."""
    strike, ret = plan.segments()
    from ttjax.planning import trajectory

    u = jnp.linspace(0.0, 1.0, samples, dtype=plan.T.dtype)
    wam = params.wam
    lo, hi = jnp.asarray(wam.q_min), jnp.asarray(wam.q_max)
    qd_max, qdd_max = jnp.asarray(wam.qd_max), jnp.asarray(wam.qdd_max)

    def seg_ok(c):
        q, qd, qdd = trajectory.evaluate(c, u[:, None] * c.T)
        return (
            jnp.all(q >= lo - tol)
            & jnp.all(q <= hi + tol)
            & jnp.all(jnp.abs(qd) <= qd_max * (1 + tol))
            & jnp.all(jnp.abs(qdd) <= qdd_max * (1 + tol))
        )

    return seg_ok(strike) & seg_ok(ret)


def _sanitize(a: jax.Array, fallback: jax.Array) -> tuple[jax.Array, jax.Array]:
    finite = jnp.all(jnp.isfinite(a))
    return jnp.where(finite, a, fallback), finite


class Prepared(NamedTuple):
    """Everything the solver stage needs for one ball (output of ``prepare``)."""

    problem: strikemod.StrikeProblem
    x0: jax.Array
    valid: jax.Array
    multipliers: object
    inputs_ok: jax.Array  # False: an input other than the ball is bad (status INVALID_INPUT)


def prepare(
    q0: jax.Array,
    qd0: jax.Array,
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array,
    goal: jax.Array,
    t_land: jax.Array,
    params: Params,
    q_rest: jax.Array,
    init: Plan | None = None,
    *,
    config: PlannerConfig = PlannerConfig(),
) -> Prepared:
    """Steps 1–4 of the pipeline for one ball: prediction, hitting window, desired racket quantities, x₀.

    The prediction is RK4 of (9) on the ``config.path_dt`` grid with the table bounce (10–13) inside the
    step; the racket table (21, 16) is solved on ``config.table_samples`` samples from the window's start
    and ``t_hi`` is cut to the solved span; the IK start (64) solves both racket faces in one batch.

    Non-finite inputs are replaced by harmless values and flagged (``valid`` False; ``inputs_ok`` False where
    the bad input is not the ball's state), so nothing downstream sees a NaN.
    """
    dtype = q0.dtype
    ball_pos, ok_p = _sanitize(ball_pos, jnp.array([0.0, -4.11, -0.76], dtype))
    ball_vel, ok_v = _sanitize(ball_vel, jnp.array([0.0, 4.0, 3.84], dtype))
    spin, ok_s = _sanitize(spin, jnp.zeros(3, dtype))
    q_rest, ok_r = _sanitize(q_rest, jnp.zeros(7, dtype))
    q0, ok_q = _sanitize(q0, q_rest)
    qd0, ok_qd = _sanitize(qd0, jnp.zeros(7, dtype))
    goal, ok_g = _sanitize(goal, targets.default_goal(params).astype(dtype))
    t_land_ok = jnp.isfinite(t_land) & (t_land > 0.05)
    t_land = jnp.where(t_land_ok, t_land, config.t_land)
    ball_ok = ok_p & ok_v & ok_s
    inputs_ok = ok_r & ok_q & ok_qd & ok_g & t_land_ok

    pred = predictmod.predict(
        ball_pos, ball_vel, spin, params, dt=config.path_dt, horizon=config.horizon, integrator="rk4", events="table"
    )
    window = strikemod.hitting_window(pred, q0, params)
    table, t_max = targets.hit_table_window(pred, spin, goal, t_land, params, window.t_lo, config.table_samples)
    t_hi = jnp.maximum(jnp.minimum(window.t_hi, t_max), window.t_lo)
    t_guess = jnp.minimum(window.t_guess, t_hi)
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
    )
    lo, hi = strikemod.bounds(problem)
    return Prepared(problem, jnp.clip(x0, lo, hi), ball_ok & inputs_ok & window.valid, multipliers, inputs_ok)


def solve_prepared(prep: Prepared, *, player: Player = "focused", config: PlannerConfig = PlannerConfig()) -> Plan:
    """Steps 5–6 for one ball: solve the player's problem and set the status (dense limit check)."""
    _check_player(player, optimising=True)
    problem = prep.problem
    objective, residuals, eq, ineq = _PROBLEMS[player]
    solver_config = dataclasses.replace(config.solver, hessian=config.focused_hessian)
    if player == "defensive":
        solver_config = dataclasses.replace(
            config.solver, max_iterations=config.defensive_iterations, hessian=config.defensive_hessian
        )
    sol = constrained.solve(
        objective,
        prep.x0,
        problem,
        eq=eq,
        ineq=ineq,
        residuals=residuals,
        bounds=strikemod.bounds(problem),
        config=solver_config,
        multipliers=prep.multipliers,
        valid=prep.valid,
    )
    x, x_finite = _sanitize(sol.x, prep.x0)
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
    limits_ok = _dense_limits_ok(result, problem.params, config.limit_samples, config.limit_tolerance)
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


def plan_one(
    q0: jax.Array,
    qd0: jax.Array,
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array,
    goal: jax.Array,
    t_land: jax.Array,
    params: Params,
    q_rest: jax.Array,
    init: Plan | None = None,
    *,
    player: Player = "focused",
    config: PlannerConfig = PlannerConfig(),
) -> Plan:
    """Plan one strike (unbatched, jittable; ``vmap`` it for batches — ``plan`` does this for you).

    Shapes: q0, qd0, q_rest (7,); ball_pos, ball_vel, spin, goal (3,); t_land (). Units SI.
    ``init``: a previous ``Plan`` whose (q_f, q̇_f, T, face, multipliers) start the solver (T measured
    from this plan's start: shift it by the time elapsed since the previous plan was made).
    """
    _check_player(player)
    if player == "vhp":
        from ttjax.planning.players import vhp

        return vhp.plan_one_vhp(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init, config=config)
    prep = prepare(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init, config=config)
    return solve_prepared(prep, player=player, config=config)


@partial(jax.jit, static_argnames=("config",))
def _prepare_flat(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init, *, config):
    def one(*a):
        prep = prepare(*a, config=config)
        return prep._replace(problem=prep.problem._replace(params=None))  # shared: not batched

    axes = (0,) * 7 + (None, 0, None if init is None else 0)
    return jax.vmap(one, in_axes=axes)(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init)


@partial(jax.jit, static_argnames=("player", "config"))
def _solve_flat(prep: Prepared, params: Params, *, player, config):
    fn = lambda p: solve_prepared(p._replace(problem=p.problem._replace(params=params)), player=player, config=config)
    return jax.vmap(fn)(prep)


def _plan_flat(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init, *, player, config):
    """Batched planning in two jitted stages (prediction and set-up, then the solve): the stages compile
    separately, which is much faster than one large program, and the first is shared by both players."""
    prep = _prepare_flat(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init, config=config)
    return _solve_flat(prep, params, player=player, config=config)


def plan(
    q0,
    qd0,
    ball_pos,
    ball_vel,
    *,
    player: Player = "defensive",
    spin=None,
    goal=None,
    t_land=None,
    q_rest=None,
    params: Params | None = None,
    init: Plan | None = None,
    config: PlannerConfig | None = None,
) -> Plan:
    """Plan table tennis strikes for a batch of balls ([K18] §4).

    Args:
      q0, qd0: arm state at the start of the strike (..., 7), rad and rad/s.
      ball_pos, ball_vel: ball state now (..., 3), m and m/s, in the frame of SCIENCE.md §1.
      player: "focused" ([K18] §4.1), "defensive" (§4.2) or "vhp" (the virtual hitting plane of [M11] §IV
        at y = −0.6; for other planes and the four-stage movement use ``ttjax.planning.players.vhp.plan_vhp``).
      spin: ball spin (..., 3) rad/s, known to the planner; default none.
      goal: the Focused Player's landing goal b_goal (..., 3); default the centre of the opponent's court.
      t_land: the Focused Player's flight time to the goal T_land (...), s; default ``config.t_land``.
      q_rest: rest posture of the return (..., 7); default q0; "optimise" chooses it by the resting-posture
        optimisation of [K18] (59–63) (``ttjax.planning.rest``): the strike is solved returning to q0, then
        only the return is retargeted to the optimised posture and re-checked.
      params: the setup (default ``Params()``).
      init: a previous ``Plan`` of the same batch shape (warm start / online correction).
      config: ``PlannerConfig``.
    Returns:
      A ``Plan`` with the broadcast batch shape of the inputs; check ``plan.status`` per ball.
    """
    _check_player(player)
    _check_type("params", params, Params, "a ttjax.Params (e.g. ttjax.load_params(path))")
    _check_type("config", config, PlannerConfig, "a PlannerConfig")
    _check_type("init", init, Plan, "a previous Plan")
    if isinstance(q_rest, str):
        return _plan_with_rest_posture(
            q0,
            qd0,
            ball_pos,
            ball_vel,
            q_rest,
            player=player,
            spin=spin,
            goal=goal,
            t_land=t_land,
            params=params,
            init=init,
            config=config,
        )
    if player == "vhp":
        from ttjax.planning.players import vhp

        return vhp.plan_vhp(
            q0,
            qd0,
            ball_pos,
            ball_vel,
            spin=spin,
            goal=goal,
            t_land=t_land,
            q_rest=q_rest,
            params=params,
            config=config,
        )
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    f = strikemod.flatten_inputs(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params, config.t_land)
    init_flat = None if init is None else strikemod.flatten_like(init, f.batch)
    out = _plan_flat(
        f.q0,
        f.qd0,
        f.ball_pos,
        f.ball_vel,
        f.spin,
        f.goal,
        f.t_land,
        params,
        f.q_rest,
        init_flat,
        player=player,
        config=config,
    )
    return strikemod.unflatten(out, f.batch)


def _plan_with_rest_posture(q0, qd0, ball_pos, ball_vel, mode, *, player, spin, goal, t_land, params, init, config):
    if mode != "optimise":
        raise ValueError(f"q_rest: expected an array of shape (..., 7) or 'optimise', got {mode!r}")
    from ttjax.planning import rest

    out = plan(
        q0,
        qd0,
        ball_pos,
        ball_vel,
        player=player,
        spin=spin,
        goal=goal,
        t_land=t_land,
        params=params,
        init=init,
        config=config,
    )
    batch, dtype = out.T.shape, out.T.dtype
    vec = lambda a: jnp.broadcast_to(jnp.asarray(a, dtype), batch + (3,)).reshape(-1, 3)
    flat = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[len(batch) :]), out._replace(multipliers=None))
    new, _ = rest.with_rest_posture(
        flat, vec(ball_pos), vec(ball_vel), vec(0.0 if spin is None else spin), Params() if params is None else params
    )
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), new)._replace(multipliers=out.multipliers)


def compile_planner(
    batch: int,
    *,
    player: Player = "defensive",
    config: PlannerConfig | None = None,
    params: Params | None = None,
    dtype=jnp.float64,
    warm_start: bool = False,
):
    """Ahead-of-time compile the planner for a fixed batch size (no compilation inside a control loop).

    Returns ``f(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init=None) -> Plan``
    taking arrays of shape (batch, 7), (batch, 7), (batch, 3), (batch, 3), (batch, 3), (batch, 3),
    (batch,), a ``Params``, (batch, 7) and, if ``warm_start``, a previous Plan of the same batch (then
    ``init`` is required). Calling it with other shapes or dtypes raises instead of compiling.
    """
    _check_player(player, optimising=True)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch: expected a positive int, got {batch!r}")
    _check_type("params", params, Params, "a ttjax.Params (e.g. ttjax.load_params(path))")
    _check_type("config", config, PlannerConfig, "a PlannerConfig")
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"dtype: expected a floating dtype, got {dtype!r}")
    config = PlannerConfig() if config is None else config
    params = Params() if params is None else params
    z = lambda *s: jax.ShapeDtypeStruct((batch,) + s, dtype)
    params_spec = jax.tree.map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), dtype), params)
    args = (z(7), z(7), z(3), z(3), z(3), z(3), z(), params_spec, z(7))
    init_spec = None
    if warm_start:
        init_spec = jax.eval_shape(lambda *a: _plan_flat(*a, None, player=player, config=config), *args)
    prep_exe = _prepare_flat.lower(*args, init_spec, config=config).compile()
    prep_spec = jax.eval_shape(lambda *a: _prepare_flat(*a, config=config), *args, init_spec)
    solve_exe = _solve_flat.lower(prep_spec, params_spec, player=player, config=config).compile()

    names = ("q0", "qd0", "ball_pos", "ball_vel", "spin", "goal", "t_land", "q_rest")
    expected = dict(zip(names, (a.shape for a in args[:7] + args[8:]), strict=True))
    kind_expected = jnp.dtype(dtype)

    def planner(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init=None):
        if warm_start and init is None:
            raise ValueError("init: this planner was compiled with warm_start=True and needs a previous Plan")
        if not isinstance(params, Params):
            raise TypeError(f"params: expected a ttjax.Params, got {type(params).__name__}")
        given = (q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest)
        for name, value in zip(names, given, strict=True):
            shape, kind = strikemod.check_numeric(name, value)
            if shape != expected[name] or kind != kind_expected:
                raise ValueError(
                    f"{name}: this planner was compiled for shape {expected[name]} {kind_expected.name}, "
                    f"got {shape} {kind.name}"
                )
        prep = prep_exe(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init)
        return solve_exe(prep, params)

    return planner
