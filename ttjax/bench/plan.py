"""`ttjax bench plan`: single-ball latency, batch throughput and verified success of the players.

* latency: ahead-of-time compiled planner for one ball, jit-warm, median and p90 over many random balls;
* phases: the preparation stage (``pipeline.prepare``) for one ball, each phase jitted on its own (prediction,
  hitting window, racket table, IK start) and the whole of it: compile seconds, jit-warm median and p90 over
  gun balls;
* throughput: strikes per second for several batch sizes, with compile times: each planner compiled from
  scratch (``jax.clear_caches`` first: JAX keeps compiled programs in memory, so a second compile of the same
  shapes, e.g. batch 1 after the latency section, would measure
  only a cache look-up), and batch 1 compiled once for latency and throughput;
* success: balls from the ball-gun distributions of docs/frame.md (left, centre, right; std 0.05 on
  position and velocity), the arm starting from the MPI posture of the same name, one plan from the true
  ball state 0.2 s after launch, executed by ``ttjax.planning.verify``; the fraction of valid balls (legal bounce
  on the robot's court) returned legally. Optionally with 3000 rpm topspin known to the planner.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.bench.common import print_table, write_record
from ttjax.constants import GUN as GUNS
from ttjax.constants import GUN_STD, TOPSPIN
from ttjax.constants import INIT_POSTURES as POSTURES
from ttjax.params import Params
from ttjax.physics import predict
from ttjax.planning import stages, strike, targets
from ttjax.planning.pipeline import predict_path, prepare
from ttjax.planning.planner import compile_planner
from ttjax.planning.types import PlannerConfig, PlanStatus, StrikeRequest
from ttjax.planning.verify import Outcome, verify_plan


def gun_batch(side: str, n: int, seed: int, std: float = GUN_STD, delay: float = 0.2, spin=None, params=None):
    """``n`` launches from a gun side, propagated ``delay`` seconds by the model: (pos, vel, spin)."""
    params = Params() if params is None else params
    mean_p, mean_v = (jnp.asarray(m) for m in GUNS[side])
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    pos = mean_p + std * jax.random.normal(k1, (n, 3))
    vel = mean_v + std * jax.random.normal(k2, (n, 3))
    w = jnp.zeros((n, 3)) if spin is None else jnp.broadcast_to(jnp.asarray(spin, pos.dtype), (n, 3))
    pred = jax.jit(lambda x, v, s: predict.predict(x, v, s, params, horizon=delay))(pos, vel, w)
    return pred.pos[:, -1], pred.vel[:, -1], w


def gun_inputs(side: str, n: int, seed: int, spin=None, params=None):
    """The planner's arguments for ``n`` balls of the ``side`` gun (``gun_batch``), the robot in the posture
    opposite the gun: (q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest), as a
    ``compile_planner`` planner takes them."""
    params = Params() if params is None else params
    pos, vel, w = gun_batch(side, n, seed, spin=spin, params=params)
    q0 = jnp.broadcast_to(jnp.asarray(POSTURES[side], pos.dtype), (n, 7))
    goal = jnp.broadcast_to(targets.default_goal(params).astype(pos.dtype), (n, 3))
    return (q0, jnp.zeros((n, 7), pos.dtype), pos, vel, w, goal, jnp.full((n,), 0.6, pos.dtype), params, q0)


def compiled(planners: dict, batch: int, player: str, config: PlannerConfig):
    """The AOT planner for ``batch`` from ``planners`` (batch -> (planner, compile s)), compiled from scratch
    and timed on a miss: JAX's in-memory caches are cleared first, so the time is a real compile of both
    stages, not a look-up of programs compiled earlier in the run."""
    if batch not in planners:
        jax.clear_caches()
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
        start = time.perf_counter()
        planner = compile_planner(batch, player=player, config=config, dtype=dtype)
        planners[batch] = (planner, time.perf_counter() - start)
    return planners[batch]


def latency(player: str, n: int, config: PlannerConfig, seed: int = 1, planners: dict | None = None) -> dict:
    """Single-ball CPU/GPU time of the AOT-compiled planner (jit-warm), with iteration and status counts."""
    planner, compile_s = compiled({} if planners is None else planners, 1, player, config)
    sides = list(GUNS)
    times, iters, status = [], [], []
    for i in range(n):
        args = gun_inputs(sides[i % 3], 1, seed + i)
        jax.block_until_ready(args)
        start = time.perf_counter()
        out = jax.block_until_ready(planner(*args))
        times.append(time.perf_counter() - start)
        iters.append(int(out.iterations[0]))
        status.append(int(out.status[0]))
    t = np.array(times)
    edges = [0, 10, 20, 40, 80, 160, 10**6]
    hist, _ = np.histogram(iters, bins=edges)
    return {
        "n": n,
        "compile_s": compile_s,
        "median_ms": float(np.median(t) * 1e3),
        "p90_ms": float(np.percentile(t, 90) * 1e3),
        "mean_iterations": float(np.mean(iters)),
        "median_iterations": float(np.median(iters)),
        "iteration_histogram": {f"{a}-{b - 1}": int(h) for a, b, h in zip(edges[:-1], edges[1:], hist, strict=True)},
        "status_counts": {PlanStatus(k).name.lower(): int(np.sum(np.array(status) == k)) for k in PlanStatus},
    }


def _timed_phase(fn, calls: list[tuple]) -> dict:
    """Compile ``jax.jit(fn)`` for the first call's shapes, then time one call per argument tuple."""
    start = time.perf_counter()
    exe = jax.jit(fn).lower(*calls[0]).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(exe(*calls[0]))
    times, outs = [], []
    for args in calls:
        start = time.perf_counter()
        outs.append(jax.block_until_ready(exe(*args)))
        times.append(time.perf_counter() - start)
    t = np.array(times) * 1e3
    return {"compile_s": compile_s, "median_ms": float(np.median(t)), "p90_ms": float(np.percentile(t, 90))}, outs


def phases(n: int, config: PlannerConfig, seed: int = 11) -> dict:
    """Per-phase times of ``pipeline.prepare`` for one ball (unbatched), jit-warm, over ``n`` gun balls.

    Each phase is compiled on its own and fed the previous phase's outputs: the prediction (RK4 with the
    table bounce, ``config.path_dt``), the hitting window, the racket table over the window (BVP (21) and
    (16)), the IK start (both faces); then the whole ``prepare`` (one program, as the planner runs it).
    """
    per_side = {side: gun_inputs(side, -(-n // len(GUNS)), seed) for side in GUNS}
    sides = list(GUNS)
    balls = []
    for i in range(n):
        args = per_side[sides[i % 3]]
        balls.append(tuple(a if isinstance(a, Params) else a[i // 3] for a in args))
    params = balls[0][7]

    def prediction(x, v, w):
        return predict_path(x, v, w, params, config)

    out = {"balls": n}
    out["prediction"], preds = _timed_phase(prediction, [(b[2], b[3], b[4]) for b in balls])
    window = lambda pred, q0: strike.hitting_window(pred, q0, params)
    out["window"], windows = _timed_phase(window, [(p, b[0]) for p, b in zip(preds, balls, strict=True)])

    def table(pred, w, goal, t_land, t_lo):
        return targets.hit_table_window(pred, w, goal, t_land, params, t_lo, config.table_samples)

    calls = [(p, b[4], b[5], b[6], win.t_lo) for p, b, win in zip(preds, balls, windows, strict=True)]
    out["racket_table"], tables = _timed_phase(table, calls)
    ik = lambda tab, q0, t_guess, q_rest: strike.initial_guess(tab, q0, t_guess, params, comfort=q_rest)
    calls = [(tab[0], b[0], win.t_guess, b[8]) for tab, b, win in zip(tables, balls, windows, strict=True)]
    out["ik_start"], _ = _timed_phase(ik, calls)
    whole = lambda q0, qd0, x, v, w, goal, t_land, params, q_rest: prepare(
        StrikeRequest(q0, qd0, x, v, w, goal, t_land, q_rest), params, config
    )
    out["prepare"], _ = _timed_phase(whole, balls)
    return out


def throughput(
    player: str, batches: Sequence[int], config: PlannerConfig, repeats: int, planners: dict | None = None
) -> list[dict]:
    """Strikes per second per batch size (median of ``repeats``), with each planner's real compile time."""
    rows = []
    planners = {} if planners is None else planners
    for b in batches:
        planner, compile_s = compiled(planners, b, player, config)
        args = gun_inputs("centre", b, 7)
        jax.block_until_ready(planner(*args))
        ts = []
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(planner(*args))
            ts.append(time.perf_counter() - start)
        t = statistics.median(ts)
        mode = stages.batch_mode(b, config, player)
        parts = stages.solve_parts(b, config, player)  # threads of a one-after-the-other batch
        rows.append(
            {"batch": b, "compile_s": compile_s, "median_s": t, "strikes_per_s": b / t, "mode": mode, "threads": parts}
        )
    return rows


def success(player: str, n: int, config: PlannerConfig, spin=None, seed: int = 3) -> dict:
    from ttjax.planning.planner import plan

    out = {}
    for side in GUNS:
        q0, qd0, pos, vel, w, goal, t_land, params, q_rest = gun_inputs(side, n, seed, spin=spin)
        start = time.perf_counter()
        pl = plan(q0, qd0, pos, vel, player=player, spin=w, goal=goal, t_land=t_land, q_rest=q_rest, config=config)
        jax.block_until_ready(pl)
        elapsed = time.perf_counter() - start
        check = verify_plan(pl, pos, vel, w, params)
        outcome = np.asarray(check.outcome)
        status = np.asarray(pl.status)
        usable = (status == PlanStatus.CONVERGED) | (status == PlanStatus.MAX_ITERATIONS)
        executed = np.where(usable, outcome, np.where(outcome == Outcome.NOT_VALID, Outcome.NOT_VALID, Outcome.MISSED))
        valid = outcome != Outcome.NOT_VALID
        returned = executed == Outcome.RETURNED
        out[side] = {
            "balls": n,
            "valid": int(valid.sum()),
            "returned": int(returned.sum()),
            "return_rate_of_valid": float(returned.sum() / max(valid.sum(), 1)),
            "usable_plans": int((usable & valid).sum()),
            "usable_but_not_returned": int((usable & valid & ~returned).sum()),
            "status_counts": {PlanStatus(k).name.lower(): int((status == k).sum()) for k in PlanStatus},
            "outcome_counts": {Outcome(k).name.lower(): int((executed == k).sum()) for k in Outcome},
            "seconds": elapsed,
        }
    return out


def tables(record: dict) -> list[tuple[str, list[str], list[list]]]:
    """The record as separate tables (title, columns, rows), one per section; sections not run are left out."""
    players = record["players"].items()
    phase_rows = [
        [name, ph["compile_s"], ph["median_ms"], ph["p90_ms"]]
        for name, ph in record.get("phases", {}).items()
        if isinstance(ph, dict)
    ]
    latency_rows = [
        [label, e["latency"]["compile_s"], e["latency"]["median_ms"], e["latency"]["p90_ms"]]
        + [e["latency"]["median_iterations"], e["latency"]["n"]]
        for label, e in players
        if "latency" in e
    ]
    throughput_rows = [
        [
            label,
            tp["batch"],
            tp.get("mode", "?"),
            tp.get("threads", 1),
            tp["compile_s"],
            tp["median_s"],
            tp["strikes_per_s"],
        ]
        for label, e in players
        for tp in e.get("throughput", [])
    ]
    success_rows = [
        [label, "3000 rpm topspin" if key == "success_topspin" else "none", side]
        + [f"{s['returned']}/{s['valid']}", s["return_rate_of_valid"], s["usable_but_not_returned"]]
        for label, e in players
        for key in ("success", "success_topspin")
        for side, s in e.get(key, {}).items()
    ]
    out = [
        ("preparation phases, one ball", ["phase", "compile s", "median ms", "p90 ms"], phase_rows),
        (
            "single-ball latency (AOT, jit-warm)",
            ["player", "compile s (from scratch)", "median ms", "p90 ms", "median iterations", "balls"],
            latency_rows,
        ),
        (
            "batch throughput",
            ["player", "batch", "solve", "threads", "compile s (from scratch)", "median s per batch", "strikes/s"],
            throughput_rows,
        ),
        (
            "verified success per gun side",
            ["player", "spin", "gun side", "returned/valid", "return rate", "usable plans not returned"],
            success_rows,
        ),
    ]
    return [t for t in out if t[2]]


NO_LANES = 1 << 30
"""``PlannerConfig.lanes`` that no batch exceeds: every batch is one vmapped solve (``--lanes off``)."""


def run(
    *,
    out: Path,
    players: Sequence[str],
    latency_balls: int,
    batches: Sequence[int],
    success_balls: int,
    repeats: int,
    topspin: bool,
    phase_balls: int = 0,
    hessians: Sequence[str] = ("default",),
    lane_modes: Sequence[str] = ("default",),
    branch_modes: Sequence[str] = ("default",),
) -> dict:
    config = PlannerConfig()
    record: dict = {"config": repr(config), "players": {}}
    if phase_balls:
        record["phases"] = phases(phase_balls, config)
        write_record("plan", record, out)
    runs = [(p, h, m, b) for p in players for h in hessians for m in lane_modes for b in branch_modes]
    for player, hessian, lanes, branches in runs:
        entry: dict = {}
        label, cfg = player, config
        if hessian != "default":
            label = f"{label}/{hessian}"
            cfg = dataclasses.replace(cfg, focused_hessian=hessian, defensive_hessian=hessian)
        if lanes == "off":  # every batch one vmapped solve: it runs until its slowest ball is done
            label = f"{label}/one-vmap"
            cfg = dataclasses.replace(cfg, batch_solve="lanes", lanes=NO_LANES)
        elif lanes in ("sequential", "lanes"):
            label = f"{label}/{lanes}"
            cfg = dataclasses.replace(cfg, batch_solve=lanes)
        if branches == "select":  # the rare second solves computed for every ball of a batch
            label = f"{label}/select"
            cfg = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, compact_branches=False))
        record["players"][label] = entry
        planners: dict = {}  # batch -> (AOT planner, compile s): batch 1 serves latency and throughput
        # The record is rewritten after every section, so a run cut short keeps what it measured.
        if latency_balls:
            entry["latency"] = latency(player, latency_balls, cfg, planners=planners)
            write_record("plan", record, out)
        if batches:
            entry["throughput"] = throughput(player, batches, cfg, repeats, planners=planners)
            write_record("plan", record, out)
        if success_balls:
            entry["success"] = success(player, success_balls, cfg)
            write_record("plan", record, out)
            if topspin:
                entry["success_topspin"] = success(player, success_balls, cfg, spin=TOPSPIN)
                write_record("plan", record, out)
    for title, columns, rows in tables(record):
        print_table(f"plan — {title}", columns, rows)
    write_record("plan", record, out)
    print(f"wrote {out / 'plan.json'}")
    return record
