"""The strike problems' own Hessian of the Lagrangian (``lagrangian_hessian`` of the Focused and Defensive
Players: effort and joint limits joint by joint, the racket constraints' curvature in closed form) against
the dense forward-over-reverse Hessian of the same Lagrangian, in float64."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ttjax
from ttjax.physics import predict as predictmod
from ttjax.planning import pipeline, strike, targets
from ttjax.planning.players import defensive, focused
from ttjax.planning.types import PlannerConfig, StrikeRequest

P = ttjax.Params()
Q_CENTRE = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])
SUPPLIED = {"focused": focused.lagrangian_hessian, "defensive": defensive.lagrangian_hessian}
LIMIT_ROWS = 56  # strike and return, 8 kinds of limit term × 7 joints: the last rows of both players' ineq


def _lagrangian(player):
    objective, residuals, eq, ineq, _ = pipeline.PROBLEMS[player]

    def lagrangian(x, p, w_eq, w_in):
        r = jnp.zeros(0) if residuals is None else residuals(x, p)
        return objective(x, p) + 0.5 * jnp.dot(r, r) + jnp.dot(w_eq, eq(x, p)) + jnp.dot(w_in, ineq(x, p))

    return lagrangian, eq, ineq


def _assert_equal_hessians(player, x, p, rng, dense, supplied):
    """The supplied Hessian equals the dense one to 1e-10 of its largest entry at x (one problem or a vmapped
    batch), with general weights; and the limit rows' curvature is part of it."""
    _, eq, ineq = _lagrangian(player)
    one = lambda a: a if x.ndim == 1 else a[0]
    x0, p0 = one(x), jax.tree.map(one, p)
    batch = x.shape[:-1]
    w_eq = jnp.asarray(rng.standard_normal(batch + jax.eval_shape(eq, x0, p0).shape))
    w_in = jnp.asarray(rng.uniform(0.0, 2.0, batch + jax.eval_shape(ineq, x0, p0).shape))
    want = np.asarray(dense(x, p, w_eq, w_in))
    got = np.asarray(supplied(x, p, w_eq, w_in))
    scale = np.max(np.abs(want), axis=(-2, -1), keepdims=True)
    err = np.max(np.abs(got - want) / scale)
    assert err < 1e-10, f"{player}: supplied Hessian off by {err:.2e} of its largest entry"
    # not a Hessian that only agrees where the limit weights vanish: they change it
    no_limits = np.asarray(dense(x, p, w_eq, w_in.at[..., -LIMIT_ROWS:].set(0.0)))
    assert np.all(np.max(np.abs(want - no_limits), axis=(-2, -1)) > 1e-6 * scale[..., 0, 0])


def _constructed_problem(rng, face):
    """A Focused-Player strike problem with a smooth made-up hitting table (ballistic ball path, slowly turning
    desired normal and velocity) and a point x off any symmetry (no ties among the cubics' extrema)."""
    K, dt = 30, 0.01
    t = jnp.arange(K) * dt
    ball = (
        jnp.array([0.3, -0.4, -0.2])
        + t[:, None] * jnp.array([0.1, 2.0, 1.0])
        - 0.5 * 9.81 * t[:, None] ** 2 * jnp.array([0, 0, 1.0])
    )
    normal = jnp.stack([jnp.sin(2 * t), -jnp.ones(K), 0.3 + t], axis=1)
    vel = jnp.stack([0.5 + t, 1.5 - t**2, 0.8 * jnp.cos(3 * t)], axis=1)
    table = targets.HitTable(
        jnp.asarray(dt), ball, vel, vel, vel, normal / jnp.linalg.norm(normal, axis=1, keepdims=True)
    )
    q0 = Q_CENTRE + jnp.asarray(rng.uniform(-0.3, 0.3, 7))
    prob = strike.StrikeProblem(
        q0, jnp.asarray(rng.uniform(-0.5, 0.5, 7)), Q_CENTRE, jnp.asarray(1.0), table, jnp.zeros(3),
        jnp.asarray(0.05), jnp.asarray(0.25), jnp.asarray(face), jnp.ones(7), P,
    )  # fmt: skip
    x = strike.join(q0 + jnp.asarray(rng.uniform(-0.4, 0.4, 7)), jnp.asarray(rng.uniform(-2, 2, 7)), jnp.asarray(0.137))
    return x, prob


@pytest.mark.slow
@pytest.mark.parametrize("face", [1.0, -1.0])
def test_focused_hessian_equals_the_dense_one_on_constructed_problems(face):
    """Slow: compiling the two Hessians takes ≈ 9 s at the tests' XLA level (2-core CPU), over the default
    suite's per-test budget."""
    rng = np.random.default_rng(int(face > 0))
    lagrangian, _, _ = _lagrangian("focused")
    dense, supplied = jax.jit(jax.hessian(lagrangian)), jax.jit(focused.lagrangian_hessian)
    for _ in range(2):
        x, prob = _constructed_problem(rng, face)
        _assert_equal_hessians("focused", x, prob, rng, dense, supplied)


@pytest.mark.slow
@pytest.mark.parametrize("player", ["focused", "defensive"])
def test_supplied_hessian_equals_the_dense_one_on_gun_balls(player):
    """On the planners' own prepared problems of the three guns' mean balls, at points moved off the IK start
    (whose q̇_f = 0 of the resting joints ties the cubic's end accelerations: a kink, where two Hessians are
    right). Slow: the Defensive Player's dense Hessian differentiates the return flight twice (≈ 170 s of
    compile at the tests' XLA level)."""

    def after_launch(pos, vel):
        pred = predictmod.predict(jnp.asarray(pos), jnp.asarray(vel), None, P, horizon=0.2)
        return pred.pos[-1], pred.vel[-1]

    launches = [([0.4, -4.11, -0.76], [-1.08, 4.80, 3.84]), ([0.0, -4.11, -0.76], [0.0, 4.5, 3.6])]
    launches.append(([-0.4, -4.11, -0.76], [1.08, 4.80, 3.84]))
    balls = [after_launch(pos, vel) for pos, vel in launches]
    n = len(balls)
    rep = lambda a: jnp.broadcast_to(a, (n, *jnp.shape(a)))
    request = StrikeRequest(
        rep(Q_CENTRE), jnp.zeros((n, 7)), jnp.stack([b[0] for b in balls]), jnp.stack([b[1] for b in balls]),
        jnp.zeros((n, 3)), rep(targets.default_goal(P)), jnp.full(n, 0.6), rep(Q_CENTRE),
    )  # fmt: skip
    prep = jax.jit(jax.vmap(lambda r: pipeline.prepare(r, P, PlannerConfig())))(request)
    assert bool(jnp.all(prep.valid))
    lagrangian, _, _ = _lagrangian(player)
    dense = jax.jit(jax.vmap(jax.hessian(lagrangian)))
    supplied = jax.jit(jax.vmap(SUPPLIED[player]))
    rng = np.random.default_rng(0)
    for _ in range(2):
        x = prep.x0 + 0.05 * jnp.asarray(rng.standard_normal(prep.x0.shape)) * jnp.asarray([1.0] * 14 + [0.1])
        _assert_equal_hessians(player, x, prep.problem, rng, dense, supplied)
