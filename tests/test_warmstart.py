"""Warm-start libraries: NPZ round trip, k-NN returns a stored plan for a stored ball, regression."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import warmstart
from ttjax.plan_types import Plan, PlanStatus

N = 50


def _library() -> warmstart.Library:
    k = jax.random.split(jax.random.PRNGKey(0), 5)
    pos = jnp.array([0.4, -3.2, -0.3]) + 0.1 * jax.random.normal(k[0], (N, 3))
    vel = jnp.array([-1.0, 4.5, 1.0]) + 0.1 * jax.random.normal(k[1], (N, 3))
    z = jnp.zeros(N)
    status = jnp.where(jnp.arange(N) % 10 == 3, PlanStatus.INFEASIBLE, PlanStatus.CONVERGED).astype(jnp.int32)
    plans = Plan(
        q0=jnp.zeros((N, 7)),
        qd0=jnp.zeros((N, 7)),
        q_f=jax.random.normal(k[2], (N, 7)),
        qd_f=jax.random.normal(k[3], (N, 7)),
        T=0.5 + 0.1 * jax.random.uniform(k[4], (N,)),
        q_rest=jnp.zeros((N, 7)),
        T_rest=z + 1.0,
        face=jnp.where(jnp.arange(N) % 2 == 0, 1.0, -1.0),
        status=status,
        cost=z,
        eq_violation=z,
        ineq_violation=z,
        iterations=jnp.arange(N, dtype=jnp.int32),
    )
    return warmstart.from_plans(pos, vel, plans, player="focused", meta={"gun": "left"})


def test_saved_library_round_trips(tmp_path):
    lib = _library()
    path = warmstart.save_library(lib, tmp_path / "lib.npz")
    back = warmstart.load_library(path)
    assert back.player == "focused" and back.meta == {"gun": "left"}
    for name in warmstart._ARRAYS:
        np.testing.assert_array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(lib, name)))


def test_knn_returns_the_stored_plan_for_a_stored_ball():
    lib = _library()
    idx = jnp.array([0, 7, 12])
    init = warmstart.knn_init(lib, lib.ball_pos[idx], lib.ball_vel[idx], jnp.zeros(7), k=5)
    np.testing.assert_allclose(init.q_f, lib.q_f[idx], atol=1e-12)
    np.testing.assert_allclose(init.qd_f, lib.qd_f[idx], atol=1e-12)
    np.testing.assert_allclose(init.T, lib.T[idx], atol=1e-12)
    np.testing.assert_array_equal(init.face, lib.face[idx])
    assert bool(jnp.all(init.status == PlanStatus.CONVERGED)) and init.multipliers is None


def test_knn_skips_unconverged_entries_and_averages_one_face():
    lib = _library()
    got, dist = warmstart.knn(lib, lib.ball_pos[3], lib.ball_vel[3], k=4)  # entry 3 is INFEASIBLE
    assert 3 not in np.asarray(got) and bool(jnp.all(dist > 0))
    query_p, query_v = lib.ball_pos[3] + 0.01, lib.ball_vel[3]
    init = warmstart.knn_init(lib, query_p, query_v, jnp.zeros(7), k=4)
    idx, _ = warmstart.knn(lib, query_p, query_v, k=4)
    same = np.asarray(lib.face[idx] == lib.face[idx[0]])
    lo = np.asarray(lib.q_f[idx][same]).min(0)
    hi = np.asarray(lib.q_f[idx][same]).max(0)
    assert np.all(np.asarray(init.q_f) >= lo - 1e-12) and np.all(np.asarray(init.q_f) <= hi + 1e-12)
    assert float(init.face) == float(lib.face[idx[0]])
