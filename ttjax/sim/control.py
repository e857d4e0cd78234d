"""The robot's tracking controller in a closed-loop trial: its reference from the current plan, the
execution-delay queue, and the command to the arm.

Tracking: computed-torque control τ = M(q)(q̈_d + K_p e + K_d ė) + bias (``mjx.inverse``) clipped at the
WAM's torque limits, or perfect tracking (``SimConfig.kinematic``), as an ``ttjax.sim.env.ArmCommand``. The
controller follows a ``Reference`` (the desired joint state of the current plan). With an execution delay
(``Conditions.execution_delay``, per trial) each tick's reference passes through a queue of
``SimConfig.max_execution_delay`` ticks, and the arm executes the one of k = round(delay / dt) ticks ago:
the planner, which plans from the reference's state now, assumes an arm that is k ticks ahead of the real
one (a plan computed at t starts moving the arm at t + k·dt, its hit k ticks late). A controller with a wrong
dynamics model (``Conditions.controller_mass_factor``) computes its inverse dynamics on ``controller_model``:
the MJX model with the arm's link masses and inertias scaled, while the MJX arm keeps the true ones.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.sim.agent import Planning, Reference, desired, piece_start
from ttjax.sim.config import Conditions, SimConfig
from ttjax.sim.env import ArmCommand, SimEnv, WorldState

__all__ = ["reference", "execute", "executed_piece_start", "controller_model", "control_torque", "control"]


def reference(planning: Planning, tick: jax.Array, cfg: SimConfig) -> Reference:
    """The controller's reference for tick ``tick`` of one trial from its current plan (``desired``): the
    desired state at the tick's start, with a kinematic arm also at its end, and with a queue the piece
    start at its end (``piece_start``)."""
    t = tick * cfg.dt
    q, qd, qdd = desired(planning, t, cfg.movement)
    q1 = qd1 = start = None
    if cfg.kinematic:
        q1, qd1, _ = desired(planning, t + cfg.dt, cfg.movement)
    if cfg.delay_ticks:
        start = piece_start(planning, tick + 1, cfg.dt, cfg.movement)
    return Reference(q, qd, qdd, q1, qd1, start)


def _delay(cond: Conditions, cfg: SimConfig) -> jax.Array:
    """The trial's execution delay in ticks, round(execution_delay / dt), within the queue's length."""
    k = jnp.round(cond.execution_delay / cfg.dt).astype(jnp.int32)
    return jnp.clip(k, 0, cfg.delay_ticks)


def execute(
    queue: Reference | None, ref: Reference, tick: jax.Array, cond: Conditions, cfg: SimConfig
) -> tuple[Reference, Reference | None]:
    """Put tick ``tick``'s reference into the queue and take out the one the arm executes now, that of tick
    ``tick`` − k (k = round(``cond.execution_delay`` / dt); the rest posture before the first tick). Without
    a queue (``max_execution_delay`` 0) ``ref`` is executed as it is. Returns (executed reference, queue)."""
    if queue is None:
        return ref, None
    n = cfg.delay_ticks + 1
    queue = jax.tree_util.tree_map(lambda b, x: b.at[tick % n].set(x), queue, ref)
    slot = (tick - _delay(cond, cfg)) % n
    return jax.tree_util.tree_map(lambda b: b[slot], queue), queue


def executed_piece_start(
    planning: Planning, queue: Reference | None, tick: jax.Array, cond: Conditions, cfg: SimConfig
) -> jax.Array:
    """When the joint path the arm executes at the end of tick ``tick`` − 1 (``tick`` ticks done) entered its
    piece, s: ``piece_start`` of the current plan, or with a queue the executed reference's, k ticks later."""
    if queue is None:
        return piece_start(planning, tick, cfg.dt, cfg.movement)
    k = _delay(cond, cfg)
    return queue.start[(tick - 1 - k) % (cfg.delay_ticks + 1)] + k * cfg.dt


def controller_model(env: SimEnv, mass_factor: jax.Array):
    """The MJX model the computed-torque controller believes in: ``env.model`` with the masses and the
    inertias of the arm's moving links (``env.arm_bodies``) times ``mass_factor`` (armature and damping, the
    motors', kept). Factor 1 gives the model itself bit for bit (x · 1 = x)."""
    m = env.model
    bodies = env.arm_bodies
    return m.replace(
        body_mass=m.body_mass.at[bodies].multiply(mass_factor),
        body_inertia=m.body_inertia.at[bodies].multiply(mass_factor),
    )


def control_torque(
    env: SimEnv, data, q_d, qd_d, qdd_d, kp: float, kd: float, torque_max, mass_factor: jax.Array | None = None
) -> jax.Array:
    """Computed-torque tracking: τ = M(q)(q̈_d + K_p(q_d − q) + K_d(q̇_d − q̇)) + bias − passive, by
    ``mjx.inverse`` of the commanded acceleration, clipped at ±torque_max (docs/robot.md). ``mass_factor``:
    the inverse dynamics on ``controller_model(env, mass_factor)`` (a wrong dynamics model); None: on the MJX
    arm's own model."""
    from mujoco import mjx

    model = env.model if mass_factor is None else controller_model(env, mass_factor)
    q, qd = data.qpos[env.arm_qpos], data.qvel[env.arm_qvel]
    acc = qdd_d + kp * (q_d - q) + kd * (qd_d - qd)
    inv = mjx.inverse(model, data.replace(qacc=jnp.zeros_like(data.qacc).at[env.arm_qvel].set(acc)))
    tau_max = jnp.asarray(torque_max, q.dtype)
    return jnp.clip(inv.qfrc_inverse[env.arm_qvel], -tau_max, tau_max)


def control(
    world: WorldState, planning: Planning, queue: Reference | None, cond: Conditions, cfg: SimConfig, env: SimEnv
) -> tuple[ArmCommand, Reference | None]:
    """The arm's command for the coming tick and the queue: the reference of the current plan (``reference``)
    delayed by the trial's execution delay (``execute``), tracked by computed torque on the controller's
    model (MJX), or perfectly, whose τ is the inverse dynamics of the executed reference at the tick's start
    (kinematic)."""
    ref, queue = execute(queue, reference(planning, world.tick, cfg), world.tick, cond, cfg)
    if cfg.kinematic:
        from ttjax.physics.dynamics import inverse_dynamics

        return ArmCommand(inverse_dynamics(ref.q, ref.qd, ref.qdd, env.dynamics), ref.q1, ref.qd1), queue
    tau_max = cond.sim.wam.torque_max
    tau = control_torque(
        env, world.data, ref.q, ref.qd, ref.qdd, cfg.kp, cfg.kd, tau_max, mass_factor=cond.controller_mass_factor
    )
    return ArmCommand(tau), queue
