"""Inverse kinematics of the redundant WAM for a racket position and normal, near a comfort posture.

[M11] §IV finds the joint configuration that puts the racket at the hitting point with the wanted
orientation while staying as close as possible to a comfort posture; [K18] uses the same idea to
initialise its players. Here: damped Gauss–Newton (Levenberg–Marquardt) on the 6 task residuals
(position, and the normal as n × n_des plus the 1 − nᵀn_des term that picks the right face) with the
comfort posture as a weak prior, joint limits by projection. A fixed number of iterations keeps it jittable
and vmappable; ``IKResult`` reports the residuals so the caller can judge reachability.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim.linalg import solve_unpivoted
from ttjax.params import WAMParams
from ttjax.physics import kinematics

__all__ = ["IKResult", "solve_ik", "velocity_ik"]


class IKResult(NamedTuple):
    """Result of ``solve_ik``: joints q (..., 7), position error (m) and normal error (1 − nᵀn_des) (...)."""

    q: jax.Array
    pos_error: jax.Array
    normal_error: jax.Array


_NORMAL_WEIGHT = 0.3
"""Weight of the normal residual n − n_des against 1 m of position error."""


def _residual(q, pos, rot, target_pos, target_normal, comfort, weight, face):
    """The 13 residuals at joints q with racket centre ``pos`` and rotation ``rot``."""
    n = face * kinematics.racket_normal(rot)
    return jnp.concatenate([pos - target_pos, _NORMAL_WEIGHT * (n - target_normal), weight * (q - comfort)])


def solve_ik(
    target_pos: jax.Array,
    target_normal: jax.Array,
    q_init: jax.Array,
    wam: WAMParams | None = None,
    *,
    comfort: jax.Array | None = None,
    comfort_weight: float = 0.02,
    face: jax.Array | float = 1.0,
    iterations: int = 20,
    damping: float = 1e-3,
) -> IKResult:
    """Joint angles putting the racket centre at ``target_pos`` with (face·)normal ``target_normal``.

    Args:
      target_pos: (3,) m; target_normal: unit (3,); q_init: (7,) start (and default comfort posture).
      comfort: posture to stay near (7,), default q_init; comfort_weight: its weight relative to 1 m of
        position error per rad.
      face: +1 to use the racket normal of ``ttjax.physics.kinematics``, −1 for the other face.
      iterations: Levenberg–Marquardt iterations (fixed); damping: λ of the LM step.
    Returns:
      ``IKResult`` for one target; vmap for batches.
    """
    wam = WAMParams() if wam is None else wam
    comfort = q_init if comfort is None else comfort
    lo, hi = jnp.asarray(wam.q_min, q_init.dtype), jnp.asarray(wam.q_max, q_init.dtype)
    eye = jnp.eye(q_init.shape[-1], dtype=q_init.dtype)

    def body(_, q):
        # residual and Jacobian from one forward pass, the Jacobian in closed form (the kinematics' analytic
        # position and normal Jacobians) rather than by forward mode through the chain: a third of the ops
        pos, rot, jac_pos, jac_normal = kinematics.racket_pose_jacobians(q, wam)
        r = _residual(q, pos, rot, target_pos, target_normal, comfort, comfort_weight, face)
        jac = jnp.concatenate([jac_pos, _NORMAL_WEIGHT * face * jac_normal, comfort_weight * eye])
        h = jac.T @ jac + damping * eye
        return jnp.clip(q - solve_unpivoted(h, jac.T @ r), lo, hi)  # h is SPD

    q = jax.lax.fori_loop(0, iterations, body, jnp.clip(q_init, lo, hi))
    pos, rot = kinematics.racket_pose(q, wam)
    n = face * kinematics.racket_normal(rot)
    return IKResult(q, jnp.linalg.norm(pos - target_pos), 1.0 - jnp.dot(n, target_normal))


def velocity_ik(q: jax.Array, racket_vel: jax.Array, wam: WAMParams | None = None, damping: float = 1e-4) -> jax.Array:
    """Joint velocities q̇ = J⁺ v giving the racket centre velocity ``racket_vel`` ([K18] eq. 64).

    The damped pseudo-inverse Jᵀ(JJᵀ + λI)⁻¹ of the 3×7 position Jacobian: the minimum-norm solution.
    """
    jac = kinematics.racket_jacobian(q, wam)
    return jac.T @ solve_unpivoted(jac @ jac.T + damping * jnp.eye(3, dtype=q.dtype), racket_vel)  # SPD
