"""Tests of ttjax.optim.compact.lane_cond: lax.cond for one element, the true branch only where taken in a batch."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.optim.compact import capacity, chunk_size, lane_cond


def _true(op):
    x, m = op
    return {"x": jnp.sin(x) * 2.0 + m @ x, "flag": jnp.any(x > 0.5)}


def _false(op):
    x, m = op
    return {"x": x - 1.0, "flag": jnp.asarray(False)}


def _reference(pred, x, m):
    return jax.vmap(lambda p, x, m: jax.lax.cond(p, _true, _false, (x, m)))(pred, x, m)


def _data(width, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(width, 3)), rng.normal(size=(width, 3, 3))


def test_one_element_is_lax_cond():
    x, m = _data(1)
    for p in (True, False):
        got = lane_cond(jnp.asarray(p), _true, _false, (x[0], m[0]))
        want = jax.lax.cond(p, _true, _false, (x[0], m[0]))
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("width", [1, 13, 40])
@pytest.mark.parametrize("fraction", [0.0, 0.3, 1.0])
def test_batched_equals_the_elementwise_cond(width, fraction):
    """Every element gets its own branch's result, whatever the chunking (partial last chunks included)."""
    x, m = _data(width, seed=width)
    pred = np.random.default_rng(1).random(width) < fraction
    got = jax.jit(jax.vmap(lambda p, x, m: lane_cond(p, _true, _false, (x, m))))(pred, x, m)
    want = _reference(pred, x, m)
    np.testing.assert_array_equal(np.asarray(got["flag"]), np.asarray(want["flag"]))
    np.testing.assert_allclose(np.asarray(got["x"]), np.asarray(want["x"]), rtol=1e-14, atol=1e-14)


def test_shared_predicate_and_shared_operands():
    """An unbatched predicate (a real conditional of the batch) and unbatched operand leaves."""
    x, m = _data(6)
    for p in (True, False):
        got = jax.vmap(lambda x, p=p: lane_cond(jnp.asarray(p), _true, _false, (x, jnp.asarray(m[0]))))(x)
        want = _reference(np.full(6, p), x, np.broadcast_to(m[0], (6, 3, 3)))
        np.testing.assert_allclose(np.asarray(got["x"]), np.asarray(want["x"]), rtol=1e-14, atol=1e-14)


def test_true_branch_runs_only_for_the_chunks_needed():
    """In a batch of 40 with 3 elements taking the true branch, the branch sees one chunk (8 elements,
    the 3 among them), not the 40 a select-based batched cond computes."""
    width = 40
    seen = []

    def true_fn(x):
        jax.debug.callback(lambda v: seen.append(float(v)), x)
        return x * 2.0

    x = jnp.arange(width, dtype=jnp.float64)
    pred = jnp.zeros(width, bool).at[jnp.array([4, 17, 31])].set(True)
    out = jax.jit(jax.vmap(lambda p, x: lane_cond(p, true_fn, lambda x: x, x)))(pred, x)
    jax.effects_barrier()
    np.testing.assert_array_equal(np.asarray(out), np.where(np.asarray(pred), 2.0 * np.arange(width), np.arange(width)))
    assert chunk_size(width) == 8 and chunk_size(1) == 1
    assert len(seen) == 8
    assert {4.0, 17.0, 31.0} <= set(seen)


@pytest.mark.parametrize("taking, computed", [(3, 10), (10, 10), (11, 40), (0, 0)])
def test_on_an_accelerator_the_true_branch_runs_once_over_a_quarter_gathered(monkeypatch, taking, computed):
    """Off the CPU (``jax.default_backend()`` at trace time) there is no chunk loop (it cost a GPU round
    18–33× its time): the true branch runs once over ``capacity`` (a quarter of the batch, 10 of 40)
    gathered elements when no more take it, over all 40 otherwise, and not at all when none does."""
    width = 40
    seen = []

    def true_fn(x):
        jax.debug.callback(lambda v: seen.append(float(v)), x)
        return x * 2.0

    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    x = jnp.arange(width, dtype=jnp.float64)
    taken = np.random.default_rng(taking).permutation(width)[:taking]
    pred = jnp.zeros(width, bool).at[jnp.asarray(taken, jnp.int32)].set(True)
    out = jax.jit(jax.vmap(lambda p, x: lane_cond(p, true_fn, lambda x: x, x)))(pred, x)
    jax.effects_barrier()
    np.testing.assert_array_equal(np.asarray(out), np.where(np.asarray(pred), 2.0 * np.arange(width), np.arange(width)))
    assert capacity(width) == 10 and capacity(13) == 8
    assert len(seen) == computed
    assert set(map(float, taken)) <= set(seen)


@pytest.mark.parametrize("width", [13, 40])
@pytest.mark.parametrize("fraction", [0.0, 0.2, 0.6, 1.0])
def test_gathered_batching_equals_the_elementwise_cond(width, fraction):
    x, m = _data(width, seed=width + 7)
    pred = np.random.default_rng(5).random(width) < fraction
    run = lambda p, x, m: lane_cond(p, _true, _false, (x, m), batching="gathered")
    got = jax.jit(jax.vmap(run))(pred, x, m)
    want = _reference(pred, x, m)
    np.testing.assert_array_equal(np.asarray(got["flag"]), np.asarray(want["flag"]))
    np.testing.assert_allclose(np.asarray(got["x"]), np.asarray(want["x"]), rtol=1e-14, atol=1e-14)


def test_unknown_batching_is_named():
    with pytest.raises(ValueError, match="batching"):
        lane_cond(jnp.asarray(True), _true, _false, (jnp.zeros(3), jnp.eye(3)), batching="loop")


def _far_point(x, a):
    return jnp.sum((x - a) ** 2)


def _disc(x, a):
    return jnp.array([x[0] + x[1] - 1.0, x[0] ** 2 + x[1] ** 2 - 4.0])


@pytest.mark.slow
def test_solver_with_compacted_branches_batched_equals_looped():
    """Slow: two solver compiles (one problem, a batch of 12), ≈ 9 s on the loaded 2-core CPU.

    ``SolverConfig.compact_branches``: a batch of problems whose steps pin variables at the box and
    land on other pieces of the model (the minimum (a, a) outside x + y ≤ 1 and the box [0, 0.45]²) is
    solved as each problem alone: same statuses and iterations, x to rounding."""
    from ttjax.optim.constrained import SolverConfig, solve

    config = SolverConfig(max_iterations=60, penalty=1e3, compact_branches=True)
    targets = jnp.asarray(np.linspace(0.3, 3.0, 12))[:, None] * jnp.array([1.0, 0.7])
    bounds = (jnp.zeros(2), jnp.full(2, 0.45))
    x0 = jnp.full(2, 0.1)
    run = lambda a: solve(_far_point, x0, a, ineq=_disc, bounds=bounds, config=config)
    batched = jax.jit(jax.vmap(run))(targets)
    single = jax.jit(run)
    for i in range(targets.shape[0]):
        alone = single(targets[i])
        assert int(alone.status) == int(batched.status[i]) and int(alone.iterations) == int(batched.iterations[i])
        np.testing.assert_allclose(np.asarray(alone.x), np.asarray(batched.x[i]), rtol=0, atol=1e-12)
    assert np.asarray(batched.x).max() == pytest.approx(0.45)  # the box is active for some of them
