"""The VHP player ([M11] §IV): plane crossing, racket model, IK, status, verified return, four stages."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ttjax
from ttjax.physics import ball, kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import targets
from ttjax.planning.players import vhp, vhp_stages
from ttjax.planning.types import PlanStatus
from ttjax.planning.verify import Outcome, verify_plan

P = ttjax.Params()
Q_LEFT = jnp.array([-1.0, 0.0, 0.0, 1.5, -1.57, 0.1, 0.3])
Y = -0.6


LAUNCH_POS = jnp.array([[0.4, -4.11, -0.76], [0.42, -4.10, -0.75], [0.0, -4.11, -0.76]])
LAUNCH_VEL = jnp.array([[-1.08, 4.80, 3.84], [-1.05, 4.75, 3.86], [0.0, 7.0, 3.84]])
"""Left gun nominal (docs/frame.md), a nearby ball, and one that flies past the table."""


@pytest.fixture(scope="module")
def batch():
    pred = jax.jit(lambda x, v: predictmod.predict(x, v, None, P, horizon=0.2))(LAUNCH_POS, LAUNCH_VEL)
    # then: a NaN ball; a ball beyond the robot's base flying away (past the plane, within reach at once);
    # the nominal ball with a bad t_land
    pos = jnp.concatenate([pred.pos[:, -1], jnp.array([[jnp.nan, -3.0, -0.5], [0.0, 0.3, -0.4]]), pred.pos[:1, -1]])
    vel = jnp.concatenate([pred.vel[:, -1], jnp.array([[0.0, 4.0, 2.0], [0.0, 3.0, 0.0]]), pred.vel[:1, -1]])
    t_land = jnp.array([0.6, 0.6, 0.6, 0.6, 0.6, 0.0])
    return pos, vel, vhp.plan_vhp(Q_LEFT, jnp.zeros(7), pos, vel, t_land=t_land, y_vhp=Y)


def test_statuses(batch):
    _, _, pl = batch
    status = np.asarray(pl.status)
    assert list(status) == [
        PlanStatus.CONVERGED,
        PlanStatus.CONVERGED,
        PlanStatus.INVALID_BALL,  # no legal bounce
        PlanStatus.INVALID_BALL,  # NaN
        PlanStatus.INFEASIBLE,  # may be struck, not by this player: the same status as the Focused Player's
        PlanStatus.INVALID_INPUT,  # t_land <= 0.05 s
    ]
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in (pl.q_f, pl.qd_f, pl.T))


@jax.jit
def _reference(pos, vel):
    """2 ms prediction, its plane crossing and the racket targets there, for two balls."""

    def one(x, v):
        pred = predictmod.predict(x, v, None, P, horizon=1.6, integrator="rk4")  # as the VHP predicts
        cross = vhp.plane_crossing(pred, Y, P)
        _, v_des, n_des = vhp.racket_targets(cross.pos, cross.vel, jnp.zeros(3), targets.default_goal(P), 0.6, P)
        fine = predictmod.predict(x, v, None, P, dt=5e-4, horizon=1.6, integrator="rk4")
        after = fine.t > fine.table.time
        t_fine = fine.t[jnp.argmax(after & (fine.pos[:, 1] >= Y))]
        return pred.pos[:, 1], pred.table.time, cross.pos, v_des, n_des, t_fine

    return jax.vmap(one)(pos, vel)


@pytest.fixture(scope="module")
def reference(batch):
    pos, vel, _ = batch
    return _reference(pos[:2], vel[:2])


def test_hitting_time_is_the_plane_crossing_time(batch, reference):
    _, _, pl = batch
    path_y, t_bounce, _, _, _, t_fine = reference
    for i in (0, 1):
        T = float(pl.T[i])
        assert T > float(t_bounce[i])  # after the bounce
        k = int(np.floor(T / 0.002))
        y0, y1 = float(path_y[i, k]), float(path_y[i, k + 1])
        assert y0 < Y <= y1  # inside the step that crosses the plane
        assert abs(y0 + (T - k * 0.002) / 0.002 * (y1 - y0) - Y) < 1e-9
        assert abs(float(t_fine[i]) - T) < 2e-3  # the 2 ms path agrees with a fine one


def test_ik_reaches_the_hitting_point_and_normal(batch, reference):
    _, _, pl = batch
    _, _, hit, v_des, n_des, _ = reference
    s = kinematics.racket_state(pl.q_f[:2], pl.qd_f[:2])
    for i in (0, 1):
        assert float(jnp.linalg.norm(s.pos[i] - hit[i])) < 1e-3
        assert 1.0 - float(jnp.dot(pl.face[i] * s.normal[i], n_des[i])) < 1e-3
        assert float(jnp.linalg.norm(s.vel[i] - v_des[i])) < 1e-2  # q̇_f = J⁺ v_des (64)


def test_nominal_plan_verifies_as_returned(batch):
    pos, vel, pl = batch
    check = verify_plan(pl, pos, vel, None, P)
    assert int(check.outcome[0]) == Outcome.RETURNED
    assert bool(check.limits_ok[0])


def test_m11_formulas_equal_the_inverse_model_without_spin_and_friction():
    bp = P.ball.__class__(racket_friction=0.0)
    key = jax.random.PRNGKey(0)
    i = jnp.array([0.5, 4.0, -1.0]) + 0.5 * jax.random.normal(key, (20, 3))
    o = jnp.array([0.0, -5.0, 1.5]) + 0.5 * jax.random.normal(jax.random.PRNGKey(1), (20, 3))

    @jax.jit
    def both(i, o):
        v_m, n_m = vhp.racket_m11(i, o, bp)
        return v_m, n_m, *ball.racket_inverse(i, None, o, bp), ball.racket_contact(i, None, v_m, n_m, bp)

    v_m, n_m, v_i, n_i, o_back = both(i, o)
    np.testing.assert_allclose(n_m, n_i, atol=1e-12)
    np.testing.assert_allclose(v_m, v_i, atol=1e-12)
    np.testing.assert_allclose(o_back, o, atol=1e-12)


def test_four_stage_movement_passes_through_the_hit(batch):
    _, _, pl = batch
    one = jax.tree.map(lambda a: a[0], pl._replace(multipliers=None))
    chain = jax.jit(vhp_stages.four_stage)(one)
    q, qd, qdd = jax.jit(vhp_stages.evaluate_four_stage)(chain, jnp.stack([0.0, one.T, one.T + one.T_rest]))
    np.testing.assert_allclose(q[0], one.q0, atol=1e-9)
    np.testing.assert_allclose(q[1], one.q_f, atol=1e-9)
    np.testing.assert_allclose(qd[1], one.qd_f, atol=1e-9)
    np.testing.assert_allclose(q[2], one.q_rest, atol=1e-9)
    assert float(chain.times[3] - chain.times[2]) == pytest.approx(0.08)


Q_CENTRE = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])
CENTRE_POS = jnp.array([0.0, -4.11, -0.76])
CENTRE_VEL = jnp.array([[0.0, 4.0, 3.84], [0.05, 4.05, 3.84], [-0.05, 3.95, 3.86], [0.0, 4.1, 3.8]])
"""The centre gun's nominal ball (docs/frame.md) and three nearby ones: slow, they reach y = −0.6 ≈ 1.1 s after
the loop's first planning ticks."""


@pytest.fixture(scope="module")
def centre():
    pred = jax.jit(lambda x, v: predictmod.predict(x, v, None, P, horizon=0.1))(
        jnp.broadcast_to(CENTRE_POS, (4, 3)), CENTRE_VEL
    )
    pos, vel = pred.pos[:, -1], pred.vel[:, -1]
    return pos, vel, vhp.plan_vhp(Q_CENTRE, jnp.zeros(7), pos, vel, y_vhp=Y)  # the batch fixture's compilation


def test_held_strike_stays_within_limits_where_one_cubic_does_not(centre):
    pos, vel, pl = centre
    assert list(np.asarray(pl.status)) == [PlanStatus.CONVERGED] * 4
    t_start = np.asarray(pl.t_start)
    assert np.all(t_start > 0.2) and np.all(t_start < np.asarray(pl.T) - 0.15)
    single = pl._replace(t_start=jnp.zeros(4))  # the same hitting states, one cubic over the whole T
    strike, _ = single.segments()
    excess = jnp.max(jnp.stack([jnp.max(v, axis=-1) for v in ttjax.planning.limits.limit_violations(strike, P.wam)]), 0)
    assert float(excess[0]) > 0.1  # the nominal ball: the one cubic swings far past a joint limit
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), pl._replace(multipliers=None), single)
    check = verify_plan(both, jnp.concatenate([pos, pos]), jnp.concatenate([vel, vel]), None, P)
    assert bool(jnp.all(check.limits_ok[:4]))  # executed as planned (Plan.evaluate): within limits
    assert list(np.asarray(check.outcome[:4])) == [Outcome.RETURNED] * 4
    assert not bool(check.limits_ok[4])
    np.testing.assert_allclose(check.hit_time[:4], pl.T, atol=5e-3)  # the hit at T, after the hold
