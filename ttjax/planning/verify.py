"""Kinematic verification of a plan: execute it, find the racket–ball contact, fly the return, classify.

The planned joint trajectory is executed perfectly (``plan.evaluate``, or with ``movement="four_stage"`` [M11]'s
four quintic stages through the plan's hitting state, ``ttjax.planning.players.vhp_stages``; the racket from ``ttjax.physics.kinematics``
every 2 ms) against the incoming ball with exactly the simulator's ball and contact physics
(``ttjax.physics.contact``: RK4 of the flight (9) with the in-step table, net and floor events (10–13), the racket
contact (14–16) where the ball's signed distance to the moving face crosses r_B inside a tick and the contact
set (42) holds), and the return is flown on until it lands. So a plan executed here and in the closed loop
(kinematic arm, true ball, the same planning instant) has the same outcome: missed, net, out or returned.
Joint limits are checked at every 2 ms sample of strike and return (not only at the extrema candidates).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params
from ttjax.physics import contact
from ttjax.physics.contact import Outcome, outcome_name
from ttjax.planning.limits import within_limits
from ttjax.planning.players.vhp_stages import MOVEMENTS, evaluate_movement
from ttjax.planning.types import Plan

__all__ = ["Outcome", "Verification", "verify_plan", "outcome_name"]


class Verification(NamedTuple):
    """Per-ball verification result (batch shape ``...``).

    Attributes:
      outcome: ``Outcome`` code, int32.
      hit_time: time of the racket contact from the plan's start, s (the horizon if none).
      offset: in-plane distance of the ball centre from the racket centre at contact, m (inf if none).
      vel_out: outgoing ball velocity (..., 3).
      landing: landing point of the return on the table-top plane (..., 3).
      net_height: height of the return above the table top where it crosses the net plane, m.
      limits_ok: joint positions, speeds and accelerations within limits at every sample.
    """

    outcome: jax.Array
    hit_time: jax.Array
    offset: jax.Array
    vel_out: jax.Array
    landing: jax.Array
    net_height: jax.Array
    limits_ok: jax.Array


def _verify_one(
    plan: Plan, ball_pos, ball_vel, spin, params: Params, dt: float, horizon: float, movement: str
) -> Verification:
    n = int(round(horizon / dt))
    t = jnp.arange(n + 1, dtype=plan.T.dtype) * dt
    q, qd, qdd = evaluate_movement(plan, t, movement)
    ex = contact.execute(ball_pos, ball_vel, spin, contact.racket_of(q, qd, params.wam), params, dt)
    valid = contact.incoming_valid(ball_pos, ball_vel, spin, params, horizon)
    hit, impact, landing, net = ex.hit, ex.impact, ex.flight.table, ex.flight.net
    outcome = contact.classify(valid, hit, net, landing, params)

    wam = params.wam
    in_time = (t <= plan.T + plan.T_rest)[:, None]
    limits_ok = jnp.all(~in_time[:, 0] | within_limits(q, qd, qdd, wam, 1e-6))
    return Verification(
        outcome=outcome,
        hit_time=jnp.where(hit, impact.time, horizon),
        offset=jnp.where(hit, impact.offset, jnp.inf),
        vel_out=jnp.where(hit, impact.vel_out, 0.0),
        landing=jnp.where(hit & landing.occurred, landing.pos, 0.0),
        net_height=jnp.where(hit & net.occurred, net.pos[2] - params.table.z, 0.0),
        limits_ok=limits_ok,
    )


@partial(jax.jit, static_argnames=("dt", "horizon", "movement"))
def _verify_flat(plan: Plan, ball_pos, ball_vel, spin, params: Params, *, dt, horizon, movement) -> Verification:
    one = lambda p, x, v, w: _verify_one(p, x, v, w, params, dt, horizon, movement)
    return jax.vmap(one)(plan, ball_pos, ball_vel, spin)


def verify_plan(
    plan: Plan,
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array | None = None,
    params: Params | None = None,
    *,
    dt: float = 0.002,
    horizon: float = 2.0,
    movement: str = "plan",
) -> Verification:
    """Execute ``plan`` kinematically against the ball and classify the outcome (batched over plan's shape).

    ``ball_pos``/``ball_vel``/``spin`` are the *true* ball state at the plan's start (..., 3). ``horizon``
    must cover the strike and the return (T + T_rest); 2.0 s does for the default planner. Every plan is
    executed whatever its status: a ball counts as NOT_VALID only if it may not be struck
    (``ttjax.physics.contact.incoming_valid``: no legal bounce on the robot's court ahead, nor already past one), so
    an unreachable ball is MISSED. ``movement``: "plan" executes ``Plan.evaluate``; "four_stage" the four
    quintic stages of [M11] §III-A through the plan's hitting state (``vhp_stages.evaluate_movement``), whose
    joint limits ``limits_ok`` then reports.
    """
    if movement not in MOVEMENTS:
        raise ValueError(f"movement: expected one of {', '.join(map(repr, MOVEMENTS))}, got {movement!r}")
    params = Params() if params is None else params
    batch = tuple(plan.T.shape)
    n = 1
    for d in batch:
        n *= d
    flat3 = lambda a: jnp.broadcast_to(jnp.asarray(a, plan.T.dtype), batch + (3,)).reshape(n, 3)
    spin = jnp.zeros(3) if spin is None else spin
    flat_plan = jax.tree.map(
        lambda a: jnp.reshape(a, (n,) + jnp.shape(a)[len(batch) :]), plan._replace(multipliers=None)
    )
    out = _verify_flat(
        flat_plan, flat3(ball_pos), flat3(ball_vel), flat3(spin), params, dt=dt, horizon=horizon, movement=movement
    )
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), out)
