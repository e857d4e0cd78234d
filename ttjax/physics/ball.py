"""Ball models of [K18] §3.1: flight with drag and Magnus force, table rebound with spin, racket contact.

All functions are pure JAX, broadcast over leading batch dimensions (positions and velocities have shape
``(..., 3)``), and are differentiable. Frame and units: docs/frame.md (origin at the WAM base, y along the
table towards the robot, z up; SI). The models with their equation numbers: docs/models.md.

Model summary (equation numbers of [K18]):

* flight (9): b̈ = g − C_D‖ḃ‖ḃ + C_L ω×ḃ, spin ω constant in flight;
* table rebound (10–13): ḃ_out = A_t ḃ_in + B_t ω with α = μ_t(1+ε_t)|ḃ_z|/‖ḃ_T‖ capped at 2/5 (the ball
  rolls instead of sliding: Nakashima's model), which also makes ‖ḃ_T‖ → 0 harmless;
* racket contact (14–16): ḃ_out = (I − Ā_r)v + Ā_r ḃ_in + R B_r Rᵀ ω with Ā_r = R A_r Rᵀ. Only the racket
  normal n enters, because A_r and B_r are invariant to rotations about the racket's normal:
  Ā_r x = (1−κ)(x − (nᵀx)n) − ε_r(nᵀx)n and R B_r Rᵀ ω = −κ r_R (n × ω).

Events inside an integration step (bounce, net, floor, racket) are located in ``ttjax.physics.events``;
predictions over a horizon and the return flight are ``ttjax.physics.predict``.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

from ttjax.params import BallParams, TableParams

__all__ = [
    "Integrator",
    "flight_acceleration",
    "table_rebound",
    "racket_contact",
    "racket_inverse",
    "step_symplectic",
    "step_rk4",
    "stepper",
    "as_spin",
    "on_table",
    "court_side",
    "ROLLING_CAP",
]

Integrator = Literal["symplectic", "rk4"]

ROLLING_CAP = 0.4
"""Upper bound 2/5 of α in the table rebound (10–13): the ball starts rolling (Nakashima et al.)."""

_TINY = 1e-30  # added under square roots: zero vectors get a zero (not NaN) gradient


def _norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis with a finite gradient at zero."""
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + _TINY)


def _dot(a: jax.Array, b: jax.Array) -> jax.Array:
    return jnp.sum(a * b, axis=-1)


def as_spin(spin: jax.Array | None, vel: jax.Array) -> jax.Array:
    """The spin ω as an array of ``vel``'s dtype: zeros like ``vel`` for None (no spin)."""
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
    spin = as_spin(spin, vel)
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
    spin = as_spin(spin, vel)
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
    spin = as_spin(spin, ball_vel)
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
    spin = as_spin(spin, ball_vel)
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


def stepper(integrator: str):
    """The integrator of (9) named ``integrator`` ("symplectic" or "rk4"); a named ValueError otherwise."""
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
