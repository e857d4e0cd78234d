"""Tests of the ball prediction (``ttjax.physics.predict``) against closed forms, finer integrations and finite
differences."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import constants
from ttjax.params import BallParams, Params
from ttjax.physics import predict as predictmod

DEFAULT = Params()
NO_AIR = dataclasses.replace(DEFAULT, ball=dataclasses.replace(DEFAULT.ball, drag=0.0, lift=0.0))
GUN_POS = jnp.array([0.0, -4.11, -0.76])
GUN_VEL = jnp.array([0.0, 4.0, 3.84])
TOPSPIN = jnp.array(constants.TOPSPIN)  # 3000 rpm about −x: topspin for a ball flying towards +y


def random_balls(key, n):
    k1, k2 = jax.random.split(key)
    pos = GUN_POS + 0.05 * jax.random.normal(k1, (n, 3))
    vel = GUN_VEL + 0.1 * jax.random.normal(k2, (n, 3))
    return pos, vel


def test_no_drag_no_spin_is_an_exact_parabola():
    # Symplectic Euler is not exact for a parabola; RK4 integrates constant acceleration exactly.
    pred = predictmod.predict(GUN_POS, GUN_VEL, params=NO_AIR, dt=0.002, horizon=0.3, integrator="rk4")
    g = NO_AIR.ball.gravity
    t = pred.t[:, None]
    expected = GUN_POS + GUN_VEL * t + 0.5 * jnp.array([0.0, 0.0, g]) * t**2
    np.testing.assert_allclose(pred.pos, expected, atol=1e-12)


def test_no_drag_flight_time_to_table_matches_closed_form():
    vel = jnp.array([0.1, 3.0, 3.84])  # without drag the gun's 4 m/s would fly past the table
    pred = predictmod.predict(GUN_POS, vel, params=NO_AIR, dt=0.002, horizon=1.2, integrator="rk4")
    g = NO_AIR.ball.gravity
    dz = GUN_POS[2] - (NO_AIR.table.z + NO_AIR.ball.ball_radius)
    vz = vel[2]
    t_land = (vz + jnp.sqrt(vz**2 + 2 * -g * dz)) / -g  # positive root of dz + vz t + g t²/2 = 0
    assert bool(pred.table.occurred) and bool(pred.bounced)
    np.testing.assert_allclose(pred.table.time, t_land, atol=1e-9)
    np.testing.assert_allclose(pred.table.pos[:2], GUN_POS[:2] + vel[:2] * t_land, atol=1e-8)
    # net crossing, closed form: y reaches y_net at t = (y_net − y0) / v_y
    t_net = (NO_AIR.table.y_net - GUN_POS[1]) / vel[1]
    np.testing.assert_allclose(pred.net.time, t_net, atol=1e-9)
    np.testing.assert_allclose(pred.net.pos[2], GUN_POS[2] + vz * t_net + 0.5 * g * t_net**2, atol=1e-9)


@pytest.mark.parametrize("integrator", ["symplectic", "rk4"])
def test_drag_only_dissipates_energy(integrator):
    # Mechanical energy per unit mass must decrease monotonically in flight (drag) with lift off.
    params = dataclasses.replace(DEFAULT, ball=dataclasses.replace(DEFAULT.ball, lift=0.0))
    pred = predictmod.predict(GUN_POS, GUN_VEL, params=params, dt=0.002, horizon=0.5, integrator=integrator)
    energy = 0.5 * jnp.sum(pred.vel**2, -1) - params.ball.gravity * pred.pos[:, 2]
    before_bounce = pred.t < pred.table.time - 0.002
    de = jnp.diff(energy)[before_bounce[1:]]
    assert de.size > 100
    assert bool(jnp.all(de < 0)), "drag added energy"
    # and without drag RK4 conserves it to round-off
    pred0 = predictmod.predict(GUN_POS, GUN_VEL, params=NO_AIR, dt=0.002, horizon=0.5, integrator="rk4")
    e0 = 0.5 * jnp.sum(pred0.vel**2, -1) - NO_AIR.ball.gravity * pred0.pos[:, 2]
    assert float(jnp.ptp(e0[pred0.t < pred0.table.time - 0.002])) < 1e-9


def _final_position(x, v, dt, integrator):
    # Flight without the table: the convergence order is that of the integrator alone.
    _, _, _, _, (path, _) = predictmod.fly(x, v, TOPSPIN, DEFAULT, dt, int(round(0.4 / dt)), integrator, False, True)
    return path[-1]


def test_symplectic_and_rk4_converge_to_the_same_flight():
    x, v = GUN_POS, GUN_VEL
    ref = predictmod.predict(x, v, TOPSPIN, DEFAULT, dt=1e-4, horizon=0.4, integrator="rk4").pos[-1]
    errs = {}
    for integ in ("symplectic", "rk4"):
        errs[integ] = [float(jnp.linalg.norm(_final_position(x, v, dt, integ) - ref)) for dt in (0.004, 0.002, 0.001)]
    se, rk = errs["symplectic"], errs["rk4"]
    # first order: halving dt halves the error; RK4 is far more accurate at the same dt
    assert 1.7 < se[0] / se[1] < 2.3 and 1.7 < se[1] / se[2] < 2.3
    assert rk[1] < 1e-3 * se[1]


def _landing_and_net(vel_out_seed):
    pos = jnp.array([0.05, -0.45, -0.7])

    def f(v_in):
        rf = predictmod.return_flight(
            pos,
            v_in,
            TOPSPIN,
            jnp.array([0.1, -2.5, 0.9]),
            jnp.array([0.05, -0.95, 0.3]) / jnp.linalg.norm(jnp.array([0.05, -0.95, 0.3])),
            DEFAULT,
        )
        return jnp.concatenate([rf.landing.pos[:2], rf.net.pos[2:3], rf.landing.time[None]])

    return jax.jit(f)


def test_gradients_of_landing_and_net_height_match_finite_differences():
    f = _landing_and_net(0)
    v_in = jnp.array([0.1, 4.2, -2.1])
    rf = predictmod.return_flight(
        jnp.array([0.05, -0.45, -0.7]),
        v_in,
        TOPSPIN,
        jnp.array([0.1, -2.5, 0.9]),
        jnp.array([0.05, -0.95, 0.3]) / jnp.linalg.norm(jnp.array([0.05, -0.95, 0.3])),
        DEFAULT,
    )
    assert bool(rf.landing.occurred) and bool(rf.net.occurred)
    jac = jax.jacfwd(f)(v_in)
    jac_rev = jax.jacrev(f)(v_in)
    h = 1e-6
    fd = jnp.stack([(f(v_in + h * e) - f(v_in - h * e)) / (2 * h) for e in jnp.eye(3)], axis=1)
    rel = jnp.linalg.norm(jac - fd) / jnp.linalg.norm(fd)
    assert float(rel) < 1e-4
    np.testing.assert_allclose(jac_rev, jac, rtol=1e-10, atol=1e-12)


def test_gradient_of_predicted_bounce_matches_finite_differences():
    def f(v0):
        pred = predictmod.predict(GUN_POS, v0, TOPSPIN, DEFAULT, dt=0.002, horizon=1.0)
        return jnp.concatenate([pred.table.pos[:2], pred.table.time[None], pred.net.pos[2:3], pred.pos[-1]])

    f = jax.jit(f)
    jac = jax.jacfwd(f)(GUN_VEL)
    h = 1e-6
    fd = jnp.stack([(f(GUN_VEL + h * e) - f(GUN_VEL - h * e)) / (2 * h) for e in jnp.eye(3)], axis=1)
    assert float(jnp.linalg.norm(jac - fd) / jnp.linalg.norm(fd)) < 1e-4


def test_event_time_is_smooth_across_step_boundaries():
    # The bounce time moves continuously as the initial height moves the crossing through several steps.
    heights = jnp.linspace(0.0, 0.02, 41)
    times = jax.vmap(lambda dz: predictmod.predict(GUN_POS + jnp.array([0, 0, dz]), GUN_VEL, None, DEFAULT).table.time)(
        heights
    )
    slopes = jnp.diff(times) / jnp.diff(heights)
    assert float(jnp.max(jnp.abs(jnp.diff(slopes)))) < 0.05 * float(jnp.max(jnp.abs(slopes)))


def test_vmap_over_a_batch_equals_a_python_loop():
    pos, vel = random_balls(jax.random.PRNGKey(7), 8)
    batched = predictmod.predict(pos, vel, TOPSPIN, DEFAULT, horizon=0.8)
    vmapped = jax.vmap(lambda x, v: predictmod.predict(x, v, TOPSPIN, DEFAULT, horizon=0.8))(pos, vel)
    one = jax.jit(lambda x, v: predictmod.predict(x, v, TOPSPIN, DEFAULT, horizon=0.8))
    for i in range(8):
        single = one(pos[i], vel[i])
        for a, b, c in zip(jax.tree.leaves(single), jax.tree.leaves(batched), jax.tree.leaves(vmapped), strict=True):
            np.testing.assert_allclose(b[i] if b.shape != a.shape else b, a, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(c[i] if c.shape != a.shape else c, a, rtol=1e-12, atol=1e-12)


def test_jit_and_eager_agree():
    pos, vel = random_balls(jax.random.PRNGKey(8), 4)
    eager = predictmod.predict(pos, vel, TOPSPIN, DEFAULT, horizon=0.6)
    jitted = jax.jit(lambda x, v: predictmod.predict(x, v, TOPSPIN, DEFAULT, horizon=0.6))(pos, vel)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_events_of_a_ball_that_misses_the_table_and_one_into_the_net():
    wide = predictmod.predict(GUN_POS, jnp.array([3.0, 4.0, 3.84]), None, DEFAULT, horizon=1.5)
    assert bool(wide.table.occurred) and not bool(wide.bounced)  # crosses the table plane off the table
    assert bool(wide.floor.occurred) and int(wide.bounces) == 0
    np.testing.assert_allclose(wide.floor.pos[2], DEFAULT.table.floor_z + DEFAULT.ball.ball_radius, atol=1e-9)
    low = predictmod.predict(GUN_POS, jnp.array([0.0, 4.0, 1.0]), None, DEFAULT, horizon=1.5)
    assert bool(low.net_hit)
    assert not bool(predictmod.predict(GUN_POS, GUN_VEL, None, DEFAULT).net_hit)


def test_no_nan_for_a_ball_that_never_lands():
    pred = predictmod.predict(jnp.array([0.0, -3.0, 0.0]), jnp.array([0.0, 0.1, 8.0]), None, DEFAULT, horizon=0.3)
    assert not bool(pred.table.occurred)
    for leaf in jax.tree.leaves(pred):
        assert bool(jnp.all(jnp.isfinite(leaf))) if jnp.issubdtype(leaf.dtype, jnp.floating) else True
    np.testing.assert_allclose(pred.table.time, 0.3)


def test_bad_inputs_raise_named_errors():
    with pytest.raises(ValueError, match="vel"):
        predictmod.predict(GUN_POS, jnp.zeros(2))
    with pytest.raises(ValueError, match="pos"):
        predictmod.predict(jnp.zeros((4, 2)), GUN_VEL)
    with pytest.raises(ValueError, match="spin"):
        predictmod.predict(GUN_POS, GUN_VEL, spin=jnp.zeros(4))
    with pytest.raises(ValueError, match="dt"):
        predictmod.predict(GUN_POS, GUN_VEL, dt=-0.002)
    with pytest.raises(ValueError, match="integrator"):
        predictmod.predict(GUN_POS, GUN_VEL, integrator="euler")
    with pytest.raises(ValueError, match="racket_normal"):
        predictmod.return_flight(GUN_POS, GUN_VEL, None, GUN_VEL, jnp.zeros(2))


def test_params_are_differentiable_leaves():
    # System identification differentiates predictions with respect to the model parameters.
    @jax.jit
    def landing_y(drag):
        p = dataclasses.replace(DEFAULT, ball=dataclasses.replace(DEFAULT.ball, drag=drag))
        return predictmod.predict(GUN_POS, GUN_VEL, None, p).table.pos[1]

    g = jax.grad(landing_y)(0.141)
    h = 1e-6
    fd = (landing_y(0.141 + h) - landing_y(0.141 - h)) / (2 * h)
    assert float(g) < 0  # more drag, shorter flight
    np.testing.assert_allclose(g, fd, rtol=1e-5)
    assert isinstance(DEFAULT.ball, BallParams)


def test_return_flight_events_agree_with_a_fine_integration():
    pos, v_in = jnp.array([0.05, -0.45, -0.7]), jnp.array([0.1, 4.2, -2.1])
    n = jnp.array([0.05, -0.95, 0.3]) / jnp.linalg.norm(jnp.array([0.05, -0.95, 0.3]))
    rf = predictmod.return_flight(pos, v_in, TOPSPIN, jnp.array([0.1, -2.5, 0.9]), n, DEFAULT)
    _, landing, net, _, _ = predictmod.fly(pos, rf.vel_out, TOPSPIN, DEFAULT, 0.0005, 4000, "rk4", False, False)
    assert bool(rf.landing.occurred) and bool(rf.net.occurred)
    np.testing.assert_allclose(rf.landing.pos, landing.pos, atol=1e-4)
    np.testing.assert_allclose(rf.net.pos, net.pos, atol=1e-4)
    np.testing.assert_allclose(rf.landing.time, landing.time, atol=1e-5)
    # a ball hit backwards never crosses the net
    away = predictmod.return_flight(pos, v_in, None, jnp.array([0.0, 6.0, 1.0]), jnp.array([0.0, 1.0, 0.0]), DEFAULT)
    assert not bool(away.net.occurred) and not bool(away.legal)


def _gun_cases():
    """The three ball guns of the planner benchmark, each without spin, with topspin and with sidespin."""
    spins = (jnp.zeros(3), TOPSPIN, jnp.array([0.0, 0.0, 314.0]))  # 3000 rpm about x (top) and z (side)
    cases = [(p, v, w) for p, v in constants.GUN.values() for w in spins]
    return tuple(jnp.array([c[i] for c in cases], dtype=jnp.float64) for i in range(3))


def test_planner_fast_prediction_agrees_with_rk4_at_2ms():
    # The strike planners predict by RK4 every 10 ms with only the table event; the simulator's ball is an
    # accurate integration of (9): RK4 at 2 ms with the bounce splitting the step. Within 0.5 mm / 0.5 ms.
    pos, vel, spin = _gun_cases()
    ref = jax.jit(lambda x, v, w: predictmod.predict(x, v, w, DEFAULT, dt=0.002, horizon=1.6, integrator="rk4"))(
        pos, vel, spin
    )
    fast = jax.jit(
        lambda x, v, w: predictmod.predict(x, v, w, DEFAULT, dt=0.01, horizon=1.6, integrator="rk4", events="table")
    )(pos, vel, spin)
    flying = (fast.t[None, :] < ref.floor.time[:, None])[..., None]  # the reference rests on the floor after
    assert bool(jnp.all(ref.bounced)) and bool(jnp.all(fast.bounced == ref.bounced))
    assert float(jnp.max(jnp.where(flying, jnp.abs(fast.pos - ref.pos[:, ::5]), 0.0))) < 5e-4
    assert float(jnp.max(jnp.abs(fast.table.time - ref.table.time))) < 5e-4
    assert float(jnp.max(jnp.abs(fast.table.pos - ref.table.pos))) < 5e-4
    # every event at 10 ms: the net crossing too
    coarse = jax.jit(lambda x, v, w: predictmod.predict(x, v, w, DEFAULT, dt=0.01, horizon=1.6, integrator="rk4"))(
        pos, vel, spin
    )
    assert bool(jnp.all(coarse.net.occurred == ref.net.occurred)) and bool(jnp.all(ref.net.occurred))
    assert float(jnp.max(jnp.abs(coarse.net.time - ref.net.time))) < 5e-4
    assert float(jnp.max(jnp.abs(coarse.net.pos - ref.net.pos))) < 5e-4
    assert float(jnp.max(jnp.abs(coarse.table.time - fast.table.time))) == 0.0


def test_table_only_events_keep_the_path_and_skip_the_others():
    pos, vel, spin = _gun_cases()
    every = predictmod.predict(pos, vel, spin, DEFAULT, dt=0.01, horizon=1.6, integrator="rk4")
    table = predictmod.predict(pos, vel, spin, DEFAULT, dt=0.01, horizon=1.6, integrator="rk4", events="table")
    flying = (every.t[None, :] <= every.floor.time[:, None])[..., None]
    np.testing.assert_array_equal(jnp.where(flying, table.pos, 0.0), jnp.where(flying, every.pos, 0.0))
    assert bool(jnp.all(every.floor.occurred)) and not bool(jnp.any(table.floor.occurred | table.net.occurred))
    assert float(jnp.min(table.pos[:, -1, 2])) < float(DEFAULT.table.floor_z)  # flies through the floor plane
    with pytest.raises(ValueError, match="events"):
        predictmod.predict(GUN_POS, GUN_VEL, events="net")


def test_unrolled_prediction_is_the_same_flight():
    # ``unroll`` only groups the steps per loop iteration (the planner's preparation takes 4): same path,
    # same events, one ball at a time as the planner predicts (the table event a branch of the step).
    pos, vel, spin = _gun_cases()
    run = lambda unroll: jax.jit(
        lambda x, v, w: predictmod.predict(
            x, v, w, DEFAULT, dt=0.01, horizon=1.6, integrator="rk4", events="table", unroll=unroll
        )
    )
    rolled, unrolled = run(1), run(4)
    for i in range(pos.shape[0]):
        a, b = rolled(pos[i], vel[i], spin[i]), unrolled(pos[i], vel[i], spin[i])
        assert bool(b.bounced) and int(b.bounces) == int(a.bounces)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0, atol=1e-12)
