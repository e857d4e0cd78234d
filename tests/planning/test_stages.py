"""The batched stages' host-side pieces: a "sequential" batch solved in parts by threads."""

from __future__ import annotations

import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.planning.stages import solve_in_parts, solve_parts
from ttjax.planning.types import PlannerConfig


class _Batch(NamedTuple):
    x0: jnp.ndarray
    tag: jnp.ndarray


@pytest.mark.parametrize("n, parts", [(7, 2), (6, 3), (5, 5), (9, 4)])
def test_parts_cover_the_batch_once_in_order(n, parts):
    """Every ball is solved in exactly one part, the padding is dropped, and the parts run on threads."""
    seen = []

    def solve(chunk, params):
        seen.append((threading.get_ident(), int(chunk.x0.shape[0])))
        return {"y": chunk.x0 * params + chunk.tag[:, None], "k": chunk.tag}

    prep = _Batch(jnp.arange(n * 2, dtype=jnp.float64).reshape(n, 2), jnp.arange(n))
    out = solve_in_parts(solve, prep, 3.0, parts)
    np.testing.assert_array_equal(np.asarray(out["y"]), np.asarray(prep.x0) * 3.0 + np.arange(n)[:, None])
    np.testing.assert_array_equal(np.asarray(out["k"]), np.arange(n))
    assert len(seen) == parts and {size for _, size in seen} == {-(-n // parts)}


def test_only_a_sequential_batch_is_split():
    """``solve_threads`` parts for a Focused-Player batch on the CPU ("auto" is "sequential" there), never
    more than its balls; one ball, a batch in lanes, or one thread: one part."""
    if jax.default_backend() != "cpu":
        pytest.skip("'auto' solves a batch one ball after the other only on the CPU")
    cfg = PlannerConfig(solve_threads=4)
    assert solve_parts(10, cfg, "focused") == 4
    assert solve_parts(3, cfg, "focused") == 3
    assert solve_parts(1, cfg, "focused") == 1
    assert solve_parts(10, cfg, "defensive") == 1  # the Defensive Player's CPU batches run in lanes
    assert solve_parts(10, PlannerConfig(solve_threads=4, batch_solve="lanes"), "focused") == 1
    assert solve_parts(10, PlannerConfig(solve_threads=1), "focused") == 1
    with pytest.raises(ValueError, match="solve_threads"):
        PlannerConfig(solve_threads=0)
