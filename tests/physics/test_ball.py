"""Tests of the ball models against closed forms, conservation laws and finite differences."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.params import Params
from ttjax.physics import ball

DEFAULT = Params()
NO_AIR = dataclasses.replace(DEFAULT, ball=dataclasses.replace(DEFAULT.ball, drag=0.0, lift=0.0))
GUN_POS = jnp.array([0.0, -4.11, -0.76])
GUN_VEL = jnp.array([0.0, 4.0, 3.84])
TOPSPIN = jnp.array([-314.0, 0.0, 0.0])  # 3000 rpm about −x: topspin for a ball flying towards +y


def test_magnus_force_is_orthogonal_to_velocity():
    key = jax.random.PRNGKey(0)
    vel = jax.random.normal(key, (100, 3)) * 5
    spin = jax.random.normal(jax.random.PRNGKey(1), (100, 3)) * 300
    p = DEFAULT.ball
    magnus = ball.flight_acceleration(vel, spin, p) - ball.flight_acceleration(vel, None, p)
    assert float(jnp.max(jnp.abs(jnp.sum(magnus * vel, -1)))) < 1e-9
    assert float(jnp.min(jnp.linalg.norm(magnus, axis=-1))) > 0


def test_rebound_without_friction_only_flips_and_scales_vz():
    p = dataclasses.replace(DEFAULT.ball, table_friction=0.0)
    vel = jnp.array([[0.3, 4.0, -3.5], [-1.0, 2.0, -1.0]])
    out = ball.table_rebound(vel, TOPSPIN, p)
    np.testing.assert_allclose(out[:, :2], vel[:, :2], atol=1e-15)
    np.testing.assert_allclose(out[:, 2], -p.table_restitution * vel[:, 2], atol=1e-15)


def test_rebound_rolling_cap_and_zero_slip_are_finite():
    p = DEFAULT.ball
    # Zero slip: a ball whose contact point does not slide keeps its tangential velocity.
    vel = jnp.array([0.0, 2.0, -3.0])
    spin = jnp.array([-2.0 / p.ball_radius, 0.0, 0.0])
    out = ball.table_rebound(vel, spin, p)
    np.testing.assert_allclose(out, [0.0, 2.0, p.table_restitution * 3.0], atol=1e-12)
    grad = jax.jacfwd(ball.table_rebound)(vel, spin, p)
    assert bool(jnp.all(jnp.isfinite(grad)))
    # Tiny slip with a hard impact: α is capped at 2/5, the tangential slip drops by exactly 2/5.
    vel = jnp.array([0.0, 1e-3, -5.0])
    out = ball.table_rebound(vel, None, p)
    np.testing.assert_allclose(out[1], (1 - ball.ROLLING_CAP) * 1e-3, rtol=1e-12)


def test_rebound_friction_matches_equations_10_to_13():
    p = DEFAULT.ball
    vel = jnp.array([0.2, 4.0, -3.0])
    spin = jnp.array([-50.0, 10.0, 5.0])
    r = p.ball_radius
    slip = jnp.array([vel[0] - r * spin[1], vel[1] + r * spin[0]])
    alpha = p.table_friction * (1 + p.table_restitution) * abs(vel[2]) / jnp.linalg.norm(slip)
    assert alpha < ball.ROLLING_CAP  # sliding regime: no cap
    A = jnp.diag(jnp.array([1 - alpha, 1 - alpha, -p.table_restitution]))
    B = jnp.array([[0, alpha * r, 0], [-alpha * r, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(ball.table_rebound(vel, spin, p), A @ vel + B @ spin, rtol=1e-12)


def _rotation_with_normal(n):
    # Any racket frame whose third axis is n; (16) must not depend on the in-plane axes.
    a = jnp.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else jnp.array([0.0, 1.0, 0.0])
    e1 = jnp.cross(a, n)
    e1 = e1 / jnp.linalg.norm(e1)
    return jnp.stack([e1, jnp.cross(n, e1), n], axis=1)


def test_racket_contact_matches_racket_frame_form_of_equation_16():
    p = DEFAULT.ball
    n = jnp.array([0.1, -0.9, 0.4])
    n = n / jnp.linalg.norm(n)
    R = _rotation_with_normal(n)
    i, v, w = jnp.array([0.1, 4.0, -2.0]), jnp.array([0.2, -1.5, 0.8]), jnp.array([-300.0, 20.0, 10.0])
    A = jnp.diag(jnp.array([1 - p.racket_friction, 1 - p.racket_friction, -p.racket_restitution]))
    a = p.racket_friction * p.racket_radius
    B = jnp.array([[0, a, 0], [-a, 0, 0], [0, 0, 0]])
    Abar = R @ A @ R.T
    expected = (jnp.eye(3) - Abar) @ v + Abar @ i + R @ B @ R.T @ w
    np.testing.assert_allclose(ball.racket_contact(i, w, v, n, p), expected, rtol=1e-12)


@pytest.mark.parametrize("spin", [None, TOPSPIN, jnp.array([100.0, -200.0, 50.0])])
def test_racket_model_composed_with_its_inverse_is_identity(spin):
    p = DEFAULT.ball
    key = jax.random.PRNGKey(3)
    i = jnp.array([0.0, 4.0, -2.0]) + 0.5 * jax.random.normal(key, (50, 3))
    o = jnp.array([0.0, -5.0, 2.5]) + 0.5 * jax.random.normal(jax.random.PRNGKey(4), (50, 3))
    v, n = ball.racket_inverse(i, spin, o, p)
    np.testing.assert_allclose(jnp.linalg.norm(n, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(jnp.cross(v, n), 0.0, atol=1e-9)  # velocity along the normal
    np.testing.assert_allclose(ball.racket_contact(i, spin, v, n, p), o, atol=1e-9)
