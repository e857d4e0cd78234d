"""Events inside an integration step: the one copy of event location and of the racket contact in a tick.

Every user of the ball models that needs an event between two integration steps finds it here: the
predictor (``ttjax.physics.predict``), the filter's transition (``ttjax.physics.transition``), the
simulator's ball tick (``ttjax.sim.loop``), the planner's checker (``ttjax.planning.verify``) and the rollout
calibration (``ttjax.estimation.rollout``).

* The crossing time of an event function f (height above the table top, distance to the net plane or the
  racket face) inside a step is the root of the cubic Hermite interpolant of the step's end values and
  slopes (``hermite``), started from the secant root and refined by Newton's method (``event_root``), so
  event times and places are smooth functions of the initial state (no ``where`` cliffs); the state at the
  event is that interpolant too (``interpolate``).
* ``flight_step``: one step of the flight (9) with the table rebound (10–13) split inside the step (fly to
  the contact, rebound, fly the rest), the net-plane crossing and the floor contact (the ball rests there).
* ``racket_crossing`` / ``ball_tick``: the simulator's tick — ``flight_tick`` (RK4) and then the racket
  contact (14–16) where the ball reaches the moving face inside the tick and the contact set (42) holds.

Frame and units: docs/frame.md (SI).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params
from ttjax.physics.ball import on_table, racket_contact, step_rk4, table_rebound

__all__ = [
    "hermite",
    "hermite_slope",
    "nonzero",
    "secant_root",
    "event_root",
    "interpolate",
    "crosses_table_plane",
    "table_crossing",
    "Event",
    "empty_event",
    "record_event",
    "Flight",
    "flight_step",
    "empty_flight",
    "flight_tick",
    "Racket",
    "Hit",
    "racket_crossing",
    "BallTick",
    "ball_tick",
]


# Location of an event inside a step --------------------------------------------------------------------


def hermite(p0, p1, m0, m1, tau):
    """Cubic Hermite interpolant on [0, 1]: values p0, p1 and derivatives m0, m1 (per unit τ), at τ.

    Plain arithmetic: works on JAX and NumPy arrays alike (broadcasting ``tau`` against the values).
    """
    t2, t3 = tau * tau, tau * tau * tau
    return (2 * t3 - 3 * t2 + 1) * p0 + (t3 - 2 * t2 + tau) * m0 + (-2 * t3 + 3 * t2) * p1 + (t3 - t2) * m1


def hermite_slope(p0, p1, m0, m1, tau):
    """Derivative d/dτ of ``hermite`` (per unit τ)."""
    t2 = tau * tau
    return (6 * t2 - 6 * tau) * p0 + (3 * t2 - 4 * tau + 1) * m0 + (-6 * t2 + 6 * tau) * p1 + (3 * t2 - 2 * tau) * m1


def nonzero(den):
    """A denominator that is never zero (1 where |den| ≤ 1e-300; its value only matters where the caller
    uses it)."""
    return jnp.where(jnp.abs(den) > 1e-300, den, 1.0)


def secant_root(f0, f1, crosses=None):
    """τ ∈ [0, 1] where the straight line through (0, f0) and (1, f1) crosses zero (clipped).

    ``crosses`` (optional, bool): where False the denominator is replaced by 1 (τ = clip(f0)), else by
    ``nonzero``; either way τ only matters where f changes sign.
    """
    den = f0 - f1
    return jnp.clip(f0 / (nonzero(den) if crosses is None else jnp.where(crosses, den, 1.0)), 0.0, 1.0)


def event_root(f0, f1, m0, m1, newton_steps: int = 3):
    """τ ∈ [0, 1] where the cubic Hermite interpolant of f (values f0, f1, slopes m0, m1 per unit τ) vanishes.

    The secant root refined by ``newton_steps`` (static) Newton steps, each clipped to [0, 1], so τ is a
    smooth function of the step's end states (its derivative is that of the interpolant's root, by the
    implicit function theorem). Fewer steps: fewer operations (XLA compile time grows with their count).
    """
    tau = secant_root(f0, f1)
    for _ in range(newton_steps):
        slope = hermite_slope(f0, f1, m0, m1, tau)
        tau = jnp.clip(tau - hermite(f0, f1, m0, m1, tau) / nonzero(slope), 0.0, 1.0)
    return tau


def interpolate(x0, v0, x1, v1, dt, tau):
    """State at fraction τ (...,) of a step of length dt from (x0, v0) to (x1, v1) (..., 3): the position by
    the cubic Hermite of the step, the velocity linearly."""
    t = tau[..., None]
    dtv = jnp.asarray(dt)[..., None]
    pos = hermite(x0, x1, v0 * dtv, v1 * dtv, t)
    vel = v0 + t * (v1 - v0)
    return pos, vel


def crosses_table_plane(x0, x1, params: Params):
    """Whether a step from x0 to x1 crosses the table-top plane z = z_T + r_B downwards, (...,) bool."""
    top = params.table.z + params.ball.ball_radius
    return (x0[..., 2] - top > 0) & (x1[..., 2] - top <= 0)


def table_crossing(x0, v0, x1, v1, dt, params: Params, newton_steps: int = 3):
    """Downward crossing of the table-top plane z = z_T + r_B inside a step (anywhere, on or off the table).

    Returns (crosses (...,) bool, τ (...,), position and velocity (..., 3) at the crossing).
    """
    top = params.table.z + params.ball.ball_radius
    f0, f1 = x0[..., 2] - top, x1[..., 2] - top
    tau = event_root(f0, f1, v0[..., 2] * dt, v1[..., 2] * dt, newton_steps)
    xc, vc = interpolate(x0, v0, x1, v1, dt, tau)
    return crosses_table_plane(x0, x1, params), tau, xc, vc


# Events along a flight ---------------------------------------------------------------------------------


class Event(NamedTuple):
    """The first occurrence of an event along a flight.

    Attributes:
      occurred: bool (...,); where False, the other fields hold the state at the end of the horizon.
      time: (...,) s from the start of the flight.
      pos: ball position at the event (..., 3).
      vel: ball velocity just before the event (..., 3).
    """

    occurred: jax.Array
    time: jax.Array
    pos: jax.Array
    vel: jax.Array


def record_event(event: Event, happens, time, pos, vel) -> Event:
    """``event`` with (time, pos, vel) recorded where ``happens`` and it had not occurred yet."""
    new = happens & ~event.occurred
    keep = lambda a, b: jnp.where(new.reshape(new.shape + (1,) * (a.ndim - new.ndim)), b, a)
    return Event(event.occurred | happens, keep(event.time, time), keep(event.pos, pos), keep(event.vel, vel))


def empty_event(pos: jax.Array) -> Event:
    """An event that has not occurred, for balls at ``pos`` (..., 3)."""
    batch = pos.shape[:-1]
    return Event(jnp.zeros(batch, bool), jnp.zeros(batch, pos.dtype), pos, jnp.zeros_like(pos))


class Flight(NamedTuple):
    """A ball in flight with its events so far (the state that ``flight_step`` advances; the simulator's
    ``State.flight``).

    Attributes:
      pos, vel: ball position and velocity (..., 3).
      active: False once the ball rests on the floor (...,).
      table: first downward crossing of the table-top plane; net: first crossing of the net plane;
        floor: first floor contact.
      bounces: table bounces so far (...,) int32.
    """

    pos: jax.Array
    vel: jax.Array
    active: jax.Array
    table: Event
    net: Event
    floor: Event
    bounces: jax.Array


def flight_step(
    state: Flight,
    t0,
    spin,
    params: Params,
    dt: float,
    step,
    table_bounce: bool,
    net: bool = True,
    floor: bool = True,
) -> Flight:
    """Advance one step of ``dt`` from time ``t0`` with table bounce, net crossing and floor contact handled
    inside the step.

    ``step`` is an integrator of (9) (``ttjax.physics.ball.step_rk4`` or ``step_symplectic``).
    ``table_bounce`` / ``net`` / ``floor`` (static) switch those events off (their ``Event`` then never
    occurs, the ball flies through the table, the floor does not stop it), for callers that only need the
    path and the table-top crossing. The table's root, rebound (10–13) and rest of the step run only where
    some ball of the step crosses the table-top plane (a ``lax.cond``: one step in a flight's hundred or
    so, the same values; under ``vmap`` it is a select and both sides run).
    """
    ball, table = params.ball, params.table
    x0, v0 = state.pos, state.vel
    x1, v1 = step(x0, v0, spin, dt, ball)

    # Table-top plane: first downward crossing of z = z_T + r_B, anywhere (the "landing" of a flight).
    crosses = state.active & crosses_table_plane(x0, x1, params)

    def table_part(x1, v1):
        _, tau, xc, vc = table_crossing(x0, v0, x1, v1, dt, params)
        hit = crosses & on_table(xc, table)
        event = record_event(state.table, crosses, t0 + tau * dt, xc, vc)
        if table_bounce:
            xb, vb = step(xc, table_rebound(vc, spin, ball), spin, (1.0 - tau) * dt, ball)
            x1 = jnp.where(hit[..., None], xb, x1)
            v1 = jnp.where(hit[..., None], vb, v1)
        return x1, v1, event, hit

    # a step without a crossing leaves the event, the state and the bounce count as they were
    quiet = lambda x1, v1: (x1, v1, state.table, jnp.zeros_like(crosses))
    x1, v1, table_event, hit_table = jax.lax.cond(jnp.any(crosses), table_part, quiet, x1, v1)

    net_event, floor_event, active = state.net, state.floor, state.active
    if net:
        # Net plane y = y_net, crossed in either direction.
        g0, g1 = x0[..., 1] - table.y_net, x1[..., 1] - table.y_net
        crosses_net = state.active & (g0 * g1 <= 0) & (g0 != g1)
        tau_n = event_root(g0, g1, v0[..., 1] * dt, v1[..., 1] * dt)
        xn, vn = interpolate(x0, v0, x1, v1, dt, tau_n)
        net_event = record_event(state.net, crosses_net, t0 + tau_n * dt, xn, vn)

    if floor:
        # Floor: the ball stops there (nothing after it matters for a strike).
        low = table.floor_z + ball.ball_radius
        h0, h1 = x0[..., 2] - low, x1[..., 2] - low
        lands = state.active & (h0 > 0) & (h1 <= 0) & ~hit_table
        tau_f = event_root(h0, h1, v0[..., 2] * dt, v1[..., 2] * dt)
        xf, vf = interpolate(x0, v0, x1, v1, dt, tau_f)
        floor_event = record_event(state.floor, lands, t0 + tau_f * dt, xf, vf)
        x1 = jnp.where(lands[..., None], xf, x1)
        v1 = jnp.where(lands[..., None], 0.0, v1)
        stopped = ~state.active
        x1 = jnp.where(stopped[..., None], x0, x1)
        v1 = jnp.where(stopped[..., None], v0, v1)
        active = state.active & ~lands
    return Flight(x1, v1, active, table_event, net_event, floor_event, state.bounces + hit_table)


def empty_flight(pos: jax.Array, vel: jax.Array) -> Flight:
    """Balls in flight at (pos, vel) (..., 3) with no events yet: the state ``flight_step`` advances."""
    empty = empty_event(pos)
    batch = pos.shape[:-1]
    return Flight(pos, vel, jnp.ones(batch, bool), empty, empty, empty, jnp.zeros(batch, jnp.int32))


def flight_tick(flight: Flight, t, spin, params: Params, dt: float) -> Flight:
    """One step of dt from time t: RK4 of (9) with the table rebound (10–13) split inside the step and the
    net and floor events found inside it (the simulator's ball tick without the racket)."""
    return flight_step(flight, t, spin, params, dt, step_rk4, True)


# The racket inside a tick ------------------------------------------------------------------------------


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


def racket_crossing(b0, b1, v0, v1, r0: Racket, r1: Racket, radius_ball, radius_racket):
    """Ball reaching the racket face during a tick: (contact, τ ∈ [0, 1], side ±1, lateral offset, ball
    position, normal and ball velocity at τ).

    The signed distance f = nᵀ(b − r) is interpolated linearly between the tick's ends (``secant_root``);
    the ball touches the face from its side s = sign f₀ where s·f − r_B changes sign, and the contact set
    (42) then requires ‖P⊥(b − r)‖ ≤ r_R at that instant. Either face may hit: (14–16) depend on the
    normal's sign only through the spin term, where the normal facing the ball (s·n) is the physical one.
    """
    f0 = jnp.dot(r0.normal, b0 - r0.pos)
    f1 = jnp.dot(r1.normal, b1 - r1.pos)
    side = jnp.where(f0 >= 0, 1.0, -1.0)
    g0, g1 = side * f0 - radius_ball, side * f1 - radius_ball
    crosses = (g0 > 0) & (g1 <= 0)
    tau = secant_root(g0, g1, crosses)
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

    flight: Flight
    contact: jax.Array
    kink: jax.Array
    before_contact: jax.Array
    impact: Hit


def ball_tick(flight: Flight, hit, t, spin, r0: Racket, r1: Racket, racket_ok, params: Params, dt: float) -> BallTick:
    """One control tick of the ball (one trial): ``flight_tick`` (RK4 of (9) with the table rebound (10–13),
    net and floor inside the tick), then the racket contact (14–16) where the ball reaches the face moving
    from ``r0`` to ``r1`` (``racket_crossing``, the contact set (42)) — once per trial (``hit``) and only
    where ``racket_ok`` — with the rest of the tick flown after it.

    After a contact the flight's events are cleared, so they then describe the return (net, landing).
    """
    ball = params.ball
    fl1 = flight_tick(flight, t, spin, params, dt)
    touch, frac, side, lateral, b_c, n_c, v_c = racket_crossing(
        flight.pos, fl1.pos, flight.vel, fl1.vel, r0, r1, ball.ball_radius, ball.racket_radius
    )
    contact = touch & ~hit & flight.active & racket_ok
    v_r = r0.vel + frac * (r1.vel - r0.vel)
    n_eff = side * n_c
    v_out = racket_contact(v_c, spin, v_r, n_eff, ball)
    b_after, v_after = step_rk4(b_c, v_out, spin, (1.0 - frac) * dt, ball)
    cleared = empty_flight(b_after, v_after)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(contact, a, b), cleared, fl1)
    new = new._replace(bounces=fl1.bounces)
    kink = (fl1.bounces != flight.bounces) | (flight.active & ~fl1.active) | contact
    return BallTick(new, contact, kink, fl1.pos, Hit(t + frac * dt, lateral, b_c, v_c, v_out, v_r, n_eff))
