"""Kinematic verification of a plan: execute it, find the racket–ball contact, fly the return, classify.

The planned joint trajectory is executed perfectly (the racket from ``ttjax.kinematics`` every 2 ms), the
incoming ball follows the ball model, and contact is decided by the hitting set of [K18] eq. (42):
0 ≤ nᵀ(b − r) ≤ r_B and ‖P⊥(b − r)‖ ≤ r_R, tested at whichever step the ball enters the slab in front of the
face. Because ball and racket close in at up to ≈ 10 m/s (2 cm per step, as thick as the slab), entering is
detected as a crossing of nᵀ(b − r) = r_B between two steps and interpolated, so no contact tunnels through.
The return is flown with the same model until it lands; the outcome is missed, net, out, or returned.
Joint limits are checked at every 2 ms sample of strike and return (not only at the extrema candidates).
"""

from __future__ import annotations

import enum
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax import ball as ballmod
from ttjax import kinematics
from ttjax.params import Params
from ttjax.plan_types import Plan

__all__ = ["Outcome", "Verification", "verify_plan", "outcome_name"]


class Outcome(enum.IntEnum):
    """Result of a strike. Stable integer codes (written to result files)."""

    NOT_VALID = 0  # the incoming ball has no legal bounce on the robot's court (or no usable plan)
    MISSED = 1  # the racket never met the ball
    NET = 2  # returned into the net
    OUT = 3  # returned, but it does not land on the opponent's court
    RETURNED = 4  # returned legally: over the net onto the opponent's court


def outcome_name(code: int) -> str:
    return Outcome(int(code)).name.lower()


class Verification(NamedTuple):
    """Per-ball verification result (batch shape ``...``).

    Attributes:
      outcome: ``Outcome`` code, int32.
      hit_time: time of the racket contact from the plan's start, s (the horizon if none).
      offset: in-plane distance of the ball centre from the racket centre at contact, m.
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


def _verify_one(plan: Plan, ball_pos, ball_vel, spin, params: Params, dt: float, horizon: float) -> Verification:
    pred = ballmod.predict(ball_pos, ball_vel, spin, params, dt=dt, horizon=horizon)
    t = pred.t
    q, qd, qdd = plan.evaluate(t)
    state = jax.vmap(lambda a, b: kinematics.racket_state(a, b, params.wam))(q, qd)
    normal = plan.face * state.normal
    rel = pred.pos - state.pos
    d = jnp.sum(rel * normal, axis=-1)
    r_b, r_r = params.ball.ball_radius, params.ball.racket_radius

    # entering the slab 0 ≤ d ≤ r_B from the front, during the strike, before the ball rests on the floor;
    # every step's crossing is interpolated, and only crossings inside the disc count: the racket's plane
    # sweeping past a distant ball is no contact.
    enters = (d[:-1] > r_b) & (d[1:] <= r_b) & (d[1:] >= -r_b) & (t[1:] <= plan.T + 0.1)
    enters = enters & ~(pred.floor.occurred & (t[1:] > pred.floor.time))
    den = d[:-1] - d[1:]
    tau = jnp.clip((d[:-1] - r_b) / jnp.where(den != 0, den, 1.0), 0.0, 1.0)[:, None]
    lerp = lambda a: a[:-1] + tau * (a[1:] - a[:-1])
    b_all, bv_all = lerp(pred.pos), lerp(pred.vel)
    r_all, rv_all = lerp(state.pos), lerp(state.vel)
    n_all = lerp(normal)
    n_all = n_all / jnp.linalg.norm(n_all, axis=-1, keepdims=True)
    rel_all = b_all - r_all
    offsets = jnp.linalg.norm(rel_all - jnp.sum(rel_all * n_all, -1, keepdims=True) * n_all, axis=-1)
    contact = enters & (offsets <= r_r)
    k = jnp.where(jnp.any(contact), jnp.argmax(contact), jnp.argmax(enters))
    any_cross = jnp.any(enters)
    b, bv, rv, n = b_all[k], bv_all[k], rv_all[k], n_all[k]
    offset = jnp.where(jnp.any(contact), offsets[k], jnp.min(jnp.where(enters, offsets, jnp.inf)))
    hit = jnp.any(contact) & pred.bounced
    tau = tau[k, 0]

    vel_out = ballmod.racket_contact(bv, spin, rv, n, params.ball)
    _, landing, net, _, _ = ballmod._fly(b, vel_out, spin, params, dt, int(round(1.5 / dt)), "symplectic", False, False)
    net_hit = ballmod._net_hit(net, params)
    on_court = landing.occurred & (ballmod.court_side(landing.pos, params.table) == -1)
    net_first = net.occurred & (net.time <= landing.time)
    outcome = jnp.where(
        ~pred.bounced | (ballmod.court_side(pred.table.pos, params.table) != 1),
        Outcome.NOT_VALID,
        jnp.where(
            ~hit,
            Outcome.MISSED,
            jnp.where(net_hit & net_first, Outcome.NET, jnp.where(on_court & net_first, Outcome.RETURNED, Outcome.OUT)),
        ),
    ).astype(jnp.int32)

    wam = params.wam
    in_time = (t <= plan.T + plan.T_rest)[:, None]
    limits_ok = jnp.all(
        ~in_time
        | (
            (q >= jnp.asarray(wam.q_min) - 1e-6)
            & (q <= jnp.asarray(wam.q_max) + 1e-6)
            & (jnp.abs(qd) <= jnp.asarray(wam.qd_max) * (1 + 1e-6))
            & (jnp.abs(qdd) <= jnp.asarray(wam.qdd_max) * (1 + 1e-6))
        )
    )
    return Verification(
        outcome=outcome,
        hit_time=jnp.where(hit, t[k] + tau * dt, horizon),
        offset=jnp.where(any_cross, offset, jnp.inf),
        vel_out=jnp.where(hit, vel_out, 0.0),
        landing=jnp.where(hit, landing.pos, 0.0),
        net_height=jnp.where(hit & net.occurred, net.pos[2] - params.table.z, 0.0),
        limits_ok=limits_ok,
    )


@partial(jax.jit, static_argnames=("dt", "horizon"))
def _verify_flat(plan: Plan, ball_pos, ball_vel, spin, params: Params, *, dt: float, horizon: float) -> Verification:
    return jax.vmap(lambda p, x, v, w: _verify_one(p, x, v, w, params, dt, horizon))(plan, ball_pos, ball_vel, spin)


def verify_plan(
    plan: Plan,
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array | None = None,
    params: Params | None = None,
    *,
    dt: float = 0.002,
    horizon: float = 2.0,
) -> Verification:
    """Execute ``plan`` kinematically against the ball and classify the outcome (batched over plan's shape).

    ``ball_pos``/``ball_vel``/``spin`` are the *true* ball state at the plan's start (..., 3). ``horizon``
    must cover the strike and the return (T + T_rest); 2.0 s does for the default planner. Every plan is
    executed whatever its status: a ball counts as NOT_VALID only if it has no legal bounce itself, so an
    unreachable ball is MISSED.
    """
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
    out = _verify_flat(flat_plan, flat3(ball_pos), flat3(ball_vel), flat3(spin), params, dt=dt, horizon=horizon)
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), out)
