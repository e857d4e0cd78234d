"""What every player shares: the ``StrikeRequest`` it is asked, the ``Plan`` it returns with its per-ball status
code, the static ``PlannerConfig``, and the ``Player`` interface itself (``ttjax.planning.planner`` holds the
registry of players by name; see docs/players.md).

A plan is the cubic strike from (q₀, q̇₀) to the hitting state (q_f, q̇_f) in T, followed by the cubic
return to the rest posture in T_rest ([K18] eqs. 7–8, 36–37). A plan may also hold q₀ for ``t_start``
before its strike begins ([M11] §III-A's awaiting stage; the VHP player uses it), so the strike cubic then
spans [t_start, T]. Every batched plan carries a status per ball so that one failed ball of ten thousand is
visible without NaNs poisoning the batch.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim import constrained
from ttjax.params import Params
from ttjax.planning import trajectory

__all__ = [
    "PlanStatus",
    "Plan",
    "status_name",
    "status_reason",
    "PlannerConfig",
    "BATCH_SOLVES",
    "StrikeRequest",
    "Player",
    "PlanFn",
]

BATCH_SOLVES = ("auto", "sequential", "lanes")
"""The values of ``PlannerConfig.batch_solve``."""


class PlanStatus(enum.IntEnum):
    """Why a plan is (not) usable. Stable integer codes: they are written to result files."""

    CONVERGED = 0  # solver converged; constraints met within tolerance; dense limit check passed
    MAX_ITERATIONS = 1  # budget spent before optimality was certified; constraints and limits are met
    INFEASIBLE = 2  # the ball may be struck, but the player's problem has no solution within its constraints
    INVALID_BALL = 3  # the ball itself: non-finite state, no legal bounce on the robot's court, never within reach
    INVALID_INPUT = 4  # another input: non-finite q0, qd0, q_rest or goal, or t_land <= 0.05 s (or not finite)


_REASONS = {
    PlanStatus.CONVERGED: "the solver converged; constraints and joint limits are met",
    PlanStatus.MAX_ITERATIONS: "iteration budget spent before optimality was certified; constraints and limits are met",
    PlanStatus.INFEASIBLE: "the ball may be struck, but no strike met the constraints and joint limits",
    PlanStatus.INVALID_BALL: (
        "the ball cannot be struck: no legal bounce on the robot's court, never within reach, or a non-finite state"
    ),
    PlanStatus.INVALID_INPUT: "an input other than the ball is not finite, or t_land is not above 0.05 s",
}


def status_name(code: int) -> str:
    """Lower-case name of a ``PlanStatus`` code (e.g. for tables)."""
    return PlanStatus(int(code)).name.lower()


def status_reason(code: int) -> str:
    """One-line explanation of a ``PlanStatus`` code (the same for every player)."""
    return _REASONS[PlanStatus(int(code))]


class Plan(NamedTuple):
    """A strike plan for one ball, or a batch of them (leading dimensions ``...``).

    Attributes:
      q0, qd0: joint state at the start of the strike (..., 7), rad and rad/s.
      q_f, qd_f: hitting state (..., 7).
      T: hitting time measured from the start of the strike (...), s.
      q_rest: posture the return goes to (..., 7); T_rest: duration of the return (...), s.
      face: +1 if the racket hits with the normal of ``ttjax.physics.kinematics``, −1 with the other face (...).
      status: ``PlanStatus`` code (...), int32.
      cost: objective value at the solution (...).
      eq_violation, ineq_violation: max |c_eq| and max(0, c_in) at the solution (...).
      iterations: solver iterations used (...), int32.
      multipliers: Lagrange multiplier state of the solver, for warm starts (pytree).
      t_start: hold before the strike (...), s, or None (the strike starts at once; FP and DP plans).

    The movement is: hold (q₀, 0, 0) on [0, t_start), the strike cubic from (q₀, q̇₀) to (q_f, q̇_f) over
    [t_start, T] ([K18] 7–8), the return over [T, T + T_rest] (36–37), then rest. A hold requires q̇₀ = 0.

    Why a hold and not [M11]'s four quintic stages (7–9): [M11] waits (awaiting stage) and then swings in a
    short preparation and an ≈ 80 ms hitting stage. Executing the whole time to the hit (≈ 1 s for a gun
    ball) as one cubic to a fast hitting state needs a long backswing that crosses the joint limits; a hold
    followed by a shorter cubic is [M11]'s awaiting stage followed by its preparation and hitting stages
    merged into one cubic. It keeps what the rest of ttjax relies on — one cubic per strike with closed-form
    extrema (38–40) and cost (29), the same return, T still measured from the plan's start — and is one
    scalar field, so plans of every player stay fixed-shape pytrees under vmap/jit. With t_start None or 0
    ``evaluate`` gives the plain strike and return bit for bit. ``players.vhp_stages.four_stage`` still builds the
    quintic chain of [M11] for comparison; it is not executed.
    """

    q0: jax.Array
    qd0: jax.Array
    q_f: jax.Array
    qd_f: jax.Array
    T: jax.Array
    q_rest: jax.Array
    T_rest: jax.Array
    face: jax.Array
    status: jax.Array
    cost: jax.Array
    eq_violation: jax.Array
    ineq_violation: jax.Array
    iterations: jax.Array
    multipliers: object = None
    t_start: jax.Array | None = None

    @property
    def ok(self) -> jax.Array:
        """Whether the plan may be executed: constraints and limits met (CONVERGED, or MAX_ITERATIONS, whose
        constraints are met but whose optimality was not certified within the budget)."""
        return (self.status == PlanStatus.CONVERGED) | (self.status == PlanStatus.MAX_ITERATIONS)

    def with_start(self) -> Plan:
        """This plan with an explicit ``t_start`` (zeros where it was None), e.g. to store plans of a player
        that holds and of one that does not in one pytree structure; evaluates identically."""
        if self.t_start is not None:
            return self
        return self._replace(t_start=jnp.zeros_like(self.T))

    def piece_start(self, t: jax.Array) -> jax.Array:
        """Start (s since the plan began) of the piece of ``evaluate`` that time t lies in: 0 (the hold, or the
        strike where there is none), t_start (the strike), T (the return) or T + T_rest (the rest).

        Between consecutive starts the joint path is one cubic; at each start q and q̇ are continuous and q̈
        jumps (e.g. at the hit T, from the strike's to the return's). Broadcasts like ``evaluate``, without
        the joint axis.
        """
        t = jnp.asarray(t)
        start = jnp.zeros(jnp.broadcast_shapes(t.shape, jnp.shape(self.T)), jnp.result_type(t, self.T))
        if self.t_start is not None:
            start = jnp.where(t >= self.t_start, self.t_start, start)
        start = jnp.where(t > self.T, self.T, start)
        return jnp.where(t > self.T + self.T_rest, self.T + self.T_rest, start)

    def segments(self) -> tuple[trajectory.Cubic, trajectory.Cubic]:
        """The strike cubic (its own time from t_start, duration T − t_start) and the return cubic."""
        T = self.T if self.t_start is None else self.T - self.t_start
        return trajectory.strike_and_return(self.q0, self.qd0, self.q_f, self.qd_f, T, self.q_rest, self.T_rest)

    def evaluate(self, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Joint position, velocity and acceleration at times t (s since the plan began): hold, strike, return.

        For a batched plan, t broadcasts against the batch shape (e.g. t of shape (K, 1) for K samples of a
        batch of shape (B,) gives (K, B, 7)).
        """
        strike, ret = self.segments()
        if self.t_start is None:
            return trajectory.evaluate_strike_and_return(strike, ret, jnp.asarray(t))
        return trajectory.evaluate_held_strike_and_return(strike, ret, self.t_start, jnp.asarray(t))


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static configuration of the planner (hashable: passed to ``jit`` as a static argument).

    Attributes:
      horizon: prediction horizon from the planning instant, s. The MPI ball gun's balls need ≈ 1.4 s from
        launch to the robot, so 1.6 s covers planning from any instant after launch.
      dt: step of the papers' 2 ms symplectic-Euler prediction ([K18] eq. 1), s (the VHP player's).
      path_dt: prediction step of the Focused and Defensive Players, s: RK4 of (9) with the table bounce
        (10–13) split inside the step and no other event (``predict.predict(..., integrator="rk4",
        events="table")``), within 0.1 mm and 1e-8 s (bounce) of RK4 at 2 ms. The same 10 ms grid carries
        the desired racket quantities, interpolated in T.
      table_samples: samples of that grid on which the desired racket quantities (21, 16) are solved, from
        the hitting window's start on (``targets.hit_table_window``); 64 × 10 ms covers the ball-gun windows
        (≤ 0.6 s). A longer window is cut to the solved span.
      t_rest: duration of the return to the rest posture, s ([K18]: 1.0).
      t_land: default T_land of the Focused Player, s.
      limit_samples: points per segment of the VHP player's dense joint-limit check (the Focused and
        Defensive Players check the segments' closed-form extrema: every instant, ``pipeline.finish``).
      limit_tolerance: violation allowed by the dense check, as a fraction of each limit (positions: rad).
      defensive_iterations: iteration budget of the Defensive Player, whose landing constraints through the
        return flight need about twice the Focused Player's iterations (measured: 50–150 vs 25–50).
      focused_hessian, defensive_hessian: the solver's curvature per player (``constrained.SolverConfig.hessian``):
        "exact" or "structured" (exact effort Hessian, Gauss–Newton penalties, secant constraint curvature).
        Measured on a 2-core CPU (float64, 30 gun balls): the Focused Player's structured iteration costs
        84 µs against 245 µs exact but needs twice the iterations (median 37 vs 19), so exact is its default;
        the Defensive Player's exact Hessian differentiates the return flight twice (≈ 5 ms an iteration
        against ≈ 0.8 ms), so structured is its default.
      defensive_landing_margin, defensive_net_line_margin, defensive_net_clearance: the Defensive Player's
        task margins, m ([K18] (44–49); docs/players.md#defensive-player): its landing set is the opponent's
        court ``defensive_landing_margin`` inside the side and far edges and ``defensive_net_line_margin``
        behind the net line, its net set starts ``defensive_net_clearance`` above the net's top (+ r_B).
      batch_solve: how a batch of balls is solved (``ttjax.planning.planner.batch_mode``): "sequential", one
        ball after the other in one compiled program (``lax.map``), each exactly as alone; "lanes", refilled
        lanes (below) or one vmapped solve; "auto" (default): "sequential" for the Focused Player on the CPU,
        "lanes" otherwise. On the CPU a vmapped Focused-Player iteration costs per ball about what an
        unbatched one costs (a batched ``eigh`` is a LAPACK call per matrix, and XLA:CPU's batched
        small-matrix arithmetic is not cheaper per ball), while lanes pay for finished balls until their
        round ends and for the tail of the last wave; the Defensive Player's evaluation (the return's flight,
        a loop of RK4 steps) is cheaper per ball batched. Measured (2-core CPU, one core, the other busy,
        300 gun balls, ``ttjax bench plan --batches 300 --lanes default,lanes``): Focused Player 144
        strikes/s sequential against 125 in lanes (compile 32 against 52 s), Defensive Player 57 against 83.
      solve_threads: threads that solve a "sequential" batch at once, each a contiguous part of it with the
        same compiled program (XLA:CPU runs one program on one core); None: the CPU cores this process may
        run on (``os.sched_getaffinity``); 1: one part. Each ball is still solved exactly as alone. Measured
        on the 2-core CPU (two batches of 100 Focused-Player gun balls): 371 strikes/s one after the other,
        493 in two threads (the two cores share execution resources).
      lanes, lane_steps: a batch of more balls than ``lanes`` is solved in ``lanes`` refilled lanes,
        ``lane_steps`` iterations per round (``ttjax.optim.batch.solve_many``): the batch then costs about the
        sum of its balls' iterations instead of its slowest ball's times the batch size. None: a quarter of
        the batch, at least 8 (``batch.default_lanes``); a batch of at most that many balls is one vmapped
        solve. Measured on the 2-core CPU, 96 gun balls (mean 21 / 45 iterations, at most 80 / 150): Focused
        Player 10 → 98 strikes/s with 16 lanes, Defensive Player 17 → 29 strikes/s with 32 lanes.
      robust_weight: W of a robust plan (``ttjax.plan(..., robust=Σ)``, ``ttjax.planning.robust``): the
        Focused Player minimises its effort + W · E‖d‖²/r_R², E‖d‖² the expected squared racket–ball offset
        in the racket plane over the sigma points. Unused by mean-state plans.
      robust_iterations: iteration budget of a robust plan (its hitting time moves further from the
        initial guess than the mean plan's: measured 20–35 iterations on average against 9–24 in the
        [K18] Fig. 9a setting, docs/gradients.md#robust-plans).
      focused_start_fraction, defensive_start_fraction: where a cold plan's hitting time T₀ starts, per
        player (``start_fraction``; the IK start (64) is solved at it): the window's guess t_g (the ball
        crossing the racket's current y, ``strike.hitting_window``) moved this fraction of the way to the
        window's end t_hi, T₀ = t_g + f (t_hi − t_g). The optimal T lies late in the window (a longer strike
        needs less acceleration): at t_hi for 52 of 59 Defensive and 14 of 59 Focused Player gun balls
        (f = 0.5), for the Focused Player a median 0.13 s after t_g, so a start at t_g spends iterations
        walking T there. Measured (``benchmarks/solver_trace.py count``, 60 latency gun balls, median / mean
        iterations, cold): f = 0 (the crossing): FP 17.5 / 19.9, DP 32.5 / 39.8; 0.5: FP 13 / 17.7, DP 26 /
        32.1; 0.75: FP 12.5 / 18.6, DP 21 / 22.7; 1 (t_hi): FP 13 / 20.0 with 4 of 59 failing, DP 20.5 / 21.8.
        The Focused Player's 0.5, not 0.75: with 0.75 it returned 287 of 290 valid no-spin balls of the
        success protocol (3 INFEASIBLE; 0.5: 290, f = 0: 289). The Defensive Player's 1: on the success
        protocol (3 guns × 100 balls, seed 3) it returned 290 of 290 valid balls, all CONVERGED, and with
        3000 rpm topspin 300 of 300 (298 CONVERGED), against 290 (285) and 300 (289) at 0.5 (2026-12-22).
        A warm start (``init``) keeps its own T.
      solver: the augmented-Lagrangian configuration (``max_iterations`` is the Focused Player's budget;
        ``compact_branches`` on: see ``constrained.SolverConfig``).
        Tolerance 1e-4: 0.1 mm on the racket position, 1 mm/s on its velocity, 1e-4 of a limit — far inside
        what the ball can tell apart.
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
        default_factory=lambda: constrained.SolverConfig(
            max_iterations=80, grad_tol=1e-4, feasibility_tol=1e-4, compact_branches=True
        )
    )
    defensive_iterations: int = 150
    focused_hessian: str = "exact"
    defensive_hessian: str = "structured"
    defensive_landing_margin: float = 0.2
    defensive_net_line_margin: float = 0.6
    defensive_net_clearance: float = 0.15
    batch_solve: str = "auto"
    solve_threads: int | None = None
    lanes: int | None = None
    lane_steps: int = 8
    robust_weight: float = 1.0
    robust_iterations: int = 200
    focused_start_fraction: float = 0.5
    defensive_start_fraction: float = 1.0

    @property
    def defensive_margins(self) -> tuple[float, float, float]:
        """(side and far edges, net line, net clearance) of the Defensive Player, m (``StrikeProblem.margins``)."""
        return (self.defensive_landing_margin, self.defensive_net_line_margin, self.defensive_net_clearance)

    def start_fraction(self, player: str) -> float:
        """The cold start's fraction of the hitting window of an optimising player ("focused" or "defensive")."""
        return self.defensive_start_fraction if player == "defensive" else self.focused_start_fraction

    def __post_init__(self):
        for name in ("defensive_landing_margin", "defensive_net_line_margin", "defensive_net_clearance"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value < math.inf:
                raise ValueError(f"{name}: expected a finite distance >= 0 m, got {value!r}")
        if self.batch_solve not in BATCH_SOLVES:
            raise ValueError(f"batch_solve: expected one of {', '.join(BATCH_SOLVES)}, got {self.batch_solve!r}")
        threads = self.solve_threads
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"solve_threads: expected None or a positive int, got {threads!r}")
        lanes_ok = self.lanes is None or (isinstance(self.lanes, int) and not isinstance(self.lanes, bool))
        if not lanes_ok or (self.lanes is not None and self.lanes < 1):
            raise ValueError(f"lanes: expected None or a positive int, got {self.lanes!r}")
        if isinstance(self.lane_steps, bool) or not isinstance(self.lane_steps, int) or self.lane_steps < 1:
            raise ValueError(f"lane_steps: expected a positive int, got {self.lane_steps!r}")
        it = self.robust_iterations
        if isinstance(it, bool) or not isinstance(it, int) or it < 1:
            raise ValueError(f"robust_iterations: expected a positive int, got {it!r}")
        for name in ("focused_start_fraction", "defensive_start_fraction"):
            f = getattr(self, name)
            if isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 <= f <= 1.0:
                raise ValueError(f"{name}: expected a number in [0, 1], got {f!r}")
        w = self.robust_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not (w >= 0 and w < float("inf")):
            raise ValueError(f"robust_weight: expected a finite number >= 0, got {w!r}")


class StrikeRequest(NamedTuple):
    """What a player is asked to strike (a pytree; batched by leading axes ``...``). Units SI.

    Attributes:
      q0, qd0: arm state at the start of the strike (..., 7), rad and rad/s.
      ball_pos, ball_vel: ball state now (..., 3), m and m/s, in the frame of docs/frame.md.
      spin: ball spin (..., 3), rad/s, known to the planner.
      goal: landing goal b_goal of the Focused and VHP players (..., 3), m.
      t_land: their flight time to the goal T_land (...), s.
      q_rest: rest posture of the return (..., 7) (the VHP player's comfort posture too).
    """

    q0: jax.Array
    qd0: jax.Array
    ball_pos: jax.Array
    ball_vel: jax.Array
    spin: jax.Array
    goal: jax.Array
    t_land: jax.Array
    q_rest: jax.Array


PlanFn = Callable[[StrikeRequest, Params, PlannerConfig, "Plan | None"], Plan]
"""``plan_one(request, params, config, init) -> Plan`` for one ball (unbatched, jittable; ``vmap`` it)."""


class Player(NamedTuple):
    """A player: how one strike is planned, by name (hashable: a ``jit`` static argument).

    Attributes:
      name: the registry's name (``ttjax.planning.planner.get_player``), e.g. "focused" or "vhp@-0.7".
      plan_one: ``PlanFn``: plans one unbatched ``StrikeRequest`` under ``Params`` and ``PlannerConfig``;
        ``init`` is a previous ``Plan`` (or None) whose (q_f, q̇_f, T, face, multipliers) start its solver,
        T measured from the new plan's start ([K18]'s online corrections); a plan of status INVALID_BALL
        (or INVALID_INPUT) in ``init`` means "no previous plan" (a cold start).
      warm_start: whether ``plan_one`` reads ``init`` (callers pass None otherwise).
    """

    name: str
    plan_one: PlanFn
    warm_start: bool = False
