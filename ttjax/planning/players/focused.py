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

from ttjax.planning import targets
from ttjax.planning.strike import StrikeProblem, effort, hit_state, limit_constraints, split

__all__ = ["objective", "equalities", "inequalities"]

NORMAL_WEIGHT = 0.3
"""Metres per unit of normal mismatch in (32): balances it against the position residual (31)."""

VELOCITY_WEIGHT = 0.1
"""Seconds: (33)'s m/s residual times this is comparable to (31)'s metres."""


def objective(x: jax.Array, p: StrikeProblem) -> jax.Array:
    return effort(x, p)


def equalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """(31–33) stacked: 9 residuals, in metres-equivalent units."""
    T = split(x)[2]
    tab = p.table
    pos, normal, vel, b, _ = hit_state(x, p)
    n_des = targets.interpolate(tab.racket_normal, T, tab.dt)
    n_des = n_des / jnp.linalg.norm(n_des)
    v_des = targets.interpolate(tab.racket_vel, T, tab.dt)
    touch = pos + p.params.ball.ball_radius * normal - b
    return jnp.concatenate([touch, NORMAL_WEIGHT * (normal - n_des), VELOCITY_WEIGHT * (vel - v_des)])


def inequalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    return limit_constraints(x, p, include_return=True)
