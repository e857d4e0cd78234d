"""The Defensive Player of [K18] §4.2: return the ball anywhere legal with the least effort.

There are no equality constraints on the racket's velocity and normal: the outgoing ball follows from the
racket state through the contact model (16) and its return flight, and only has to

* be hit: the ball touches the racket face at T (hitting set (42));
* cross the net above it and below the wall z_wall (net set (44–46)), ``net clearance`` above its top;
* land on the opponent's court (landing set (47–49)), a margin inside its side and far edges and a larger one
  behind the net line.

The margins are data (``StrikeProblem.margins``, from ``PlannerConfig.defensive_margins``: 0.2 m from the
edges, 0.6 m behind the net line, 0.15 m above the net). The least-effort return is a short ball just over
the net, so the optimum sits on the net-line and clearance constraints; with [K18] Fig. 9b's unknown topspin
seen through the EKF, returns planned 0.2 m behind the net line and 0.05 m above it came back up to 0.5 m
shorter (15 of 48 hit balls short or into the net), and 0.6 m / 0.15 m keep them in the court (README,
"Why the Defensive Player's corrections returned fewer balls"; docs/players.md#defensive-player).

minimise ∫₀ᵀ q̈ᵀRq̈ dt + ∫ return + α_hit φ_hit + α_land φ_land     (55, 50)

(the penalties written as least-squares residuals, ½‖r‖², so that the solver can give them Gauss–Newton
curvature)

with φ the squared distances to the hitting and landing sets (α = 10), subject to the sets as constraints
and the joint limits (57–58; here over the return as well, so that every accepted plan can be executed).
The return flight is ``ball.return_events`` after ``ball.racket_contact`` (events by Newton on the flight time): smooth in (q_f, q̇_f, T).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.physics import ball as ballmod
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import targets
from ttjax.planning.strike import (
    HitState,
    StrikeProblem,
    effort,
    hit_state,
    joint_hessian,
    limit_constraints,
    racket_curvature,
    split,
)
from ttjax.planning.types import PlannerConfig

__all__ = [
    "objective",
    "residuals",
    "equalities",
    "vectors",
    "inequalities",
    "lagrangian_hessian",
    "margins",
    "ALPHA_HIT",
    "ALPHA_LAND",
    "DEFAULT_MARGINS",
]

ALPHA_HIT = 10.0
ALPHA_LAND = 10.0
DEFAULT_MARGINS = PlannerConfig().defensive_margins
"""(side and far edges, net line, net clearance), m: the margins of a ``StrikeProblem`` without its own."""
TASK_SCALE = 0.2
"""Scale of the landing and net constraints (m → solver units). The landing point moves ≈ 5 m per radian
of racket normal, so unscaled these constraints' gradients are ≈ 5× the racket's and every change of their
activity changes the augmented Lagrangian's curvature by ρ‖∇c‖²: the trust region collapses at each switch."""


class _Return(NamedTuple):
    """What the sets (44–49) need of the return flight."""

    land: jax.Array  # landing point (x, y), m
    net_z: jax.Array  # height of the net crossing, m
    net_time: jax.Array  # s after the hit
    land_time: jax.Array
    landed: jax.Array  # 1.0 if the landing was found within the flight's horizon, else 0.0


def _return_vector(ball_pos, vel_out, spin, params):
    rf = predictmod.return_events(ball_pos, vel_out, spin, params)
    return jnp.concatenate(
        [
            rf.landing.pos[:2],
            jnp.stack([rf.net.pos[2], rf.net.time, rf.landing.time, rf.landing.occurred.astype(vel_out.dtype)]),
        ]
    )


def _return_of(hs: HitState, p: StrikeProblem) -> _Return:
    """The return flight after the impact of the hit state ``hs`` (racket contact (16), then the flight)."""
    vel_out = ballmod.racket_contact(hs.ball_vel, p.spin, hs.racket_vel, hs.racket_normal, p.params.ball)
    r = _return_vector(hs.ball_pos, vel_out, p.spin, p.params)
    return _Return(r[:2], r[2], r[3], r[4], r[5])


def margins(p: StrikeProblem, dtype) -> jax.Array:
    """The problem's task margins (side and far edges, net line, net clearance) (3,), m: ``p.margins``, or
    ``DEFAULT_MARGINS`` where the problem carries none."""
    return jnp.asarray(DEFAULT_MARGINS if p.margins is None else p.margins, dtype)


def _landing_box(p: StrikeProblem, dtype, edge=0.0, net_line=0.0):
    """The landing set (47–49): the opponent's court, ``edge`` inside its side and far edges and ``net_line``
    behind the net line, as (lo, hi) corners of (x, y), m."""
    t = p.params.table
    half = 0.5 * t.width - edge
    lo = jnp.stack([t.x_center - half, t.y_far + edge]).astype(dtype)
    hi = jnp.stack([t.x_center + half, t.y_net - net_line]).astype(dtype)
    return lo, hi


def _hit_residual(hs: HitState, p: StrikeProblem) -> jax.Array:
    """Ball centre minus the point one ball radius in front of the racket centre, (3,) m."""
    return hs.ball_pos - (hs.racket_pos + p.params.ball.ball_radius * hs.racket_normal)


def objective(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """The effort part of (55); the penalties α φ are ½‖``residuals``‖²."""
    return effort(x, p)


def vectors(x: jax.Array, p: StrikeProblem) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(``residuals``, ``equalities``, ``inequalities``) from one hit state and one return flight: the solver's
    evaluation of all three (``constrained.Part``; separately, each flies the return again)."""
    hs = hit_state(x, p)
    rf = _return_of(hs, p)
    ineq = jnp.concatenate([_task_inequalities(rf, p), limit_constraints(x, p, include_return=True)])
    return _residuals_of(hs, rf, p), _hit_residual(hs, p), ineq


def residuals(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """(50)'s penalties as least-squares terms: ½‖r‖² = α_hit φ_hit + α_land φ_land, (5,).

    φ_hit is the squared distance to the hitting set's centre, φ_land the squared distance of the landing
    point to the whole court: the margin lives in the constraints only, so φ_land is zero (and smooth) where
    the solutions lie, on the margin's boundary.
    """
    hs = hit_state(x, p)
    return _residuals_of(hs, _return_of(hs, p), p)


def _residuals_of(hs: HitState, rf: _Return, p: StrikeProblem) -> jax.Array:
    """``residuals`` of a hit state and its return flight."""
    lo, hi = _landing_box(p, hs.ball_pos.dtype)
    land = rf.land
    outside = jnp.maximum(lo - land, 0.0) + jnp.maximum(land - hi, 0.0)  # one side at most is non-zero
    return jnp.concatenate([jnp.sqrt(2.0 * ALPHA_HIT) * _hit_residual(hs, p), jnp.sqrt(2.0 * ALPHA_LAND) * outside])


def equalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """The hitting condition (42) at its centre: 3 residuals, m."""
    return _hit_residual(hit_state(x, p), p)


def inequalities(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """Landing set (47–49), net set (44–46), landing after the net, and joint limits; ≤ 0 when met."""
    return vectors(x, p)[2]


def _task_inequalities(rf: _Return, p: StrikeProblem) -> jax.Array:
    """The landing set, the net set, landing after the net, and landing at all, scaled by ``TASK_SCALE``."""
    t = p.params.table
    dtype = rf.land.dtype
    edge, net_line, clearance = margins(p, dtype)
    lo, hi = _landing_box(p, dtype, edge, net_line)
    land = rf.land
    net_z = rf.net_z - t.z
    r = p.params.ball.ball_radius
    task = jnp.concatenate(
        [
            lo - land,
            land - hi,
            jnp.stack(
                [
                    t.net_height + r + clearance - net_z,  # above the net (44–45)
                    net_z - t.wall_height,  # below the wall (46)
                    rf.net_time - rf.land_time + 0.02,  # crosses the net before it lands
                    0.5 - rf.landed,  # lands within the horizon at all
                ]
            ),
        ]
    )
    return TASK_SCALE * task


TASKS = 8
"""Rows of ``inequalities`` before the joint limits (the landing and net sets)."""


def lagrangian_hessian(x: jax.Array, p: StrikeProblem, w_eq: jax.Array, w_in: jax.Array) -> jax.Array:
    """∇²ₓ[(55) + w_eqᵀ(42) + w_inᵀ(44–49, 57–58)] exactly, the solver's ``lagrangian_hessian`` (15, 15).

    The effort and the joint limits joint by joint (``strike.joint_hessian``). The penalties (50), the hitting
    set and the landing and net sets depend on x only through y = (racket centre, normal, velocity, T) (10,)
    — the racket's state of (q_f, q̇_f) and the ball's of T — so by the chain rule their Hessian is
    Jᵀ ∇²_y φ J plus the racket state's own curvature weighted by ∇_y φ: one dense forward-over-reverse
    pass through the return flight over 10 variables instead of 15, with the flight flown once (not once
    per term), and the kinematics' second derivatives in closed form (``kinematics.racket_hit_curvature``).
    """
    q_f, qd_f, T = split(x)
    tab = p.table
    wam = p.params.wam

    def task(y):
        pos, normal, vel, t = y[0:3], y[3:6], y[6:9], y[9]
        b = targets.interpolate(tab.ball_pos, t, tab.dt)
        bv = targets.interpolate(tab.ball_vel, t, tab.dt)
        hs = HitState(pos, normal, vel, b, bv)
        rf = _return_of(hs, p)
        r = _residuals_of(hs, rf, p)
        hit = _hit_residual(hs, p)
        return 0.5 * jnp.dot(r, r) + jnp.dot(w_eq, hit) + jnp.dot(w_in[:TASKS], _task_inequalities(rf, p))

    def racket(x):  # y and, as aux, y again: its value and its Jacobian from one forward pass
        q_f, qd_f, T = split(x)
        pos, normal, vel = kinematics.racket_hit_state(q_f, qd_f, wam)
        y = jnp.concatenate([pos, p.face * normal, vel, jnp.reshape(T, (1,))])
        return y, y

    def grad_aux(y):
        g = jax.grad(task)(y)
        return g, g

    jac, y = jax.jacfwd(racket, has_aux=True)(x)  # (10, 15), (10,)
    hess_y, grad_y = jax.jacfwd(grad_aux, has_aux=True)(y)
    h_qq, h_qqd = kinematics.racket_hit_curvature(q_f, qd_f, wam, grad_y[0:3], p.face * grad_y[3:6], grad_y[6:9])
    limits_part = joint_hessian(x, p, w_in[TASKS:], include_return=True)
    return limits_part + jac.T @ hess_y @ jac + racket_curvature(h_qq, h_qqd)
