"""The closed loop: ball gun → cameras → estimator → player → tracking controller → arm, ball and racket.

One trial is one element of a batch. ``reset(key, cond)`` and ``step(state, cond)`` are pure per-trial
functions over the ``State`` pytree (MuJoCo Playground style); ``rollout`` is a ``lax.scan`` over 2 ms
ticks of the vmapped ``step``, with the player called at the planning ticks. The planning call sits at the
batch level behind one scalar ``lax.cond`` ("does any trial want a plan now?"), so the expensive planner
runs only at planning ticks and only when some ball needs it, instead of as a masked select every tick.

Per tick (SCIENCE.md §2, §3, §5; [K18] §6):

1. planning ticks (per trial every 1/replan_rate s, or 1/check_rate s until the first plan when planning
   once; the rate is a per-trial condition, so trials of several rates share one compiled program):
   after N observations, while the estimated ball is still in front of the racket and the current strike
   has not reached its hitting time, the player plans from the arm's *desired* state now and the current
   estimate (already propagated to now, which subtracts the elapsed time); the plan's time origin is that
   tick. An update replaces the current trajectory only if it is usable (``Plan.ok``: constraints and
   limits met, as ``ttjax.plan`` reports it), it hits later than ``min_hit_time`` and the ball is in front
   of the racket ([K18] §6 acceptance checks); a player that plans once is asked again only after an
   unusable plan. Accepted updates after the first are counted. A re-plan is warm-started from the current
   plan (its T shifted by the time since it was made, its face and solver multipliers kept), as [K18]'s
   online corrections are, for players that take ``init`` (``ttjax.sim.players.accepts_init``). Trials
   that do not want a plan at a planning tick are handed a non-finite ball, which every player reports
   invalid without solver work, so a planning call costs the slowest ball that wants one.
2. the arm: computed-torque control τ = M(q)(q̈_d + K_p e + K_d ė) + bias (``mjx.inverse``) clipped at the
   WAM's torque limits, then ``mjx.step``; or perfect tracking (``kinematic``).
3. the ball: ``ttjax.physics.contact.ball_tick``, RK4 of (9) with table, net and floor events inside the tick (the
   event machinery of ``ttjax.physics.ball.predict``), then the racket contact (14–16) if the ball reaches the
   racket face during the tick: the contact set (42) is tested at the crossing time of the ball's signed
   distance to the racket plane, interpolated between ticks, so fast balls cannot tunnel through the
   racket. ``ttjax.planning.verify`` executes plans with the same function, so both meet the same ball.
4. the cameras and the estimator: the "true" estimator, or the EKF of ``ttjax.estimation.ekf`` whose frame-rate
   updates and initial fits run at the batch level behind scalar ``lax.cond``s (``ekf_observe``,
   ``ekf_start``), like the planner.

After the last tick a return still in the air is flown on until it lands (``ttjax.physics.contact.fly_on``), so a
late, high return is judged by where it lands, not cut off by ``duration``.

MuJoCo's own ball contacts stay off: its soft contacts give too little restitution at 2 ms. The MJX ball
body is not synchronised with the simulated ball (nothing in MJX touches it).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.estimation import ekf as filtermod
from ttjax.estimation.ekf import FilterState
from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics.contact import classify, fly_on, incoming_valid, racket_of
from ttjax.physics.events import Flight, Hit, Racket, ball_tick, empty_flight, flight_tick
from ttjax.physics.transition import transition
from ttjax.planning.types import Plan, PlanStatus
from ttjax.sim import gun as gunmod
from ttjax.sim.config import Conditions, SimConfig
from ttjax.sim.players import accepts_init, get_player, hold_player

__all__ = [
    "SimEnv",
    "State",
    "TrialResult",
    "make_env",
    "reset",
    "step",
    "rollout",
    "simulate",
    "warm_start",
    "make_simulator",
    "control_torque",
    "piece_start",
]


TRUE_RESET_GAP = 0.1
"""The "true" estimator accepts any frame after this long without an accepted one, s."""


class SimEnv(NamedTuple):
    """The MuJoCo side of the simulator: the MJX model and arm indices (None in kinematic mode), and the
    arm's rigid-body parameters for the torques of kinematic tracking (``ttjax.physics.dynamics``)."""

    model: Any  # mjx.Model
    arm_qpos: Any  # np.ndarray (7,)
    arm_qvel: Any
    actuators: Any
    dynamics: Any = None  # ttjax.physics.dynamics.ArmDynamics


def make_env(cfg: SimConfig) -> SimEnv:
    """Load ``ttjax/scenes/scene.xml`` into MJX (``contacts`` off unless configured), or, in kinematic mode, only
    the arm's inertial parameters."""
    import mujoco

    from ttjax.physics import dynamics, scene

    if cfg.kinematic:
        return SimEnv(None, None, None, None, dynamics.arm_dynamics(scene.load_model()))
    mjx = scene.import_mjx()  # the first MJX import of a simulation: without the Warp backend's notice

    m = scene.load_model()
    if not cfg.contacts:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    m.opt.timestep = cfg.dt
    idx = scene.scene_indices(m)
    return SimEnv(mjx.put_model(m), idx.arm_qpos, idx.arm_qvel, idx.actuators)


class Stats(NamedTuple):
    peak_qd: jax.Array
    peak_tau: jax.Array
    limit_violation: jax.Array
    torque_violation: jax.Array
    min_distance: jax.Array


class State(NamedTuple):
    """State of one trial (a batch stacks it along a leading axis).

    ``flight`` is the ball state with its events; after the racket impact the events are cleared, so they
    then describe the return (net crossing, landing).
    """

    tick: jax.Array
    key: jax.Array
    flight: Flight
    spin: jax.Array
    valid: jax.Array
    hit: jax.Array
    impact: Hit
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    data: Any  # mjx.Data or None
    racket: Racket
    est_pos: jax.Array
    est_vel: jax.Array
    n_obs: jax.Array
    n_rejected: jax.Array
    seen_tick: jax.Array
    pend_ok: jax.Array
    pend_tick: jax.Array
    pend_pos: jax.Array
    pend_vel: jax.Array
    obs_new: jax.Array
    obs_pos: jax.Array
    obs_t: jax.Array
    ekf: FilterState
    ekf_ready: jax.Array
    buf_t: jax.Array
    buf_pos: jax.Array
    buf_n: jax.Array
    plan: Plan
    plan_start: jax.Array
    has_plan: jax.Array
    n_replans: jax.Array
    n_plan_calls: jax.Array
    plan_iterations: jax.Array
    first_plan_time: jax.Array
    plan_est_error: jax.Array
    stats: Stats
    init_pos: jax.Array
    init_vel: jax.Array


class TrialResult(NamedTuple):
    """Per-trial outcome and measurements (see ``ttjax.sim.outcome.Outcome``).

    landing: first table-plane crossing after the hit (NaN without one). hit_time: s since launch (NaN if
    missed). hit_offset: ‖P⊥(b − r)‖ at impact, m (NaN if missed). min_distance: closest racket-centre to
    ball-centre distance before the impact (or overall), m. peak_qd, peak_tau: max |q̇| (rad/s) and |τ| (N·m)
    per joint (kinematic mode: the inverse dynamics of the tracked motion). limit_violation: a joint left its
    position or speed range. torque_violation: a joint's torque reached its limit (MJX: the controller
    saturated; kinematic: the motion needs more torque than the WAM has). plan_est_error: the estimator's
    ball position error when the first plan was accepted, m. n_plan_calls: planner calls; plan_iterations:
    solver iterations summed over them (0 for players without a solver).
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


def _racket(q, qd, params: Params) -> Racket:
    return racket_of(q, qd, params.wam)


def reset(key: jax.Array, cond: Conditions, cfg: SimConfig, env: SimEnv) -> State:
    """Initial state of one trial: a ball from the gun, the arm at rest at ``cond.q_init``."""
    k_gun, k_run = jax.random.split(key)
    pos, vel, spin = gunmod.sample_ball(k_gun, cond)
    q = cond.q_init
    zero7 = jnp.zeros_like(q)
    dtype = q.dtype
    nan3 = jnp.full((3,), jnp.nan, dtype)
    nan = jnp.asarray(jnp.nan, dtype)
    plan = _placeholder_plan(q, pos, vel, spin, cond, cfg)
    data = None
    if not cfg.kinematic:
        from mujoco import mjx

        data = mjx.make_data(env.model)
        data = data.replace(qpos=data.qpos.at[env.arm_qpos].set(q))
    return State(
        tick=jnp.zeros((), jnp.int32),
        key=k_run,
        flight=empty_flight(pos, vel),
        spin=spin,
        valid=incoming_valid(pos, vel, spin, cond.sim, cfg.duration),
        hit=jnp.zeros((), bool),
        impact=Hit(nan, nan, nan3, nan3, nan3, nan3, nan3),
        q=q,
        qd=zero7,
        tau=jnp.zeros_like(q),
        data=data,
        racket=_racket(q, zero7, cond.sim),
        est_pos=pos,
        est_vel=vel,
        n_obs=jnp.zeros((), jnp.int32),
        n_rejected=jnp.zeros((), jnp.int32),
        seen_tick=jnp.zeros((), jnp.int32),
        pend_ok=jnp.zeros((), bool),
        pend_tick=jnp.zeros((), jnp.int32),
        pend_pos=pos,
        pend_vel=vel,
        obs_new=jnp.zeros((), bool),
        obs_pos=pos,
        obs_t=jnp.zeros((), dtype),
        ekf=FilterState(
            jnp.concatenate([pos, vel]),
            jnp.eye(6, dtype=dtype),
            cond.model_spin,
            jnp.zeros((), dtype),
            jnp.zeros((), dtype),
        ),
        ekf_ready=jnp.zeros((), bool),
        buf_t=jnp.zeros((cfg.n_obs_start,), dtype),
        buf_pos=jnp.zeros((cfg.n_obs_start, 3), dtype),
        buf_n=jnp.zeros((), jnp.int32),
        plan=plan,
        plan_start=jnp.zeros((), dtype),
        has_plan=jnp.zeros((), bool),
        n_replans=jnp.zeros((), jnp.int32),
        n_plan_calls=jnp.zeros((), jnp.int32),
        plan_iterations=jnp.zeros((), jnp.int32),
        first_plan_time=nan,
        plan_est_error=nan,
        stats=Stats(zero7, zero7, jnp.zeros((), bool), jnp.zeros((), bool), jnp.asarray(jnp.inf, dtype)),
        init_pos=pos,
        init_vel=vel,
    )


def _placeholder_plan(q, pos, vel, spin, cond: Conditions, cfg: SimConfig) -> Plan:
    """The plan a trial holds before its first one: stay at q, with ``t_start`` and, for a player that
    warm-starts, zero solver multipliers shaped like the player's (a cold start: zero multipliers and the
    initial penalty), so that it shares one pytree structure with the players' plans."""
    zero7 = jnp.zeros_like(q)
    # with_start: every plan in the state carries t_start (0 for players without a hold); it evaluates bit
    # for bit as without.
    plan = hold_player(q, zero7, pos, vel, spin, cond.goal, cond.t_land, q, cond.model).with_start()
    player = get_player(cfg.player)
    if not accepts_init(player):
        return plan
    shapes = jax.eval_shape(player, q, zero7, pos, vel, spin, cond.goal, cond.t_land, q, cond.model)
    return plan._replace(multipliers=jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes.multipliers))


def warm_start(state: State, t: jax.Array) -> Plan:
    """The ``init`` of a re-plan at absolute time t (one trial): the current plan with T measured from t
    (the time since it was made subtracted; face and multipliers kept), or, before the first plan, a plan
    of status INVALID_BALL, which the players read as "start cold"."""
    plan = state.plan
    status = jnp.where(state.has_plan, plan.status, PlanStatus.INVALID_BALL).astype(plan.status.dtype)
    return plan._replace(T=plan.T - (t - state.plan_start), status=status)


def desired(state: State, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Desired joint position, velocity, acceleration at absolute time t: the current plan, or rest."""
    q, qd, qdd = state.plan.evaluate(t - state.plan_start)
    keep = state.has_plan
    return (
        jnp.where(keep, q, state.plan.q0),
        jnp.where(keep, qd, 0.0),
        jnp.where(keep, qdd, 0.0),
    )


def piece_start(state: State, dt: float) -> jax.Array:
    """When the desired joint path entered the cubic piece it follows at the end of the last tick (absolute
    time, s): the current plan's start or one of its pieces (``Plan.piece_start``), 0 before the first plan."""
    t = state.tick * dt - state.plan_start
    return jnp.where(state.has_plan, state.plan_start + state.plan.piece_start(t), 0.0)


def control_torque(env: SimEnv, data, q_d, qd_d, qdd_d, kp: float, kd: float, torque_max) -> jax.Array:
    """Computed-torque tracking: τ = M(q)(q̈_d + K_p(q_d − q) + K_d(q̇_d − q̇)) + bias − passive, by
    ``mjx.inverse`` of the commanded acceleration, clipped at ±torque_max (SCIENCE.md §3)."""
    from mujoco import mjx

    q, qd = data.qpos[env.arm_qpos], data.qvel[env.arm_qvel]
    acc = qdd_d + kp * (q_d - q) + kd * (qd_d - qd)
    inv = mjx.inverse(env.model, data.replace(qacc=jnp.zeros_like(data.qacc).at[env.arm_qvel].set(acc)))
    tau_max = jnp.asarray(torque_max, q.dtype)
    return jnp.clip(inv.qfrc_inverse[env.arm_qvel], -tau_max, tau_max)


def _arm_step(state: State, cond: Conditions, cfg: SimConfig, env: SimEnv):
    t = state.tick * cfg.dt
    if cfg.kinematic:
        # Perfect tracking; τ is the inverse dynamics of the desired motion at the tick's start.
        from ttjax.physics.dynamics import inverse_dynamics

        tau = inverse_dynamics(*desired(state, t), env.dynamics)
        q1, qd1, _ = desired(state, t + cfg.dt)
        return q1, qd1, tau, None
    from mujoco import mjx

    q_d, qd_d, qdd_d = desired(state, t)
    tau = control_torque(env, state.data, q_d, qd_d, qdd_d, cfg.kp, cfg.kd, cond.sim.wam.torque_max)
    data = mjx.step(env.model, state.data.replace(ctrl=state.data.ctrl.at[env.actuators].set(tau)))
    return data.qpos[env.arm_qpos], data.qvel[env.arm_qvel], tau, data


def _fly_estimate(pos, vel, spin, cond: Conditions, dt):
    """Propagate the estimate by dt with the model physics (bounce included)."""
    f = flight_tick(empty_flight(pos, vel), 0.0, spin, cond.model, dt)
    return f.pos, f.vel


def _camera(state: State, b1, v1, cond: Conditions, cfg: SimConfig):
    """The cameras: a frame of the ball at the end of this tick (if due and seen) enters the latency queue;
    returns the queue fields and the frame delivered now, if any: (fields, deliver, position, velocity,
    frame time)."""
    tick1 = state.tick + 1
    key = jax.random.fold_in(state.key, tick1)
    meas, seen = gunmod.observe(key, b1, cond)
    frame = gunmod.frame_due(state.tick, cfg.dt, cfg.camera_rate) & seen
    lat_ticks = jnp.round(cond.latency / cfg.dt).astype(jnp.int32)
    pend_ok = jnp.where(frame, True, state.pend_ok)
    pend_tick = jnp.where(frame, tick1 + lat_ticks, state.pend_tick)
    pend_pos = jnp.where(frame, meas, state.pend_pos)
    pend_vel = jnp.where(frame, v1, state.pend_vel)
    deliver = pend_ok & (pend_tick <= tick1)
    fields = dict(pend_ok=pend_ok & ~deliver, pend_tick=pend_tick, pend_pos=pend_pos, pend_vel=pend_vel)
    return fields, deliver, pend_pos, pend_vel, (pend_tick - lat_ticks) * cfg.dt


def _estimator(state: State, b1, v1, cond: Conditions, cfg: SimConfig):
    """Cameras and the estimator's per-tick part: returns the updated estimator fields.

    "true": a delivered frame (true velocity, measured position) is flown forward to now with the model and
    replaces the estimate unless it is further than ``gate`` from it. "ekf": the estimate is flown forward
    one tick; the delivered frame is handed to ``ekf_observe`` (at the batch level, see ``rollout``).
    """
    tick1 = state.tick + 1
    fields, deliver, m_pos, m_vel, t_m = _camera(state, b1, v1, cond, cfg)
    spin = state.ekf.spin if cfg.estimator == "ekf" else cond.model_spin
    est_pos, est_vel = _fly_estimate(state.est_pos, state.est_vel, spin, cond, cfg.dt)
    if cfg.estimator == "ekf":
        return dict(est_pos=est_pos, est_vel=est_vel, obs_new=deliver, obs_pos=m_pos, obs_t=t_m, **fields)
    age = tick1 * cfg.dt - t_m
    for _ in range(4):
        m_pos, m_vel = ballmod.step_rk4(m_pos, m_vel, cond.model_spin, age / 4, cond.model.ball)
    far = jnp.linalg.norm(m_pos - est_pos) > cond.gate
    # After TRUE_RESET_GAP without an accepted frame the estimate itself is suspect (e.g. it started on an
    # outlier): the next frame is accepted whatever its distance.
    stale = (tick1 - state.seen_tick) * cfg.dt > TRUE_RESET_GAP
    reject = deliver & (state.n_obs > 0) & far & ~stale
    accept = deliver & ~reject
    return dict(
        est_pos=jnp.where(accept, m_pos, est_pos),
        est_vel=jnp.where(accept, m_vel, est_vel),
        n_obs=state.n_obs + accept,
        n_rejected=state.n_rejected + reject,
        seen_tick=jnp.where(accept, tick1, state.seen_tick),
        **fields,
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


def ekf_observe(state: State, cond: Conditions, cfg: SimConfig) -> State:
    """Hand the frame delivered this tick to the EKF (one trial): before the filter starts it joins the
    buffer of the initial fit; after, one predict/gate/update step ([K18] App. B) at the frame's time."""
    fcfg = _filter_config(cond, cfg)
    new, ready = state.obs_new, state.ekf_ready
    add = new & ~ready
    idx = jnp.minimum(state.buf_n, cfg.n_obs_start - 1)
    buf_t = jnp.where(add, state.buf_t.at[idx].set(state.obs_t), state.buf_t)
    buf_pos = jnp.where(add, state.buf_pos.at[idx].set(state.obs_pos), state.buf_pos)
    upd = new & ready
    fs, info = filtermod.filter_step(state.ekf, state.obs_pos, state.obs_t, cond.model, fcfg, observed=upd)
    ekf = jax.tree_util.tree_map(lambda a, b: jnp.where(upd, a, b), fs, state.ekf)
    acc = upd & info.accepted
    p, v = _estimate_now(ekf, state.tick * cfg.dt, cond)
    return state._replace(
        buf_t=buf_t,
        buf_pos=buf_pos,
        buf_n=state.buf_n + add,
        ekf=ekf,
        est_pos=jnp.where(acc, p, state.est_pos),
        est_vel=jnp.where(acc, v, state.est_vel),
        n_obs=state.n_obs + add + acc,
        n_rejected=state.n_rejected + (upd & ~info.accepted),
        obs_new=jnp.zeros((), bool),
    )


def ekf_start(state: State, cond: Conditions, cfg: SimConfig) -> State:
    """Start the EKF of one trial once its buffer holds ``n_obs_start`` frames: the robust joint fit of
    state and spin on them (``ttjax.estimation.ekf.init_state``), flown forward to now."""
    start = ~state.ekf_ready & (state.buf_n >= cfg.n_obs_start)
    fs, fit = filtermod.init_state(state.buf_t, state.buf_pos, None, cond.model, _filter_config(cond, cfg))
    ok = start & fit.ok
    p, v = _estimate_now(fs, state.tick * cfg.dt, cond)
    return state._replace(
        ekf=jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), fs, state.ekf),
        ekf_ready=state.ekf_ready | ok,
        est_pos=jnp.where(ok, p, state.est_pos),
        est_vel=jnp.where(ok, v, state.est_vel),
        # A failed fit (too few usable frames) starts over on the next frames.
        buf_n=jnp.where(start & ~fit.ok, 0, state.buf_n),
    )


def _estimator_batch(states: State, conds: Conditions, cfg: SimConfig) -> State:
    """The EKF's frame-rate part at the batch level, behind scalar ``lax.cond``s so that its updates run
    only at ticks where some trial received a frame, and its initial fits only where one is due."""
    if cfg.estimator != "ekf":
        return states
    observe = jax.vmap(lambda s, c: ekf_observe(s, c, cfg))
    start = jax.vmap(lambda s, c: ekf_start(s, c, cfg))
    states = jax.lax.cond(jnp.any(states.obs_new), lambda s: observe(s, conds), lambda s: s, states)
    due = ~states.ekf_ready & (states.buf_n >= cfg.n_obs_start)
    return jax.lax.cond(jnp.any(due), lambda s: start(s, conds), lambda s: s, states)


def step(state: State, cond: Conditions, cfg: SimConfig, env: SimEnv) -> State:
    """Advance one trial by one control tick (arm, ball, racket contact, cameras, estimator)."""
    dt = cfg.dt
    t = state.tick * dt
    sim = cond.sim
    q1, qd1, tau, data = _arm_step(state, cond, cfg, env)
    racket1 = _racket(q1, qd1, sim)

    tick = ball_tick(state.flight, state.hit, t, state.spin, state.racket, racket1, True, sim, dt)
    flight, contact = tick.flight, tick.contact
    impact = jax.tree_util.tree_map(lambda new, old: jnp.where(contact, new, old), tick.impact, state.impact)
    hit = state.hit | contact

    est = _estimator(state, flight.pos, flight.vel, cond, cfg)

    wam = sim.wam
    q_lo, q_hi = jnp.asarray(wam.q_min, q1.dtype), jnp.asarray(wam.q_max, q1.dtype)
    tau_max = jnp.asarray(wam.torque_max, tau.dtype)
    violation = jnp.any((q1 < q_lo) | (q1 > q_hi) | (jnp.abs(qd1) > jnp.asarray(wam.qd_max, q1.dtype)))
    dist = jnp.linalg.norm(tick.before_contact - racket1.pos)
    stats = Stats(
        peak_qd=jnp.maximum(state.stats.peak_qd, jnp.abs(qd1)),
        peak_tau=jnp.maximum(state.stats.peak_tau, jnp.abs(tau)),
        limit_violation=state.stats.limit_violation | violation,
        torque_violation=state.stats.torque_violation | jnp.any(jnp.abs(tau) >= tau_max * (1.0 - 1e-9)),
        min_distance=jnp.where(state.hit, state.stats.min_distance, jnp.minimum(state.stats.min_distance, dist)),
    )
    return state._replace(
        tick=state.tick + 1,
        flight=flight,
        hit=hit,
        impact=impact,
        q=q1,
        qd=qd1,
        tau=tau,
        data=data,
        racket=racket1,
        stats=stats,
        **est,
    )


def _select(mask, new, old):
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b), new, old
    )


def plan_step(states: State, conds: Conditions, cfg: SimConfig) -> State:
    """Ask the player for (re-)plans where wanted and accept them by the checks of [K18] §6 (batched)."""
    player_fn = get_player(cfg.player)
    warm = accepts_init(player_fn)
    player = jax.vmap(player_fn)
    t = states.tick * cfg.dt
    in_front = (states.est_pos[..., 1] < states.racket.pos[..., 1] - conds.sim.ball.ball_radius) & (
        states.est_vel[..., 1] > 0
    )
    before_hit = t < states.plan_start + states.plan.T - cfg.min_hit_time
    replans = conds.replan_rate > 0
    may = jnp.where(states.has_plan, replans & before_hit, True)
    due = states.tick % cfg.plan_period(conds.replan_rate) == 0
    started = states.ekf_ready if cfg.estimator == "ekf" else states.n_obs >= cfg.n_obs_start
    want = due & started & in_front & ~states.hit & may & states.flight.active

    def run(states: State) -> State:
        q_d, qd_d, _ = jax.vmap(desired)(states, t)
        # A trial that does not want a plan gets a non-finite ball: invalid input, no solver iterations.
        ball_pos = jnp.where(want[:, None], states.est_pos, jnp.nan)
        args = (q_d, qd_d, ball_pos, states.est_vel, conds.model_spin, conds.goal, conds.t_land, conds.q_init)
        if warm:
            cand = player(*args, conds.model, jax.vmap(warm_start)(states, t))
        else:
            cand = player(*args, conds.model)._replace(multipliers=None)
        cand = cand.with_start()
        finite = jnp.all(jnp.isfinite(cand.q_f), -1) & jnp.all(jnp.isfinite(cand.qd_f), -1) & jnp.isfinite(cand.T)
        # Plan.ok: constraints and limits met (CONVERGED, or MAX_ITERATIONS: met, optimality not certified),
        # the planner's own acceptance, so the loop executes the plan ``ttjax.plan`` would.
        accept = want & cand.ok & (cand.T > cfg.min_hit_time) & finite
        plan = _select(accept, cand, states.plan)
        return states._replace(
            plan=plan,
            plan_start=jnp.where(accept, t, states.plan_start),
            n_replans=states.n_replans + (accept & states.has_plan),
            has_plan=states.has_plan | accept,
            first_plan_time=jnp.where(accept & ~states.has_plan, t, states.first_plan_time),
            plan_est_error=jnp.where(
                accept & ~states.has_plan,
                jnp.linalg.norm(states.est_pos - states.flight.pos, axis=-1),
                states.plan_est_error,
            ),
            n_plan_calls=states.n_plan_calls + want,
            plan_iterations=states.plan_iterations + jnp.where(want, cand.iterations, 0),
        )

    return jax.lax.cond(jnp.any(want), run, lambda s: s, states)


def result(state: State, cond: Conditions) -> TrialResult:
    """Classify one finished trial."""
    fl = state.flight
    nan3 = jnp.full((3,), jnp.nan, fl.pos.dtype)
    landing = jnp.where(state.hit & fl.table.occurred, fl.table.pos, nan3)
    return TrialResult(
        outcome=classify(state.valid, state.hit, fl.net, fl.table, cond.sim),
        valid=state.valid,
        hit=state.hit,
        landing=landing,
        hit_time=state.impact.time,
        hit_offset=state.impact.offset,
        min_distance=state.stats.min_distance,
        peak_qd=state.stats.peak_qd,
        peak_tau=state.stats.peak_tau,
        limit_violation=state.stats.limit_violation,
        torque_violation=state.stats.torque_violation,
        n_replans=state.n_replans,
        n_plan_calls=state.n_plan_calls,
        plan_iterations=state.plan_iterations,
        n_obs=state.n_obs,
        first_plan_time=state.first_plan_time,
        plan_est_error=state.plan_est_error,
        plan_T=jnp.where(state.has_plan, state.plan_start + state.plan.T, jnp.nan),
        plan_status=state.plan.status,
        init_pos=state.init_pos,
        init_vel=state.init_vel,
    )


class Trace(NamedTuple):
    """Per-tick samples of a rollout (``record=True``) at each tick's end, (T, B, ...): ball position and
    velocity, arm q, q̇, τ, racket position, and ``piece_start``, s: when the desired joint path entered the
    cubic piece it follows at the tick's end (the current plan's acceptance, or its hold, strike, return or
    rest, ``Plan.piece_start``; 0 before the first plan), where its acceleration jumps."""

    ball_pos: jax.Array
    ball_vel: jax.Array
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    racket_pos: jax.Array
    piece_start: jax.Array


def rollout(
    keys: jax.Array, conds: Conditions, cfg: SimConfig, env: SimEnv, record: bool = False, n_ticks: int | None = None
):
    """Run a batch of trials: ``keys`` (B, 2) uint32 (or typed keys (B,)), ``conds`` batched (B, ...).

    Returns ``(final_state, TrialResult, Trace | None)``; not jitted here (see ``simulate``).
    """
    n_ticks = cfg.n_ticks if n_ticks is None else n_ticks
    states = jax.vmap(lambda k, c: reset(k, c, cfg, env))(keys, conds)
    vstep = jax.vmap(lambda s, c: step(s, c, cfg, env))

    def body(states, _):
        states = plan_step(states, conds, cfg)
        states = vstep(states, conds)
        states = _estimator_batch(states, conds, cfg)
        trace = None
        if record:
            trace = Trace(
                states.flight.pos,
                states.flight.vel,
                states.q,
                states.qd,
                states.tau,
                states.racket.pos,
                piece_start(states, cfg.dt),
            )
        return states, trace

    states, trace = jax.lax.scan(body, states, None, length=n_ticks)
    # A return still in the air when the trial's time is up is flown on until it lands (ball only).
    t_end = n_ticks * cfg.dt
    finish = jax.vmap(lambda fl, hit, spin, c: fly_on(fl, hit, t_end, spin, c.sim, cfg.dt))
    states = states._replace(flight=finish(states.flight, states.hit, states.spin, conds))
    return states, jax.vmap(result)(states, conds), trace


def make_simulator(cfg: SimConfig, env: SimEnv | None = None, record: bool = False):
    """A jitted ``(keys, conds) -> (TrialResult, Trace | None)`` for one static configuration.

    Keep it to reuse the compiled program across chunks; ``env`` from ``make_env`` (loaded if None).
    """
    cfg.validate()
    env = make_env(cfg) if env is None else env
    return jax.jit(lambda k, c: rollout(k, c, cfg, env, record)[1:])


def simulate(
    keys: jax.Array, conds: Conditions, cfg: SimConfig | None = None, env: SimEnv | None = None, record: bool = False
) -> tuple[TrialResult, Any]:
    """Batched closed-loop simulation (compiles each call; use ``make_simulator`` to reuse the program)."""
    return make_simulator(SimConfig() if cfg is None else cfg, env, record)(keys, conds)
