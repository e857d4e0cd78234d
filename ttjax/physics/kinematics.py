"""Forward kinematics of the hanging 7-DoF Barrett WAM: racket pose, normal, velocity and Jacobians.

The chain is the MPI Tübingen one of docs/robot.md#chain ([M11], [K18]): a base rotation diag(1, −1, −1) (the arm
hangs, base rotated by π about x), seven joint transforms T_i = [A_i Rz(q_i) | t_i] that each rotate about
the local z axis of their frame, and a fixed racket offset (0, 0, racket_offset) along the last local z.
The racket centre is the translation of the full product and the racket normal is the **second column**
(local y axis) of its rotation. All lengths come from ``WAMParams`` (m); angles are in rad.

Everything is plain ``jax.numpy`` on arrays whose last axis holds the 7 joints, so any number of leading
batch dimensions broadcast, and every function works under ``jit``, ``vmap`` and ``grad``. Jacobians are
analytic (each joint i turns the distal chain about its axis z_i through the frame origin o_i), which keeps
them cheap inside batched optimisers; ``tests/physics/test_kinematics.py`` checks them against finite differences.

``ttjax/scenes/wam.xml`` is built from the same chain: MuJoCo's bodies ``wam_base``, ``wam_link1`` … ``wam_link7``
and ``racket`` coincide with the nine frames of :func:`link_frames`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from ttjax.params import WAMParams

__all__ = [
    "NUM_JOINTS",
    "RacketState",
    "link_frames",
    "joint_axes",
    "racket_pose",
    "racket_normal",
    "racket_state",
    "racket_jacobian",
    "normal_jacobian",
    "velocity_jacobian",
    "racket_hit_state",
    "racket_hit_curvature",
    "racket_pose_jacobians",
]

Array = jax.Array

NUM_JOINTS = 7
"""Joints of the WAM; ``q`` arrays have this many entries on their last axis."""

# Rotation pattern of each joint transform in docs/robot.md#chain: "z" is a plain Rz(q) (joint 1); "minus" and
# "plus" are Ry(∓π/2) Rz(q), the alternating quarter turns between consecutive joint axes (joints 2–7).
_PATTERNS = ("z", "minus", "plus", "minus", "plus", "minus", "plus")


class RacketState(NamedTuple):
    """Racket pose and its rate of change in the robot-base frame (docs/robot.md#racket).

    Attributes:
      pos: racket centre, (..., 3), m.
      normal: unit racket normal (second column of ``rot``), (..., 3).
      rot: racket rotation, world-from-racket, (..., 3, 3).
      vel: linear velocity of the racket centre J(q) q̇, (..., 3), m/s.
      normal_rate: time derivative of the normal, (..., 3), 1/s.
    """

    pos: Array
    normal: Array
    rot: Array
    vel: Array
    normal_rate: Array


def _as_joints(q: Array, name: str = "q") -> Array:
    """``q`` as a floating array with the 7 joints on its last axis; a clear error otherwise."""
    q = jnp.asarray(q)
    if q.ndim == 0 or q.shape[-1] != NUM_JOINTS:
        raise ValueError(f"{name}: expected shape (..., {NUM_JOINTS}), one per WAM joint; got {q.shape}")
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.result_type(float))
    return q


def _rotate(rot: Array, v: Array) -> Array:
    """rot @ v for rotations (..., 3, 3) and a vector (3,), column by column (elementwise ops, no matrix product:
    inside a solver's derivative passes a 3 × 3 product is a library call each)."""
    return rot[..., :, 0] * v[0] + rot[..., :, 1] * v[1] + rot[..., :, 2] * v[2]


def _turn(rot: Array, pattern: str, c: Array, s: Array) -> Array:
    """rot @ A_i Rz(qi), (..., 3, 3): the rotation of one joint transform (docs/robot.md#chain table; ``_PATTERNS``)
    applied to the columns of rot, with the structural zeros of A_i Rz(qi) skipped; c, s = cos qi, sin qi (...)."""
    c, s = c[..., None], s[..., None]
    x, y, z = rot[..., :, 0], rot[..., :, 1], rot[..., :, 2]
    if pattern == "z":  # Rz(q): columns (c, s, 0), (−s, c, 0), (0, 0, 1)
        cols = (c * x + s * y, c * y - s * x, z)
    elif pattern == "minus":  # columns (0, s, c), (0, c, −s), (−1, 0, 0)
        cols = (s * y + c * z, c * y - s * z, -x)
    else:  # "plus": columns (0, s, −c), (0, c, s), (1, 0, 0)
        cols = (s * y - c * z, c * y + s * z, x)
    return jnp.stack(cols, axis=-1)


def _joint_offsets(wam: WAMParams, dtype) -> tuple[Array, ...]:
    """Translations t_1 … t_7 of the joint transforms, each (3,), m, in the parent frame."""
    v = lambda x, y, z: jnp.stack([jnp.asarray(a, dtype) for a in (x, y, z)])
    return (
        v(0.0, 0.0, wam.zsfe),
        v(0.0, 0.0, 0.0),
        v(wam.zhr, 0.0, 0.0),
        v(0.0, wam.yeb, wam.zeb),
        v(wam.zwr, wam.ywr, 0.0),
        v(0.0, 0.0, wam.zwfe),
        v(0.0, 0.0, 0.0),
    )


def link_frames(q: Array, wam: WAMParams | None = None) -> tuple[Array, Array]:
    """Origins and orientations of the nine frames of the chain (docs/robot.md#chain).

    Frame 0 is the base (the mount, at the origin, rotated by π about x), frame i = 1…7 is the frame after
    joint i (its z axis is joint i's axis, its origin lies on that axis), frame 8 is the racket.

    Args:
      q: joint angles, (..., 7), rad.
      wam: link constants; ``WAMParams()`` when None.

    Returns:
      ``(positions, rotations)``: frame origins (..., 9, 3), m, and world-from-frame rotations (..., 9, 3, 3).
    """
    wam = WAMParams() if wam is None else wam
    q = _as_joints(q)
    batch = q.shape[:-1]
    rot = jnp.broadcast_to(jnp.diag(jnp.array([1.0, -1.0, -1.0], q.dtype)), (*batch, 3, 3))
    pos = jnp.zeros((*batch, 3), q.dtype)
    positions, rotations = [pos], [rot]
    # all joints' cos and sin as two 7-wide ops: per joint, XLA's fusion recomputes them in every consumer
    # (39 cosines for 7 joints in the racket state and its Jacobians), and each is a polynomial per element
    cos, sin = jnp.cos(q), jnp.sin(q)
    for i, (pattern, offset) in enumerate(zip(_PATTERNS, _joint_offsets(wam, q.dtype), strict=True)):
        pos = pos + _rotate(rot, offset)
        rot = _turn(rot, pattern, cos[..., i], sin[..., i])
        positions.append(pos)
        rotations.append(rot)
    # The racket frame keeps the wrist orientation (identity rotation) and sits racket_offset along its z.
    positions.append(pos + jnp.asarray(wam.racket_offset, q.dtype) * rot[..., :, 2])
    rotations.append(rot)
    return jnp.stack(positions, axis=-2), jnp.stack(rotations, axis=-3)


def joint_axes(q: Array, wam: WAMParams | None = None) -> tuple[Array, Array]:
    """World axes z_i of the 7 joints and a point o_i on each, for joint angles ``q`` (..., 7).

    Returns:
      ``(axes, origins)``: unit axes (..., 7, 3) and points on them (..., 7, 3), m.
    """
    positions, rotations = link_frames(q, wam)
    return rotations[..., 1:8, :, 2], positions[..., 1:8, :]


def racket_pose(q: Array, wam: WAMParams | None = None) -> tuple[Array, Array]:
    """Racket centre (..., 3) in m and racket rotation (..., 3, 3) for joint angles ``q`` (..., 7) in rad."""
    positions, rotations = link_frames(q, wam)
    return positions[..., -1, :], rotations[..., -1, :, :]


def racket_normal(rot: Array) -> Array:
    """Racket normal (..., 3): the second column (local y axis) of the racket rotation (..., 3, 3), §3."""
    return rot[..., :, 1]


def _jacobians(q: Array, wam: WAMParams | None) -> tuple[Array, Array, Array, Array]:
    """Racket position, rotation, position Jacobian (..., 3, 7) and normal Jacobian (..., 3, 7)."""
    positions, rotations = link_frames(q, wam)
    pos, rot = positions[..., -1, :], rotations[..., -1, :, :]
    axes, origins = rotations[..., 1:8, :, 2], positions[..., 1:8, :]
    # Turning joint i by dq_i rotates everything distal about the axis z_i through o_i:
    # dp = z_i × (p − o_i) dq_i and dn = z_i × n dq_i.
    jac_pos = jnp.cross(axes, pos[..., None, :] - origins)
    jac_normal = jnp.cross(axes, jnp.broadcast_to(racket_normal(rot)[..., None, :], axes.shape))
    return pos, rot, jnp.swapaxes(jac_pos, -1, -2), jnp.swapaxes(jac_normal, -1, -2)


def racket_pose_jacobians(q: Array, wam: WAMParams | None = None) -> tuple[Array, Array, Array, Array]:
    """Racket centre (..., 3), rotation (..., 3, 3), position Jacobian (..., 3, 7) and normal Jacobian
    (..., 3, 7) from one forward pass (for iterative solvers that need all four, e.g. ``ttjax.planning.ik``)."""
    return _jacobians(_as_joints(q), wam)


def racket_jacobian(q: Array, wam: WAMParams | None = None) -> Array:
    """Position Jacobian ∂p/∂q of the racket centre, (..., 3, 7), m/rad, for ``q`` (..., 7) in rad."""
    return _jacobians(q, wam)[2]


def normal_jacobian(q: Array, wam: WAMParams | None = None) -> Array:
    """Jacobian ∂n/∂q of the racket normal, (..., 3, 7), 1/rad, for ``q`` (..., 7) in rad."""
    return _jacobians(q, wam)[3]


def velocity_jacobian(q: Array, qd: Array, wam: WAMParams | None = None) -> Array:
    """∂(J(q) q̇)/∂q of the racket centre's velocity, (..., 3, 7), m/(s·rad), in closed form.

    With J_i = z_i × (p − o_i), turning joint j moves p by J_j and rotates every distal axis and lever
    rigidly about z_j, so ∂J_i/∂q_j = z_i × J_j for i < j and z_j × J_i for i ≥ j. Summed with q̇:
    ∂v/∂q_j = (Σ_{i<j} q̇_i z_i) × J_j + z_j × (Σ_{i≥j} q̇_i J_i).
    """
    q, qd = _as_joints(q), _as_joints(qd, "qd")
    positions, rotations = link_frames(q, wam)
    pos = positions[..., -1, :]
    axes, origins = rotations[..., 1:8, :, 2], positions[..., 1:8, :]
    jac = jnp.cross(axes, pos[..., None, :] - origins)  # (..., 7, 3): J_i as rows
    w = qd[..., :, None] * axes
    before = jnp.cumsum(w, axis=-2) - w  # Σ_{i<j} q̇_i z_i
    wj = qd[..., :, None] * jac
    after = jnp.flip(jnp.cumsum(jnp.flip(wj, axis=-2), axis=-2), axis=-2)  # Σ_{i≥j} q̇_i J_i
    return jnp.swapaxes(jnp.cross(before, jac) + jnp.cross(axes, after), -1, -2)


@jax.custom_jvp
def racket_hit_state(q: Array, qd: Array, wam: WAMParams) -> tuple[Array, Array, Array]:
    """Racket centre, normal and centre velocity J(q) q̇ for one arm state (q, q̇ of shape (7,)).

    The same numbers as ``racket_state``, with a forward-mode rule from the analytic Jacobians
    (``racket_jacobian``, ``normal_jacobian``, ``velocity_jacobian``): a Jacobian of the three with respect
    to (q, q̇) costs one evaluation of them and a few 3 × 7 products instead of one pass per direction through
    the kinematic chain. The rule is itself differentiable, so second derivatives are exact too.
    """
    pos, rot, jac_pos, _ = _jacobians(q, wam)
    return pos, racket_normal(rot), jac_pos @ qd


def _racket_hit_state_jvp(primals, tangents):
    q, qd, wam = primals
    dq, dqd, dwam = tangents
    pos, rot, jac_pos, jac_normal = _jacobians(q, wam)
    out = (pos, racket_normal(rot), jac_pos @ qd)
    zero = lambda t: isinstance(t, SymbolicZero)
    dq = jnp.zeros_like(q) if zero(dq) else dq
    dqd = jnp.zeros_like(qd) if zero(dqd) else dqd
    d_out = (jac_pos @ dq, jac_normal @ dq, jac_pos @ dqd + velocity_jacobian(q, qd, wam) @ dq)
    if not all(zero(t) for t in jax.tree_util.tree_leaves(dwam, is_leaf=zero)):
        # Link constants moved (rare: identification of the arm): differentiate the chain itself.
        dwam = jax.tree_util.tree_map(lambda t, w: jnp.zeros_like(w) if zero(t) else t, dwam, wam, is_leaf=zero)
        _, d_wam = jax.jvp(lambda w: racket_hit_state.fun(q, qd, w), (wam,), (dwam,))
        d_out = tuple(a + b for a, b in zip(d_out, d_wam, strict=True))
    return out, d_out


racket_hit_state.defjvp(_racket_hit_state_jvp, symbolic_zeros=True)


def _sorted_triples() -> np.ndarray:
    """Flat index α·49 + β·7 + γ of the sorted triple (α ≤ β ≤ γ) of every (i, k, j), (7, 7, 7)."""
    idx = np.sort(np.stack(np.meshgrid(*[np.arange(NUM_JOINTS)] * 3, indexing="ij"), axis=-1), axis=-1)
    return idx[..., 0] * NUM_JOINTS**2 + idx[..., 1] * NUM_JOINTS + idx[..., 2]


_TRIPLES = _sorted_triples()
_LOWER = np.minimum.outer(np.arange(NUM_JOINTS), np.arange(NUM_JOINTS))
_UPPER = np.maximum.outer(np.arange(NUM_JOINTS), np.arange(NUM_JOINTS))


def racket_hit_curvature(q: Array, qd: Array, wam: WAMParams, a: Array, b: Array, c: Array) -> tuple[Array, Array]:
    """Second derivatives of φ(q, q̇) = a·p(q) + b·n(q) + c·J(q) q̇ in closed form: (∂²φ/∂q², ∂²φ/∂q∂q̇), (7, 7) each.

    p, n, J q̇ are the racket centre, normal and velocity of ``racket_hit_state``; a, b, c (3,) weights (a
    Lagrangian's multipliers of the racket constraints). Turning joint k rotates everything distal about the
    axis z_k through o_k, and the axes and origins of the later joints with it, so the derivatives of the
    chain are nested cross products with the joints in increasing order (d_i = p − o_i):

        ∂²p/∂q_i∂q_k = z_α × (z_β × d_β),   ∂²n/∂q_i∂q_k = z_α × (z_β × n),   (α, β) = sorted(i, k)
        ∂³p/∂q_i∂q_k∂q_j = z_α × (z_β × (z_γ × d_γ)),   (α, β, γ) = sorted(i, k, j)

    and J q̇ = Σ_j q̇_j ∂p/∂q_j, so ∂²(c·J q̇)/∂q_i∂q_k = Σ_j q̇_j c·∂³p/∂q_i∂q_k∂q_j and ∂²(c·J q̇)/∂q_i∂q̇_k =
    c·∂²p/∂q_i∂q_k. Every contraction is a product of dot products of 7 × 3 arrays (elementwise ops, no
    derivative pass through the chain). Unbatched: q, qd (7,).
    """
    positions, rotations = link_frames(q, wam)
    pos, normal = positions[-1], rotations[-1, :, 1]
    z, d = rotations[1:8, :, 2], pos - positions[1:8]  # (7, 3) axes and levers
    dot = lambda u, v: jnp.sum(u[:, None, :] * v[None, :, :], axis=-1)  # (7, 7) of row dot products
    zz, zd = dot(z, z), dot(z, d)  # z_α·z_β, z_α·d_β

    along = lambda u, w: jnp.sum(u * w, axis=-1)  # row-wise u_i·w

    def nested(w, v, zv):  # w·(z_α × (z_β × v_β)) = (w·z_β)(z_α·v_β) − (w·v_β)(z_α·z_β), for α ≤ β
        return along(z, w)[None, :] * zv - along(v, w)[None, :] * zz

    sym = lambda m: m[_LOWER, _UPPER]  # entry (min, max): the derivatives are symmetric in their order
    h_pos = nested(a, d, zd)
    h_normal = along(z, b)[None, :] * along(z, normal)[:, None] - jnp.sum(normal * b) * zz
    h_cross = nested(c, d, zd)
    # c·(z_α × (z_β × (z_γ × d_γ))) = (c × z_α)·z_γ (z_β·d_γ) − (c × z_α)·d_γ (z_β·z_γ)
    cz = jnp.cross(c[None, :], z)  # (7, 3): c × z_α
    third = dot(cz, z)[:, None, :] * zd[None, :, :] - dot(cz, d)[:, None, :] * zz[None, :, :]  # (α, β, γ)
    h_vel = jnp.sum(third.reshape(-1)[_TRIPLES] * qd[None, None, :], axis=-1)
    return sym(h_pos) + sym(h_normal) + h_vel, sym(h_cross)


def racket_state(q: Array, qd: Array, wam: WAMParams | None = None) -> RacketState:
    """Racket pose, normal and their time derivatives for joint angles and speeds.

    Args:
      q: joint angles, (..., 7), rad.
      qd: joint velocities q̇, (..., 7), rad/s; broadcasts against ``q``.
      wam: link constants; ``WAMParams()`` when None.

    Returns:
      A :class:`RacketState` with ``vel`` = J(q) q̇ and ``normal_rate`` = (∂n/∂q) q̇.
    """
    q, qd = _as_joints(q), _as_joints(qd, "qd")
    pos, rot, jac_pos, jac_normal = _jacobians(q, wam)
    vel = jnp.einsum("...ij,...j->...i", jac_pos, qd)
    normal_rate = jnp.einsum("...ij,...j->...i", jac_normal, qd)
    batch = jnp.broadcast_shapes(q.shape[:-1], qd.shape[:-1])
    pos, rot = jnp.broadcast_to(pos, (*batch, 3)), jnp.broadcast_to(rot, (*batch, 3, 3))
    return RacketState(pos=pos, normal=racket_normal(rot), rot=rot, vel=vel, normal_rate=normal_rate)
