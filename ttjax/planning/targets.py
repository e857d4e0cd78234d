"""Desired racket quantities along a predicted ball path ([K18] §4.1, eqs. 18–21).

For every sample of the predicted incoming path the Focused Player needs the outgoing velocity that lands
the ball at the goal b_goal after T_land — the boundary value problem (21) — and from it, by the inverted
racket contact model (16), the racket velocity v_des and normal n_des that produce it. They are computed
once per plan on the samples of the predicted path (every 10 ms in the planner; ``hit_table_window``: only
over the hitting window, the only times the solver reads) and interpolated in the hitting time T during
optimisation, with a C¹ (Catmull–Rom) spline so that Newton steps see a continuous derivative in T. The BVP
is solved for all samples at once, elementwise: Newton steps on a coarse flight with its forward-mode 3×3
Jacobian from the drag-free closed form, then chord steps on the accurate flight (``outgoing_velocity``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim.linalg import solve_unpivoted
from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics import predict as predictmod

__all__ = ["HitTable", "outgoing_velocity", "hit_table", "hit_table_window", "interpolate", "default_goal"]


def default_goal(params: Params) -> jax.Array:
    """The centre of the opponent's court on the table-top plane of ball centres, (3,) m."""
    t = params.table
    y = 0.5 * (t.y_net + t.y_far)
    return jnp.array([t.x_center, y, t.z + params.ball.ball_radius])


def outgoing_velocity(
    pos: jax.Array,
    spin: jax.Array | None,
    goal: jax.Array,
    t_land: jax.Array | float,
    params: Params,
    *,
    init: jax.Array | None = None,
    newton_steps: int = 2,
    coarse_steps: int = 2,
    chord_steps: int = 2,
    flight_steps: int = 20,
) -> jax.Array:
    """Solve the boundary value problem (21): the velocity o with which a ball leaving ``pos`` reaches
    ``goal`` after ``t_land`` seconds under the flight model (9), integrated by ``flight_steps`` RK4 steps.

    Two stages, all samples at once (elementwise over the batch): ``newton_steps`` Newton steps on a coarse
    model of the flight (``coarse_steps`` RK4 steps) with its exact 3×3 Jacobian (forward mode), started from
    the drag-free closed form o = (goal − pos − ½ g t²e_z)/t (or from ``init``); then ``chord_steps`` chord
    steps on the accurate flight with the coarse Jacobian kept. The coarse Jacobian differs from the
    accurate one by ≈ 1e-3 (relative), so each chord step gains about three digits: the defaults agree with
    a converged Newton solve on the accurate flight to ≈ 1e-7 m/s (tested to 1e-6; 7.5e-8 m/s at most over
    60 ball-gun balls' windows, 64 samples each; 4 coarse steps: 1.0e-8). Two coarse steps rather than
    four: the Newton stage (each step one forward-mode pass with three tangents)
    was half of the racket table's time, 0.32 → 0.25 ms for 64 samples on one core.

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

    def land(o_, steps):
        return predictmod.flight_for(pos, o_, spin, t_land, params.ball, steps)[0] - goal

    # Forward mode over the three directions at once: the tangents ride along the batch of the flight.
    eye = jnp.eye(3, dtype=pos.dtype)

    def newton(_, carry):
        o_, _ = carry
        tangent = lambda e: jax.jvp(lambda v: land(v, coarse_steps), (o_,), (jnp.broadcast_to(e, o_.shape),))
        r, cols = jax.vmap(tangent)(eye)
        jac = jnp.moveaxis(cols, 0, -1)  # (..., 3 residual, 3 velocity)
        return o_ - solve_unpivoted(jac, r[0]), jac

    # rolled loops: one traced copy of each stage keeps the compile short
    jac = t_land[..., None, None] * eye  # the drag-free Jacobian, used if newton_steps = 0
    o, jac = jax.lax.fori_loop(0, newton_steps, newton, (o, jnp.broadcast_to(jac, o.shape + (3,))))
    o = jax.lax.fori_loop(0, chord_steps, lambda _, o_: o_ - solve_unpivoted(jac, land(o_, flight_steps)), o)
    return o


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


def _racket_quantities(pos, vel, spin, goal, t_land, params: Params):
    """(o, v_des, n_des) at ball states (..., K, 3): the BVP (21), then the inverted racket model (16)."""
    expand = lambda a: None if a is None else jnp.broadcast_to(jnp.asarray(a)[..., None, :], pos.shape)
    w = expand(spin)
    t = jnp.broadcast_to(jnp.asarray(t_land, pos.dtype)[..., None], pos.shape[:-1])
    out = outgoing_velocity(pos, w, expand(goal), t, params)
    v_des, n_des = ballmod.racket_inverse(vel, w, out, params.ball)
    return out, v_des, n_des


def hit_table(
    pred: predictmod.Prediction,
    spin: jax.Array | None,
    goal: jax.Array,
    t_land: jax.Array | float,
    params: Params,
) -> HitTable:
    """Desired outgoing velocity, racket velocity and normal at every sample of a prediction (18–21, 16).

    Args:
      pred: ``predict.predict`` output for one ball (path (K, 3)) or a batch ((..., K, 3)).
      spin: the ball's spin (..., 3) or None; goal: b_goal (..., 3); t_land: T_land (...), s.
    """
    out, v_des, n_des = _racket_quantities(pred.pos, pred.vel, spin, goal, t_land, params)
    return HitTable(pred.t[1] - pred.t[0], pred.pos, pred.vel, out, v_des, n_des)


def hit_table_window(
    pred: predictmod.Prediction,
    spin: jax.Array | None,
    goal: jax.Array,
    t_land: jax.Array | float,
    params: Params,
    t_lo: jax.Array,
    samples: int,
) -> tuple[HitTable, jax.Array]:
    """``hit_table`` solved only on ``samples`` consecutive samples from t_lo on (the hitting window).

    The solver never looks outside its window [t_lo, t_hi] (T is bounded there), so the BVP (21) and (16)
    are solved on the samples from the one before t_lo on (the Catmull–Rom stencil of ``interpolate``) and
    the table keeps the whole path's grid: ``ball_pos``/``ball_vel`` on every sample, the racket quantities
    held at the nearest solved sample outside the solved span.

    Args:
      pred: ``predict.predict`` output (path (..., K, 3)); spin, goal, t_land: as ``hit_table``.
      t_lo: start of the hitting window (...), s; samples: solved samples (static, ≤ K).
    Returns:
      (table, t_max): the table on the whole grid, and the latest hitting time (...) whose interpolation
      uses solved samples only (clamp the window's t_hi to it).
    """
    pos, vel = pred.pos, pred.vel
    k = pos.shape[-2]
    n = min(samples, k)
    dt = pred.t[1] - pred.t[0]
    first = jnp.clip(jnp.floor(t_lo / dt).astype(jnp.int32) - 1, 0, k - n)
    take = lambda a, idx: jnp.take_along_axis(a, idx[..., None], axis=-2)
    span = first[..., None] + jnp.arange(n)
    solved = _racket_quantities(take(pos, span), take(vel, span), spin, goal, t_land, params)
    back = jnp.clip(jnp.arange(k) - first[..., None], 0, n - 1)
    out, v_des, n_des = (take(a, back) for a in solved)
    last = jnp.where(first + n >= k, k - 1, first + n - 3)  # T up to here reads samples ≤ first + n − 1
    return HitTable(dt, pos, vel, out, v_des, n_des), last.astype(dt.dtype) * dt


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
