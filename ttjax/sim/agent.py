"""The robot's side of a closed-loop trial: cameras, ball estimator, player calls and tracking controller.

``AgentState`` is a pytree of one trial (``camera``, ``estimate``, ``planning``); its functions are pure. The
per-trial parts (``camera``, ``estimate_tick``, ``control``) are vmapped by ``ttjax.sim.loop``; the expensive
parts run at the batch level behind one scalar ``lax.cond`` each and take and return the agent state they
own: ``estimator_batch`` (the EKF's frame-rate updates and initial fits) and ``plan_step`` (the player), so
that they run only at ticks where some trial needs them (docs/estimation.md, docs/players.md; [K18] §6).

Planning (per trial every 1/replan_rate s, or 1/check_rate s until the first plan when planning once; the
rate is a per-trial condition, so trials of several rates share one compiled program): after N
observations, while the estimated ball is still in front of the racket and the current strike has not
reached its hitting time, the player plans from the arm's *desired* state now and the current estimate
(already propagated to now, which subtracts the elapsed time); the plan's time origin is that tick. An
update replaces the current trajectory only if it is usable (``Plan.ok``: constraints and limits met, as
``ttjax.plan`` reports it), it hits later than ``min_hit_time`` and the ball is in front of the racket
([K18] §6 acceptance checks); a player that plans once is asked again only after an unusable plan, and
with ``SimConfig.one_shot = "once"`` (the papers' one-shot protocol) never. Accepted
updates after the first are counted. A re-plan is warm-started from the current plan (its T shifted by the
time since it was made, its face and solver multipliers kept), as [K18]'s online corrections are, for
players that take one (``Player.warm_start``). Trials that do not want a plan at a
planning tick are handed a non-finite ball, which every player reports invalid without solver work, so a
planning call costs the slowest ball that wants one.

Tracking (the controller, its reference and the execution-delay queue): ``ttjax.sim.control``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.estimation import ekf as filtermod
from ttjax.estimation.ekf import FilterState
from ttjax.physics import ball as ballmod
from ttjax.physics.events import empty_flight, flight_tick
from ttjax.physics.transition import transition
from ttjax.planning.players import hold, vhp_stages
from ttjax.planning.types import Plan, PlanStatus, StrikeRequest
from ttjax.sim import gun as gunmod
from ttjax.sim.config import Conditions, SimConfig
from ttjax.sim.env import WorldState
from ttjax.sim.players import get_player, plan_trial

__all__ = [
    "TRUE_RESET_GAP",
    "Camera",
    "Frame",
    "Filter",
    "Estimate",
    "Planning",
    "AgentState",
    "Reference",
    "reset",
    "camera",
    "estimate_tick",
    "ekf_observe",
    "ekf_start",
    "estimator_batch",
    "plan_step",
    "warm_start",
    "desired",
    "piece_start",
]

TRUE_RESET_GAP = 0.1
"""The "true" estimator accepts any frame after this long without an accepted one, s."""


class Camera(NamedTuple):
    """The cameras of one trial: their noise key and the latency queue (one frame in flight: taken, due at
    ``pend_tick``, measured position and true velocity)."""

    key: jax.Array
    pend_ok: jax.Array
    pend_tick: jax.Array
    pend_pos: jax.Array
    pend_vel: jax.Array


class Frame(NamedTuple):
    """The camera frame delivered to the estimator this tick (an output of ``camera``, not state): ``new``
    whether one arrived, its measured position, the true velocity (the "true" estimator's) and its time."""

    new: jax.Array
    pos: jax.Array
    vel: jax.Array
    t: jax.Array


class Filter(NamedTuple):
    """The EKF of one trial: its state, whether its initial fit succeeded, and the buffer of that fit."""

    state: FilterState
    ready: jax.Array
    buf_t: jax.Array
    buf_pos: jax.Array
    buf_n: jax.Array


class Estimate(NamedTuple):
    """The ball estimate of one trial, flown forward to now: position, velocity, frames used (buffered or
    accepted), frames rejected, the tick of the last accepted frame ("true"), and the EKF ("ekf")."""

    pos: jax.Array
    vel: jax.Array
    n_obs: jax.Array
    n_rejected: jax.Array
    seen_tick: jax.Array
    ekf: Filter


class Planning(NamedTuple):
    """The player's side of one trial: the current ``plan`` and its time origin ``start`` (absolute, s),
    whether one was accepted, accepted re-plans, player calls, solver iterations summed over them, the time
    of the first accepted plan and the estimator's ball position error then, m, and the status of the last
    plan the player gave (``PlanStatus``; INVALID_BALL before the first call)."""

    plan: Plan
    start: jax.Array
    has_plan: jax.Array
    n_replans: jax.Array
    n_calls: jax.Array
    iterations: jax.Array
    first_time: jax.Array
    est_error: jax.Array
    last_status: jax.Array


class Reference(NamedTuple):
    """The tracking controller's reference for one tick: the desired joint position, velocity and acceleration
    at the tick's start (rad, rad/s, rad/s²); with a kinematic arm, the desired position and velocity at its end
    (``q1``, ``qd1``; None under MJX); and ``start``, s, when the desired joint path entered the piece it
    follows at the tick's end (``piece_start``; None without a queue). The queue of an execution delay is a
    ``Reference`` whose leaves carry a leading axis of ``SimConfig.delay_ticks`` + 1 ticks."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    q1: jax.Array | None = None
    qd1: jax.Array | None = None
    start: jax.Array | None = None


class AgentState(NamedTuple):
    """The robot's side of one trial (a batch stacks it along a leading axis); ``queue``: the references of the
    last ``SimConfig.delay_ticks`` + 1 ticks, slot tick % length (None when ``max_execution_delay`` is 0)."""

    camera: Camera
    estimate: Estimate
    planning: Planning
    queue: Reference | None = None


def _placeholder_plan(q, pos, vel, spin, cond: Conditions, cfg: SimConfig) -> Plan:
    """The plan a trial holds before its first one: stay at q, with ``t_start`` and, for a player that
    warm-starts, zero solver multipliers shaped like the player's (a cold start: zero multipliers and the
    initial penalty), so that it shares one pytree structure with the players' plans."""
    zero7 = jnp.zeros_like(q)
    # with_start: every plan in the state carries t_start (0 for players without a hold); it evaluates bit
    # for bit as without.
    request = StrikeRequest(q, zero7, pos, vel, spin, cond.goal, cond.t_land, q)
    plan = hold.plan_one(request).with_start()
    player = get_player(cfg.player)
    if not player.warm_start:
        return plan
    shapes = jax.eval_shape(lambda r, p: plan_trial(player, r, p, config=cfg.planner), request, cond.model)
    return plan._replace(multipliers=jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes.multipliers))


def reset(key: jax.Array, world: WorldState, cond: Conditions, cfg: SimConfig) -> AgentState:
    """The robot's side of one trial at launch: cameras keyed by ``key``, the estimate at the launch state
    (unused before the first frame), the arm holding ``cond.q_init``."""
    pos, vel, q = world.init_pos, world.init_vel, cond.q_init
    dtype = q.dtype
    i0, z, no, nan = jnp.zeros((), jnp.int32), jnp.zeros((), dtype), jnp.zeros((), bool), jnp.asarray(jnp.nan, dtype)
    filt = FilterState(jnp.concatenate([pos, vel]), jnp.eye(6, dtype=dtype), cond.model_spin, z, z)
    buf_t, buf_pos = jnp.zeros((cfg.n_obs_start,), dtype), jnp.zeros((cfg.n_obs_start, 3), dtype)
    plan = _placeholder_plan(q, pos, vel, world.spin, cond, cfg)
    return AgentState(
        camera=Camera(key, no, i0, pos, vel),
        estimate=Estimate(pos, vel, i0, i0, i0, Filter(filt, no, buf_t, buf_pos, i0)),
        planning=Planning(plan, z, no, i0, i0, i0, nan, nan, jnp.asarray(PlanStatus.INVALID_BALL, plan.status.dtype)),
        queue=_rest_queue(q, cfg),
    )


def _rest_queue(q: jax.Array, cfg: SimConfig) -> Reference | None:
    """The queue of an execution delay before the first tick: every slot the rest reference at q (the arm
    holds its posture until the first reference reaches it); None without a delay."""
    if cfg.delay_ticks == 0:
        return None
    zero7 = jnp.zeros_like(q)
    kin = cfg.kinematic
    rest = Reference(q, zero7, zero7, q if kin else None, zero7 if kin else None, jnp.zeros((), q.dtype))
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (cfg.delay_ticks + 1, *x.shape)), rest)


# Cameras and estimator -------------------------------------------------------------------------------


def camera(cam: Camera, tick: jax.Array, b1, v1, cond: Conditions, cfg: SimConfig) -> tuple[Camera, Frame]:
    """The cameras over tick ``tick``: a frame of the ball (b1, v1) at the tick's end, if due and seen, enters
    the latency queue; returns the queue and the frame delivered now (``Frame.new`` False if none)."""
    tick1 = tick + 1
    meas, seen = gunmod.observe(jax.random.fold_in(cam.key, tick1), b1, cond)
    frame = gunmod.frame_due(tick, cfg.dt, cfg.camera_rate) & seen
    lat_ticks = jnp.round(cond.latency / cfg.dt).astype(jnp.int32)
    pend_ok = jnp.where(frame, True, cam.pend_ok)
    pend_tick = jnp.where(frame, tick1 + lat_ticks, cam.pend_tick)
    pend_pos = jnp.where(frame, meas, cam.pend_pos)
    pend_vel = jnp.where(frame, v1, cam.pend_vel)
    deliver = pend_ok & (pend_tick <= tick1)
    cam = Camera(cam.key, pend_ok & ~deliver, pend_tick, pend_pos, pend_vel)
    return cam, Frame(deliver, pend_pos, pend_vel, (pend_tick - lat_ticks) * cfg.dt)


def _fly_estimate(pos, vel, spin, cond: Conditions, dt):
    """Propagate the estimate by dt with the model physics (bounce included)."""
    f = flight_tick(empty_flight(pos, vel), 0.0, spin, cond.model, dt)
    return f.pos, f.vel


def estimate_tick(est: Estimate, frame: Frame, tick: jax.Array, cond: Conditions, cfg: SimConfig) -> Estimate:
    """The estimator's per-tick part over tick ``tick``.

    "true": the delivered frame (true velocity, measured position) is flown forward to now with the model and
    replaces the estimate unless it is further than ``gate`` from it. "ekf": the estimate is flown forward
    one tick; the frame is handed to ``ekf_observe`` (at the batch level, ``estimator_batch``).
    """
    tick1 = tick + 1
    spin = est.ekf.state.spin if cfg.estimator == "ekf" else cond.model_spin
    est_pos, est_vel = _fly_estimate(est.pos, est.vel, spin, cond, cfg.dt)
    if cfg.estimator == "ekf":
        return est._replace(pos=est_pos, vel=est_vel)
    m_pos, m_vel = frame.pos, frame.vel
    age = tick1 * cfg.dt - frame.t
    for _ in range(4):
        m_pos, m_vel = ballmod.step_rk4(m_pos, m_vel, cond.model_spin, age / 4, cond.model.ball)
    far = jnp.linalg.norm(m_pos - est_pos) > cond.gate
    # After TRUE_RESET_GAP without an accepted frame the estimate itself is suspect (e.g. it started on an
    # outlier): the next frame is accepted whatever its distance.
    stale = (tick1 - est.seen_tick) * cfg.dt > TRUE_RESET_GAP
    reject = frame.new & (est.n_obs > 0) & far & ~stale
    accept = frame.new & ~reject
    return est._replace(
        pos=jnp.where(accept, m_pos, est_pos),
        vel=jnp.where(accept, m_vel, est_vel),
        n_obs=est.n_obs + accept,
        n_rejected=est.n_rejected + reject,
        seen_tick=jnp.where(accept, tick1, est.seen_tick),
    )


def _filter_config(cond: Conditions, cfg: SimConfig) -> filtermod.FilterConfig:
    """The EKF's configuration for one trial: ``cfg.filter_config()`` with the trial's spin as the spin
    prior and, unless ``ekf_obs_noise`` is set, the trial's camera σ (≥ 1 mm) as the observation σ.

    These two fields enter the filter only arithmetically, so they may be traced per-trial arrays here.
    """
    base = cfg.filter_config()
    noise = jnp.maximum(cond.obs_noise, 1e-3) if cfg.ekf_obs_noise is None else base.obs_noise
    return dataclasses.replace(base, obs_noise=noise, spin_prior=cond.model_spin)


def _estimate_now(fs: FilterState, now, cond: Conditions):
    """The filter's mean flown from its time to ``now`` (the camera latency) with the model physics."""
    age = now - fs.t
    p, v = transition(fs.mean[:3], fs.mean[3:], fs.spin, jnp.maximum(age, 1e-9), cond.model)
    keep = age > 0
    return jnp.where(keep, p, fs.mean[:3]), jnp.where(keep, v, fs.mean[3:])


def ekf_observe(est: Estimate, frame: Frame, tick: jax.Array, cond: Conditions, cfg: SimConfig) -> Estimate:
    """Hand the delivered frame to the EKF (one trial, ``tick`` ticks done): before the filter starts it joins
    the buffer of the initial fit; after, one predict/gate/update step ([K18] App. B) at the frame's time."""
    fcfg = _filter_config(cond, cfg)
    ekf = est.ekf
    add = frame.new & ~ekf.ready
    idx = jnp.minimum(ekf.buf_n, cfg.n_obs_start - 1)
    buf_t = jnp.where(add, ekf.buf_t.at[idx].set(frame.t), ekf.buf_t)
    buf_pos = jnp.where(add, ekf.buf_pos.at[idx].set(frame.pos), ekf.buf_pos)
    upd = frame.new & ekf.ready
    fs, info = filtermod.filter_step(ekf.state, frame.pos, frame.t, cond.model, fcfg, observed=upd)
    fs = jax.tree_util.tree_map(lambda a, b: jnp.where(upd, a, b), fs, ekf.state)
    acc = upd & info.accepted
    p, v = _estimate_now(fs, tick * cfg.dt, cond)
    return est._replace(
        ekf=ekf._replace(state=fs, buf_t=buf_t, buf_pos=buf_pos, buf_n=ekf.buf_n + add),
        pos=jnp.where(acc, p, est.pos),
        vel=jnp.where(acc, v, est.vel),
        n_obs=est.n_obs + add + acc,
        n_rejected=est.n_rejected + (upd & ~info.accepted),
    )


def _fit_due(ekf: Filter, cfg: SimConfig) -> jax.Array:
    return ~ekf.ready & (ekf.buf_n >= cfg.n_obs_start)


def ekf_start(est: Estimate, tick: jax.Array, cond: Conditions, cfg: SimConfig) -> Estimate:
    """Start the EKF of one trial once its buffer holds ``n_obs_start`` frames: the robust joint fit of
    state and spin on them (``ttjax.estimation.ekf.init_state``), flown forward to now."""
    ekf = est.ekf
    start = _fit_due(ekf, cfg)
    fs, fit = filtermod.init_state(ekf.buf_t, ekf.buf_pos, None, cond.model, _filter_config(cond, cfg))
    ok = start & fit.ok
    p, v = _estimate_now(fs, tick * cfg.dt, cond)
    return est._replace(
        ekf=ekf._replace(
            state=jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), fs, ekf.state),
            ready=ekf.ready | ok,
            # A failed fit (too few usable frames) starts over on the next frames.
            buf_n=jnp.where(start & ~fit.ok, 0, ekf.buf_n),
        ),
        pos=jnp.where(ok, p, est.pos),
        vel=jnp.where(ok, v, est.vel),
    )


def estimator_batch(est: Estimate, frame: Frame, tick: jax.Array, conds: Conditions, cfg: SimConfig) -> Estimate:
    """The EKF's frame-rate part at the batch level (``tick`` (B,) ticks done), behind scalar ``lax.cond``s so
    that its updates run only at ticks where some trial received a frame, and its initial fits only where
    one is due. The "true" estimator has none: ``est`` is returned as it is."""
    if cfg.estimator != "ekf":
        return est
    observe = jax.vmap(lambda e, f, k, c: ekf_observe(e, f, k, c, cfg))
    start = jax.vmap(lambda e, k, c: ekf_start(e, k, c, cfg))
    est = jax.lax.cond(jnp.any(frame.new), lambda e: observe(e, frame, tick, conds), lambda e: e, est)
    return jax.lax.cond(jnp.any(_fit_due(est.ekf, cfg)), lambda e: start(e, tick, conds), lambda e: e, est)


# Player --------------------------------------------------------------------------------------------


def warm_start(planning: Planning, t: jax.Array) -> Plan:
    """The ``init`` of a re-plan at absolute time t (one trial): the current plan with T measured from t
    (the time since it was made subtracted; face and multipliers kept), or, before the first plan, a plan
    of status INVALID_BALL, which the players read as "start cold"."""
    plan = planning.plan
    status = jnp.where(planning.has_plan, plan.status, PlanStatus.INVALID_BALL).astype(plan.status.dtype)
    return plan._replace(T=plan.T - (t - planning.start), status=status)


def desired(planning: Planning, t: jax.Array, movement: str = "plan") -> tuple[jax.Array, jax.Array, jax.Array]:
    """Desired joint position, velocity, acceleration at absolute time t: the current plan executed as
    ``movement`` (``SimConfig.movement``), or rest."""
    q, qd, qdd = vhp_stages.evaluate_movement(planning.plan, t - planning.start, movement)
    keep = planning.has_plan
    return (
        jnp.where(keep, q, planning.plan.q0),
        jnp.where(keep, qd, 0.0),
        jnp.where(keep, qdd, 0.0),
    )


def piece_start(planning: Planning, tick: jax.Array, dt: float, movement: str = "plan") -> jax.Array:
    """When the desired joint path entered the piece it follows at time ``tick``·dt (absolute time, s): the
    current plan's start or one of its pieces (``vhp_stages.movement_start``), 0 before the first plan."""
    t = tick * dt - planning.start
    start = vhp_stages.movement_start(planning.plan, t, movement)
    return jnp.where(planning.has_plan, planning.start + start, 0.0)


def _select(mask, new, old):
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b), new, old
    )


def plan_step(agent: AgentState, world: WorldState, conds: Conditions, cfg: SimConfig) -> AgentState:
    """Ask the player for (re-)plans where wanted and accept them by the checks of [K18] §6 (batched)."""
    player = get_player(cfg.player)
    est, planning = agent.estimate, agent.planning
    t = world.tick * cfg.dt
    in_front = (est.pos[..., 1] < world.racket.pos[..., 1] - conds.sim.ball.ball_radius) & (est.vel[..., 1] > 0)
    before_hit = t < planning.start + planning.plan.T - cfg.min_hit_time
    replans = conds.replan_rate > 0
    # Before the first accepted plan: a trial that corrects asks at its rate; one that plans once asks
    # until a plan is accepted ("until_plan") or only its first time ("once", SimConfig.one_shot).
    ask_first = replans | (planning.n_calls == 0) if cfg.one_shot == "once" else True
    may = jnp.where(planning.has_plan, replans & before_hit, ask_first)
    due = world.tick % cfg.plan_period(conds.replan_rate) == 0
    started = est.ekf.ready if cfg.estimator == "ekf" else est.n_obs >= cfg.n_obs_start
    want = due & started & in_front & ~world.hit & may & world.flight.active

    def run(planning: Planning) -> Planning:
        q_d, qd_d, _ = jax.vmap(lambda p, s: desired(p, s, cfg.movement))(planning, t)
        # A trial that does not want a plan gets a non-finite ball: invalid input, no solver iterations.
        ball_pos = jnp.where(want[:, None], est.pos, jnp.nan)
        # q_rest = q_d: the return goes to the desired posture at the planning instant (as ttjax.plan's default
        # q_rest = q0 did before the Player interface; see the README's noticed items).
        request = StrikeRequest(q_d, qd_d, ball_pos, est.vel, conds.model_spin, conds.goal, conds.t_land, q_d)
        init = jax.vmap(warm_start)(planning, t) if player.warm_start else None
        plan_one = lambda r, p, i: plan_trial(player, r, p, i, config=cfg.planner)
        cand = jax.vmap(plan_one)(request, conds.model, init).with_start()
        cand = jax.vmap(lambda p, w: vhp_stages.with_movement_status(p, cfg.movement, w))(cand, conds.model.wam)
        finite = jnp.all(jnp.isfinite(cand.q_f), -1) & jnp.all(jnp.isfinite(cand.qd_f), -1) & jnp.isfinite(cand.T)
        # Plan.ok: constraints and limits met (CONVERGED, or MAX_ITERATIONS: met, optimality not certified),
        # the planner's own acceptance, so the loop executes the plan ``ttjax.plan`` would.
        accept = want & cand.ok & (cand.T > cfg.min_hit_time) & finite
        first = accept & ~planning.has_plan
        return Planning(
            plan=_select(accept, cand, planning.plan),
            start=jnp.where(accept, t, planning.start),
            has_plan=planning.has_plan | accept,
            n_replans=planning.n_replans + (accept & planning.has_plan),
            n_calls=planning.n_calls + want,
            iterations=planning.iterations + jnp.where(want, cand.iterations, 0),
            first_time=jnp.where(first, t, planning.first_time),
            est_error=jnp.where(first, jnp.linalg.norm(est.pos - world.flight.pos, axis=-1), planning.est_error),
            last_status=jnp.where(want, cand.status, planning.last_status),
        )

    return agent._replace(planning=jax.lax.cond(jnp.any(want), run, lambda p: p, planning))


# Tracking controller -----------------------------------------------------------------------------------
