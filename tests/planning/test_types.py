"""``Plan.evaluate``: plain strike and return unchanged bit for bit; the held strike (``t_start``) continuous."""

import jax
import jax.numpy as jnp
import numpy as np

import ttjax
from ttjax.planning import limits, trajectory
from ttjax.planning.types import Plan

P = ttjax.Params()
Q0 = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])
QF = jnp.array([0.45, 0.55, -0.2, 1.2, -1.5, 0.3, 0.1])
QDF = jnp.array([1.5, 2.0, -0.5, -1.0, 0.8, 0.4, 0.2])


def _plan(qd0, t_start=None):
    """A batch of 3 plans (different T), strike from (Q0, qd0)."""
    z = jnp.zeros(3)
    T = jnp.array([0.6, 1.1, 0.9])
    b = lambda a: jnp.broadcast_to(a, (3, 7))
    return Plan(
        b(Q0),
        b(qd0),
        b(QF),
        b(QDF),
        T,
        b(Q0),
        z + 1.0,
        z + 1.0,
        jnp.zeros(3, jnp.int32),
        z,
        z,
        z,
        jnp.zeros(3, jnp.int32),
        None,
        t_start,
    )


_eval = jax.jit(lambda plan, t: plan.evaluate(t))  # one compilation per pytree structure


def test_plans_without_a_hold_evaluate_exactly_as_the_strike_and_return():
    plan = _plan(jnp.array([0.3, -0.2, 0.1, 0.0, 0.5, -0.4, 0.2]))  # moving at the start, as after a replan
    t = jnp.concatenate([jnp.array([-0.01, 0.0]), jnp.linspace(1e-3, 2.2, 301), plan.T])[:, None]
    strike, ret = trajectory.strike_and_return(plan.q0, plan.qd0, plan.q_f, plan.qd_f, plan.T, plan.q_rest, 1.0)
    ref = trajectory.evaluate_strike_and_return(strike, ret, t)
    for a, b in zip(plan.evaluate(t), ref, strict=True):
        np.testing.assert_array_equal(a, b)  # eager: the unchanged code path
    jitted = _eval(plan, t)
    for a, b in zip(_eval(plan.with_start(), t), jitted, strict=True):
        np.testing.assert_array_equal(a, b)  # t_start = 0 (what the closed loop stores) changes no bit
    assert plan.with_start().t_start.shape == (3,)


def test_held_strike_is_continuous_and_reaches_the_hitting_state_at_T():
    t_start = jnp.array([0.2, 0.55, 0.0])
    plan = _plan(jnp.zeros(7), t_start)
    T = plan.T
    eps = 1e-7
    q, qd, qdd = _eval(plan, jnp.stack([t_start - eps, t_start, t_start + eps, T - eps, T, T + eps, 0.5 * t_start]))
    # the hold: at q0, at rest
    np.testing.assert_array_equal(q[0, :2], np.broadcast_to(Q0, (2, 7)))
    np.testing.assert_array_equal(qd[6], 0.0)
    np.testing.assert_array_equal(q[6], np.broadcast_to(Q0, (3, 7)))
    # continuous in position and velocity where the strike starts and where it hands over to the return
    for i, j in ((0, 2), (3, 5)):
        np.testing.assert_allclose(q[j], q[i], atol=2 * eps * 10.0)
        np.testing.assert_allclose(qd[j], qd[i], atol=2 * eps * 200.0)
    # the hitting state at T (measured from the plan's start, not from the strike's)
    np.testing.assert_allclose(q[4], np.broadcast_to(QF, (3, 7)), atol=1e-12)
    np.testing.assert_allclose(qd[4], np.broadcast_to(QDF, (3, 7)), atol=1e-12)
    # the strike after the hold is the cubic of duration T − t_start, shifted
    s = trajectory.cubic(plan.q0, plan.qd0, plan.q_f, plan.qd_f, T - t_start)
    mid = t_start + 0.5 * (T - t_start)
    np.testing.assert_allclose(_eval(plan, mid)[0], trajectory.evaluate(s, 0.5 * (T - t_start))[0], atol=1e-14)
    assert np.all(np.abs(np.asarray(qdd[4])) < 1e3)


QF_LIMIT = QF.at[5].set(-1.5)  # 0.1 rad above joint 6's lower limit, moving away from it at the hit
QDF_LIMIT = QDF.at[5].set(2.6)


def _excess(c):
    m = limits.limit_margins(c, P.wam)
    rel = lambda x, lim: x / jnp.asarray(lim)
    return max(float(jnp.max(v)) for v in (m.q_lower, m.q_upper, rel(m.qd, P.wam.qd_max), rel(m.qdd, P.wam.qdd_max)))


def test_strike_start_holds_only_at_rest_and_prefers_the_cheapest_feasible_strike():
    args = (QF_LIMIT, QDF_LIMIT, 1.1, P.wam, limits.STRIKE_DURATIONS)
    one = jax.jit(lambda qd0: limits.strike_start(Q0, qd0, *args, tol=0.0))
    assert _excess(trajectory.cubic(Q0, jnp.zeros(7), QF_LIMIT, QDF_LIMIT, 1.1)) > 0.05  # one cubic: dips past
    rest = one(jnp.zeros(7))
    moving = one(jnp.full(7, 1e-3))
    assert float(moving.t_start) == 0.0 and not bool(moving.limits_ok)  # no hold while moving
    assert 0.0 < float(rest.t_start) < 1.1
    assert bool(rest.limits_ok) and _excess(rest.strike) <= 0.0
    np.testing.assert_allclose(float(rest.strike.T), 1.1 - float(rest.t_start), rtol=1e-14)
    for d in limits.STRIKE_DURATIONS:  # no feasible candidate is cheaper
        c = trajectory.cubic(Q0, jnp.zeros(7), QF_LIMIT, QDF_LIMIT, d)
        if _excess(c) <= 0.0:
            assert float(trajectory.cost(c)) >= float(rest.cost) * (1 - 1e-12)
