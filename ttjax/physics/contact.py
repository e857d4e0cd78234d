"""A ball against a moving racket, tick by tick: the one copy of the strike's execution.

The closed loop (``ttjax.sim.loop``), the rollout calibration (``ttjax.estimation.rollout``) and the planner's
checker (``ttjax.planning.verify``) all fly the ball and find the racket contact with the functions here, so a plan
executed by the checker and by the simulator meets the same ball (SCIENCE.md §2):

* ``ball_tick``: one control tick of the ball — classical RK4 of the flight (9) with the table rebound
  (10–13), net and floor found inside the tick (the in-step events of ``ttjax.physics.ball``), then the racket contact
  (14–16) where the ball reaches the moving face (``racket_crossing``, the contact set (42)), the rest of the
  tick flown after it. RK4 at 2 ms is within micrometres of the exact flight over a second; the papers'
  symplectic Euler ([K18] eq. 1) is centimetres away at the bounce, which the planner's models do not share.
* ``fly_on``: after the strike, the ball flown on (no racket) until its return lands or rests on the floor,
  so a late, high return is classified by where it lands, not by when a rollout happens to end.
* ``execute``: a whole strike against sampled racket states (``scan`` of ``ball_tick``, then ``fly_on``).
* ``incoming_valid`` and ``classify``: whether a ball may be struck, and the ``Outcome`` of a trial.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params, WAMParams
from ttjax.physics import ball as ballmod
from ttjax.physics import kinematics

__all__ = [
    "Racket",
    "Hit",
    "BallTick",
    "Execution",
    "Outcome",
    "outcome_name",
    "racket_of",
    "empty_flight",
    "free_tick",
    "racket_crossing",
    "ball_tick",
    "fly_on",
    "execute",
    "incoming_valid",
    "classify",
    "RETURN_HORIZON",
]

RETURN_HORIZON = 3.0
"""Longest flight after the strike that ``fly_on`` waits for a landing, s (a return lands within ≈ 1.5 s)."""


class Outcome(enum.IntEnum):
    """Result of a strike ([K18] §7 counts returned balls; [M11] hits and returns). Stable integer codes
    (written to result files)."""

    INVALID = 0  # the incoming ball has no legal bounce on the robot's court: not counted against a player
    NOT_VALID = 0  # alias of INVALID
    MISSED = 1  # legal ball, the racket never met it
    NET = 2  # hit, but the return met the net
    OUT = 3  # hit, but the return did not land on the opponent's court over the net
    RETURNED = 4  # hit and landed on the opponent's court after crossing above the net


def outcome_name(code: int) -> str:
    """Lower-case name of an ``Outcome`` code."""
    return Outcome(int(code)).name.lower()


class Racket(NamedTuple):
    """Racket centre (..., 3) m, unit normal (..., 3) and centre velocity (..., 3) m/s."""

    pos: jax.Array
    normal: jax.Array
    vel: jax.Array


class Hit(NamedTuple):
    """The racket impact: time (s), lateral racket–ball offset (m), ball position, velocity in / out, racket
    velocity and the normal facing the ball."""

    time: jax.Array
    offset: jax.Array
    pos: jax.Array
    vel_in: jax.Array
    vel_out: jax.Array
    racket_vel: jax.Array
    racket_normal: jax.Array


def racket_of(q: jax.Array, qd: jax.Array, wam: WAMParams) -> Racket:
    """The ``Racket`` of joint state (q, q̇) (..., 7) (``ttjax.physics.kinematics.racket_state``)."""
    rs = kinematics.racket_state(q, qd, wam)
    return Racket(rs.pos, rs.normal, rs.vel)


empty_flight = ballmod.empty_flight
"""A ball in flight at (pos, vel) (3,) with no events yet (``ttjax.physics.ball.empty_flight``)."""

free_tick = ballmod.flight_tick
"""One tick of the ball without the racket (``ttjax.physics.ball.flight_tick``)."""


def racket_crossing(b0, b1, v0, v1, r0: Racket, r1: Racket, radius_ball, radius_racket):
    """Ball reaching the racket face during a tick: (contact, τ ∈ [0, 1], side ±1, lateral offset, ball
    position, normal and ball velocity at τ).

    The signed distance f = nᵀ(b − r) is interpolated linearly between the tick's ends; the ball touches the
    face from its side s = sign f₀ where s·f − r_B changes sign, and the contact set (42) then requires
    ‖P⊥(b − r)‖ ≤ r_R at that instant. Either face may hit: (14–16) depend on the normal's sign only through
    the spin term, where the normal facing the ball (s·n) is the physical one.
    """
    f0 = jnp.dot(r0.normal, b0 - r0.pos)
    f1 = jnp.dot(r1.normal, b1 - r1.pos)
    side = jnp.where(f0 >= 0, 1.0, -1.0)
    g0, g1 = side * f0 - radius_ball, side * f1 - radius_ball
    crosses = (g0 > 0) & (g1 <= 0)
    tau = jnp.clip(g0 / jnp.where(crosses, g0 - g1, 1.0), 0.0, 1.0)
    b = b0 + tau * (b1 - b0)
    r = r0.pos + tau * (r1.pos - r0.pos)
    n = r0.normal + tau * (r1.normal - r0.normal)
    n = n / jnp.linalg.norm(n)
    d = b - r
    lateral = jnp.linalg.norm(d - jnp.dot(d, n) * n)
    return crosses & (lateral <= radius_racket), tau, side, lateral, b, n, v0 + tau * (v1 - v0)


class BallTick(NamedTuple):
    """One tick of the ball: the flight after it, whether the racket struck it, whether the tick holds an
    event (bounce, landing or contact: a kink of the path), the position the ball would have reached without
    the contact, and the impact (meaningful where ``contact``)."""

    flight: object  # ttjax.physics.ball._Flight
    contact: jax.Array
    kink: jax.Array
    before_contact: jax.Array
    impact: Hit


def ball_tick(flight, hit, t, spin, r0: Racket, r1: Racket, racket_ok, params: Params, dt: float) -> BallTick:
    """One control tick of the ball (one trial): RK4 of (9) with the table rebound (10–13), net and floor
    inside the tick (``ttjax.physics.ball``'s in-step events), then the racket contact (14–16) where the ball reaches
    the face moving from ``r0`` to ``r1`` (``racket_crossing``, the contact set (42)) — once per trial
    (``hit``) and only where ``racket_ok`` — with the rest of the tick flown after it.

    After a contact the flight's events are cleared, so they then describe the return (net, landing).
    """
    ball = params.ball
    fl1 = free_tick(flight, t, spin, params, dt)
    touch, frac, side, lateral, b_c, n_c, v_c = racket_crossing(
        flight.pos, fl1.pos, flight.vel, fl1.vel, r0, r1, ball.ball_radius, ball.racket_radius
    )
    contact = touch & ~hit & flight.active & racket_ok
    v_r = r0.vel + frac * (r1.vel - r0.vel)
    n_eff = side * n_c
    v_out = ballmod.racket_contact(v_c, spin, v_r, n_eff, ball)
    b_after, v_after = ballmod.step_rk4(b_c, v_out, spin, (1.0 - frac) * dt, ball)
    cleared = empty_flight(b_after, v_after)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(contact, a, b), cleared, fl1)
    new = new._replace(bounces=fl1.bounces)
    kink = (fl1.bounces != flight.bounces) | (flight.active & ~fl1.active) | contact
    return BallTick(new, contact, kink, fl1.pos, Hit(t + frac * dt, lateral, b_c, v_c, v_out, v_r, n_eff))


def fly_on(flight, hit, t, spin, params: Params, dt: float, horizon: float = RETURN_HORIZON):
    """Fly a struck ball on from time ``t`` with ``ball_tick``'s physics (no racket) until its return has
    landed (the first table-top crossing after the hit) or rests on the floor, at most ``horizon`` s.
    Unstruck balls are returned as they are. One trial; under ``vmap`` the loop runs until all are done."""
    n_max = int(round(horizon / dt))

    def pending(c):
        fl, k = c
        return hit & fl.active & ~fl.table.occurred & (k < n_max)

    def body(c):
        fl, k = c
        return free_tick(fl, t + k * dt, spin, params, dt), k + 1

    return jax.lax.while_loop(pending, body, (flight, jnp.zeros((), jnp.int32)))[0]


class Execution(NamedTuple):
    """A strike executed against sampled racket states: the final flight (events of the return after a
    hit), whether the racket hit, and the impact."""

    flight: object  # ttjax.physics.ball._Flight
    hit: jax.Array
    impact: Hit


def execute(pos, vel, spin, racket: Racket, params: Params, dt: float) -> Execution:
    """The ball from (pos, vel) (3,) at time 0 against the racket sampled at times k·dt (K+1, ...) — the
    racket moves linearly in between (``ball_tick``) — then ``fly_on`` until the return lands (one trial)."""
    n_ticks = racket.pos.shape[0] - 1
    nan, nan3 = jnp.full((), jnp.nan, pos.dtype), jnp.full((3,), jnp.nan, pos.dtype)
    init = (empty_flight(pos, vel), jnp.zeros((), bool), Hit(nan, nan, nan3, nan3, nan3, nan3, nan3))
    rk = lambda k: jax.tree.map(lambda a: a[k], racket)

    def body(carry, k):
        flight, hit, impact = carry
        tick = ball_tick(flight, hit, k * dt, spin, rk(k), rk(k + 1), True, params, dt)
        impact = jax.tree.map(lambda a, b: jnp.where(tick.contact, a, b), tick.impact, impact)
        return (tick.flight, hit | tick.contact, impact), None

    (flight, hit, impact), _ = jax.lax.scan(body, init, jnp.arange(n_ticks))
    flight = fly_on(flight, hit, n_ticks * dt, spin, params, dt)
    return Execution(flight, hit, impact)


def incoming_valid(pos, vel, spin, params: Params, horizon: float) -> jax.Array:
    """Whether a ball, left alone, may be struck: it bounces first on the robot's court without meeting the
    net, or it is already over the robot's half moving towards the robot (``ttjax.physics.ball.legal_incoming``)."""
    pred = ballmod.predict(pos, vel, spin, params, dt=0.002, horizon=horizon, integrator="rk4")
    legal = ballmod.legal_incoming(pred, params.table)
    return legal & ~(pred.net_hit & (pred.net.time <= pred.table.time))


def classify(valid: jax.Array, hit: jax.Array, net: ballmod.Event, landing: ballmod.Event, params: Params):
    """``Outcome`` code (int32, shape of ``valid``).

    Args:
      valid: the incoming ball may be struck (``incoming_valid``) (...,).
      hit: the racket met the ball (...,).
      net: first net-plane crossing after the hit; landing: first downward crossing of the table-top
        plane z_T + r_B after the hit (``ball.Event``, batch (...)).
      params: the true setup (table, net geometry).
    """
    table, r = params.table, params.ball.ball_radius
    met_net = (
        net.occurred
        & (net.pos[..., 2] < table.z + table.net_height + r)
        & (jnp.abs(net.pos[..., 0] - table.x_center) <= 0.5 * table.width + table.net_overhang + r)
        & (~landing.occurred | (net.time <= landing.time))
    )
    legal = (
        landing.occurred
        & (ballmod.court_side(landing.pos, table) == -1)
        & net.occurred
        & (net.time < landing.time)
        & ~met_net
    )
    code = jnp.where(legal, Outcome.RETURNED, Outcome.OUT)
    code = jnp.where(met_net, Outcome.NET, code)
    code = jnp.where(hit, code, Outcome.MISSED)
    return jnp.where(valid, code, Outcome.INVALID).astype(jnp.int32)
