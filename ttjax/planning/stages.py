"""The optimising players' batched stages: the preparation (``pipeline.prepare`` per ball), the solve, the plans.

Each stage is its own jitted program, so they compile separately — much faster than one large program — and
the preparation is compiled once per player (their cold starts differ). The solve stage runs a batch as
``batch_mode`` says (``PlannerConfig.batch_solve``): one ball unbatched; on the CPU the Focused Player's balls
one after the other in one program (``lax.map``, each exactly as alone), in equal parts that threads solve at
once (``solve_parts``, ``PlannerConfig.solve_threads``); otherwise in refilled lanes
(``ttjax.optim.batch.solve_many``), so that a batch costs about the sum of its balls' iterations rather than
its slowest ball's times the batch size (a ball's plan is the one a plain batched solve gives, up to the
rounding of batched arithmetic at another width), or one vmapped solve when it has no more balls than lanes.
``ttjax.planning.planner`` (``plan``, ``compile_planner``) drives them.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import jax
import jax.numpy as jnp

from ttjax.optim import batch as batchmod
from ttjax.optim import constrained
from ttjax.params import Params
from ttjax.planning import pipeline, strike
from ttjax.planning.pipeline import Prepared
from ttjax.planning.types import Plan, PlannerConfig, StrikeRequest

__all__ = [
    "prepare_batch",
    "solve_batch",
    "PROGRAMS",
    "lane_problem",
    "finish_batch",
    "lane_count",
    "batch_mode",
    "solve_parts",
    "part_size",
    "solve_in_parts",
    "solve_lanes",
    "solve_stage",
    "cold_multipliers",
    "plan_batch",
]


@partial(jax.jit, static_argnames=("config", "player"))
def prepare_batch(
    request: StrikeRequest, params: Params, init: Plan | None, cov=None, *, config: PlannerConfig, player: str
) -> Prepared:
    def one(r, i, c):
        prep = pipeline.prepare(r, params, config, i, c, player=player)
        return prep._replace(problem=prep.problem._replace(params=None))  # shared: not batched

    if request.ball_pos.shape[0] == 1:
        # One ball (the single-ball latency): unbatched, so the prediction's table event stays a branch taken
        # in one step of ~160 (``events.flight_step``'s cond; under ``vmap`` it is a select of both sides).
        first = lambda tree: jax.tree_util.tree_map(lambda a: a[0], tree)
        prep = jax.tree_util.tree_map(lambda a: a[None], one(first(request), first(init), first(cov)))
    else:
        axes = (0, None if init is None else 0, None if cov is None else 0)
        prep = jax.vmap(one, in_axes=axes)(request, init, cov)
    if prep.multipliers is None:  # here, so that their shapes are found once per compile, not per call
        prep = prep._replace(multipliers=cold_multipliers(prep, params, player, config))
    return prep


@partial(jax.jit, static_argnames=("player", "config"))
def solve_batch(prep: Prepared, params: Params, *, player: str, config: PlannerConfig) -> Plan:
    fn = lambda p: pipeline.solve_prepared(p._replace(problem=p.problem._replace(params=params)), player, config)
    mode = batch_mode(prep.x0.shape[0], config, player)
    if mode == "one":
        # One ball: unbatched, so that the iteration's rare branches (a second trust-region solve on a face
        # of the box or another piece of the model) stay conditionals taken only when needed; under a vmap of
        # width one they are ``lane_cond``'s gather/scatter loops. 0.106 against 0.17 ms a Focused-Player
        # iteration on one CPU core (2026-12-22).
        return jax.tree_util.tree_map(lambda a: a[None], fn(jax.tree_util.tree_map(lambda a: a[0], prep)))
    if mode == "sequential":  # one ball after the other, each solved as alone (``PlannerConfig.batch_solve``)
        return jax.lax.map(fn, prep)
    return jax.vmap(fn)(prep)


PROGRAMS = {"prepare": prepare_batch.__name__, "solve": solve_batch.__name__}
"""The names under which ``plan``'s batched preparation and solve appear in ``ttjax.compilation`` counts (a
warm-started call of a batch shape already planned cold traces "prepare" again, "solve" not)."""


@jax.jit
def lane_problem(prep: Prepared, params: Params):
    """The batch's strike problems with the shared parameters broadcast to every ball, and their bounds."""
    n = prep.x0.shape[0]
    shared = jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), params)
    problem = prep.problem._replace(params=shared)
    return problem, jax.vmap(strike.bounds)(problem)


@partial(jax.jit, static_argnames=("config",))
def finish_batch(prep: Prepared, sol, params: Params, *, config: PlannerConfig) -> Plan:
    fn = lambda p, s: pipeline.finish(p._replace(problem=p.problem._replace(params=params)), s, config)
    return jax.vmap(fn)(prep, sol)


def lane_count(batch: int, config: PlannerConfig) -> int:
    """Lanes the batched planner solves ``batch`` balls in (``PlannerConfig.lanes``; ≥ batch: one vmap)."""
    return batchmod.default_lanes(batch) if config.lanes is None else min(int(config.lanes), batch)


def batch_mode(batch: int, config: PlannerConfig, player: str) -> str:
    """How the solve stage runs ``batch`` balls of ``player`` (``PlannerConfig.batch_solve``): "one" (a
    single ball, unbatched), "sequential" (one ball after the other in one program, ``lax.map``), "lanes"
    (refilled lanes, ``ttjax.optim.batch.solve_many``) or "vmap" (one vmapped solve: no more balls than
    lanes). "auto" is "sequential" for the Focused Player on the CPU (``jax.default_backend()``), "lanes"
    otherwise."""
    if batch == 1:
        return "one"
    mode = config.batch_solve
    if mode == "auto":
        mode = "sequential" if player == "focused" and jax.default_backend() == "cpu" else "lanes"
    if mode == "lanes" and lane_count(batch, config) >= batch:
        return "vmap"
    return mode


def solve_parts(batch: int, config: PlannerConfig, player: str) -> int:
    """Parts a batch's solve stage runs in, one thread each (``PlannerConfig.solve_threads``): more than one
    only for a "sequential" batch, and never more than it has balls."""
    if batch_mode(batch, config, player) != "sequential":
        return 1
    threads = config.solve_threads
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(int(threads), batch))


def part_size(batch: int, parts: int) -> int:
    """Balls per part of a batch solved in ``parts`` equal parts (the last padded)."""
    return -(-batch // parts)


def solve_in_parts(solve, prep: Prepared, params: Params, parts: int) -> Plan:
    """``solve(prep, params)`` of a batch in ``parts`` equal contiguous parts run by as many threads, the
    last part padded with copies of the last ball (solved and dropped); ``solve`` takes parts of
    ``part_size(batch, parts)`` balls and solves each ball as alone, so the plans are those of one call."""
    n = prep.x0.shape[0]
    size = part_size(n, parts)
    pad = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], size * parts - n, axis=0)])
    padded = jax.tree_util.tree_map(pad, prep)
    chunks = [jax.tree_util.tree_map(lambda a, i=i: a[i * size : (i + 1) * size], padded) for i in range(parts)]
    with ThreadPoolExecutor(parts) as pool:
        outs = list(pool.map(lambda c: jax.block_until_ready(solve(c, params)), chunks))
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[:n], *outs)


def solve_lanes(prep: Prepared, params: Params, *, player: str, config: PlannerConfig) -> Plan:
    """The solve stage in refilled lanes (``ttjax.optim.batch.solve_many``), then the plans' statuses."""
    call = pipeline.solver_call(player, config, robust_plan=prep.problem.sigma is not None)
    problem, bounds = lane_problem(prep, params)
    sol = batchmod.solve_many(
        call.objective,
        prep.x0,
        problem,
        eq=call.eq,
        ineq=call.ineq,
        residuals=call.residuals,
        lagrangian_hessian=call.lagrangian_hessian,
        bounds=bounds,
        config=call.config,
        multipliers=prep.multipliers,
        valid=prep.valid,
        lanes=lane_count(prep.x0.shape[0], config),
        steps=config.lane_steps,
    )
    return finish_batch(prep, sol, params, config=config)


def solve_stage(prep: Prepared, params: Params, *, player: str, config: PlannerConfig) -> Plan:
    traced = isinstance(prep.x0, jax.core.Tracer)  # under a caller's jit: no host loop, one vmapped solve
    if not traced and batch_mode(prep.x0.shape[0], config, player) == "lanes":
        return solve_lanes(prep, params, player=player, config=config)
    parts = 1 if traced else solve_parts(prep.x0.shape[0], config, player)
    if parts > 1:
        return solve_in_parts(partial(solve_batch, player=player, config=config), prep, params, parts)
    return solve_batch(prep, params, player=player, config=config)


def cold_multipliers(prep: Prepared, params: Params, player: str, config: PlannerConfig) -> constrained.Multipliers:
    """Zero multipliers with penalty 0 for a batch planned from scratch: the solver starts them at its own
    initial penalty (``constrained.init``), exactly as with none, but the solve stage then sees the same
    pytree cold and warm, so a warm-started batch reuses the cold batch's compiled solve. ``prepare_batch``
    adds them inside its program: their shapes come from tracing the problem's constraints, ≈ 130 ms that
    every ``plan`` call paid when done outside (one CPU core, 2026-12-22)."""
    call = pipeline.solver_call(player, config, robust_plan=prep.problem.sigma is not None)

    def counts(p: Prepared):
        problem = p.problem._replace(params=params)
        return call.eq(p.x0, problem), call.ineq(p.x0, problem)

    eq, ineq = jax.eval_shape(jax.vmap(counts), prep)
    dtype = prep.x0.dtype
    zeros = lambda s: jnp.zeros(s.shape, dtype)
    return constrained.Multipliers(eq=zeros(eq), ineq=zeros(ineq), penalty=jnp.zeros(prep.x0.shape[:1], dtype))


def plan_batch(request: StrikeRequest, params: Params, init: Plan | None, *, player: str, config, cov=None) -> Plan:
    """Batched planning of an optimising player in its jitted stages (see module doc)."""
    prep = prepare_batch(request, params, init, cov, config=config, player=player)
    return solve_stage(prep, params, player=player, config=config)
