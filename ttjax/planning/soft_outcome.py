"""A smooth surrogate of "the ball is returned", differentiable through plan → execution → return flight
(docs/gradients.md#the-outcome).

``ttjax.planning.verify`` executes a plan tick by tick and classifies the outcome (missed, net, out,
returned): a step function of everything upstream. Here the same strike is judged by signed margins, each
positive where the corresponding part of "returned" holds, all smooth in the plan and the ball:

* ``hit``: r_racket − the in-plane distance of the true ball's centre from the racket centre at the
  planned hitting time T (the contact set (42));
* ``net``: height of the return above the net's top (+ r_B) where it crosses the net plane (44–45);
* ``left``, ``right``, ``far``, ``near``: signed distances of the landing point to the opponent court's
  edges and to the net line (47–49).

The true ball at T is the planner's prediction of the true state (``predict.predict``, RK4 every 10 ms
with the table bounce inside the step, interpolated in T like the planner's table); the racket is the
plan's hitting state (``kinematics.racket_hit_state``); the return is the contact model (14–16)
(``ball.racket_contact``) and ``predict.return_events`` (Newton on the flight time). The soft return
probability is Π σ(mᵢ/sᵢ) over the margins with scales s (``SCALES``); ``loss`` is its negative log,
Σ softplus(−mᵢ/sᵢ), which a gradient method drives to positive margins.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import targets
from ttjax.planning.types import Plan

__all__ = ["Margins", "SCALES", "margins", "soft_returned", "loss", "PATH_DT", "HORIZON"]

PATH_DT = 0.01
"""Step of the true ball's prediction, s (the planner's ``PlannerConfig.path_dt``)."""

HORIZON = 1.6
"""Prediction horizon of the true ball from the plan's start, s (the planner's)."""


class Margins(NamedTuple):
    """Signed margins of a strike, m (batch ``...``); all positive where the strike returns the ball."""

    hit: jax.Array
    net: jax.Array
    left: jax.Array
    right: jax.Array
    far: jax.Array
    near: jax.Array


SCALES = Margins(hit=0.02, net=0.05, left=0.1, right=0.1, far=0.1, near=0.1)
"""Widths of the sigmoids of ``soft_returned``, m: a margin of one scale counts as σ(1) ≈ 0.73."""


def _smooth_norm(v: jax.Array, eps: float = 1e-9) -> jax.Array:
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + eps * eps)


def margins(plan: Plan, ball_pos, ball_vel, spin, params: Params) -> Margins:
    """The ``Margins`` of one plan (unbatched; ``vmap`` it) executed against the true ball (ball_pos,
    ball_vel, spin) (3,) at the plan's start."""
    dtype = plan.T.dtype
    pred = predictmod.predict(
        ball_pos, ball_vel, spin, params, dt=PATH_DT, horizon=HORIZON, integrator="rk4", events="table"
    )
    dt = jnp.asarray(PATH_DT, dtype)
    b = targets.interpolate(pred.pos, plan.T, dt)
    bv = targets.interpolate(pred.vel, plan.T, dt)
    pos, normal, vel = kinematics.racket_hit_state(plan.q_f, plan.qd_f, params.wam)
    normal = plan.face * normal
    d = b - pos
    in_plane = d - jnp.dot(d, normal) * normal
    hit = params.ball.racket_radius - _smooth_norm(in_plane)
    vel_out = ballmod.racket_contact(bv, spin, vel, normal, params.ball)
    rf = predictmod.return_events(b, vel_out, spin, params)
    t = params.table
    x, y = rf.landing.pos[0], rf.landing.pos[1]
    half = 0.5 * t.width
    net = rf.net.pos[2] - (t.z + t.net_height + params.ball.ball_radius)
    return Margins(
        hit=hit,
        net=net,
        left=x - (t.x_center - half),
        right=(t.x_center + half) - x,
        far=y - t.y_far,
        near=t.y_net - y,
    )


def soft_returned(m: Margins, scales: Margins = SCALES) -> jax.Array:
    """Π σ(mᵢ/sᵢ): a smooth stand-in for the 0/1 "returned" (batch ``...``)."""
    return jnp.exp(-loss(m, scales))


def loss(m: Margins, scales: Margins = SCALES) -> jax.Array:
    """−log ``soft_returned`` = Σ softplus(−mᵢ/sᵢ) (batch ``...``)."""
    terms = jax.tree.map(lambda a, s: jax.nn.softplus(-a / s), m, scales)
    return sum(jax.tree.leaves(terms))
