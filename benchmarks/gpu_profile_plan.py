"""Where a batched plan's time goes on an accelerator (not a test): the Focused and Defensive Players' pieces
at a few batch widths, each jitted alone and timed jit-warm (median of ``--reps`` calls).

    python benchmarks/gpu_profile_plan.py [--players focused,defensive] [--widths 1000,25000] [--x32] [--out DIR]

Per player and width W (W gun balls of the three sides, 0.2 s after launch, ``PlannerConfig()``):

* prepare: ``vmap(pipeline.prepare)`` (prediction, window, racket table, IK start);
* eigh: ``vmap(jnp.linalg.eigh)`` of W symmetric n × n matrices (the trust-region subproblem's core);
* evaluate: the derivative evaluation the player's solver makes once per iteration, vmapped;
* round (compact / select): 8 solver iterations of all W problems from their starts
  (``vmap(constrained.run(steps=8))``), with the iteration's rare second solves compacted
  (``SolverConfig.compact_branches``, ``ttjax.optim.compact.lane_cond``) or computed for every ball;
* solve: the whole batch by ``solve_many`` (refilled lanes, ``PlannerConfig.lanes``), with the mean and
  maximum iterations of its balls.

Prints a table and writes ``profile.json`` after every item (a run cut short keeps what it measured).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def timed(fn, *args, reps: int) -> tuple[float, float]:
    """(compile + first call s, median s of ``reps`` further calls)."""
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return first, float(np.median(times))


def requests(width: int, dtype):
    """W gun-ball requests, the three sides in turn (``ttjax.bench.plan.gun_batch``)."""
    from ttjax.bench.plan import POSTURES, gun_batch
    from ttjax.constants import GUN_SIDES
    from ttjax.params import Params
    from ttjax.planning import targets
    from ttjax.planning.types import StrikeRequest

    params = Params()
    per = -(-width // len(GUN_SIDES))
    parts = []
    for k, side in enumerate(GUN_SIDES):
        pos, vel, w = gun_batch(side, per, seed=11 + k, params=params)
        q0 = jnp.broadcast_to(jnp.asarray(POSTURES[side], dtype), (per, 7))
        goal = jnp.broadcast_to(targets.default_goal(params).astype(dtype), (per, 3))
        t_land = jnp.full((per,), 0.6, dtype)
        parts.append(
            StrikeRequest(
                q0, jnp.zeros_like(q0), pos.astype(dtype), vel.astype(dtype), w.astype(dtype), goal, t_land, q0
            )
        )
    return jax.tree.map(lambda *a: jnp.concatenate(a)[:width], *parts), params


def profile(player: str, width: int, reps: int, dtype) -> dict:
    from ttjax.optim import constrained, evaluation
    from ttjax.optim.batch import solve_many
    from ttjax.planning import pipeline, strike
    from ttjax.planning.types import PlannerConfig

    config = PlannerConfig()
    request, params = requests(width, dtype)
    out: dict = {}
    prep_fn = jax.jit(jax.vmap(lambda r: pipeline.prepare(r, params, config)))
    out["prepare"] = timed(prep_fn, request, reps=reps)
    prep = prep_fn(request)
    call = pipeline.solver_call(player, config)
    n = prep.x0.shape[-1]
    mats = jax.random.normal(jax.random.PRNGKey(0), (width, n, n), dtype)
    out["eigh"] = timed(jax.jit(jax.vmap(jnp.linalg.eigh)), mats + jnp.swapaxes(mats, 1, 2), reps=reps)

    def evaluate_one(x, problem):
        fns = evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, problem, dtype)
        h, g = call.eq(x, problem), call.ineq(x, problem)
        if call.config.hessian == "structured":
            return evaluation.evaluate_structured(fns[0], fns[1], x)
        lam, mu, rho = jnp.full_like(h, 0.1), jnp.full_like(g, 0.1), jnp.asarray(10.0, dtype)
        return evaluation.evaluate_supplied(fns[2], call.lagrangian_hessian, problem, x, lam, mu, rho)

    out["evaluate"] = timed(jax.jit(jax.vmap(evaluate_one)), prep.x0, prep.problem, reps=reps)

    fns = dict(eq=call.eq, ineq=call.ineq, residuals=call.residuals)  # the player's problem, as the planner passes it
    init_one = lambda p, cfg: constrained.init(
        call.objective, p.x0, p.problem, **fns, bounds=strike.bounds(p.problem), config=cfg, valid=p.valid
    )
    for name, compact in (("round (compact)", True), ("round (select)", False)):
        cfg = dataclasses.replace(call.config, compact_branches=compact)
        states = jax.jit(jax.vmap(partial(init_one, cfg=cfg)))(prep)
        run_one = partial(constrained.run, call.objective, **fns, lagrangian_hessian=call.lagrangian_hessian)
        run = jax.jit(jax.vmap(partial(run_one, config=cfg, steps=8)))
        out[name] = timed(run, states, reps=reps)
    bounds = jax.vmap(strike.bounds)(prep.problem)

    def solve_all():
        return jax.block_until_ready(
            solve_many(
                call.objective, prep.x0, prep.problem, **fns, lagrangian_hessian=call.lagrangian_hessian,
                bounds=bounds, config=call.config, valid=prep.valid, lanes=config.lanes, steps=config.lane_steps,
            )
        )  # fmt: skip

    start = time.perf_counter()
    solve_all()  # compiles the rounds
    first = time.perf_counter() - start
    start = time.perf_counter()
    sol = solve_all()
    out["solve (lanes)"] = (first, time.perf_counter() - start)
    it = np.asarray(sol.iterations)
    out["iterations"] = {"mean": float(it.mean()), "max": int(it.max()), "p90": float(np.percentile(it, 90))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", default="focused,defensive")
    ap.add_argument("--widths", default="1000,25000")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--x32", action="store_true")
    ap.add_argument("--out", default="bench-results")
    args = ap.parse_args()
    if not args.x32:
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.float32 if args.x32 else jnp.float64
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"device": jax.devices()[0].device_kind, "dtype": str(jnp.dtype(dtype)), "results": {}}
    for player in args.players.split(","):
        for width in (int(w) for w in args.widths.split(",")):
            res = profile(player, width, args.reps, dtype)
            record["results"][f"{player}@{width}"] = res
            (out / "profile.json").write_text(json.dumps(record, indent=1))
            print(f"{player} W={width}", flush=True)
            for name, v in res.items():
                if name == "iterations":
                    print(f"  iterations: {v}")
                else:
                    print(
                        f"  {name:18s} first {v[0]:8.3f} s   warm {1e3 * v[1]:10.2f} ms   {1e6 * v[1] / width:8.2f} µs/ball"
                    )


if __name__ == "__main__":
    main()
