"""The closed loop: ball gun → cameras → estimator → player → tracking controller → arm, ball and racket.

One trial is one element of a batch. Its ``State`` nests the physical world (``ttjax.sim.env.WorldState``),
the robot's side (``ttjax.sim.agent.AgentState``) and the running measurements (``ttjax.sim.env.Stats``);
``reset(key, cond)`` and ``step(state, cond)`` are pure per-trial functions over it (MuJoCo Playground
style). ``rollout`` is a ``lax.scan`` over 2 ms ticks; per tick (docs/players.md, docs/estimation.md,
docs/robot.md; [K18] §6):

1. at planning ticks the player is asked for (re-)plans, at the batch level behind one scalar ``lax.cond``
   ("does any trial want a plan now?"), so the expensive planner runs only at planning ticks and only when
   some ball needs it (``ttjax.sim.agent.plan_step``);
2. the vmapped per-trial ``step``: the tracking controller's command (``ttjax.sim.control.control``), the arm,
   the ball and its contacts (``ttjax.sim.env.step``), the cameras and the estimator's per-tick part;
3. the EKF's frame-rate updates and initial fits, at the batch level behind scalar ``lax.cond``s
   (``ttjax.sim.agent.estimator_batch``), fed the frames that ``step`` delivered.

After the last tick a return still in the air is flown on until it lands (``ttjax.physics.contact.fly_on``),
so a late, high return is judged by where it lands, not cut off by ``duration``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.physics.contact import classify, fly_on
from ttjax.sim import agent as agentmod
from ttjax.sim import control as controlmod
from ttjax.sim import env as envmod
from ttjax.sim.agent import AgentState, Frame, piece_start, warm_start
from ttjax.sim.config import Conditions, SimConfig
from ttjax.sim.control import control_torque
from ttjax.sim.env import SimEnv, Stats, WorldState, make_env

__all__ = [
    "SimEnv",
    "State",
    "Trace",
    "TrialResult",
    "make_env",
    "reset",
    "step",
    "result",
    "rollout",
    "simulate",
    "warm_start",
    "make_simulator",
    "control_torque",
    "piece_start",
]


class State(NamedTuple):
    """State of one trial (a batch stacks it along a leading axis): the physical ``world``, the robot's
    side ``agent`` (cameras, estimate, planning) and the running ``stats``."""

    world: WorldState
    agent: AgentState
    stats: Stats


class TrialResult(NamedTuple):
    """Per-trial outcome and measurements (see ``ttjax.sim.outcome.Outcome``).

    landing: first table-plane crossing after the hit (NaN without one). hit_time: s since launch (NaN if
    missed). hit_offset: ‖P⊥(b − r)‖ at impact, m (NaN if missed). min_distance: closest racket-centre to
    ball-centre distance before the impact (or overall), m. peak_qd, peak_tau: max |q̇| (rad/s) and |τ| (N·m)
    per joint (kinematic mode: the inverse dynamics of the tracked motion). limit_violation: a joint left its
    position or speed range. torque_violation: a joint's torque reached its limit (MJX: the controller
    saturated; kinematic: the motion needs more torque than the WAM has). plan_est_error: the estimator's
    ball position error when the first plan was accepted, m. n_plan_calls: planner calls; plan_iterations:
    solver iterations summed over them (0 for players without a solver). plan_status: the last accepted
    plan's ``PlanStatus``, or without one the last unusable plan's (INVALID_BALL if the player was never
    asked), so a ball the player could not plan says why.
    """

    outcome: jax.Array
    valid: jax.Array
    hit: jax.Array
    landing: jax.Array
    hit_time: jax.Array
    hit_offset: jax.Array
    min_distance: jax.Array
    peak_qd: jax.Array
    peak_tau: jax.Array
    limit_violation: jax.Array
    torque_violation: jax.Array
    n_replans: jax.Array
    n_plan_calls: jax.Array
    plan_iterations: jax.Array
    n_obs: jax.Array
    first_plan_time: jax.Array
    plan_est_error: jax.Array
    plan_T: jax.Array
    plan_status: jax.Array
    init_pos: jax.Array
    init_vel: jax.Array


class Trace(NamedTuple):
    """Per-tick samples of a rollout (``record=True``) at each tick's end, (T, B, ...): ball position and
    velocity, arm q, q̇, τ, racket position, and ``piece_start``, s: when the desired joint path entered the
    cubic piece it follows at the tick's end (the current plan's acceptance, or its hold, strike, return or
    rest, ``Plan.piece_start``; 0 before the first plan), where its acceleration jumps; with an execution
    delay of k ticks, the piece of the executed (delayed) path, which began k·dt after the planned one."""

    ball_pos: jax.Array
    ball_vel: jax.Array
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    racket_pos: jax.Array
    piece_start: jax.Array


def reset(key: jax.Array, cond: Conditions, cfg: SimConfig, env: SimEnv) -> State:
    """Initial state of one trial: a ball from the gun, the arm at rest at ``cond.q_init``."""
    k_gun, k_run = jax.random.split(key)
    world = envmod.reset(k_gun, cond, cfg, env)
    return State(world, agentmod.reset(k_run, world, cond, cfg), envmod.initial_stats(cond.q_init))


def step(state: State, cond: Conditions, cfg: SimConfig, env: SimEnv) -> tuple[State, Frame]:
    """Advance one trial by one control tick (controller, arm, ball, racket contact, cameras, the estimator's
    per-tick part); returns the state and the camera frame delivered this tick, for the EKF's batch step."""
    agent, tick = state.agent, state.world.tick
    cmd, queue = controlmod.control(state.world, agent.planning, agent.queue, cond, cfg, env)
    world, stats = envmod.step(state.world, state.stats, cmd, cond, cfg, env)
    cam, frame = agentmod.camera(agent.camera, tick, world.flight.pos, world.flight.vel, cond, cfg)
    est = agentmod.estimate_tick(agent.estimate, frame, tick, cond, cfg)
    return State(world, agent._replace(camera=cam, estimate=est, queue=queue), stats), frame


def result(state: State, cond: Conditions) -> TrialResult:
    """Classify one finished trial."""
    world, planning = state.world, state.agent.planning
    fl = world.flight
    nan3 = jnp.full((3,), jnp.nan, fl.pos.dtype)
    return TrialResult(
        outcome=classify(world.valid, world.hit, fl.net, fl.table, cond.sim),
        valid=world.valid,
        hit=world.hit,
        landing=jnp.where(world.hit & fl.table.occurred, fl.table.pos, nan3),
        hit_time=world.impact.time,
        hit_offset=world.impact.offset,
        min_distance=state.stats.min_distance,
        peak_qd=state.stats.peak_qd,
        peak_tau=state.stats.peak_tau,
        limit_violation=state.stats.limit_violation,
        torque_violation=state.stats.torque_violation,
        n_replans=planning.n_replans,
        n_plan_calls=planning.n_calls,
        plan_iterations=planning.iterations,
        n_obs=state.agent.estimate.n_obs,
        first_plan_time=planning.first_time,
        plan_est_error=planning.est_error,
        plan_T=jnp.where(planning.has_plan, planning.start + planning.plan.T, jnp.nan),
        plan_status=jnp.where(planning.has_plan, planning.plan.status, planning.last_status),
        init_pos=world.init_pos,
        init_vel=world.init_vel,
    )


def _trace(state: State, conds: Conditions, cfg: SimConfig) -> Trace:
    w, a = state.world, state.agent
    start = jax.vmap(lambda p, q, k, c: controlmod.executed_piece_start(p, q, k, c, cfg))(
        a.planning, a.queue, w.tick, conds
    )
    return Trace(w.flight.pos, w.flight.vel, w.q, w.qd, w.tau, w.racket.pos, start)


def rollout(
    keys: jax.Array, conds: Conditions, cfg: SimConfig, env: SimEnv, record: bool = False, n_ticks: int | None = None
):
    """Run a batch of trials: ``keys`` (B, 2) uint32 (or typed keys (B,)), ``conds`` batched (B, ...).

    Returns ``(final_state, TrialResult, Trace | None)``; not jitted here (see ``simulate``).
    """
    n_ticks = cfg.n_ticks if n_ticks is None else n_ticks
    states = jax.vmap(lambda k, c: reset(k, c, cfg, env))(keys, conds)
    vstep = jax.vmap(lambda s, c: step(s, c, cfg, env))

    def body(states: State, _):
        states = states._replace(agent=agentmod.plan_step(states.agent, states.world, conds, cfg))
        states, frame = vstep(states, conds)
        est = agentmod.estimator_batch(states.agent.estimate, frame, states.world.tick, conds, cfg)
        states = states._replace(agent=states.agent._replace(estimate=est))
        return states, (_trace(states, conds, cfg) if record else None)

    states, trace = jax.lax.scan(body, states, None, length=n_ticks)
    # A return still in the air when the trial's time is up is flown on until it lands (ball only).
    t_end = n_ticks * cfg.dt
    finish = jax.vmap(lambda w, c: fly_on(w.flight, w.hit, t_end, w.spin, c.sim, cfg.dt))
    states = states._replace(world=states.world._replace(flight=finish(states.world, conds)))
    return states, jax.vmap(result)(states, conds), trace


def make_simulator(cfg: SimConfig, env: SimEnv | None = None, record: bool = False):
    """A jitted ``(keys, conds) -> (TrialResult, Trace | None)`` for one static configuration.

    Keep it to reuse the compiled program across chunks; ``env`` from ``make_env`` (loaded if None). Concrete
    ``conds`` are checked against ``cfg`` first (``SimConfig.check_conditions``: ValueError naming the field);
    ``.lower(keys, conds)`` lowers the jitted program ahead of time.
    """
    cfg.validate()
    env = make_env(cfg) if env is None else env
    run = jax.jit(lambda k, c: rollout(k, c, cfg, env, record)[1:])

    def simulator(keys, conds):
        cfg.check_conditions(conds)
        return run(keys, conds)

    simulator.lower = run.lower  # ahead-of-time compilation, as of the jitted function (no check)
    return simulator


def simulate(
    keys: jax.Array, conds: Conditions, cfg: SimConfig | None = None, env: SimEnv | None = None, record: bool = False
) -> tuple[TrialResult, Any]:
    """Batched closed-loop simulation (compiles each call; use ``make_simulator`` to reuse the program)."""
    return make_simulator(SimConfig() if cfg is None else cfg, env, record)(keys, conds)
