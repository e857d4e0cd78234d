"""Warm-start libraries: NPZ round trip, k-NN returns a stored plan for a stored ball, regression."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.planning import warmstart
from ttjax.planning.types import Plan, PlanStatus

N = 50


def _library() -> warmstart.Library:
    rng = np.random.default_rng(0)
    pos = np.array([0.4, -3.2, -0.3]) + 0.1 * rng.standard_normal((N, 3))
    vel = np.array([-1.0, 4.5, 1.0]) + 0.1 * rng.standard_normal((N, 3))
    z = np.zeros(N)
    status = np.where(np.arange(N) % 10 == 3, PlanStatus.INFEASIBLE, PlanStatus.CONVERGED).astype(np.int32)
    plans = Plan(
        q0=np.zeros((N, 7)),
        qd0=np.zeros((N, 7)),
        q_f=rng.standard_normal((N, 7)),
        qd_f=rng.standard_normal((N, 7)),
        T=0.5 + 0.1 * rng.uniform(size=N),
        q_rest=np.zeros((N, 7)),
        T_rest=z + 1.0,
        face=np.where(np.arange(N) % 2 == 0, 1.0, -1.0),
        status=status,
        cost=z,
        eq_violation=z,
        ineq_violation=z,
        iterations=np.arange(N, dtype=np.int32),
    )
    return warmstart.from_plans(pos, vel, plans, player="focused", meta={"gun": "left"})


LIB = _library()


@partial(jax.jit, static_argnames=("k",))
def _knn_init(pos, vel, k):
    return warmstart.knn_init(LIB, pos, vel, jnp.zeros(7), k=k)


@partial(jax.jit, static_argnames=("k",))
def _knn(pos, vel, k):
    return warmstart.knn(LIB, pos, vel, k=k)


def test_saved_library_round_trips(tmp_path):
    lib = LIB
    path = warmstart.save_library(lib, tmp_path / "lib.npz")
    back = warmstart.load_library(path)
    assert back.player == "focused" and back.meta == {"gun": "left"}
    for name in warmstart.LIBRARY_ARRAYS:
        np.testing.assert_array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(lib, name)))


def test_knn_returns_the_stored_plan_for_a_stored_ball():
    lib = LIB
    idx = jnp.array([0, 7, 12])
    init = _knn_init(lib.ball_pos[idx], lib.ball_vel[idx], 5)
    np.testing.assert_allclose(init.q_f, lib.q_f[idx], atol=1e-12)
    np.testing.assert_allclose(init.qd_f, lib.qd_f[idx], atol=1e-12)
    np.testing.assert_allclose(init.T, lib.T[idx], atol=1e-12)
    np.testing.assert_array_equal(init.face, lib.face[idx])
    assert bool(jnp.all(init.status == PlanStatus.CONVERGED)) and init.multipliers is None


def test_knn_skips_unconverged_entries_and_averages_one_face():
    lib = LIB
    got, dist = _knn(lib.ball_pos[3], lib.ball_vel[3], 4)  # entry 3 is INFEASIBLE
    assert 3 not in np.asarray(got) and bool(jnp.all(dist > 0))
    query_p, query_v = lib.ball_pos[3] + 0.01, lib.ball_vel[3]
    init = _knn_init(query_p, query_v, 4)
    idx, _ = _knn(query_p, query_v, 4)
    same = np.asarray(lib.face[idx] == lib.face[idx[0]])
    lo = np.asarray(lib.q_f[idx][same]).min(0)
    hi = np.asarray(lib.q_f[idx][same]).max(0)
    assert np.all(np.asarray(init.q_f) >= lo - 1e-12) and np.all(np.asarray(init.q_f) <= hi + 1e-12)
    assert float(init.face) == float(lib.face[idx[0]])


def test_small_library_is_one_call_of_its_own_size(monkeypatch):
    """16 balls are planned as one batch of 16, not padded to the default chunk of 200 (12x the work)."""
    shapes = []

    def fake_plan(q0, qd0, pos, vel, **kw):
        n = pos.shape[0]
        shapes.append(n)
        z = np.zeros(n)
        return Plan(
            np.asarray(q0),
            np.asarray(qd0),
            np.zeros((n, 7)),
            np.zeros((n, 7)),
            z + 0.5,
            np.asarray(q0),
            z + 1.0,
            z + 1.0,
            np.zeros(n, np.int32),
            z,
            z,
            z,
            np.zeros(n, np.int32),
        )

    monkeypatch.setattr("ttjax.planning.planner.plan", fake_plan)
    rng = np.random.default_rng(1)
    lib = warmstart.build_library(rng.standard_normal((16, 3)), rng.standard_normal((16, 3)), np.zeros(7))
    assert shapes == [16] and lib.ball_pos.shape == (16, 3)
    warmstart.build_library(rng.standard_normal((5, 3)), rng.standard_normal((5, 3)), np.zeros(7), chunk=2)
    assert shapes[1:] == [2, 2, 2]
