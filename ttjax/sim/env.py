"""The physical world of a closed-loop trial: the WAM (MuJoCo MJX or perfect tracking), the ball's flight and
its contacts with table, net, floor and racket.

MuJoCo Playground style (``mjx_env``): ``WorldState`` is a pytree and ``reset`` / ``step`` are pure functions
of one trial (the loop vmaps them). ``step`` takes an ``ArmCommand`` from the robot's side
(``ttjax.sim.agent``): the torque of the tracking controller, or, with a kinematic arm, the tracked joint
state itself. The ball (docs/models.md; [K18] §6):

* ``ttjax.physics.events.ball_tick``: RK4 of (9) with table, net and floor events inside the tick (the event
  machinery of ``ttjax.physics.predict.predict``), then the racket contact (14–16) if the ball reaches the
  racket face during the tick: the contact set (42) is tested at the crossing time of the ball's signed
  distance to the racket plane, interpolated between ticks, so fast balls cannot tunnel through the racket.
  ``ttjax.planning.verify`` executes plans with the same function, so both meet the same ball.
* MuJoCo's own ball contacts stay off: its soft contacts give too little restitution at 2 ms. The MJX ball
  body is not synchronised with the simulated ball (nothing in MJX touches it).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.physics.contact import incoming_valid, racket_of
from ttjax.physics.events import Hit, Racket, ball_tick, empty_flight
from ttjax.sim import gun as gunmod
from ttjax.sim.config import Conditions, SimConfig

__all__ = ["SimEnv", "make_env", "WorldState", "Stats", "ArmCommand", "reset", "step", "initial_stats"]


class SimEnv(NamedTuple):
    """The MuJoCo side of the simulator: the MJX model and arm indices (None in kinematic mode), the arm's
    rigid-body parameters for the torques of kinematic tracking (``ttjax.physics.dynamics``), and the body ids
    of the arm's moving links (``ttjax.physics.scene.MOVING_BODY_NAMES``; None in kinematic mode), whose masses
    and inertias a controller with a wrong dynamics model scales (``ttjax.sim.control.controller_model``)."""

    model: Any  # mjx.Model
    arm_qpos: Any  # np.ndarray (7,)
    arm_qvel: Any
    actuators: Any
    dynamics: Any = None  # ttjax.physics.dynamics.ArmDynamics
    arm_bodies: Any = None  # np.ndarray (8,)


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
    return SimEnv(mjx.put_model(m), idx.arm_qpos, idx.arm_qvel, idx.actuators, arm_bodies=idx.arm_bodies)


class WorldState(NamedTuple):
    """The physical state of one trial (a batch stacks it along a leading axis).

    ``tick``: control ticks done. ``flight``: the ball state with its events (``ttjax.physics.ball``'s
    flight); after the racket impact the events are cleared, so they then describe the return (net crossing,
    landing). ``spin``: the ball's true spin. ``valid``: the incoming ball is a fair one
    (``ttjax.physics.contact.incoming_valid``). ``hit``, ``impact``: whether and how the racket struck it.
    ``q``, ``qd``, ``tau``: the arm's joint state and the torque of the last tick; ``data``: ``mjx.Data`` (None
    with a kinematic arm); ``racket``: the racket at the tick's end. ``init_pos``, ``init_vel``: the launch.
    """

    tick: jax.Array
    flight: Any  # ttjax.physics.ball flight state
    spin: jax.Array
    valid: jax.Array
    hit: jax.Array
    impact: Hit
    q: jax.Array
    qd: jax.Array
    tau: jax.Array
    data: Any  # mjx.Data or None
    racket: Racket
    init_pos: jax.Array
    init_vel: jax.Array


class Stats(NamedTuple):
    """Running measurements of one trial (``ttjax.sim.loop.TrialResult`` documents them)."""

    peak_qd: jax.Array
    peak_tau: jax.Array
    limit_violation: jax.Array
    torque_violation: jax.Array
    min_distance: jax.Array


class ArmCommand(NamedTuple):
    """What the robot's side sends the arm for one tick: ``tau``, the joint torque (applied under MJX; with
    a kinematic arm, the inverse dynamics of the tracked motion, reported only), and, with a kinematic arm,
    the joint position and velocity at the tick's end (None under MJX)."""

    tau: jax.Array
    q: jax.Array | None = None
    qd: jax.Array | None = None


def reset(key: jax.Array, cond: Conditions, cfg: SimConfig, env: SimEnv) -> WorldState:
    """The world of one trial at launch: a ball from the gun (``key``), the arm at rest at ``cond.q_init``."""
    pos, vel, spin = gunmod.sample_ball(key, cond)
    q = cond.q_init
    zero7 = jnp.zeros_like(q)
    nan3 = jnp.full((3,), jnp.nan, q.dtype)
    nan = jnp.asarray(jnp.nan, q.dtype)
    data = None
    if not cfg.kinematic:
        from mujoco import mjx

        data = mjx.make_data(env.model)
        data = data.replace(qpos=data.qpos.at[env.arm_qpos].set(q))
    return WorldState(
        tick=jnp.zeros((), jnp.int32),
        flight=empty_flight(pos, vel),
        spin=spin,
        valid=incoming_valid(pos, vel, spin, cond.sim, cfg.duration),
        hit=jnp.zeros((), bool),
        impact=Hit(nan, nan, nan3, nan3, nan3, nan3, nan3),
        q=q,
        qd=zero7,
        tau=jnp.zeros_like(q),
        data=data,
        racket=racket_of(q, zero7, cond.sim.wam),
        init_pos=pos,
        init_vel=vel,
    )


def initial_stats(q: jax.Array) -> Stats:
    """The measurements before the first tick (peaks 0, no violation, distance ∞)."""
    zero7 = jnp.zeros_like(q)
    return Stats(zero7, zero7, jnp.zeros((), bool), jnp.zeros((), bool), jnp.asarray(jnp.inf, q.dtype))


def _arm(world: WorldState, cmd: ArmCommand, cfg: SimConfig, env: SimEnv):
    """The arm over one tick: the commanded joint state (kinematic), or ``mjx.step`` under the torque."""
    if cfg.kinematic:
        return cmd.q, cmd.qd, None
    from mujoco import mjx

    data = mjx.step(env.model, world.data.replace(ctrl=world.data.ctrl.at[env.actuators].set(cmd.tau)))
    return data.qpos[env.arm_qpos], data.qvel[env.arm_qvel], data


def step(
    world: WorldState, stats: Stats, cmd: ArmCommand, cond: Conditions, cfg: SimConfig, env: SimEnv
) -> tuple[WorldState, Stats]:
    """Advance the world of one trial by one control tick (arm, ball, racket contact) and its measurements."""
    dt = cfg.dt
    t = world.tick * dt
    sim = cond.sim
    tau = cmd.tau
    q1, qd1, data = _arm(world, cmd, cfg, env)
    racket1 = racket_of(q1, qd1, sim.wam)

    tick = ball_tick(world.flight, world.hit, t, world.spin, world.racket, racket1, True, sim, dt)
    contact = tick.contact
    impact = jax.tree_util.tree_map(lambda new, old: jnp.where(contact, new, old), tick.impact, world.impact)

    wam = sim.wam
    q_lo, q_hi = jnp.asarray(wam.q_min, q1.dtype), jnp.asarray(wam.q_max, q1.dtype)
    tau_max = jnp.asarray(wam.torque_max, tau.dtype)
    violation = jnp.any((q1 < q_lo) | (q1 > q_hi) | (jnp.abs(qd1) > jnp.asarray(wam.qd_max, q1.dtype)))
    dist = jnp.linalg.norm(tick.before_contact - racket1.pos)
    stats = Stats(
        peak_qd=jnp.maximum(stats.peak_qd, jnp.abs(qd1)),
        peak_tau=jnp.maximum(stats.peak_tau, jnp.abs(tau)),
        limit_violation=stats.limit_violation | violation,
        torque_violation=stats.torque_violation | jnp.any(jnp.abs(tau) >= tau_max * (1.0 - 1e-9)),
        min_distance=jnp.where(world.hit, stats.min_distance, jnp.minimum(stats.min_distance, dist)),
    )
    world = world._replace(
        tick=world.tick + 1,
        flight=tick.flight,
        hit=world.hit | contact,
        impact=impact,
        q=q1,
        qd=qd1,
        tau=tau,
        data=data,
        racket=racket1,
    )
    return world, stats
