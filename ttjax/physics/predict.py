"""Ball prediction over a horizon and the return flight after a racket impact ([K18] §3.1, models (9–16)).

``predict`` integrates a ball over a horizon with events found *inside* the step (``ttjax.physics.events``):
the crossing time is the root of the cubic Hermite interpolant of the step, refined by Newton's method, so
event times and places are smooth functions of the initial state and their gradients are exact for the
discretised model (no ``where`` cliffs). At a table contact the step is split: integrate to the contact,
rebound, integrate the rest of the step. ``return_flight`` strikes the ball with the racket (14–16) and flies
the return until it lands, by Newton's method on the flight time (the Defensive Player's (44–49)).
``legal_incoming``, ``strike_after`` and ``net_hit`` judge predicted flights.

Frame and units: docs/frame.md (SI).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import BallParams, Params, TableParams
from ttjax.physics.ball import Integrator, as_spin, court_side, on_table, racket_contact, step_rk4, stepper
from ttjax.physics.events import Event, empty_flight, flight_step

__all__ = [
    "Prediction",
    "ReturnFlight",
    "predict",
    "fly",
    "net_hit",
    "legal_incoming",
    "strike_after",
    "return_flight",
    "return_events",
    "flight_for",
]

Events = Literal["all", "table"]


def _check_vectors(**arrays) -> None:
    """Raise a ValueError naming the argument whose last axis is not of size 3 (xyz)."""
    for name, a in arrays.items():
        if a is None:
            continue
        shape = jnp.shape(a)
        if len(shape) == 0 or shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., 3) in metres/seconds, got {shape}")


def fly(
    pos,
    vel,
    spin,
    params: Params,
    dt: float,
    n_steps: int,
    integrator: str,
    table_bounce: bool,
    store: bool,
    net: bool = True,
    floor: bool = True,
    unroll: int = 1,
):
    """Fly balls from (pos, vel) (..., 3) for ``n_steps`` steps of ``dt`` with ``events.flight_step``.

    ``integrator`` "symplectic" or "rk4"; ``table_bounce``, ``net``, ``floor`` (static) switch those
    events (see ``flight_step``); ``store``: also return the path; ``unroll`` (static): steps per iteration
    of the loop (the same steps and values; fewer sequential loop iterations, more compiled code). Returns
    (final ``Flight``, table, net and floor ``Event``s — where one did not occur, its fields hold the final
    state at time ``n_steps·dt`` — and the path ((n_steps, ..., 3) positions, velocities) or None).
    """
    step = stepper(integrator)
    _check_vectors(pos=pos, vel=vel, spin=spin)
    dtype = jnp.result_type(pos, vel, float)
    pos, vel = jnp.asarray(pos, dtype), jnp.asarray(vel, dtype)
    pos, vel = jnp.broadcast_arrays(pos, vel)
    spin = as_spin(spin, vel)
    init = empty_flight(pos, vel)

    def body(state, k):
        new = flight_step(state, k * dt, spin, params, dt, step, table_bounce, net, floor)
        return new, ((new.pos, new.vel) if store else None)

    final, path = jax.lax.scan(body, init, jnp.arange(n_steps, dtype=dtype), unroll=unroll)

    def finish(event: Event) -> Event:
        # Events that did not occur report the state at the end of the horizon (never NaN).
        t_end = jnp.full_like(event.time, n_steps * dt)
        occ = event.occurred
        return Event(
            occ,
            jnp.where(occ, event.time, t_end),
            jnp.where(occ[..., None], event.pos, final.pos),
            jnp.where(occ[..., None], event.vel, final.vel),
        )

    return final, finish(final.table), finish(final.net), finish(final.floor), path


def _n_steps(horizon: float, dt: float) -> int:
    if not dt > 0:
        raise ValueError(f"dt: must be positive, got {dt}")
    if not horizon > 0:
        raise ValueError(f"horizon: must be positive, got {horizon}")
    return max(1, int(round(horizon / dt)))


# Public prediction API ---------------------------------------------------------------------------------


class Prediction(NamedTuple):
    """A predicted ball flight sampled every ``dt``.

    Attributes:
      t: sample times (N+1,), s, starting at 0.
      pos, vel: ball positions and velocities (..., N+1, 3).
      table: first downward crossing of the table-top plane z = z_T + r_B (on or off the table).
      bounced: whether that crossing was over the table (a bounce) (...,).
      net: first crossing of the net plane y = y_net; ``net.pos[..., 2]`` is the crossing height.
      net_hit: whether the ball met the net there (below its top, within its span) (...,).
      floor: first floor contact; the ball rests there afterwards.
      bounces: number of table bounces within the horizon (...,).
    """

    t: jax.Array
    pos: jax.Array
    vel: jax.Array
    table: Event
    bounced: jax.Array
    net: Event
    net_hit: jax.Array
    floor: Event
    bounces: jax.Array


def legal_incoming(pred: Prediction, table: TableParams) -> jax.Array:
    """Whether a predicted incoming ball may be struck: it bounces on the robot's court, or it is already
    over the robot's half moving towards the robot without a further bounce (it bounced before the
    prediction started — the case of every re-plan after the bounce). A ball seen over the robot's half
    that goes long without bouncing is also accepted; the rules, not the planner, judge that one."""
    bounces_here = pred.bounced & (court_side(pred.table.pos, table) == 1)
    p0, v0 = pred.pos[..., 0, :], pred.vel[..., 0, :]
    past_bounce = ~pred.bounced & (p0[..., 1] > table.y_net) & (v0[..., 1] > 0)
    return bounces_here | past_bounce


def strike_after(pred: Prediction) -> jax.Array:
    """Time from which a predicted ball may be struck: its bounce, or 0 when the prediction holds no bounce
    (``pred.table`` also records a crossing of the table-top plane off the table, which is not one)."""
    return jnp.where(pred.bounced, pred.table.time, jnp.zeros_like(pred.table.time))


def net_hit(net: Event, params: Params) -> jax.Array:
    """Whether a ball met the net at its net-plane crossing ``net``: below the net's top and within its
    span (the ball's radius included) (...,)."""
    table, r = params.table, params.ball.ball_radius
    below_top = net.pos[..., 2] < table.z + table.net_height + r
    within = jnp.abs(net.pos[..., 0] - table.x_center) <= 0.5 * table.width + table.net_overhang + r
    return net.occurred & below_top & within


def predict(
    pos: jax.Array,
    vel: jax.Array,
    spin: jax.Array | None = None,
    params: Params | None = None,
    *,
    dt: float = 0.002,
    horizon: float = 1.0,
    integrator: Integrator = "symplectic",
    events: Events = "all",
    unroll: int = 1,
) -> Prediction:
    """Predict a ball's flight over ``horizon`` seconds, bouncing on the table, with events.

    Args:
      pos, vel: initial ball position (..., 3) m and velocity (..., 3) m/s; leading dimensions broadcast.
      spin: constant spin ω (..., 3) rad/s, or None for none.
      params: setup parameters (defaults: ``Params()``).
      dt: integration step, s (static). horizon: s (static); N = round(horizon / dt) steps.
      integrator: "symplectic" (the papers' choice, eq. 1) or "rk4".
      events: "all" (table, net, floor) or "table": only the table-top crossing and the bounces (10–13);
        then ``net`` and ``floor`` never occur, ``net_hit`` is False and the ball flies through the floor
        plane. The strike planners' fast path: RK4 at 10 ms with "table" agrees with an RK4 integration at
        2 ms to ≈ 0.1 mm and 1e-8 s on the bounce (tested) at a fraction of the cost: the in-step event code
        (root, rebound (10–13), rest of the step) runs only in a step that crosses the table-top plane
        (``events.flight_step``), 0.31 ms for the planner's 160 steps on one core (0.47 ms when every step
        ran it).
      unroll: integration steps per iteration of the loop (static; ``fly``): the same values. The planner's
        single-ball preparation takes 4, one loop iteration costing µs on XLA:CPU: 0.30 → 0.26 ms for its
        160 steps on one core (2026-12-22).
    Returns:
      A ``Prediction``; every field is finite, events that do not happen have ``occurred`` False.
    """
    params = Params() if params is None else params
    n = _n_steps(horizon, dt)
    if events not in ("all", "table"):
        raise ValueError(f"events: unknown {events!r} (expected 'all' or 'table')")
    every = events == "all"
    final, table_ev, net_ev, floor_ev, (path_x, path_v) = fly(
        pos, vel, spin, params, dt, n, integrator, table_bounce=True, store=True, net=every, floor=every, unroll=unroll
    )
    x0 = jnp.broadcast_to(jnp.asarray(pos, final.pos.dtype), final.pos.shape)
    v0 = jnp.broadcast_to(jnp.asarray(vel, final.pos.dtype), final.pos.shape)
    path_x = jnp.concatenate([x0[None], path_x], axis=0)
    path_v = jnp.concatenate([v0[None], path_v], axis=0)
    bounced = table_ev.occurred & on_table(table_ev.pos, params.table)
    return Prediction(
        t=jnp.arange(n + 1, dtype=final.pos.dtype) * dt,
        pos=jnp.moveaxis(path_x, 0, -2),
        vel=jnp.moveaxis(path_v, 0, -2),
        table=table_ev,
        bounced=bounced,
        net=net_ev,
        net_hit=net_hit(net_ev, params),
        floor=floor_ev,
        bounces=final.bounces,
    )


class ReturnFlight(NamedTuple):
    """The ball returned by a racket impact, flown until it lands (no bounce).

    Attributes:
      vel_out: outgoing velocity after the impact (..., 3).
      net: crossing of the net plane; ``net.pos[..., 2] − z_T`` is the clearance above the table top.
      landing: first downward crossing of the table-top plane; ``landing.pos`` is the landing point.
      legal: landed on the opponent's court, having crossed the net above it (...,).
    """

    vel_out: jax.Array
    net: Event
    landing: Event
    legal: jax.Array


def flight_for(pos, vel, spin, duration, ball: BallParams, steps: int):
    """State after flying ``duration`` (...) seconds without an event: ``steps`` RK4 steps of duration/steps."""
    h = duration / steps
    # a rolled loop: compiles (and differentiates) one step instead of ``steps`` copies
    return jax.lax.fori_loop(0, steps, lambda _, s: step_rk4(s[0], s[1], spin, h, ball), (pos, vel))


def _time_to_plane(pos, vel, spin, ball: BallParams, axis, level, t0, steps: int, newton: int):
    """Flight times at which coordinate ``axis`` reaches ``level``: Newton's method on the flight duration.

    Each iterate flies the whole duration with ``steps`` RK4 steps (so the event time is a smooth function
    of the initial state: no step boundaries at all) and corrects by the coordinate's rate, the velocity.
    Several events of one flight at once: ``axis`` a tuple of k static axes, ``level`` and ``t0`` (..., k),
    pos, vel, spin (..., 3); the k flights run side by side in one loop (the same arithmetic, a k-wide
    state: per-op costs, not widths, dominate a small flight). Returns (t (..., k), pos, vel (..., k, 3)).
    """
    pick = jnp.asarray(np.equal.outer(np.asarray(axis), np.arange(3)))  # (k, 3): the event's coordinate
    at = lambda a: jnp.sum(jnp.where(pick, a, 0.0), axis=-1)  # a[..., i, axis[i]], exactly
    wide = lambda a: jnp.broadcast_to(a[..., None, :], (*a.shape[:-1], len(axis), 3))
    pos, vel, spin = wide(pos), wide(vel), wide(spin)
    t = t0
    for _ in range(newton):
        x, v = flight_for(pos, vel, spin, t, ball, steps)
        rate = at(v)
        t = t - (at(x) - level) / jnp.where(jnp.abs(rate) > 1e-6, rate, -1.0)
        t = jnp.clip(t, 1e-3, 5.0)
    x, v = flight_for(pos, vel, spin, t, ball, steps)
    return t, x, v


def return_flight(
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array | None,
    racket_vel: jax.Array,
    racket_normal: jax.Array,
    params: Params | None = None,
    *,
    steps: int = 6,
    newton: int = 3,
) -> ReturnFlight:
    """Strike the ball with the racket and fly the return until it lands: outgoing velocity, net crossing
    and landing point, all smooth and differentiable in every input (the Defensive Player's (44–49)).

    The two events are found by Newton's method on the flight time, started from the drag-free closed
    forms, each iterate integrating (9) over the whole candidate duration with ``steps`` RK4 steps. This is
    cheap (no scan, a few dozen acceleration evaluations), has no step-boundary kinks, and agrees with a
    2 ms integration to well under a millimetre (tested).

    Args:
      ball_pos, ball_vel: ball state at impact (..., 3); spin: (..., 3) or None.
      racket_vel, racket_normal: racket centre velocity and unit normal at impact (..., 3).
      params: setup parameters.
      steps: RK4 steps per flight; newton: Newton iterations per event (static).
    """
    params = Params() if params is None else params
    _check_vectors(ball_pos=ball_pos, ball_vel=ball_vel, racket_vel=racket_vel, racket_normal=racket_normal)
    vel_out = racket_contact(ball_vel, spin, racket_vel, racket_normal, params.ball)
    return return_events(ball_pos, vel_out, spin, params, steps=steps, newton=newton)


def return_events(
    ball_pos: jax.Array,
    vel_out: jax.Array,
    spin: jax.Array | None,
    params: Params | None = None,
    *,
    steps: int = 6,
    newton: int = 3,
) -> ReturnFlight:
    """The flight part of ``return_flight``: net crossing and landing of a ball leaving ``ball_pos`` with
    ``vel_out`` (..., 3), by Newton's method on the flight time (see ``return_flight``)."""
    params = Params() if params is None else params
    table, bp = params.table, params.ball
    ball_pos = jnp.broadcast_to(jnp.asarray(ball_pos, vel_out.dtype), vel_out.shape)
    spin = as_spin(spin, vel_out)
    spin = jnp.broadcast_to(spin, vel_out.shape)
    g = -bp.gravity
    top = table.z + bp.ball_radius

    # net plane: drag-free guess from the y velocity
    vy = vel_out[..., 1]
    heads_net = vy * (table.y_net - ball_pos[..., 1]) > 0
    t_net0 = jnp.where(heads_net, (table.y_net - ball_pos[..., 1]) / jnp.where(heads_net, vy, 1.0), 1.0)

    # table-top plane, descending root of z0 + vz t − g t²/2 = top
    vz, dz = vel_out[..., 2], ball_pos[..., 2] - top
    disc = vz * vz + 2.0 * g * dz
    has_root = disc > 0
    t_land0 = jnp.where(has_root, (vz + jnp.sqrt(jnp.where(has_root, disc, 1.0))) / g, 1.0)

    # both events by one Newton iteration on two flights side by side
    level = jnp.stack([jnp.full_like(t_net0, table.y_net), jnp.full_like(t_land0, top)], -1)
    t, x, v = _time_to_plane(
        ball_pos, vel_out, spin, bp, (1, 2), level, jnp.stack([t_net0, t_land0], -1), steps, newton
    )
    t_net, x_net, v_net = t[..., 0], x[..., 0, :], v[..., 0, :]
    t_land, x_land, v_land = t[..., 1], x[..., 1, :], v[..., 1, :]
    net_ok = heads_net & (jnp.abs(x_net[..., 1] - table.y_net) < 1e-3)
    land_ok = has_root & (jnp.abs(x_land[..., 2] - top) < 1e-3) & (v_land[..., 2] < 0)

    net = Event(net_ok, t_net, x_net, v_net)
    landing = Event(land_ok, t_land, x_land, v_land)
    legal = land_ok & (court_side(x_land, table) == -1) & net_ok & ~net_hit(net, params) & (t_net < t_land)
    return ReturnFlight(vel_out, net, landing, legal)
