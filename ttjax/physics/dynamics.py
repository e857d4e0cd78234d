"""Rigid-body inverse dynamics of the 7-DoF Barrett WAM by the recursive Newton–Euler algorithm.

:func:`inverse_dynamics` returns the joint torques that produce the accelerations ``qdd`` at the state
``(q, qd)``:

    τ = M(q) q̈ + c(q, q̇) + g(q) + armature · q̈ + damping · q̇ + stiffness · (q − q_spring),

the rigid-body terms (inertia, Coriolis and centrifugal, gravity) plus MuJoCo's per-joint armature (reflected
rotor inertia), viscous damping and joint springs. It is what ``mujoco.mj_inverse`` writes into
``qfrc_inverse`` for the arm's dofs (``qfrc_inverse = M qacc + qfrc_bias − qfrc_passive`` with
``qfrc_passive = −damping q̇ − stiffness (q − q_spring)``) when nothing else moves, contacts are off and no
joint is beyond its limit; ``tests/physics/test_dynamics.py`` checks this against MuJoCo's C implementation.

The recursion is the classic moving-frame one (Luh, Walker & Paul 1980; Siciliano, Sciavicco, Villani &
Oriolo, *Robotics: Modelling, Planning and Control*, 2009, §7.5; Featherstone, *Rigid Body Dynamics
Algorithms*, 2008, §5.3 for its spatial form). Every quantity of link i is expressed in link i's frame:

* forward pass, base to tip (gravity enters as a base acceleration −g, so no link needs a gravity force):
    ω_i = R_iᵀ ω_{i−1} + z_i q̇_i,
    ω̇_i = R_iᵀ ω̇_{i−1} + z_i q̈_i + ω_i × z_i q̇_i,
    a_i = R_iᵀ (a_{i−1} + ω̇_{i−1} × p_i + ω_{i−1} × (ω_{i−1} × p_i)),
  and the net force and moment (about the centre of mass c_i) that move the link:
    F_i = m_i (a_i + ω̇_i × c_i + ω_i × (ω_i × c_i)),   N_i = I_i ω̇_i + ω_i × (I_i ω_i);
* backward pass, tip to base, for the force f_i and moment n_i that link i−1 exerts on link i:
    f_i = R_{i+1} f_{i+1} + F_i,
    n_i = R_{i+1} n_{i+1} + p_{i+1} × (R_{i+1} f_{i+1}) + c_i × F_i + N_i,
  and the joint torque τ_i = z_i · n_i.

Here R_i = R⁰_i Rot(z_i, q_i) and p_i are the rotation and origin of frame i in frame i−1, z_i is joint i's
unit axis in frame i, and frame 0 is the world frame (so the base may sit anywhere, in any orientation).
Frame i is link i's MuJoCo body frame moved to the joint's anchor (``jnt_pos``; zero for the WAM, where the
two coincide). All in SI units: m, kg, kg·m², rad, N·m.

:func:`arm_dynamics` reads these constants once from a ``mujoco.MjModel`` (by default the scene of
:func:`ttjax.physics.scene.load_model`): bodies welded below or between the arm's links (the racket) are lumped into
the link that carries them, bodies outside the arm (ball, table) are ignored. The result is a frozen pytree,
so it passes through ``jit``, ``vmap`` and ``grad`` as data; :func:`inverse_dynamics` is a pure function of
arrays, differentiable, and runs in the floating dtype of its inputs (float32 or float64).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.physics import scene

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "ArmDynamics",
    "arm_dynamics",
    "inverse_dynamics",
    "mass_matrix",
    "gravity_torques",
]

Array = jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ArmDynamics:
    """Inertial and joint constants of a serial arm, link 1 first (see the module docstring for the frames).

    Every field is a pytree leaf; the leading axis of the per-link fields has one entry per joint (7).

    Attributes:
      pos: p_i, origin of frame i in frame i−1 (frame 0: the world), (n, 3), m.
      rot: R⁰_i, rotation of frame i in frame i−1 at q_i = 0, parent-from-child, (n, 3, 3).
      axis: z_i, unit joint axis in frame i, (n, 3).
      mass: m_i, link mass including the bodies welded to it, (n,), kg.
      com: c_i, centre of mass in frame i, (n, 3), m.
      inertia: I_i, inertia tensor about the centre of mass in frame i's axes, (n, 3, 3), kg·m².
      armature: reflected rotor inertia added to M's diagonal, (n,), kg·m².
      damping: viscous joint damping, (n,), N·m·s/rad.
      stiffness: joint spring stiffness, (n,), N·m/rad.
      spring_ref: joint angle at which the spring is relaxed, (n,), rad.
      gravity: gravitational acceleration in the world frame, (3,), m/s².
    """

    pos: Array
    rot: Array
    axis: Array
    mass: Array
    com: Array
    inertia: Array
    armature: Array
    damping: Array
    stiffness: Array
    spring_ref: Array
    gravity: Array


# ---------------------------------------------------------------------------------------------------------
# Reading the constants from a MuJoCo model (numpy, float64, once).


def _quat_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion (w, x, y, z), normalised first, (3, 3)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues' formula), (3, 3)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _welded_pose(model: mujoco.MjModel, body: int, ancestor: int) -> tuple[np.ndarray, np.ndarray]:
    """Pose (position, rotation) of ``body``'s frame in ``ancestor``'s frame, ``body``'s own joints at rest.

    Every body strictly between the two must be jointless (welded to its parent); ValueError otherwise.
    """
    path = []
    b = body
    while b != ancestor:
        if b == 0:
            raise ValueError(f"body {ancestor} is not an ancestor of body {body}")
        if b != body and model.body_jntnum[b] != 0:
            raise ValueError(f"body {b} between bodies {ancestor} and {body} has joints; expected a rigid link")
        path.append(b)
        b = model.body_parentid[b]
    pos, rot = np.zeros(3), np.eye(3)
    for b in reversed(path):
        pos = pos + rot @ model.body_pos[b]
        rot = rot @ _quat_matrix(model.body_quat[b])
    return pos, rot


def _carrier(model: mujoco.MjModel, body: int) -> int:
    """The nearest body at or above ``body`` that has joints (0, the world, if none): the one it moves with."""
    while body != 0 and model.body_jntnum[body] == 0:
        body = model.body_parentid[body]
    return body


def _body_inertia(model: mujoco.MjModel, body: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia tensor about it, in ``body``'s frame, (), (3,), (3, 3)."""
    r = _quat_matrix(model.body_iquat[body])
    return float(model.body_mass[body]), model.body_ipos[body].copy(), r @ np.diag(model.body_inertia[body]) @ r.T


def _lumped_inertia(model: mujoco.MjModel, link: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre of mass and central inertia (link frame) of ``link`` and every body welded to it."""
    parts = [
        (_welded_pose(model, b, link), _body_inertia(model, b))
        for b in range(1, model.nbody)
        if b == link or (model.body_jntnum[b] == 0 and _carrier(model, b) == link)
    ]
    masses = np.array([m for _, (m, _, _) in parts])
    coms = np.array([p + r @ c for (p, r), (_, c, _) in parts])
    total = masses.sum()
    com = masses @ coms / total if total > 0 else np.zeros(3)
    inertia = np.zeros((3, 3))
    for ((_, r), (m, _, i_c)), c in zip(parts, coms, strict=True):
        d = c - com  # parallel-axis theorem: shift each part's central inertia to the common centre
        inertia += r @ i_c @ r.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    return total, com, inertia


def _check_chain(model: mujoco.MjModel, bodies: np.ndarray) -> None:
    """ValueError unless ``bodies`` form a serial chain of one-joint links fixed to the world and carrying
    no other moving body (a joint below the arm that is not one of its joints would couple to it)."""
    for i, b in enumerate(bodies):
        if model.body_jntnum[b] != 1:
            raise ValueError(f"body {b} of the arm has {model.body_jntnum[b]} joints; expected 1")
        parent = _carrier(model, model.body_parentid[b])
        expected = bodies[i - 1] if i > 0 else 0
        if parent != expected:
            raise ValueError(f"body {b} moves with body {parent}, expected {expected}: not a serial chain")
    arm = set(bodies.tolist())
    for b in range(1, model.nbody):
        if model.body_jntnum[b] > 0 and b not in arm and _carrier(model, model.body_parentid[b]) in arm:
            raise ValueError(f"body {b} has its own joints but hangs from the arm; it is not modelled")
    if np.any(model.body_gravcomp[bodies] != 0):
        raise ValueError("gravity compensation (body_gravcomp) is not modelled")
    if model.opt.density != 0 or model.opt.viscosity != 0:
        raise ValueError("MuJoCo fluid forces (opt.density, opt.viscosity) are not modelled")


def arm_dynamics(model: mujoco.MjModel | None = None, joint_names: tuple[str, ...] = scene.JOINT_NAMES) -> ArmDynamics:
    """The arm's :class:`ArmDynamics`, read from ``model`` (default: :func:`ttjax.physics.scene.load_model`).

    ``joint_names`` are the arm's hinge joints, base first (default: the WAM's ``wam_j1`` … ``wam_j7``).
    Bodies welded to a link (the racket below link 7) add to its mass and inertia; bodies not in the arm's
    subtree (the ball, the table) are ignored. The world poses of the bodies above joint 1 (``wam_base``) are
    folded into link 1's ``pos`` / ``rot``, so gravity stays in world axes. Respects the model's
    ``opt.gravity`` and the gravity, spring and damper disable flags. Raises ValueError for what is not
    modelled: a non-serial chain, joints hanging from the arm, gravity compensation or fluid forces.
    """
    import mujoco

    if model is None:
        model = scene.load_model()
    qpos_adr = scene.joint_qpos_addresses(model, joint_names)  # also checks that they are hinges
    dof_adr = scene.joint_qvel_addresses(model, joint_names)
    joints = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names])
    bodies = model.jnt_bodyid[joints]
    _check_chain(model, bodies)

    pos, rot, axis, mass, com, inertia = [], [], [], [], [], []
    anchor_parent = np.zeros(3)  # frame 0 is the world frame itself
    for j, b in zip(joints, bodies, strict=True):
        parent = bodies[len(pos) - 1] if pos else 0
        p, r = _welded_pose(model, b, parent)
        anchor = model.jnt_pos[j]
        z = model.jnt_axis[j] / np.linalg.norm(model.jnt_axis[j])
        # MuJoCo turns hinge j by qpos − qpos0; fold the reference angle into the rest rotation.
        pos.append(p + r @ anchor - anchor_parent)
        rot.append(r @ _axis_angle_matrix(z, -model.qpos0[model.jnt_qposadr[j]]))
        axis.append(z)
        m, c, i_c = _lumped_inertia(model, b)
        mass.append(m)
        com.append(c - anchor)
        inertia.append(i_c)
        anchor_parent = anchor

    flags = model.opt.disableflags
    off = lambda bit: bool(flags & bit)
    zeros = np.zeros(len(joint_names))
    return ArmDynamics(
        pos=np.array(pos),
        rot=np.array(rot),
        axis=np.array(axis),
        mass=np.array(mass),
        com=np.array(com),
        inertia=np.array(inertia),
        armature=model.dof_armature[dof_adr].copy(),
        damping=zeros.copy() if off(mujoco.mjtDisableBit.mjDSBL_DAMPER) else model.dof_damping[dof_adr].copy(),
        stiffness=zeros.copy() if off(mujoco.mjtDisableBit.mjDSBL_SPRING) else model.jnt_stiffness[joints].copy(),
        spring_ref=model.qpos_spring[qpos_adr].copy(),
        gravity=np.zeros(3) if off(mujoco.mjtDisableBit.mjDSBL_GRAVITY) else model.opt.gravity.copy(),
    )


# ---------------------------------------------------------------------------------------------------------
# The recursion (jax.numpy, pure).


def _skew(v: Array) -> Array:
    """Cross-product matrix [v]ₓ of a 3-vector, (3, 3): [v]ₓ w = v × w."""
    zero = jnp.zeros_like(v[0])
    return jnp.array([[zero, -v[2], v[1]], [v[2], zero, -v[0]], [-v[1], v[0], zero]])


def _joint_rotation(axis: Array, angle: Array) -> Array:
    """Rot(z, q): rotation by ``angle`` about the unit ``axis`` (Rodrigues' formula), (3, 3)."""
    k = _skew(axis)
    return jnp.eye(3, dtype=k.dtype) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def _link_rotations(q: Array, dyn: ArmDynamics) -> Array:
    """R_i = R⁰_i Rot(z_i, q_i), frame i in frame i−1, for all links, (n, 3, 3)."""
    return dyn.rot @ jax.vmap(_joint_rotation)(dyn.axis, q)


def _forward_step(parent: tuple[Array, Array, Array], link: tuple[Array, ...]) -> tuple[tuple, tuple]:
    """One forward Newton–Euler step: the parent's (ω, ω̇, a) in its frame to link i's in frame i."""
    w, dw, a = parent
    r, p, z, qd, qdd = link
    a_i = r.T @ (a + jnp.cross(dw, p) + jnp.cross(w, jnp.cross(w, p)))
    w_i = r.T @ w + z * qd
    dw_i = r.T @ dw + z * qdd + jnp.cross(w_i, z * qd)
    out = (w_i, dw_i, a_i)
    return out, out


def _link_wrench(w: Array, dw: Array, a: Array, mass: Array, com: Array, inertia: Array) -> tuple[Array, Array]:
    """Net force F_i (Newton) and moment N_i about the centre of mass (Euler) that move one link."""
    a_c = a + jnp.cross(dw, com) + jnp.cross(w, jnp.cross(w, com))
    return mass * a_c, inertia @ dw + jnp.cross(w, inertia @ w)


def _backward_step(child: tuple[Array, Array], link: tuple[Array, ...]) -> tuple[tuple, Array]:
    """One backward Newton–Euler step: the child's (f, n) in its frame to link i's (f_i, n_i) in frame i."""
    f_child, n_child = child
    r_child, p_child, force, moment, com = link
    f_c = r_child @ f_child
    f = f_c + force
    n = r_child @ n_child + jnp.cross(p_child, f_c) + jnp.cross(com, force) + moment
    return (f, n), n


def _rnea(q: Array, qd: Array, qdd: Array, dyn: ArmDynamics) -> Array:
    """Joint torques τ (n,) for one state (n,) by the two Newton–Euler passes plus the joint terms."""
    r = _link_rotations(q, dyn)
    zero = jnp.zeros(3, dtype=q.dtype)
    base = (zero, zero, -dyn.gravity)  # ω₀ = ω̇₀ = 0, a₀ = −g: gravity as an upward base acceleration
    _, (w, dw, a) = jax.lax.scan(_forward_step, base, (r, dyn.pos, dyn.axis, qd, qdd))
    force, moment = jax.vmap(_link_wrench)(w, dw, a, dyn.mass, dyn.com, dyn.inertia)
    # Link i receives its child's wrench through the child's transform; the tip has no child.
    r_child = jnp.concatenate([r[1:], jnp.eye(3, dtype=q.dtype)[None]])
    p_child = jnp.concatenate([dyn.pos[1:], zero[None]])
    _, n = jax.lax.scan(_backward_step, (zero, zero), (r_child, p_child, force, moment, dyn.com), reverse=True)
    rigid = jnp.sum(n * dyn.axis, axis=-1)
    return rigid + dyn.armature * qdd + dyn.damping * qd + dyn.stiffness * (q - dyn.spring_ref)


def _as_float(x: Array) -> Array:
    """``x`` as a floating array (integers become the default float)."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def _cast(dyn: ArmDynamics, dtype: jnp.dtype) -> ArmDynamics:
    """``dyn`` with every leaf as a ``dtype`` array, so float32 inputs stay float32."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=dtype), dyn)


def inverse_dynamics(q: Array, qd: Array, qdd: Array, dyn: ArmDynamics) -> Array:
    """Joint torques τ = M(q) q̈ + c(q, q̇) + g(q) + armature q̈ + damping q̇ + stiffness (q − q_spring), N·m.

    Args:
      q, qd, qdd: joint angles (rad), velocities (rad/s) and accelerations (rad/s²), (..., n); leading
        dimensions broadcast against each other.
      dyn: the arm, from :func:`arm_dynamics`.

    Returns:
      τ, (..., n), in the common floating dtype of the inputs. Equals ``mujoco.mj_inverse``'s
      ``qfrc_inverse`` on the arm's dofs (other dofs at rest, no contacts, joints within their limits).
    """
    q, qd, qdd = (_as_float(x) for x in (q, qd, qdd))
    dtype = jnp.result_type(q, qd, qdd)
    n = dyn.axis.shape[0]
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd)):
        if x.ndim == 0 or x.shape[-1] != n:
            raise ValueError(f"{name}: expected shape (..., {n}), one per arm joint; got {x.shape}")
    dyn = _cast(dyn, dtype)
    rnea = jnp.vectorize(lambda a, b, c: _rnea(a, b, c, dyn), signature="(n),(n),(n)->(n)")
    return rnea(q.astype(dtype), qd.astype(dtype), qdd.astype(dtype))


def gravity_torques(q: Array, dyn: ArmDynamics) -> Array:
    """g(q) + stiffness (q − q_spring): the torques that hold the arm still at ``q``, (..., n), N·m."""
    zero = jnp.zeros_like(_as_float(q))
    return inverse_dynamics(q, zero, zero, dyn)


def mass_matrix(q: Array, dyn: ArmDynamics) -> Array:
    """Joint-space inertia M(q) + diag(armature), (..., n, n), kg·m², column j = τ(q, 0, e_j) − τ(q, 0, 0).

    Symmetric positive definite; equals ``mujoco.mj_fullM`` on the arm's block.
    """
    q = _as_float(q)
    n = q.shape[-1]
    zero = jnp.zeros_like(q)
    eye = jnp.eye(n, dtype=q.dtype)
    columns = inverse_dynamics(q[..., None, :], zero[..., None, :], eye, dyn) - gravity_torques(q, dyn)[..., None, :]
    return jnp.swapaxes(columns, -1, -2)
