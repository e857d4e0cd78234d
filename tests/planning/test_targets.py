"""Desired racket quantities: the BVP (21) lands on the goal, the interpolation is C¹ and exact on its grid."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.physics import ball
from ttjax.physics import predict as predictmod
from ttjax.planning import targets

P = Params()
TOPSPIN = jnp.array([-314.0, 0.0, 0.0])


def _landing_after(pos, vel, spin, t):
    # An independent integration of the flight: 2 ms symplectic Euler steps without the table.
    _, _, _, _, (path, _) = predictmod.fly(pos, vel, spin, P, 0.0005, int(round(t / 0.0005)), "rk4", False, True)
    return path[-1]


def test_bvp_lands_on_the_goal_within_a_millimetre():
    key = jax.random.PRNGKey(0)
    starts = jnp.array([0.0, -0.6, -0.75]) + 0.1 * jax.random.normal(key, (6, 3))
    goal = targets.default_goal(P)
    for spin in (None, TOPSPIN):
        out = targets.outgoing_velocity(starts, spin, goal, 0.6, P)
        for i in range(starts.shape[0]):
            w = jnp.zeros(3) if spin is None else spin
            end = _landing_after(starts[i], out[i], w, 0.6)
            assert float(jnp.linalg.norm(end - goal)) < 1e-3


def test_bvp_with_drag_differs_from_the_drag_free_closed_form():
    start, goal = jnp.array([0.0, -0.6, -0.75]), targets.default_goal(P)
    out = targets.outgoing_velocity(start, None, goal, 0.6, P)
    g = jnp.array([0.0, 0.0, P.ball.gravity])
    closed = (goal - start - 0.5 * g * 0.36) / 0.6
    assert float(jnp.linalg.norm(out - closed)) > 0.05  # drag matters: needs a faster ball
    assert float(jnp.linalg.norm(out)) > float(jnp.linalg.norm(closed))


def test_hit_table_racket_quantities_return_the_ball_to_the_goal():
    pred = predictmod.predict(jnp.array([0.0, -4.11, -0.76]), jnp.array([0.0, 4.0, 3.84]), TOPSPIN, P, horizon=1.3)
    coarse = pred._replace(t=pred.t[::5], pos=pred.pos[::5], vel=pred.vel[::5])
    tab = targets.hit_table(coarse, TOPSPIN, targets.default_goal(P), 0.6, P)
    k = 120  # 1.2 s, after the bounce
    out = ball.racket_contact(tab.ball_vel[k], TOPSPIN, tab.racket_vel[k], tab.racket_normal[k], P.ball)
    np.testing.assert_allclose(out, tab.out_vel[k], atol=1e-9)


def test_catmull_rom_interpolation_is_exact_on_the_grid_and_c1():
    t = jnp.linspace(0, 1, 11)
    values = jnp.stack([jnp.sin(3 * t), t**2], axis=-1)
    dt = t[1] - t[0]
    for k in (1, 4, 8):
        np.testing.assert_allclose(targets.interpolate(values, t[k], dt), values[k], atol=1e-12)
    d = jax.grad(lambda s: targets.interpolate(values, s, dt)[0])
    left, right = d(t[5] - 1e-9), d(t[5] + 1e-9)
    np.testing.assert_allclose(left, right, rtol=1e-6)
    np.testing.assert_allclose(targets.interpolate(values, 0.55, dt)[0], jnp.sin(1.65), atol=5e-3)


def _converged_newton(pos, spin, goal, t_land, steps=20, iterations=8):
    # Newton's method on the accurate flight with its forward-mode Jacobian, to round-off.
    g = jnp.array([0.0, 0.0, P.ball.gravity])

    def one(p):
        f = lambda o: predictmod.flight_for(p, o, spin, t_land, P.ball, steps)[0] - goal
        o = (goal - p - 0.5 * g * t_land**2) / t_land
        return jax.lax.fori_loop(0, iterations, lambda _, o: o - jnp.linalg.solve(jax.jacfwd(f)(o), f(o)), o)

    return jax.jit(jax.vmap(one))(pos)


def _window_path(spin):
    fly = lambda x, v, w: predictmod.predict(x, v, w, P, dt=0.01, horizon=1.6, integrator="rk4", events="table")
    return jax.jit(fly)(jnp.array([0.0, -4.11, -0.76]), jnp.array([0.0, 4.0, 3.84]), spin)


def test_bvp_newton_then_chord_steps_match_a_converged_newton_solve():
    goal = targets.default_goal(P)
    for spin in (jnp.zeros(3), TOPSPIN):
        pos = _window_path(spin).pos[80:140]  # after the bounce, where the players hit
        fast = jax.jit(lambda p, w: targets.outgoing_velocity(p, w, goal, 0.6, P))(pos, spin)
        ref = _converged_newton(pos, spin, goal, 0.6)
        assert float(jnp.max(jnp.abs(fast - ref))) < 1e-6  # m/s
        no_chord = jax.jit(lambda p, w: targets.outgoing_velocity(p, w, goal, 0.6, P, chord_steps=0))(pos, spin)
        assert float(jnp.max(jnp.abs(no_chord - ref))) > 1e-4  # the coarse flight alone is not the BVP (21)


def test_window_table_equals_the_full_table_where_the_solver_reads_it():
    pred, goal = _window_path(TOPSPIN), targets.default_goal(P)
    full = jax.jit(lambda p: targets.hit_table(p, TOPSPIN, goal, 0.6, P))(pred)
    t_lo = jnp.asarray(0.734)
    tab, t_max = jax.jit(lambda p, t: targets.hit_table_window(p, TOPSPIN, goal, 0.6, P, t, 40))(pred, t_lo)
    np.testing.assert_array_equal(tab.ball_pos, full.ball_pos)
    assert abs(float(t_max) - (72 + 40 - 3) * 0.01) < 1e-12  # solved samples 72 … 111
    for t in np.linspace(float(t_lo), float(t_max), 23):
        for name in ("out_vel", "racket_vel", "racket_normal"):
            a = targets.interpolate(getattr(tab, name), t, tab.dt)
            b = targets.interpolate(getattr(full, name), t, full.dt)
            np.testing.assert_allclose(a, b, atol=1e-9, err_msg=f"{name} at t={t:.3f}")
    # outside the solved span the values are held, not solved
    np.testing.assert_array_equal(tab.out_vel[:72], jnp.broadcast_to(tab.out_vel[72], (72, 3)))
    assert float(jnp.max(jnp.abs(tab.out_vel[150] - full.out_vel[150]))) > 1e-3
