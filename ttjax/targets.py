"""Desired racket quantities along a predicted ball path ([K18] §4.1, eqs. 18–21).

For every sample of the predicted incoming path the Focused Player needs the outgoing velocity that lands
the ball at the goal b_goal after T_land — the boundary value problem (21) — and from it, by the inverted
racket contact model (16), the racket velocity v_des and normal n_des that produce it. They are computed
once per plan on the whole path (every 2 ms) and interpolated in the hitting time T during optimisation,
with a C¹ (Catmull–Rom) spline so that Newton steps see a continuous derivative in T.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax import ball as ballmod
from ttjax.params import Params

__all__ = ["HitTable", "outgoing_velocity", "hit_table", "interpolate", "default_goal"]


def default_goal(params: Params) -> jax.Array:
    """The centre of the opponent's court on the table-top plane of ball centres, (3,) m."""
    t = params.table
    y = 0.5 * (t.y_net + t.y_far)
    return jnp.array([t.x_center, y, t.z + params.ball.ball_radius])


def _fly_for(pos, vel, spin, params: Params, duration, steps: int):
    """Ball state after flying ``duration`` seconds (no bounce), RK4 with ``steps`` steps."""
    dt = duration / steps

    def body(_, state):
        return ballmod.step_rk4(state[0], state[1], spin, dt, params.ball)

    return jax.lax.fori_loop(0, steps, body, (pos, vel))[0]


def outgoing_velocity(
    pos: jax.Array,
    spin: jax.Array | None,
    goal: jax.Array,
    t_land: jax.Array | float,
    params: Params,
    *,
    init: jax.Array | None = None,
    newton_steps: int = 4,
    flight_steps: int = 20,
) -> jax.Array:
    """Solve the boundary value problem (21): the velocity o with which a ball leaving ``pos`` reaches
    ``goal`` after ``t_land`` seconds under the flight model (9).

    Newton's method on o ↦ b(t_land; pos, o) − goal with the exact 3×3 Jacobian, started from the drag-free
    closed form o = (goal − pos − ½ g t²e_z)/t (or from ``init``, e.g. the previous time step's solution).
    Converges quadratically: 4 steps reach ≪ 1 mm for table tennis speeds.

    Args:
      pos: start positions (..., 3); spin: (..., 3) or None; goal: (..., 3); t_land: (...) s.
    Returns:
      o, (..., 3) m/s.
    """
    pos = jnp.asarray(pos)
    goal = jnp.broadcast_to(jnp.asarray(goal, pos.dtype), pos.shape)
    t_land = jnp.broadcast_to(jnp.asarray(t_land, pos.dtype), pos.shape[:-1])
    spin = jnp.zeros_like(pos) if spin is None else jnp.broadcast_to(jnp.asarray(spin, pos.dtype), pos.shape)
    g = jnp.zeros_like(pos).at[..., 2].set(params.ball.gravity)
    o = (goal - pos - 0.5 * g * t_land[..., None] ** 2) / t_land[..., None] if init is None else init

    def solve_one(p, w, gl, tl, o0):
        f = lambda o_: _fly_for(p, o_, w, params, tl, flight_steps) - gl

        def newton(o_, _):
            r, jac = f(o_), jax.jacfwd(f)(o_)
            return o_ - jnp.linalg.solve(jac, r), None

        return jax.lax.scan(newton, o0, None, length=newton_steps)[0]

    flat = lambda a, k: a.reshape((-1,) + a.shape[a.ndim - k :])
    out = jax.vmap(solve_one)(flat(pos, 1), flat(spin, 1), flat(goal, 1), t_land.reshape(-1), flat(o, 1))
    return out.reshape(pos.shape)


class HitTable(NamedTuple):
    """Desired racket quantities on a uniform time grid t_k = k·dt of the predicted incoming path.

    Attributes:
      dt: grid spacing, s (scalar array).
      ball_pos, ball_vel: predicted incoming ball (..., K, 3).
      out_vel: outgoing velocity solving (21) (..., K, 3).
      racket_vel, racket_normal: v_des and n_des from the inverted racket model (16) (..., K, 3).
    """

    dt: jax.Array
    ball_pos: jax.Array
    ball_vel: jax.Array
    out_vel: jax.Array
    racket_vel: jax.Array
    racket_normal: jax.Array


def hit_table(
    pred: ballmod.Prediction,
    spin: jax.Array | None,
    goal: jax.Array,
    t_land: jax.Array | float,
    params: Params,
) -> HitTable:
    """Desired outgoing velocity, racket velocity and normal at every sample of a prediction (18–21, 16).

    Args:
      pred: ``ball.predict`` output for one ball (path (K, 3)) or a batch ((..., K, 3)).
      spin: the ball's spin (..., 3) or None; goal: b_goal (..., 3); t_land: T_land (...), s.
    """
    pos, vel = pred.pos, pred.vel
    k = pos.shape[-2]
    expand = lambda a: None if a is None else jnp.broadcast_to(jnp.asarray(a)[..., None, :], pos.shape)
    w = expand(spin)
    out = outgoing_velocity(
        pos, w, expand(goal), jnp.broadcast_to(jnp.asarray(t_land, pos.dtype)[..., None], pos.shape[:-1]), params
    )
    v_des, n_des = ballmod.racket_inverse(vel, w, out, params.ball)
    dt = pred.t[1] - pred.t[0]
    del k
    return HitTable(dt, pos, vel, out, v_des, n_des)


def interpolate(values: jax.Array, t: jax.Array, dt: jax.Array) -> jax.Array:
    """C¹ Catmull–Rom interpolation of samples ``values`` (K, d) on the grid k·dt at time t (clamped).

    Differentiable in t (the derivative is continuous across samples), which the Newton-type solver needs.
    """
    k_max = values.shape[-2] - 1
    s = jnp.clip(t / dt, 0.0, k_max - 1e-9)
    i = jnp.floor(s).astype(jnp.int32)
    u = s - i
    p0 = values[jnp.clip(i - 1, 0, k_max)]
    p1 = values[i]
    p2 = values[jnp.clip(i + 1, 0, k_max)]
    p3 = values[jnp.clip(i + 2, 0, k_max)]
    u2, u3 = u * u, u * u * u
    return 0.5 * (
        2.0 * p1 + (-p0 + p2) * u + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u2 + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * u3
    )
