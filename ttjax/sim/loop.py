"""The closed loop: ball gun → cameras → estimator → player → tracking controller → arm, ball and racket.

One trial is one element of a batch. ``reset(key, cond)`` and ``step(state, cond)`` are pure per-trial
functions over the ``State`` pytree (MuJoCo Playground style); ``rollout`` is a ``lax.scan`` over 2 ms
ticks of the vmapped ``step``, with the player called at the planning ticks. The planning call sits at the
batch level behind one scalar ``lax.cond`` ("does any trial want a plan now?"), so the expensive planner
runs only at planning ticks and only when some ball needs it, instead of as a masked select every tick.

Per tick (SCIENCE.md §2, §3, §5; [K18] §6):

1. planning ticks (every 1/replan_rate s, or 1/check_rate s until the first plan when planning once):
   after N observations, while the estimated ball is still in front of the racket and the current strike
   has not reached its hitting time, the player plans from the arm's *desired* state now and the current
   estimate (already propagated to now, which subtracts the elapsed time). An update replaces the current
   trajectory only if its status is CONVERGED, it hits later than ``min_hit_time`` and the ball is in front
   of the racket ([K18] §6 acceptance checks). Accepted updates after the first are counted.
2. the arm: computed-torque control τ = M(q)(q̈_d + K_p e + K_d ė) + bias (``mjx.inverse``) clipped at the
   WAM's torque limits, then ``mjx.step``; or perfect tracking (``kinematic``).
3. the ball: symplectic Euler of (9) with table, net and floor events inside the step (the event machinery
   of ``ttjax.ball.predict``), then the racket contact (14–16) if the ball reaches the racket face during
   the tick: the contact set (42) is tested at the crossing time of the ball's signed distance to the
   racket plane, interpolated between ticks, so fast balls cannot tunnel through the racket.
4. the cameras and the estimator.

MuJoCo's own ball contacts stay off: its soft contacts give too little restitution at 2 ms. The MJX ball
body is not synchronised with the simulated ball (nothing in MJX touches it).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ttjax import ball as ballmod
from ttjax import kinematics
from ttjax.params import Params
from ttjax.plan_types import Plan, PlanStatus
from ttjax.sim import gun as gunmod
from ttjax.sim.config import Conditions, SimConfig
from ttjax.sim.outcome import classify
from ttjax.sim.players import get_player, hold_player

__all__ = [
    "SimEnv",
    "State",
    "TrialResult",
    "make_env",
    "reset",
    "step",
    "rollout",
    "simulate",
    "make_simulator",
    "control_torque",
]


class SimEnv(NamedTuple):
    """The MJX side of the simulator (None fields in kinematic mode)."""

    model: Any  # mjx.Model
    arm_qpos: Any  # np.ndarray (7,)
    arm_qvel: Any
    actuators: Any


def make_env(cfg: SimConfig) -> SimEnv:
    """Load ``scenes/scene.xml`` into MJX (``contacts`` off unless configured); empty env if kinematic."""
    if cfg.kinematic:
        return SimEnv(None, None, None, None)
    import mujoco
    from mujoco import mjx

    from ttjax import scene

    m = scene.load_model()
    if not cfg.contacts:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    m.opt.timestep = cfg.dt
    idx = scene.scene_indices(m)
    return SimEnv(mjx.put_model(m), idx.arm_qpos, idx.arm_qvel, idx.actuators)


class Racket(NamedTuple):
    pos: jax.Array
    normal: jax.Array
    vel: jax.Array


class Hit(NamedTuple):
    """The racket impact: time (s), lateral racket–ball offset (m), ball velocity in / out, racket state."""

    time: jax.Array
    offset: jax.Array
    pos: jax.Array
    vel_in: jax.Array
    vel_out: jax.Array
    racket_vel: jax.Array
    racket_normal: jax.Array


class Stats(NamedTuple):
    peak_qd: jax.Array
    peak_tau: jax.Array
    limit_violation: jax.Array
    min_distance: jax.Array


class State(NamedTuple):
    """State of one trial (a batch stacks it along a leading axis).

    ``flight`` is the ball state with its events; after the racket impact the events are cleared, so they
    then describe the return (net crossing, landing).
    """

    tick: jax.Array
    key: jax.Array
    flight: Any  # ttjax.ball._Flight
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
    pend_ok: jax.Array
    pend_tick: jax.Array
    pend_pos: jax.Array
    pend_vel: jax.Array
    plan: Plan
    plan_start: jax.Array
    has_plan: jax.Array
    n_replans: jax.Array
    n_plan_calls: jax.Array
    first_plan_time: jax.Array
    stats: Stats
    init_pos: jax.Array
    init_vel: jax.Array


class TrialResult(NamedTuple):
    """Per-trial outcome and measurements (see ``ttjax.sim.outcome.Outcome``).

    landing: first table-plane crossing after the hit (NaN without one). hit_time: s since launch (NaN if
    missed). hit_offset: ‖P⊥(b − r)‖ at impact, m (NaN if missed). min_distance: closest racket-centre to
    ball-centre distance before the impact (or overall), m. peak_qd, peak_tau: max |q̇| (rad/s) and |τ| (N·m)
    per joint (τ NaN in kinematic mode). limit_violation: a joint left its position or speed range.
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
    n_replans: jax.Array
    n_plan_calls: jax.Array
    n_obs: jax.Array
    first_plan_time: jax.Array
    plan_T: jax.Array
    plan_status: jax.Array
    init_pos: jax.Array
    init_vel: jax.Array


def _empty_flight(pos, vel):
    empty = ballmod._empty_event(pos)
    return ballmod._Flight(pos, vel, jnp.ones((), bool), empty, empty, empty, jnp.zeros((), jnp.int32))


def _racket(q, qd, params: Params) -> Racket:
    rs = kinematics.racket_state(q, qd, params.wam)
    return Racket(rs.pos, rs.normal, rs.vel)


def incoming_valid(pos, vel, spin, params: Params, horizon: float) -> jax.Array:
    """Whether a ball, left alone, bounces first on the robot's court without meeting the net."""
    pred = ballmod.predict(pos, vel, spin, params, dt=0.002, horizon=horizon)
    legal = pred.bounced & (ballmod.court_side(pred.table.pos, params.table) == 1)
    return legal & ~(pred.net_hit & (pred.net.time <= pred.table.time))


def reset(key: jax.Array, cond: Conditions, cfg: SimConfig, env: SimEnv) -> State:
    """Initial state of one trial: a ball from the gun, the arm at rest at ``cond.q_init``."""
    k_gun, k_run = jax.random.split(key)
    pos, vel, spin = gunmod.sample_ball(k_gun, cond)
    q = cond.q_init
    zero7 = jnp.zeros_like(q)
    dtype = q.dtype
    nan3 = jnp.full((3,), jnp.nan, dtype)
    nan = jnp.asarray(jnp.nan, dtype)
    plan = hold_player(q, zero7, pos, vel, spin, cond.goal, cond.t_land, q, cond.model)
    data = None
    if not cfg.kinematic:
        from mujoco import mjx

        data = mjx.make_data(env.model)
        data = data.replace(qpos=data.qpos.at[env.arm_qpos].set(q))
    return State(
        tick=jnp.zeros((), jnp.int32),
        key=k_run,
        flight=_empty_flight(pos, vel),
        spin=spin,
        valid=incoming_valid(pos, vel, spin, cond.sim, cfg.duration),
        hit=jnp.zeros((), bool),
        impact=Hit(nan, nan, nan3, nan3, nan3, nan3, nan3),
        q=q,
        qd=zero7,
        tau=jnp.full_like(q, jnp.nan if cfg.kinematic else 0.0),
        data=data,
        racket=_racket(q, zero7, cond.sim),
        est_pos=pos,
        est_vel=vel,
        n_obs=jnp.zeros((), jnp.int32),
        n_rejected=jnp.zeros((), jnp.int32),
        pend_ok=jnp.zeros((), bool),
        pend_tick=jnp.zeros((), jnp.int32),
        pend_pos=pos,
        pend_vel=vel,
        plan=plan,
        plan_start=jnp.zeros((), dtype),
        has_plan=jnp.zeros((), bool),
        n_replans=jnp.zeros((), jnp.int32),
        n_plan_calls=jnp.zeros((), jnp.int32),
        first_plan_time=nan,
        stats=Stats(
            zero7, jnp.where(cfg.kinematic, jnp.nan, 0.0) + zero7, jnp.zeros((), bool), jnp.asarray(jnp.inf, dtype)
        ),
        init_pos=pos,
        init_vel=vel,
    )


def desired(state: State, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Desired joint position, velocity, acceleration at absolute time t: the current plan, or rest."""
    q, qd, qdd = state.plan.evaluate(t - state.plan_start)
    keep = state.has_plan
    return (
        jnp.where(keep, q, state.plan.q0),
        jnp.where(keep, qd, 0.0),
        jnp.where(keep, qdd, 0.0),
    )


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
        q1, qd1, _ = desired(state, t + cfg.dt)
        return q1, qd1, state.tau, None
    from mujoco import mjx

    q_d, qd_d, qdd_d = desired(state, t)
    tau = control_torque(env, state.data, q_d, qd_d, qdd_d, cfg.kp, cfg.kd, cond.sim.wam.torque_max)
    data = mjx.step(env.model, state.data.replace(ctrl=state.data.ctrl.at[env.actuators].set(tau)))
    return data.qpos[env.arm_qpos], data.qvel[env.arm_qvel], tau, data


def racket_crossing(b0, b1, v0, v1, r0: Racket, r1: Racket, radius_ball, radius_racket):
    """Ball reaching the racket face during a tick: (contact, τ ∈ [0, 1], side ±1, lateral offset).

    The signed distance f = nᵀ(b − r) is interpolated linearly between the tick's ends; the ball touches the
    face from its side s = sign f₀ where s·f − r_B changes sign, and the contact set (42) then requires
    ‖P⊥(b − r)‖ ≤ r_R at that instant.
    """
    f0 = jnp.dot(r0.normal, b0 - r0.pos)
    f1 = jnp.dot(r1.normal, b1 - r1.pos)
    side = jnp.where(f0 >= 0, 1.0, -1.0)
    g0, g1 = side * f0 - radius_ball, side * f1 - radius_ball
    crosses = (g0 > 0) & (g1 <= 0)
    tau = jnp.clip(g0 / jnp.where(crosses, g0 - g1, 1.0), 0.0, 1.0)
    b = b0 + tau * (b1 - b0)
    r = r0.pos + tau * (r1.pos - r0.pos)
    n = r0.normal + tau * (r1.normal - r0.normal)
    n = n / jnp.linalg.norm(n)
    d = b - r
    lateral = jnp.linalg.norm(d - jnp.dot(d, n) * n)
    return crosses & (lateral <= radius_racket), tau, side, lateral, b, n, v0 + tau * (v1 - v0)


def _fly_estimate(pos, vel, cond: Conditions, dt):
    """Propagate the estimate by dt with the model physics (bounce included)."""
    f = ballmod._flight_step(
        _empty_flight(pos, vel), 0.0, cond.model_spin, cond.model, dt, ballmod.step_symplectic, True
    )
    return f.pos, f.vel


def _estimator(state: State, b1, v1, cond: Conditions, cfg: SimConfig):
    """Cameras and the "true" estimator: returns the updated estimator fields."""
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
    # Predict the estimate to now with the model; a delivered frame of time t_m is flown forward to now.
    est_pos, est_vel = _fly_estimate(state.est_pos, state.est_vel, cond, cfg.dt)
    age = (tick1 - (pend_tick - lat_ticks)) * cfg.dt
    m_pos, m_vel = pend_pos, pend_vel
    for _ in range(4):
        m_pos, m_vel = ballmod.step_symplectic(m_pos, m_vel, cond.model_spin, age / 4, cond.model.ball)
    far = jnp.linalg.norm(m_pos - est_pos) > cond.gate
    reject = deliver & (state.n_obs > 0) & far
    accept = deliver & ~reject
    return dict(
        est_pos=jnp.where(accept, m_pos, est_pos),
        est_vel=jnp.where(accept, m_vel, est_vel),
        n_obs=state.n_obs + accept,
        n_rejected=state.n_rejected + reject,
        pend_ok=pend_ok & ~deliver,
        pend_tick=pend_tick,
        pend_pos=pend_pos,
        pend_vel=pend_vel,
    )


def step(state: State, cond: Conditions, cfg: SimConfig, env: SimEnv) -> State:
    """Advance one trial by one control tick (arm, ball, racket contact, cameras, estimator)."""
    dt = cfg.dt
    t = state.tick * dt
    sim = cond.sim
    q1, qd1, tau, data = _arm_step(state, cond, cfg, env)
    racket1 = _racket(q1, qd1, sim)

    fl0 = state.flight
    fl1 = ballmod._flight_step(fl0, t, state.spin, sim, dt, ballmod.step_symplectic, True)
    touch, frac, side, lateral, b_c, n_c, v_c = racket_crossing(
        fl0.pos, fl1.pos, fl0.vel, fl1.vel, state.racket, racket1, sim.ball.ball_radius, sim.ball.racket_radius
    )
    contact = touch & ~state.hit & fl0.active
    v_r = state.racket.vel + frac * (racket1.vel - state.racket.vel)
    n_eff = side * n_c
    v_out = ballmod.racket_contact(v_c, state.spin, v_r, n_eff, sim.ball)
    b_after, v_after = ballmod.step_symplectic(b_c, v_out, state.spin, (1.0 - frac) * dt, sim.ball)
    cleared = _empty_flight(b_after, v_after)
    flight = jax.tree_util.tree_map(lambda a, b: jnp.where(contact, a, b), cleared, fl1)
    flight = flight._replace(bounces=fl1.bounces)
    impact = jax.tree_util.tree_map(
        lambda new, old: jnp.where(contact, new, old),
        Hit(t + frac * dt, lateral, b_c, v_c, v_out, v_r, n_eff),
        state.impact,
    )
    hit = state.hit | contact

    est = _estimator(state, flight.pos, flight.vel, cond, cfg)

    wam = sim.wam
    q_lo, q_hi = jnp.asarray(wam.q_min, q1.dtype), jnp.asarray(wam.q_max, q1.dtype)
    violation = jnp.any((q1 < q_lo) | (q1 > q_hi) | (jnp.abs(qd1) > jnp.asarray(wam.qd_max, q1.dtype)))
    dist = jnp.linalg.norm(fl1.pos - racket1.pos)
    stats = Stats(
        peak_qd=jnp.maximum(state.stats.peak_qd, jnp.abs(qd1)),
        peak_tau=jnp.maximum(state.stats.peak_tau, jnp.abs(tau)),
        limit_violation=state.stats.limit_violation | violation,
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
    player = jax.vmap(get_player(cfg.player))
    t = states.tick * cfg.dt
    in_front = (states.est_pos[..., 1] < states.racket.pos[..., 1] - conds.sim.ball.ball_radius) & (
        states.est_vel[..., 1] > 0
    )
    before_hit = t < states.plan_start + states.plan.T - cfg.min_hit_time
    may = jnp.where(states.has_plan, cfg.replan_rate > 0, True) & jnp.where(states.has_plan, before_hit, True)
    want = (states.n_obs >= cfg.n_obs_start) & in_front & ~states.hit & may & states.flight.active

    def run(states: State) -> State:
        q_d, qd_d, _ = jax.vmap(desired)(states, t)
        cand = player(
            q_d,
            qd_d,
            states.est_pos,
            states.est_vel,
            conds.model_spin,
            conds.goal,
            conds.t_land,
            conds.q_init,
            conds.model,
        )
        cand = cand._replace(multipliers=None)
        finite = jnp.all(jnp.isfinite(cand.q_f), -1) & jnp.all(jnp.isfinite(cand.qd_f), -1) & jnp.isfinite(cand.T)
        accept = want & (cand.status == PlanStatus.CONVERGED) & (cand.T > cfg.min_hit_time) & finite
        plan = _select(accept, cand, states.plan._replace(multipliers=None))
        return states._replace(
            plan=plan,
            plan_start=jnp.where(accept, t, states.plan_start),
            n_replans=states.n_replans + (accept & states.has_plan),
            has_plan=states.has_plan | accept,
            first_plan_time=jnp.where(accept & ~states.has_plan, t, states.first_plan_time),
            n_plan_calls=states.n_plan_calls + want,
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
        n_replans=state.n_replans,
        n_plan_calls=state.n_plan_calls,
        n_obs=state.n_obs,
        first_plan_time=state.first_plan_time,
        plan_T=jnp.where(state.has_plan, state.plan_start + state.plan.T, jnp.nan),
        plan_status=state.plan.status,
        init_pos=state.init_pos,
        init_vel=state.init_vel,
    )


class Trace(NamedTuple):
    """Per-tick samples of a rollout (``record=True``): ball position, arm q, racket position, (T, B, ...)."""

    ball_pos: jax.Array
    ball_vel: jax.Array
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    racket_pos: jax.Array


def rollout(
    keys: jax.Array, conds: Conditions, cfg: SimConfig, env: SimEnv, record: bool = False, n_ticks: int | None = None
):
    """Run a batch of trials: ``keys`` (B, 2) uint32 (or typed keys (B,)), ``conds`` batched (B, ...).

    Returns ``(final_state, TrialResult, Trace | None)``; not jitted here (see ``simulate``).
    """
    n_ticks = cfg.n_ticks if n_ticks is None else n_ticks
    states = jax.vmap(lambda k, c: reset(k, c, cfg, env))(keys, conds)
    every = cfg.plan_every
    vstep = jax.vmap(lambda s, c: step(s, c, cfg, env))

    def body(states, _):
        states = jax.lax.cond(states.tick[0] % every == 0, lambda s: plan_step(s, conds, cfg), lambda s: s, states)
        states = vstep(states, conds)
        trace = None
        if record:
            trace = Trace(states.flight.pos, states.flight.vel, states.q, states.qd, states.tau, states.racket.pos)
        return states, trace

    states, trace = jax.lax.scan(body, states, None, length=n_ticks)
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
