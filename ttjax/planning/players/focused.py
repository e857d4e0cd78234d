"""The Focused Player of [K18] §4.1: hit the ball so that it lands at b_goal after T_land.

minimise   ∫₀ᵀ q̈ᵀRq̈ dt + ∫ return            (30)
subject to r(q_f) + r_B n  = b(T)              (31)  ball touching the racket face at its centre
           n(q_f)          = n_des(T)          (32)  racket normal from the inverted contact model (16)
           J(q_f) q̇_f      = v_des(T)          (33)  racket velocity from (16), outgoing velocity from (21)
           joint limits over strike and return (34–35, 38–40)

over x = (q_f, q̇_f, T). b, n_des and v_des come from ``targets.hit_table`` and are interpolated in T.
(31) puts the ball centre one ball radius in front of the racket centre rather than at it: that is where
the contact of (42) happens, so the racket state at T is the one the impact sees.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.physics import kinematics
from ttjax.planning import targets
from ttjax.planning.strike import StrikeProblem, effort, joint_hessian, limit_constraints, racket_curvature, split

__all__ = ["objective", "equalities", "inequalities", "lagrangian_hessian"]

NORMAL_WEIGHT = 0.3
"""Metres per unit of normal mismatch in (32): balances it against the position residual (31)."""

VELOCITY_WEIGHT = 0.1
"""Seconds: (33)'s m/s residual times this is comparable to (31)'s metres."""


def objective(x: jax.Array, p: StrikeProblem) -> jax.Array:
    return effort(x, p)


def _racket_side(pos: jax.Array, normal: jax.Array, vel: jax.Array, p: StrikeProblem) -> jax.Array:
    """The racket's half of (31–33), linear in the racket centre, normal (of ``kinematics``) and velocity."""
    normal = p.face * normal
    touch = pos + p.params.ball.ball_radius * normal
    return jnp.concatenate([touch, NORMAL_WEIGHT * normal, VELOCITY_WEIGHT * vel])


def _ball_side(T: jax.Array, p: StrikeProblem) -> jax.Array:
    """The ball's half of (31–33) at the hitting time T: b(T), n_des(T) and v_des(T), weighted alike."""
    tab = p.table
    b = targets.interpolate(tab.ball_pos, T, tab.dt)
    n_des = targets.interpolate(tab.racket_normal, T, tab.dt)
    n_des = n_des / jnp.linalg.norm(n_des)
    v_des = targets.interpolate(tab.racket_vel, T, tab.dt)
    return jnp.concatenate([b, NORMAL_WEIGHT * n_des, VELOCITY_WEIGHT * v_des])


def equalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """(31–33) stacked: 9 residuals, in metres-equivalent units."""
    q_f, qd_f, T = split(x)
    return _racket_side(*kinematics.racket_hit_state(q_f, qd_f, p.params.wam), p) - _ball_side(T, p)


def inequalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    return limit_constraints(x, p, include_return=True)


def lagrangian_hessian(x: jax.Array, p: StrikeProblem, w_eq: jax.Array, w_in: jax.Array) -> jax.Array:
    """∇²ₓ[(30) + w_eqᵀ(31–33) + w_inᵀ(38–40)] exactly, the solver's ``lagrangian_hessian`` (15, 15).

    The effort and the joint limits joint by joint (``strike.joint_hessian``: seven 3 × 3 blocks). The racket
    equalities are a function of q_f and q̇_f (the racket's side, affine in q̇_f) minus one of T (the ball's
    side), so their Hessian has a (q_f, q_f) block, a (q_f, q̇_f) block and a (T, T) entry: the first two in
    closed form from the chain's axes (``kinematics.racket_hit_curvature``, with the weights the racket's side
    gives the centre, normal and velocity), the last by forward-over-forward differentiation in T.
    """
    q_f, qd_f, T = split(x)
    zero = jnp.zeros(3, x.dtype)
    _, pull = jax.vjp(lambda pos, n, v: _racket_side(pos, n, v, p), zero, zero, zero)
    a, b, c = pull(w_eq)
    h_qq, h_qqd = kinematics.racket_hit_curvature(q_f, qd_f, p.params.wam, a, b, c)
    ball = lambda t: jnp.dot(w_eq, _ball_side(t, p))
    one = jnp.ones((), x.dtype)
    h_tt = -jax.jvp(lambda t: jax.jvp(ball, (t,), (one,))[1], (T,), (one,))[1]
    return joint_hessian(x, p, w_in, include_return=True) + racket_curvature(h_qq, h_qqd, h_tt)
