"""The ball's transition between observation samples: the model of the filter and the direct fit.

The state x = (b, ḃ) ∈ R⁶ is flown over a sample interval with flight (9) (spin ω a constant parameter), the
table rebound (10–13) applied *inside* the step at the crossing of the table-top plane and, where a racket
is given, the racket contact (14–16) at the crossing of its face, both located with
``ttjax.physics.events`` (the cubic Hermite of the step, one Newton step from the secant root: few
operations on purpose, XLA compile time grows with their count), so the transition and its Jacobian stay
smooth functions of the state. Used by the EKF (``ttjax.estimation.ekf``), its initial fit
(``ttjax.estimation.init_fit``) and the direct parameter fit (``ttjax.estimation.sysid``).

The racket here (:class:`RacketSample`) is the direct model's: a plane with a fixed normal moving linearly
over the interval, struck from the side its normal points to, without the contact set's lateral test. The
simulator's racket (``ttjax.physics.events.ball_tick``) interpolates the normal, lets either face hit and
tests the contact set (42).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params
from ttjax.physics.ball import on_table, racket_contact, stepper, table_rebound
from ttjax.physics.events import event_root, interpolate, table_crossing

__all__ = ["RacketSample", "transition", "trajectory", "trajectory_jac"]

_NEWTON = 1  # Newton steps of the in-step event roots (the predictor takes 3)


class RacketSample(NamedTuple):
    """Racket state at the start of a sample interval (moving linearly over it) and whether it may strike.

    Attributes: pos (3,) m, vel (3,) m/s, normal (3,) unit, active () bool.
    """

    pos: jax.Array
    vel: jax.Array
    normal: jax.Array
    active: jax.Array


def _substep(x0, v0, spin, h, params: Params, step, racket: RacketSample | None, s0):
    """One integration step of length h with table (10–13) and racket (14–16) contacts inside it."""
    ball, table = params.ball, params.table
    x1, v1 = step(x0, v0, spin, h, ball)
    crosses, tau, xc, vc = table_crossing(x0, v0, x1, v1, h, params, _NEWTON)
    hit = crosses & on_table(xc, table)
    xb, vb = step(xc, table_rebound(vc, spin, ball), spin, (1.0 - tau) * h, ball)
    x1, v1 = jnp.where(hit, xb, x1), jnp.where(hit, vb, v1)
    if racket is not None:
        n = racket.normal
        r0 = racket.pos + racket.vel * s0
        r1 = r0 + racket.vel * h
        g0 = jnp.dot(n, x0 - r0) - ball.ball_radius
        g1 = jnp.dot(n, x1 - r1) - ball.ball_radius
        sig = jnp.dot(n, v0 - racket.vel) * h, jnp.dot(n, v1 - racket.vel) * h
        tr = event_root(g0, g1, *sig, _NEWTON)
        xr, vr = interpolate(x0, v0, x1, v1, h, tr)
        strike = racket.active & (g0 > 0) & (g1 <= 0) & ~hit
        out = racket_contact(vr, spin, racket.vel, n, ball)
        xs, vs = step(xr, out, spin, (1.0 - tr) * h, ball)
        x1, v1 = jnp.where(strike, xs, x1), jnp.where(strike, vs, v1)
    return x1, v1


def transition(
    pos: jax.Array,
    vel: jax.Array,
    spin: jax.Array,
    dt: jax.Array | float,
    params: Params,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Ball state after ``dt`` seconds: flight (9) with the table bounce (10–13) and, if ``racket`` is
    given and active, a racket contact (14–16) found inside the step (crossing of nᵀ(b − r) = r_B).

    Args: pos, vel, spin (3,); dt () s (traced); params; substeps (static) integration steps over dt;
      integrator: "rk4" or "symplectic".
    Returns: (pos, vel) (3,) each.
    """
    step = stepper(integrator)
    h = jnp.asarray(dt) / substeps
    for i in range(substeps):
        pos, vel = _substep(pos, vel, spin, h, params, step, racket, i * h)
    return pos, vel


def trajectory(
    pos0: jax.Array,
    vel0: jax.Array,
    spin: jax.Array,
    t: jax.Array,
    params: Params,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Ball positions and velocities (L, 3) at sample times ``t`` (L,) from the state at ``t[0]``.

    ``racket`` (optional) holds per-interval racket samples with leading axis L (the last is unused).
    """
    dts = jnp.diff(t)

    def body(carry, inp):
        x, v = carry
        dt, rk = inp
        x, v = transition(x, v, spin, dt, params, substeps=substeps, integrator=integrator, racket=rk)
        return (x, v), (x, v)

    rk = None if racket is None else jax.tree.map(lambda a: a[:-1], racket)
    _, (xs, vs) = jax.lax.scan(body, (pos0, vel0), (dts, rk))
    return jnp.concatenate([pos0[None], xs]), jnp.concatenate([vel0[None], vs])


def trajectory_jac(
    x0: jax.Array,
    pvec: jax.Array,
    t: jax.Array,
    build,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    racket: RacketSample | None = None,
) -> tuple[jax.Array, jax.Array]:
    """States (L, 6) at sample times ``t`` (L,) and their Jacobians (L, 6, 6 + P) with respect to the initial
    state ``x0`` (6,) and a parameter vector ``pvec`` (P,), by the chain rule along the samples.

    ``build(pvec) -> (spin, params)`` maps the parameter vector to the model (e.g. spin and fitted globals).
    One Jacobian of :func:`transition` per interval (forward mode), so the compiled program stays small.
    """

    def f(x, pv, dt, rk):
        spin, params = build(pv)
        p, v = transition(x[:3], x[3:], spin, dt, params, substeps=substeps, integrator=integrator, racket=rk)
        out = jnp.concatenate([p, v])
        return out, out

    n_p = pvec.shape[0]
    s0 = jnp.concatenate([jnp.eye(6, dtype=x0.dtype), jnp.zeros((6, n_p), x0.dtype)], axis=1)

    def body(carry, inp):
        x, sens = carry
        dt, rk = inp
        (jx, jp), xn = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(x, pvec, dt, rk)
        sens = jx @ sens + jnp.concatenate([jnp.zeros((6, 6), x0.dtype), jp], axis=1)
        return (xn, sens), (xn, sens)

    rk = None if racket is None else jax.tree.map(lambda a: a[:-1], racket)
    _, (xs, ss) = jax.lax.scan(body, (x0, s0), (jnp.diff(t), rk))
    return jnp.concatenate([x0[None], xs]), jnp.concatenate([s0[None], ss])
