"""A strike executed tick by tick, and its outcome: the one copy of the strike's execution and judging.

The closed loop (``ttjax.sim.loop``), the rollout calibration (``ttjax.estimation.rollout``) and the planner's
checker (``ttjax.planning.verify``) all fly the ball and find the racket contact with
``ttjax.physics.events.ball_tick`` (RK4 of the flight (9) with the table rebound (10–13), net and floor found
inside the tick, then the racket contact (14–16) where the ball reaches the moving face, the contact set
(42)), so a plan executed by the checker and by the simulator meets the same ball (docs/models.md). RK4 at
2 ms is within micrometres of the exact flight over a second; the papers' symplectic Euler ([K18] eq. 1) is
centimetres away at the bounce, which the planner's models do not share. Here:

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
from ttjax.physics import kinematics
from ttjax.physics.ball import court_side
from ttjax.physics.events import Event, Flight, Hit, Racket, ball_tick, empty_flight, flight_tick
from ttjax.physics.predict import legal_incoming, net_hit, predict

__all__ = [
    "Execution",
    "Outcome",
    "outcome_name",
    "racket_of",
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


def racket_of(q: jax.Array, qd: jax.Array, wam: WAMParams) -> Racket:
    """The ``Racket`` of joint state (q, q̇) (..., 7) (``ttjax.physics.kinematics.racket_state``)."""
    rs = kinematics.racket_state(q, qd, wam)
    return Racket(rs.pos, rs.normal, rs.vel)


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
        return flight_tick(fl, t + k * dt, spin, params, dt), k + 1

    return jax.lax.while_loop(pending, body, (flight, jnp.zeros((), jnp.int32)))[0]


class Execution(NamedTuple):
    """A strike executed against sampled racket states: the final flight (events of the return after a
    hit), whether the racket hit, and the impact."""

    flight: Flight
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
    net, or it is already over the robot's half moving towards the robot (``ttjax.physics.predict.legal_incoming``)."""
    pred = predict(pos, vel, spin, params, dt=0.002, horizon=horizon, integrator="rk4")
    legal = legal_incoming(pred, params.table)
    return legal & ~(pred.net_hit & (pred.net.time <= pred.table.time))


def classify(valid: jax.Array, hit: jax.Array, net: Event, landing: Event, params: Params):
    """``Outcome`` code (int32, shape of ``valid``).

    Args:
      valid: the incoming ball may be struck (``incoming_valid``) (...,).
      hit: the racket met the ball (...,).
      net: first net-plane crossing after the hit; landing: first downward crossing of the table-top
        plane z_T + r_B after the hit (``ttjax.physics.events.Event``, batch (...)).
      params: the true setup (table, net geometry).
    """
    met_net = net_hit(net, params) & (~landing.occurred | (net.time <= landing.time))
    legal = (
        landing.occurred
        & (court_side(landing.pos, params.table) == -1)
        & net.occurred
        & (net.time < landing.time)
        & ~met_net
    )
    code = jnp.where(legal, Outcome.RETURNED, Outcome.OUT)
    code = jnp.where(met_net, Outcome.NET, code)
    code = jnp.where(hit, code, Outcome.MISSED)
    return jnp.where(valid, code, Outcome.INVALID).astype(jnp.int32)
