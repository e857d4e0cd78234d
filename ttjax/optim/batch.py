"""Large batches of small constrained problems whose iteration counts differ: lanes that are refilled.

``jax.vmap(constrained.solve)`` runs its loop until the slowest problem of the batch is done, so a batch
whose problems need 10–80 iterations (the strike problems of a ball-gun distribution) pays the 80 for all
of them. ``solve_many`` keeps ``lanes`` problems in flight instead: it iterates them ``steps`` iterations at
a time (one compiled program for the lane width), and between rounds writes the finished problems back and
loads the next ones into their lanes, as continuous batching does. The work is then about the sum of the
iteration counts, not their maximum times the batch size; every problem's own iteration is the same as in
a plain solve (same arithmetic, interrupted and resumed), so its ``Solution`` is too.

A host-side driver (not jittable: it decides between rounds what to load), for batches of problems
prepared on the device: the rounds and the refills stay on the device, one small transfer of the lanes'
"finished" flags per round.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ttjax.optim import constrained
from ttjax.optim.constrained import Constraint, Hessian, Multipliers, Objective, Solution, SolverConfig, SolverState

__all__ = ["solve_many", "default_lanes"]


def default_lanes(n: int) -> int:
    """Lanes for ``n`` problems when not given: a quarter of the batch (four waves, so the idle tail is a
    small part of the work), at least 8 and at most ``n``."""
    return int(min(n, max(8, n // 4)))


@partial(jax.jit, static_argnames=("objective", "eq", "ineq", "residuals", "config"))
def _init(objective, x0, args, bounds, multipliers, valid, *, eq, ineq, residuals, config) -> SolverState:
    one = lambda x, a, b, m, v: constrained.init(
        objective, x, a, eq=eq, ineq=ineq, residuals=residuals, bounds=b, config=config, multipliers=m, valid=v
    )
    return jax.vmap(one)(x0, args, bounds, multipliers, valid)


@partial(jax.jit, static_argnames=("objective", "eq", "ineq", "residuals", "lagrangian_hessian", "config", "steps"))
def _run(
    objective, lanes: SolverState, *, eq, ineq, residuals, lagrangian_hessian, config, steps
) -> tuple[SolverState, jax.Array]:
    fns = dict(eq=eq, ineq=ineq, residuals=residuals, lagrangian_hessian=lagrangian_hessian)
    step = lambda s: constrained.run(objective, s, **fns, config=config, steps=steps)
    lanes = jax.vmap(step)(lanes)
    return lanes, jax.vmap(lambda s: constrained.finished(s, config))(lanes)


@jax.jit
def _take(states: SolverState, index: jax.Array) -> SolverState:
    return jax.tree_util.tree_map(lambda a: a[index], states)


@jax.jit
def _swap(states: SolverState, lanes: SolverState, held: jax.Array, load: jax.Array, next_index: jax.Array):
    """Write every lane back to its problem ``held``; where ``load``, put problem ``next_index`` in the lane."""
    states = jax.tree_util.tree_map(lambda s, a: s.at[held].set(a), states, lanes)

    def pick(s, a):
        mask = load.reshape(load.shape + (1,) * (a.ndim - 1))
        return jnp.where(mask, s[next_index], a)

    return states, jax.tree_util.tree_map(pick, states, lanes)


@partial(jax.jit, static_argnames=("config",))
def _result(states: SolverState, *, config) -> Solution:
    return jax.vmap(lambda s: constrained.result(s, config))(states)


def solve_many(
    objective: Objective,
    x0: ArrayLike,
    args: Any = None,
    *,
    eq: Constraint | None = None,
    ineq: Constraint | None = None,
    residuals: Constraint | None = None,
    lagrangian_hessian: Hessian | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
    multipliers: Multipliers | None = None,
    valid: ArrayLike = True,
    lanes: int | None = None,
    steps: int = 8,
) -> Solution:
    """``jax.vmap(constrained.solve)`` over a batch of N problems, computed in ``lanes`` refilled lanes.

    Arguments as for ``constrained.solve``, each with a leading batch axis of length N: x0 (N, n); every
    leaf of ``args``, ``bounds`` and ``multipliers`` (broadcast a shared leaf to N rows); ``valid`` (N,) or
    a scalar. ``lanes``: problems iterated at once (default ``default_lanes(N)``); ``steps``: iterations per
    round between refills. Returns the batched ``Solution`` (leading axis N), equal to the plain batched
    solve's: each problem iterates exactly as alone.
    """
    x0 = jnp.asarray(x0)
    if x0.ndim != 2:
        raise ValueError(f"x0: expected a batch of vectors (N, n), got shape {x0.shape}")
    if steps < 1:
        raise ValueError(f"steps: expected a positive number of iterations per round, got {steps}")
    n_prob, n = x0.shape
    dtype = x0.dtype if jnp.issubdtype(x0.dtype, jnp.floating) else jnp.asarray(0.0).dtype
    width = default_lanes(n_prob) if lanes is None else int(lanes)
    if not 1 <= width:
        raise ValueError(f"lanes: expected at least 1, got {lanes}")
    width = min(width, n_prob)
    if bounds is None:
        bounds = (jnp.full((n_prob, n), -jnp.inf, dtype), jnp.full((n_prob, n), jnp.inf, dtype))
    valid = jnp.broadcast_to(jnp.asarray(valid, bool), (n_prob,))
    fns = dict(eq=eq, ineq=ineq, residuals=residuals)
    states = _init(objective, x0, args, bounds, multipliers, valid, **fns, config=config)

    held = np.arange(width)  # the problem in each lane
    queued = width  # the next problem to load
    lanes_state = _take(states, jnp.asarray(held))
    while True:
        lanes_state, fin = _run(
            objective, lanes_state, **fns, lagrangian_hessian=lagrangian_hessian, config=config, steps=steps
        )
        fin = np.asarray(fin)
        if queued >= n_prob and fin.all():
            break
        free = np.flatnonzero(fin)[: n_prob - queued]
        if free.size == 0:
            continue
        load = np.zeros(width, bool)
        load[free] = True
        nxt = held.copy()
        nxt[free] = np.arange(queued, queued + free.size)
        states, lanes_state = _swap(states, lanes_state, jnp.asarray(held), jnp.asarray(load), jnp.asarray(nxt))
        held, queued = nxt, queued + free.size
    states, _ = _swap(states, lanes_state, jnp.asarray(held), jnp.zeros(width, bool), jnp.asarray(held))
    return _result(states, config=config)
