"""Ball models of [K18] §3.1: flight with drag and Magnus force, table rebound with spin, racket contact.

All functions are pure JAX, broadcast over leading batch dimensions (positions and velocities have shape
``(..., 3)``), and are differentiable. Frame and units: SCIENCE.md §1 (origin at the WAM base, y along the
table towards the robot, z up; SI).

Model summary (equation numbers of [K18]):

* flight (9): b̈ = g − C_D‖ḃ‖ḃ + C_L ω×ḃ, spin ω constant in flight;
* table rebound (10–13): ḃ_out = A_t ḃ_in + B_t ω with α = μ_t(1+ε_t)|ḃ_z|/‖ḃ_T‖ capped at 2/5 (the ball
  rolls instead of sliding: Nakashima's model), which also makes ‖ḃ_T‖ → 0 harmless;
* racket contact (14–16): ḃ_out = (I − Ā_r)v + Ā_r ḃ_in + R B_r Rᵀ ω with Ā_r = R A_r Rᵀ. Only the racket
  normal n enters, because A_r and B_r are invariant to rotations about the racket's normal:
  Ā_r x = (1−κ)(x − (nᵀx)n) − ε_r(nᵀx)n and R B_r Rᵀ ω = −κ r_R (n × ω).

``predict`` integrates a ball over a horizon with events found *inside* the step: the crossing time is the
root of the cubic Hermite interpolant of the step, refined by Newton's method, so event times and places are
smooth functions of the initial state and their gradients are exact for the discretised model (no
``where`` cliffs). At a table contact the step is split: integrate to the contact, rebound, integrate the
rest of the step.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import BallParams, Params, TableParams

__all__ = [
    "Event",
    "Prediction",
    "ReturnFlight",
    "flight_acceleration",
    "table_rebound",
    "racket_contact",
    "racket_inverse",
    "step_symplectic",
    "step_rk4",
    "predict",
    "return_flight",
    "return_events",
    "flight_for",
    "empty_flight",
    "flight_tick",
    "on_table",
    "court_side",
    "ROLLING_CAP",
]

Integrator = Literal["symplectic", "rk4"]
Events = Literal["all", "table"]

ROLLING_CAP = 0.4
"""Upper bound 2/5 of α in the table rebound (10–13): the ball starts rolling (Nakashima et al.)."""

_TINY = 1e-30  # added under square roots: zero vectors get a zero (not NaN) gradient


def _norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis with a finite gradient at zero."""
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + _TINY)


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    return jnp.sum(a * b, axis=-1)


def _spin_or_zero(spin: jax.Array | None, vel: jax.Array) -> jax.Array:
    return jnp.zeros_like(vel) if spin is None else jnp.asarray(spin, dtype=jnp.result_type(vel))


# Contact and flight models -----------------------------------------------------------------------------


def flight_acceleration(vel: jax.Array, spin: jax.Array | None, ball: BallParams) -> jax.Array:
    """Ball acceleration in flight, [K18] eq. (9).

    Args:
      vel: ball velocity ḃ, (..., 3) m/s.
      spin: angular velocity ω, (..., 3) rad/s (None: no spin).
      ball: model parameters (C_D, C_L, g).
    Returns:
      b̈, (..., 3) m/s².
    """
    spin = _spin_or_zero(spin, vel)
    gravity = jnp.asarray([0.0, 0.0, 1.0], vel.dtype) * ball.gravity  # broadcast, not a scatter: lighter HLO
    drag = -ball.drag * _norm(vel)[..., None] * vel
    magnus = ball.lift * jnp.cross(spin, vel)
    return gravity + drag + magnus


def table_rebound(vel: jax.Array, spin: jax.Array | None, ball: BallParams) -> jax.Array:
    """Outgoing velocity of a table bounce, [K18] eqs. (10–13).

    ḃ_out = A_t ḃ_in + B_t ω with A_t = diag(1−α, 1−α, −ε_t), B_t = [[0, αr, 0], [−αr, 0, 0], [0, 0, 0]],
    α = μ_t(1+ε_t)|ḃ_z| / ‖ḃ_T‖ and ḃ_T = (ḃ_x − r ω_y, ḃ_y + r ω_x) the slip velocity of the contact point.
    Written as ḃ_out,T = ḃ_T,in − α ḃ_T: the friction impulse is min(μ_t(1+ε_t)|ḃ_z|, ⅖‖ḃ_T‖) along the
    slip direction. The cap at α = 2/5 is the rolling regime and keeps ‖ḃ_T‖ → 0 finite and continuous.

    Args:
      vel: incoming velocity (..., 3) m/s; spin: (..., 3) rad/s or None; ball: parameters (μ_t, ε_t, r_B).
    Returns:
      outgoing velocity (..., 3) m/s.
    """
    spin = _spin_or_zero(spin, vel)
    r = ball.ball_radius
    slip = jnp.stack([vel[..., 0] - r * spin[..., 1], vel[..., 1] + r * spin[..., 0]], axis=-1)
    slip_speed = _norm(slip)
    impulse = jnp.minimum(
        ball.table_friction * (1.0 + ball.table_restitution) * jnp.abs(vel[..., 2]), ROLLING_CAP * slip_speed
    )
    tangential = vel[..., :2] - (impulse / slip_speed)[..., None] * slip
    normal = -ball.table_restitution * vel[..., 2]
    return jnp.concatenate([tangential, normal[..., None]], axis=-1)


def racket_contact(
    ball_vel: jax.Array,
    spin: jax.Array | None,
    racket_vel: jax.Array,
    racket_normal: jax.Array,
    ball: BallParams,
) -> jax.Array:
    """Outgoing ball velocity after a racket impact, [K18] eqs. (14–16).

    ḃ_out = (I − Ā_r)v + Ā_r ḃ_in − κ r_R (n × ω), with Ā_r x = (1−κ)(x − (nᵀx)n) − ε_r (nᵀx) n.

    Args:
      ball_vel: incoming ball velocity ḃ_in (..., 3) m/s.
      spin: ball spin ω (..., 3) rad/s or None.
      racket_vel: racket centre velocity v (..., 3) m/s.
      racket_normal: unit racket normal n (..., 3), pointing to the side that hits.
      ball: parameters (κ, ε_r, r_R).
    Returns:
      outgoing ball velocity (..., 3) m/s.
    """
    spin = _spin_or_zero(spin, ball_vel)
    n = racket_normal
    kappa, eps = ball.racket_friction, ball.racket_restitution
    rel = ball_vel - racket_vel  # Ā_r acts on the velocity relative to the racket
    rel_n = _dot(rel, n)[..., None]
    reflected = (1.0 - kappa) * (rel - rel_n * n) - eps * rel_n * n
    return racket_vel + reflected - kappa * ball.racket_radius * jnp.cross(n, spin)


def racket_inverse(
    ball_vel: jax.Array,
    spin: jax.Array | None,
    out_vel: jax.Array,
    ball: BallParams,
    iterations: int = 12,
) -> tuple[jax.Array, jax.Array]:
    """Racket velocity and normal that return the ball with ``out_vel``: the inverse of (16).

    The inverse is underdetermined (6 unknowns, 3 equations); as in [K18] the racket velocity is taken
    along its normal, v = v_n n. Then (16) reads o − (1−κ)i + κ r_R (n × ω) = [(1+ε_r)v_n − (1−κ+ε_r)i_n] n,
    so n is the unit vector of the left side, found by a fixed-point iteration that contracts with factor
    ≈ κ r_R‖ω‖/‖o − (1−κ)i‖ (≈ 0.05 for 3000 rpm), and v_n follows from the normal component. The normal
    points along the velocity change (nᵀ(o − i) > 0), the side of the racket that hits.

    Args:
      ball_vel: incoming ball velocity i (..., 3); spin: ω (..., 3) or None; out_vel: wanted o (..., 3).
      ball: parameters (κ, ε_r, r_R); iterations: fixed-point iterations (12 reach float64 round-off).
    Returns:
      (racket_vel, racket_normal), each (..., 3).
    """
    spin = _spin_or_zero(spin, ball_vel)
    kappa, eps = ball.racket_friction, ball.racket_restitution
    base = out_vel - (1.0 - kappa) * ball_vel
    change = out_vel - ball_vel

    def orient(d):
        n = d / _norm(d)[..., None]
        return jnp.where((_dot(n, change) < 0)[..., None], -n, n)

    def body(_, n):
        return orient(base + kappa * ball.racket_radius * jnp.cross(n, spin))

    n = jax.lax.fori_loop(0, iterations, body, orient(base))
    d_n = _dot(base + kappa * ball.racket_radius * jnp.cross(n, spin), n)
    v_n = (d_n + (1.0 - kappa + eps) * _dot(ball_vel, n)) / (1.0 + eps)
    return v_n[..., None] * n, n


# Integrators -------------------------------------------------------------------------------------------


def step_symplectic(
    pos: jax.Array, vel: jax.Array, spin: jax.Array | None, dt: jax.Array | float, ball: BallParams
) -> tuple[jax.Array, jax.Array]:
    """One symplectic (semi-implicit) Euler step of (9), the integrator of both papers ([K18] eq. 1).

    ḃ' = ḃ + b̈(ḃ) dt, b' = b + ḃ' dt. ``dt`` may be an array broadcasting against the batch.
    """
    dt = jnp.asarray(dt)[..., None]
    vel = vel + flight_acceleration(vel, spin, ball) * dt
    return pos + vel * dt, vel


def step_rk4(
    pos: jax.Array, vel: jax.Array, spin: jax.Array | None, dt: jax.Array | float, ball: BallParams
) -> tuple[jax.Array, jax.Array]:
    """One classical Runge–Kutta step of (9) for the state (b, ḃ); fourth order in dt."""
    dt = jnp.asarray(dt)[..., None]
    acc = lambda v: flight_acceleration(v, spin, ball)
    k1v = acc(vel)
    k2v = acc(vel + 0.5 * dt * k1v)
    k3v = acc(vel + 0.5 * dt * k2v)
    k4v = acc(vel + dt * k3v)
    k1x, k2x, k3x, k4x = vel, vel + 0.5 * dt * k1v, vel + 0.5 * dt * k2v, vel + dt * k3v
    pos = pos + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
    vel = vel + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return pos, vel


_STEPS = {"symplectic": step_symplectic, "rk4": step_rk4}


def _stepper(integrator: str):
    try:
        return _STEPS[integrator]
    except KeyError:
        raise ValueError(f"integrator: unknown {integrator!r} (expected one of {sorted(_STEPS)})") from None


# Geometry helpers --------------------------------------------------------------------------------------


def on_table(pos: jax.Array, table: TableParams) -> jax.Array:
    """Whether the (x, y) of ``pos`` (..., 3) lies over the table top (edges included)."""
    half = 0.5 * table.width
    return (
        (jnp.abs(pos[..., 0] - table.x_center) <= half) & (pos[..., 1] <= table.y_edge) & (pos[..., 1] >= table.y_far)
    )


def court_side(pos: jax.Array, table: TableParams) -> jax.Array:
    """+1 on the robot's court, −1 on the opponent's court, 0 off the table (int32, shape ``pos.shape[:-1]``)."""
    side = jnp.where(pos[..., 1] > table.y_net, 1, -1)
    return jnp.where(on_table(pos, table), side, 0).astype(jnp.int32)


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


# Events inside a step ----------------------------------------------------------------------------------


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


def _hermite(p0, p1, m0, m1, tau):
    """Cubic Hermite interpolant on [0, 1]: values p0, p1 and derivatives m0, m1 (per unit τ)."""
    t2, t3 = tau * tau, tau * tau * tau
    return (2 * t3 - 3 * t2 + 1) * p0 + (t3 - 2 * t2 + tau) * m0 + (-2 * t3 + 3 * t2) * p1 + (t3 - t2) * m1


def _hermite_slope(p0, p1, m0, m1, tau):
    t2 = tau * tau
    return (6 * t2 - 6 * tau) * p0 + (3 * t2 - 4 * tau + 1) * m0 + (-6 * t2 + 6 * tau) * p1 + (3 * t2 - 2 * tau) * m1


def _safe(den):
    """A denominator that is never zero (its value only matters where the caller uses it)."""
    return jnp.where(jnp.abs(den) > 1e-300, den, 1.0)


def _crossing_fraction(f0, f1, m0, m1, newton_steps: int = 3):
    """τ ∈ [0, 1] where the Hermite interpolant of f (values f0, f1, slopes m0, m1) crosses zero.

    Starts from the secant root and refines with Newton's method, so τ is a smooth function of the step's
    end states (its derivative is that of the interpolant's root, by the implicit function theorem).
    """
    tau = jnp.clip(f0 / _safe(f0 - f1), 0.0, 1.0)
    for _ in range(newton_steps):
        slope = _hermite_slope(f0, f1, m0, m1, tau)
        tau = jnp.clip(tau - _hermite(f0, f1, m0, m1, tau) / _safe(slope), 0.0, 1.0)
    return tau


def _interpolate_state(x0, v0, x1, v1, dt, tau):
    t = tau[..., None]
    dtv = jnp.asarray(dt)[..., None]
    pos = _hermite(x0, x1, v0 * dtv, v1 * dtv, t)
    vel = v0 + t * (v1 - v0)
    return pos, vel


def _record(event: Event, happens, time, pos, vel) -> Event:
    new = happens & ~event.occurred
    keep = lambda a, b: jnp.where(new.reshape(new.shape + (1,) * (a.ndim - new.ndim)), b, a)
    return Event(event.occurred | happens, keep(event.time, time), keep(event.pos, pos), keep(event.vel, vel))


def _empty_event(pos: jax.Array) -> Event:
    batch = pos.shape[:-1]
    return Event(jnp.zeros(batch, bool), jnp.zeros(batch, pos.dtype), pos, jnp.zeros_like(pos))


class _Flight(NamedTuple):
    pos: jax.Array
    vel: jax.Array
    active: jax.Array  # False once the ball rests on the floor
    table: Event
    net: Event
    floor: Event
    bounces: jax.Array


def _flight_step(
    state: _Flight,
    t0,
    spin,
    params: Params,
    dt: float,
    step,
    table_bounce: bool,
    net: bool = True,
    floor: bool = True,
) -> _Flight:
    """Advance one step with table bounce, net crossing and floor contact handled inside the step.

    ``net`` / ``floor`` (static) switch those events off (their ``Event`` then never occurs and the floor
    does not stop the ball), for callers that only need the path and the table bounce.
    """
    ball, table = params.ball, params.table
    x0, v0 = state.pos, state.vel
    x1, v1 = step(x0, v0, spin, dt, ball)

    # Table-top plane: first downward crossing of z = z_T + r_B, anywhere (the "landing" of a flight).
    top = table.z + ball.ball_radius
    f0, f1 = x0[..., 2] - top, x1[..., 2] - top
    crosses = state.active & (f0 > 0) & (f1 <= 0)
    tau = _crossing_fraction(f0, f1, v0[..., 2] * dt, v1[..., 2] * dt)
    xc, vc = _interpolate_state(x0, v0, x1, v1, dt, tau)
    hit_table = crosses & on_table(xc, table)
    table_event = _record(state.table, crosses, t0 + tau * dt, xc, vc)
    if table_bounce:
        xb, vb = step(xc, table_rebound(vc, spin, ball), spin, (1.0 - tau) * dt, ball)
        x1 = jnp.where(hit_table[..., None], xb, x1)
        v1 = jnp.where(hit_table[..., None], vb, v1)

    net_event, floor_event, active = state.net, state.floor, state.active
    if net:
        # Net plane y = y_net, crossed in either direction.
        g0, g1 = x0[..., 1] - table.y_net, x1[..., 1] - table.y_net
        crosses_net = state.active & (g0 * g1 <= 0) & (g0 != g1)
        tau_n = _crossing_fraction(g0, g1, v0[..., 1] * dt, v1[..., 1] * dt)
        xn, vn = _interpolate_state(x0, v0, x1, v1, dt, tau_n)
        net_event = _record(state.net, crosses_net, t0 + tau_n * dt, xn, vn)

    if floor:
        # Floor: the ball stops there (nothing after it matters for a strike).
        low = table.floor_z + ball.ball_radius
        h0, h1 = x0[..., 2] - low, x1[..., 2] - low
        lands = state.active & (h0 > 0) & (h1 <= 0) & ~hit_table
        tau_f = _crossing_fraction(h0, h1, v0[..., 2] * dt, v1[..., 2] * dt)
        xf, vf = _interpolate_state(x0, v0, x1, v1, dt, tau_f)
        floor_event = _record(state.floor, lands, t0 + tau_f * dt, xf, vf)
        x1 = jnp.where(lands[..., None], xf, x1)
        v1 = jnp.where(lands[..., None], 0.0, v1)
        stopped = ~state.active
        x1 = jnp.where(stopped[..., None], x0, x1)
        v1 = jnp.where(stopped[..., None], v0, v1)
        active = state.active & ~lands
    return _Flight(x1, v1, active, table_event, net_event, floor_event, state.bounces + hit_table)


def empty_flight(pos: jax.Array, vel: jax.Array) -> _Flight:
    """A ball in flight at (pos, vel) (3,) with no events yet: the state ``flight_tick`` advances."""
    empty = _empty_event(pos)
    return _Flight(pos, vel, jnp.ones((), bool), empty, empty, empty, jnp.zeros((), jnp.int32))


def flight_tick(flight: _Flight, t, spin, params: Params, dt: float) -> _Flight:
    """One step of dt from time t: RK4 of (9) with the table rebound (10–13) split inside the step and the
    net and floor events found inside it (the simulator's ball tick without the racket)."""
    return _flight_step(flight, t, spin, params, dt, step_rk4, True)


def _check_vectors(**arrays) -> None:
    """Raise a ValueError naming the argument whose last axis is not of size 3 (xyz)."""
    for name, a in arrays.items():
        if a is None:
            continue
        shape = jnp.shape(a)
        if len(shape) == 0 or shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., 3) in metres/seconds, got {shape}")


def _fly(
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
):
    step = _stepper(integrator)
    _check_vectors(pos=pos, vel=vel, spin=spin)
    dtype = jnp.result_type(pos, vel, float)
    pos, vel = jnp.asarray(pos, dtype), jnp.asarray(vel, dtype)
    pos, vel = jnp.broadcast_arrays(pos, vel)
    spin = _spin_or_zero(spin, vel)
    empty = _empty_event(pos)
    init = _Flight(pos, vel, jnp.ones(pos.shape[:-1], bool), empty, empty, empty, jnp.zeros(pos.shape[:-1], jnp.int32))

    def body(state, k):
        new = _flight_step(state, k * dt, spin, params, dt, step, table_bounce, net, floor)
        return new, ((new.pos, new.vel) if store else None)

    final, path = jax.lax.scan(body, init, jnp.arange(n_steps, dtype=dtype))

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


def _net_hit(net: Event, params: Params) -> jax.Array:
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
        2 ms to ≈ 0.1 mm and 1e-8 s on the bounce (tested) at a fraction of the cost (the in-step event code
        is most of a step's cost).
    Returns:
      A ``Prediction``; every field is finite, events that do not happen have ``occurred`` False.
    """
    params = Params() if params is None else params
    n = _n_steps(horizon, dt)
    if events not in ("all", "table"):
        raise ValueError(f"events: unknown {events!r} (expected 'all' or 'table')")
    every = events == "all"
    final, table_ev, net_ev, floor_ev, (path_x, path_v) = _fly(
        pos, vel, spin, params, dt, n, integrator, table_bounce=True, store=True, net=every, floor=every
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
        net_hit=_net_hit(net_ev, params),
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


def _time_to_plane(pos, vel, spin, ball: BallParams, axis: int, level, t0, steps: int, newton: int):
    """Flight time at which coordinate ``axis`` reaches ``level``: Newton's method on the flight duration.

    Each iterate flies the whole duration with ``steps`` RK4 steps (so the event time is a smooth function
    of the initial state: no step boundaries at all) and corrects by the coordinate's rate, the velocity.
    Returns (t, pos, vel) at the event.
    """
    t = t0
    for _ in range(newton):
        x, v = flight_for(pos, vel, spin, t, ball, steps)
        rate = v[..., axis]
        t = t - (x[..., axis] - level) / jnp.where(jnp.abs(rate) > 1e-6, rate, -1.0)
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
    spin = _spin_or_zero(spin, vel_out)
    spin = jnp.broadcast_to(spin, vel_out.shape)
    g = -bp.gravity
    top = table.z + bp.ball_radius

    # net plane: drag-free guess from the y velocity
    vy = vel_out[..., 1]
    heads_net = vy * (table.y_net - ball_pos[..., 1]) > 0
    t_net0 = jnp.where(heads_net, (table.y_net - ball_pos[..., 1]) / jnp.where(heads_net, vy, 1.0), 1.0)
    t_net, x_net, v_net = _time_to_plane(ball_pos, vel_out, spin, bp, 1, table.y_net, t_net0, steps, newton)
    net_ok = heads_net & (jnp.abs(x_net[..., 1] - table.y_net) < 1e-3)

    # table-top plane, descending root of z0 + vz t − g t²/2 = top
    vz, dz = vel_out[..., 2], ball_pos[..., 2] - top
    disc = vz * vz + 2.0 * g * dz
    has_root = disc > 0
    t_land0 = jnp.where(has_root, (vz + jnp.sqrt(jnp.where(has_root, disc, 1.0))) / g, 1.0)
    t_land, x_land, v_land = _time_to_plane(ball_pos, vel_out, spin, bp, 2, top, t_land0, steps, newton)
    land_ok = has_root & (jnp.abs(x_land[..., 2] - top) < 1e-3) & (v_land[..., 2] < 0)

    net = Event(net_ok, t_net, x_net, v_net)
    landing = Event(land_ok, t_land, x_land, v_land)
    legal = land_ok & (court_side(x_land, table) == -1) & net_ok & ~_net_hit(net, params) & (t_net < t_land)
    return ReturnFlight(vel_out, net, landing, legal)
