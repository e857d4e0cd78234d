"""HLO ops of one solver iteration of the Focused and Defensive Players, per piece (not a test).

XLA:CPU spends a roughly fixed time per executed op (a fusion, a library call, a copy: ≈ 0.15 µs each), so
the time of a small solver iteration is nearly proportional to how many it executes. This compiles the
pieces of one iteration for a ball-gun ball, and the whole solve, and counts the ops of each optimised
program (``jit(f).lower(...).compile().as_text()``): fusions and library calls count one, a ``call`` its
callee, a ``conditional`` its larger branch, a ``while`` the ops of one pass through its body (and
condition); parameters, constants, tuples and bitcasts count nothing.

    python benchmarks/ops_count.py [--players focused,defensive] [--side centre]
"""

from __future__ import annotations

import argparse
import re
import time
from functools import partial

import jax
import jax.numpy as jnp

from ttjax.constants import GUN_SIDES, INIT_POSTURES
from ttjax.optim import evaluation
from ttjax.optim.lagrangian import weights
from ttjax.params import Params
from ttjax.planning import pipeline, strike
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


def count(
    comps: dict[str, list[str]], name: str, whiles: list | None = None, inner: bool = False, outer: bool = False
) -> int:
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
            body = sum(count(comps, _callee(line, k)[0], whiles, inner, outer) for k in ("body", "condition"))
            trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
            if trips is not None and not outer:  # a loop of known length (fori_loop) inside the counted pass
                body *= int(trips.group(1))
            if whiles is not None:
                whiles.append(body)
            total += body
        elif op == "conditional":
            branches = _callee(line, "branch_computations") or (
                _callee(line, "true_computation") + _callee(line, "false_computation")
            )
            total += 1 + max(count(comps, b, whiles, inner, outer) for b in branches)
        elif op == "call":
            total += count(comps, _callee(line, "to_apply")[0], whiles, inner, outer)
        elif op == "fusion" and inner:
            total += count(comps, _callee(line, "calls")[0], None, inner, outer)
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


def ops(fn, *args) -> tuple[int, int, float, list, list, float]:
    """(ops of one pass through the compiled entry, the same counting fused instructions, compile s, and
    both counts of each while body met on the way)."""
    start = time.perf_counter()
    exe = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    comps, entry = parse_hlo(exe.as_text())
    whiles: list = []
    whiles_inner: list = []
    n = count(comps, entry, whiles)
    return n, count(comps, entry, whiles_inner, inner=True), compile_s, whiles, whiles_inner, run_us(exe, args)


def prepared(side: str, params: Params, config: PlannerConfig):
    from ttjax.bench.plan import gun_batch

    pos, vel, w = gun_batch(side, 1, seed=1, params=params)
    q0 = jnp.asarray(INIT_POSTURES[side], pos.dtype)
    goal = jnp.asarray(pipeline.targets.default_goal(params), pos.dtype)
    request = StrikeRequest(q0, jnp.zeros(7, pos.dtype), pos[0], vel[0], w[0], goal, jnp.asarray(0.6, pos.dtype), q0)
    return jax.jit(partial(pipeline.prepare, config=config))(request, params)


def report(player: str, prep, config: PlannerConfig) -> None:
    call = pipeline.solver_call(player, config)
    p, x = prep.problem, prep.x0
    dtype = x.dtype
    fobj, fres, fc, values = evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, p, dtype)
    h, g = call.eq(x, p), call.ineq(x, p)
    lam, mu, rho = jnp.zeros_like(h), jnp.zeros_like(g), jnp.asarray(10.0, dtype)
    w_h, w_g = weights(h, g, lam + 0.1, mu + 0.1, rho)
    pieces = {
        "(dispatch: identity)": (lambda x, p: x, (x, p)),
        "evaluate (supplied)": (
            lambda x, p, lam, mu: evaluation.evaluate_supplied(
                evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, p, dtype)[2],
                call.lagrangian_hessian,
                p,
                x,
                lam,
                mu,
                rho,
            ),
            (x, p, lam, mu),
        ),
        "values": (lambda x, p: evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, p, dtype)[3](x), (x, p)),
        "jacobians (fc jacfwd)": (lambda x, p: jax.jacfwd(lambda y: evaluation.problem_functions(call.objective, call.eq, call.ineq, call.residuals, p, dtype)[2](y))(x), (x, p)),
        "lagrangian_hessian": (call.lagrangian_hessian, (x, p, w_h, w_g)),
        "joint_hessian": (lambda x, p, w: strike.joint_hessian(x, p, w[-56:]), (x, p, w_g)),
        "limit_constraints": (strike.limit_constraints, (x, p)),
        "limit_constraints jacfwd": (jax.jacfwd(strike.limit_constraints), (x, p)),
        "equalities": (call.eq, (x, p)),
        "equalities jacfwd": (jax.jacfwd(call.eq), (x, p)),
        "ineq jacfwd": (jax.jacfwd(call.ineq), (x, p)),
    }
    print(f"\n{player}")
    for name, (fn, args) in pieces.items():
        n, n_in, c, _, _, us = ops(fn, *args)
        print(f"  {name:28s} {n:6d} ops {n_in:7d} fused-in   compile {c:6.2f} s   run {us:7.1f} µs")
    n, n_in, c, whiles, whiles_in, _ = ops(lambda prep: pipeline.solve_prepared(prep, player, config), prep)
    print(f"  {'solve (whole program)':28s} {n:6d} ops {n_in:7d} fused-in   compile {c:6.2f} s")
    print(f"    while bodies: ops {whiles}, fused-in {whiles_in}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--players", default="focused,defensive")
    parser.add_argument("--side", default="centre", choices=GUN_SIDES)
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    params, config = Params(), PlannerConfig()
    prep = prepared(args.side, params, config)
    for player in args.players.split(","):
        report(player, prep, config)


if __name__ == "__main__":
    main()
