"""HLO ops of one solver iteration of the Focused and Defensive Players, per piece (not a test).

On XLA:CPU the time of a small solver iteration grows with the number of ops it executes, the program's
size with the ops it holds (and its compile time with both). This compiles the pieces of one iteration
for a ball-gun ball (the evaluation the player's solver uses, the values alone, the supplied Hessian) and
the whole solve, and counts the optimised programs' ops (``jit(f).lower(...).compile().as_text()``):

* thunks: executed ops, a fusion or library call counting one;
* instructions: executed HLO instructions, the fused ones counted one by one;
* size: instructions in the program, every loop body once.

A ``call`` counts its callee, a ``conditional`` its larger branch, a ``while`` one pass through its body
and condition, times its trip count where XLA knows it (``fori_loop``s inside an iteration), except for
size; parameters, constants, tuples and bitcasts count nothing. "one iteration" is the solver's while body.
Uses public names only, so it runs on an older checkout too (``PYTHONPATH``).

    python benchmarks/ops_count.py [--players focused,defensive] [--side centre] [--time]
"""

from __future__ import annotations

import argparse
import re
import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.constants import GUN_SIDES, INIT_POSTURES
from ttjax.optim import evaluation
from ttjax.optim.lagrangian import weights
from ttjax.params import Params
from ttjax.planning import pipeline, targets
from ttjax.planning.types import PlannerConfig, StrikeRequest

FREE = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "after-all"}
_OPCODE = re.compile(r"=\s+(?:\([^=]*?\)\s+|\S+\s+)([a-z][a-z0-9\-]*)\(")
_COMMENT = re.compile(r"/\*.*?\*/")
_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s")


def parse_hlo(text: str) -> tuple[dict[str, list[str]], str]:
    """Computations of an HLO module text (name -> instruction lines) and the entry's name."""
    comps, entry, name = {}, None, None
    for line in text.splitlines():
        line = _COMMENT.sub("", line)
        if line and not line[0].isspace() and line.rstrip().endswith("{"):
            m = _HEADER.match(line)
            name = m.group(1) if m else None
            comps[name] = []
            if line.startswith("ENTRY"):
                entry = name
        elif line.startswith("}"):
            name = None
        elif name is not None and " = " in line:
            comps[name].append(line)
    return comps, entry


def _callee(line: str, key: str) -> list[str]:
    m = re.search(key + r"=\{?%?([\w.\-]+(?:,\s*%?[\w.\-]+)*)\}?", line)
    return [] if m is None else [c.strip().lstrip("%") for c in m.group(1).split(",")]


def count(comps: dict[str, list[str]], name: str, inner: bool = False, outer: bool = False) -> int:
    """Ops executed by one pass through computation ``name`` (see the module doc); ``inner``: a fusion
    counts the instructions it fuses instead of one; loops of a known trip count (``fori_loop``) count
    that many passes, except with ``outer`` (then every loop counts one pass)."""
    total = 0
    for line in comps[name]:
        m = _OPCODE.search(line)
        op = m.group(1) if m else "?"
        if op in FREE:
            continue
        if op == "while":
            body = sum(count(comps, _callee(line, k)[0], inner, outer) for k in ("body", "condition"))
            trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
            if trips is not None and not outer:  # a loop of known length (fori_loop) inside the counted pass
                body *= int(trips.group(1))
            total += body
        elif op == "conditional":
            branches = _callee(line, "branch_computations") or (
                _callee(line, "true_computation") + _callee(line, "false_computation")
            )
            total += 1 + max(count(comps, b, inner, outer) for b in branches)
        elif op == "call":
            total += count(comps, _callee(line, "to_apply")[0], inner, outer)
        elif op == "fusion" and inner:
            total += count(comps, _callee(line, "calls")[0], inner, outer)
        else:
            total += 1
    return total


def run_us(exe, args, reps: int = 300) -> float:
    """Median µs of one call of a compiled program (jit-warm; includes the dispatch)."""
    jax.block_until_ready(exe(*args))
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        jax.block_until_ready(exe(*args))
        times.append(time.perf_counter() - start)
    return 1e6 * sorted(times)[reps // 2]


class Counts(NamedTuple):
    thunks: int  # executed ops, a fusion counting one (loops of known length: per pass)
    instructions: int  # executed HLO instructions, fused ones counted one by one
    size: int  # instructions in the program, every loop body once
    compile_s: float


def counts(comps: dict[str, list[str]], name: str, compile_s: float = 0.0) -> Counts:
    return Counts(
        count(comps, name), count(comps, name, inner=True), count(comps, name, inner=True, outer=True), compile_s
    )


def compiled(fn, *args):
    """(the compiled program, its computations, the entry's name, compile s)."""
    start = time.perf_counter()
    exe = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    comps, entry = parse_hlo(exe.as_text())
    return exe, comps, entry, compile_s


def prepared(side: str, params: Params, config: PlannerConfig):
    """The planner's prepared problem of one ball-gun ball (``pipeline.prepare``)."""
    from ttjax.bench.plan import gun_batch

    pos, vel, w = gun_batch(side, 1, seed=1, params=params)
    q0 = jnp.asarray(INIT_POSTURES[side], pos.dtype)
    goal = jnp.asarray(targets.default_goal(params), pos.dtype)
    request = StrikeRequest(q0, jnp.zeros(7, pos.dtype), pos[0], vel[0], w[0], goal, jnp.asarray(0.6, pos.dtype), q0)
    return jax.jit(partial(pipeline.prepare, config=config))(request, params)


def pieces(player: str, prep, config: PlannerConfig) -> dict:
    """The per-iteration pieces of a player's solve: (function, arguments) by name."""
    call = pipeline.solver_call(player, config)
    p, x = prep.problem, prep.x0
    dtype = x.dtype
    fns = lambda p: evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, p, dtype)
    h, g = call.eq(x, p), call.ineq(x, p)
    lam, mu, rho = jnp.full_like(h, 0.1), jnp.full_like(g, 0.1), jnp.asarray(10.0, dtype)
    w_h, w_g = weights(h, g, lam, mu, rho)
    if call.config.hessian == "structured":
        evaluate = lambda x, p: evaluation.evaluate_structured(fns(p)[0], fns(p)[1], x)
    else:
        evaluate = lambda x, p: evaluation.evaluate_supplied(fns(p)[2], call.lagrangian_hessian, p, x, lam, mu, rho)
    return {
        f"evaluate ({call.config.hessian})": (evaluate, (x, p)),
        "values": (lambda x, p: fns(p)[3](x), (x, p)),
        "lagrangian_hessian": (call.lagrangian_hessian, (x, p, w_h, w_g)),
    }


def report(player: str, prep, config: PlannerConfig, timed: bool) -> None:
    print(f"\n{player}: {'':31s} thunks  instructions    size  compile s" + ("   run µs" if timed else ""))
    for name, (fn, args) in pieces(player, prep, config).items():
        exe, comps, entry, compile_s = compiled(fn, *args)
        c = counts(comps, entry, compile_s)
        line = f"  {name:38s} {c.thunks:6d} {c.instructions:13d} {c.size:7d} {c.compile_s:10.1f}"
        print(line + (f" {run_us(exe, args):8.1f}" if timed else ""))
    exe, comps, entry, compile_s = compiled(lambda prep: pipeline.solve_prepared(prep, player, config), prep)
    loop = next(line for line in comps[entry] if _OPCODE.search(line) and _OPCODE.search(line).group(1) == "while")
    body = counts(comps, _callee(loop, "body")[0])
    whole = counts(comps, entry, compile_s)
    print(f"  {'solve: one iteration (while body)':38s} {body.thunks:6d} {body.instructions:13d} {body.size:7d}")
    print(f"  {'solve: whole program':38s} {'':6s} {'':13s} {whole.size:7d} {whole.compile_s:10.1f}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--players", default="focused,defensive")
    parser.add_argument("--side", default="centre", choices=GUN_SIDES)
    parser.add_argument("--time", action="store_true", help="also time each piece (median µs, with dispatch)")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    params, config = Params(), PlannerConfig()
    prep = prepared(args.side, params, config)
    for player in args.players.split(","):
        report(player, prep, config, args.time)


if __name__ == "__main__":
    main()
