"""Robust plans under the ball-state covariance (ttjax.planning.robust, ``ttjax.plan(..., robust=Σ)``).

Default run: the argument checks (before anything compiles), the sigma points, and the offset over the
sigma points on a constructed case with straight-line balls (a small program). The plans themselves are
``slow``: one robust and one mean-state planner program for a batch of three balls, shared by the tests
through a module fixture, take several minutes to compile on a 2-core CPU.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ttjax
from ttjax.constants import GUN, INIT_POSTURES
from ttjax.params import Params
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import pipeline, robust, targets
from ttjax.planning import strike as strikemod
from ttjax.planning.types import PlannerConfig, PlanStatus, StrikeRequest

Q_CENTRE = np.array(INIT_POSTURES["centre"])
POS, VEL = (np.array(a) for a in GUN["centre"])
EKF_LIKE = np.diag([1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-2])
"""An EKF-like covariance after 12 frames of 2 cm noise: 1 cm in position, 0.1 m/s in velocity."""


def _plan(cov, **kw):
    return ttjax.plan(Q_CENTRE, np.zeros(7), POS, VEL, player="focused", robust=cov, **kw)


# argument checks: before anything compiles --------------------------------------------------------------


@pytest.mark.parametrize(
    "cov, words",
    [
        (np.eye(3), "shape (..., 6, 6)"),
        (np.zeros((2, 6, 5)), "shape (..., 6, 6)"),
        (np.diag([1.0, 1, 1, 1, 1, -1e-3]), "positive semi-definite"),
        (np.eye(6) + np.triu(np.ones((6, 6)), 1) * 1e-3, "not symmetric"),
        (np.full((6, 6), np.nan), "non-finite"),
        (np.zeros((4, 6, 6)), "does not broadcast"),
    ],
)
def test_bad_covariance_is_a_one_line_error_naming_robust(cov, words):
    q0 = np.broadcast_to(Q_CENTRE, (3, 7))
    with pytest.raises(ValueError, match="^robust: ") as e:
        ttjax.plan(q0, np.zeros((3, 7)), POS, VEL, player="focused", robust=cov)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_robust_needs_the_focused_player():
    with pytest.raises(ValueError, match="^robust: only the 'focused' player"):
        ttjax.plan(Q_CENTRE, np.zeros(7), POS, VEL, player="defensive", robust=EKF_LIKE)


@pytest.mark.parametrize(
    "field, value", [("robust_weight", -1.0), ("robust_weight", float("inf")), ("robust_iterations", 0)]
)
def test_planner_config_checks_robust_fields(field, value):
    with pytest.raises(ValueError, match=f"^{field}: "):
        PlannerConfig(**{field: value})


def test_robust_solver_call_adds_the_residuals_and_budget():
    config = PlannerConfig(robust_iterations=123)
    call = pipeline.solver_call("focused", config, robust_plan=True)
    assert call.residuals is robust.residuals and call.config.max_iterations == 123
    plain = pipeline.solver_call("focused", config)
    assert plain.residuals is None and plain.config.max_iterations == config.solver.max_iterations


# sigma points -------------------------------------------------------------------------------------------


def test_sigma_points_match_the_first_two_moments():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    cov = a @ a.T * 1e-2
    mean = rng.normal(size=6)
    pts, w = jax.jit(robust.sigma_points)(jnp.asarray(mean), jnp.asarray(cov))
    pts, w = np.asarray(pts), np.asarray(w)
    assert pts.shape == (13, 6) and np.isclose(w.sum(), 1.0) and np.all(w >= 0)
    np.testing.assert_allclose(w @ pts, mean, atol=1e-12)
    dev = pts - mean
    np.testing.assert_allclose((w[:, None] * dev).T @ dev, cov, atol=1e-12)
    # a singular (here zero) covariance: every point is the mean
    pts0, _ = jax.jit(robust.sigma_points)(jnp.asarray(mean), jnp.zeros((6, 6)))
    np.testing.assert_array_equal(np.asarray(pts0), np.broadcast_to(mean, (13, 6)))


# the offset over the sigma points: straight-line balls --------------------------------------------------


@jax.jit
def _straight(deltas, weights):
    """Sigma balls flying straight lines past a resting racket (the centre posture): ball i is at
    r + r_B n + δᵢ at T = 0.5 s, moving with u = −3 n + e (e in the racket plane); W = 2. Returns the
    offsets, the expected offset, the residuals and (n, e, u), from one small program."""
    params = Params()
    q_f = jnp.asarray(Q_CENTRE)
    r, n, _ = kinematics.racket_hit_state(q_f, jnp.zeros(7), params.wam)
    e = jnp.cross(n, jnp.array([0.0, 0.0, 1.0]))
    e = e / jnp.linalg.norm(e)
    u = -3.0 * n + e
    T, dt, k = 0.5, 0.01, 101
    t = jnp.arange(k) * dt
    pos = r + params.ball.ball_radius * n + deltas[:, None, :] + (t - T)[None, :, None] * u
    zeros = jnp.zeros((k, 3))
    problem = strikemod.StrikeProblem(
        q0=q_f,
        qd0=jnp.zeros(7),
        q_rest=q_f,
        T_rest=jnp.asarray(1.0),
        table=targets.HitTable(jnp.asarray(dt), zeros, zeros, zeros, zeros, zeros),
        spin=jnp.zeros(3),
        t_lo=jnp.asarray(0.1),
        t_hi=jnp.asarray(0.9),
        face=jnp.asarray(1.0),
        weights=jnp.ones(7),
        params=params,
        sigma=robust.SigmaPaths(pos, jnp.broadcast_to(u, pos.shape), weights, jnp.asarray(2.0)),
    )
    x = strikemod.join(q_f, jnp.zeros(7), jnp.asarray(T))
    d = robust.offsets(x, problem)
    return d, robust.expected_offset(x, problem), robust.residuals(x, problem), (n, e, u)


def _w(weights):
    return jnp.asarray(np.asarray(weights, np.float64))  # one dtype and weak type: one compiled _straight


def test_offsets_are_the_in_plane_offsets_where_the_balls_meet_the_face():
    deltas = 0.03 * np.random.default_rng(1).normal(size=(4, 3))
    d, _, _, (n, e, u) = _straight(jnp.asarray(deltas), _w([0.25] * 4))
    n, e, u = (np.asarray(a) for a in (n, e, u))
    tau = deltas @ n / 3.0  # n·(b − r) = r_B at T + τ: n·δ − 3τ = 0
    np.testing.assert_allclose(np.asarray(d), deltas - np.outer(deltas @ n, n) + tau[:, None] * e, atol=1e-12)
    # a pure along-track shift (the ball early or late on the same line) is no offset at the contact
    d_track = _straight(jnp.asarray(np.outer([0.05, -0.04, 0.02, 0.0], u)), _w([0.25] * 4))[0]
    np.testing.assert_allclose(np.asarray(d_track), 0.0, atol=1e-12)


def test_expected_offset_and_residuals_weigh_the_sigma_points():
    # point 0 is the centre (the mean ball, touching the racket: d₀ = 0, as where (31) holds)
    deltas = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.04], [0.05, 0.05, 0.05]])
    d, e2, r, _ = _straight(jnp.asarray(deltas), _w([0.25, 0.5, 0.25, 0.0]))
    d, e2, r = np.asarray(d), float(e2), np.asarray(r)
    assert e2 > 0 and np.sum(d[3] ** 2) > 0  # the zero-weight point's offset does not count
    np.testing.assert_allclose(d[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(e2, 0.5 * np.sum(d[1] ** 2) + 0.25 * np.sum(d[2] ** 2), rtol=1e-12)
    rr = Params().ball.racket_radius
    np.testing.assert_allclose(0.5 * r @ r, 2.0 * e2 / rr**2, rtol=1e-12)  # ½‖r‖² = W E‖d‖²/r_R², W = 2
    # the residuals are offsets relative to the centre's: with every sigma ball at the mean they vanish
    # wherever the racket is (here one displaced by 3 cm in x: every dᵢ = d₀ ≠ 0)
    shifted = np.full((4, 3), 0.0) + np.array([0.03, 0.0, 0.0])
    d_s, _, r_s, _ = _straight(jnp.asarray(shifted), _w([0.25, 0.5, 0.25, 0.0]))
    assert np.linalg.norm(np.asarray(d_s)[0]) > 0.01
    np.testing.assert_array_equal(np.asarray(r_s), 0.0)


def test_hit_probability_is_the_rayleigh_chance():
    rr = Params().ball.racket_radius
    np.testing.assert_allclose(robust.hit_probability(rr**2, Params()), 1 - np.exp(-1.0), rtol=1e-12)
    assert float(robust.hit_probability(0.0, Params())) == 1.0


# plans (slow: compiling) --------------------------------------------------------------------------------


def _balls(n=3):
    """Three centre-gun balls 0.2 s after launch, with the EKF-like covariance and per-ball variations."""
    rng = np.random.default_rng(2)
    pos0 = POS + 0.05 * rng.normal(size=(n, 3))
    vel0 = VEL + 0.05 * rng.normal(size=(n, 3))
    pred = predictmod.predict(
        jnp.asarray(pos0), jnp.asarray(vel0), None, Params(), dt=0.002, horizon=0.2, integrator="rk4"
    )
    return np.asarray(pred.pos)[:, -1], np.asarray(pred.vel)[:, -1]


@pytest.fixture(scope="module")
def plans():
    """Mean-state, zero-covariance and EKF-covariance plans of the same three balls (one compiled
    program per mode and batch), and the expected offsets of the mean and robust plans."""
    pos, vel = _balls()
    n = pos.shape[0]
    q0 = np.broadcast_to(Q_CENTRE, (n, 7))
    mean = ttjax.plan(q0, np.zeros((n, 7)), pos, vel, player="focused")
    zero = ttjax.plan(q0, np.zeros((n, 7)), pos, vel, player="focused", robust=np.zeros((n, 6, 6)))
    rob = ttjax.plan(q0, np.zeros((n, 7)), pos, vel, player="focused", robust=EKF_LIKE)
    config = PlannerConfig()
    request = StrikeRequest(
        jnp.asarray(q0),
        jnp.zeros((n, 7)),
        jnp.asarray(pos),
        jnp.asarray(vel),
        jnp.zeros((n, 3)),
        jnp.broadcast_to(targets.default_goal(Params()), (n, 3)),
        jnp.full((n,), config.t_land),
        jnp.asarray(q0),
    )

    def offset(plan):
        def one(p, r):
            prob = pipeline.prepare(r, Params(), config, None, jnp.asarray(EKF_LIKE)).problem._replace(face=p.face)
            return robust.expected_offset(strikemod.join(p.q_f, p.qd_f, p.T), prob)

        return np.asarray(jax.jit(jax.vmap(one))(plan._replace(multipliers=None), request))

    return {"mean": mean, "zero": zero, "robust": rob, "e_mean": offset(mean), "e_robust": offset(rob)}


@pytest.mark.slow
def test_zero_covariance_gives_the_mean_plan(plans):
    mean, zero = plans["mean"], plans["zero"]
    assert np.all(np.asarray(mean.status) == PlanStatus.CONVERGED)
    np.testing.assert_array_equal(np.asarray(zero.status), np.asarray(mean.status))
    np.testing.assert_allclose(np.asarray(zero.T), np.asarray(mean.T), atol=1e-4)
    np.testing.assert_allclose(np.asarray(zero.q_f), np.asarray(mean.q_f), atol=1e-3)
    np.testing.assert_allclose(np.asarray(zero.qd_f), np.asarray(mean.qd_f), atol=1e-2)


@pytest.mark.slow
def test_robust_plans_are_defined_and_reduce_the_expected_offset(plans):
    rob = plans["robust"]
    assert rob.status.shape == (3,) and rob.T.shape == (3,)
    assert np.all(np.asarray(rob.status) == PlanStatus.CONVERGED)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in (rob.q_f, rob.qd_f, rob.T, rob.cost))
    assert np.all(plans["e_robust"] < plans["e_mean"])
    # it hits earlier, before the prediction error has grown
    assert np.all(np.asarray(rob.T) < np.asarray(plans["mean"].T))
