"""Where a sweep's time goes: per static group (player × estimator), the trace and XLA compile of its
closed-loop program and the run of its chunks, in wall and process CPU (user + sys) seconds.

    python benchmarks/profile_sweep.py [CONFIG.toml] [--trials N] [--chunk N] [--duration S]

Without a config it profiles the packaged default sweep. Nothing is written; the persistent compilation
cache is not used (each compile is from scratch). Prints one line per phase and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def _clock():
    t = os.times()
    return time.perf_counter(), t.user + t.system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=None)
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--chunk", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="override [sim] duration, s")
    ap.add_argument("--only", default=None, help="comma-separated players to profile (default: all)")
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from ttjax.experiments import chunk_inputs, load_sweep, plan_chunks
    from ttjax.sim.config import SimConfig
    from ttjax.sim.loop import make_env, make_simulator
    from ttjax.sim.outcome import Outcome

    cfg = load_sweep(args.config, args.trials, args.chunk)
    if args.duration is not None:
        cfg = cfg.__class__(**{**cfg.__dict__, "sim": {**cfg.sim, "duration": args.duration}})
    only = None if args.only is None else set(args.only.split(","))
    chunks = plan_chunks(cfg)
    dtype = jax.numpy.result_type(float)
    env = None
    rows = []
    start = _clock()
    groups: dict = {}
    for ch in chunks:
        groups.setdefault(tuple(ch["static"].items()), []).append(ch)
    for key, chs in groups.items():
        static = dict(key)
        if only is not None and static["player"] not in only:
            continue
        scfg = SimConfig(player=static["player"], estimator=static["estimator"], **cfg.sim)
        env = make_env(scfg) if env is None else env
        sim = make_simulator(scfg, env)
        inputs = [chunk_inputs(cfg, ch, dtype) for ch in chs]
        w0, c0 = _clock()
        lowered = sim.lower(*inputs[0])
        w1, c1 = _clock()
        exe = lowered.compile()
        w2, c2 = _clock()
        outcomes, calls, iters, replans = [], [], [], []
        for ch, (keys, conds) in zip(chs, inputs, strict=True):
            res, _ = exe(keys, conds)
            n = len(ch["items"])
            outcomes.append(np.asarray(res.outcome)[:n])
            calls.append(np.asarray(res.n_plan_calls)[:n])
            iters.append(np.asarray(res.plan_iterations)[:n])
            replans.append(np.asarray(res.n_replans)[:n])
        w3, c3 = _clock()
        row = {
            **static,
            "batch": chs[0]["batch"],
            "chunks": len(chs),
            "trials": int(sum(len(ch["items"]) for ch in chs)),
            "trace_wall": w1 - w0,
            "trace_cpu": c1 - c0,
            "compile_wall": w2 - w1,
            "compile_cpu": c2 - c1,
            "run_wall": w3 - w2,
            "run_cpu": c3 - c2,
            "returned": int(np.sum(np.concatenate(outcomes) == Outcome.RETURNED)),
            "plan_calls": int(np.sum(np.concatenate(calls))),
            "plan_iterations": int(np.sum(np.concatenate(iters))),
            "replans": int(np.sum(np.concatenate(replans))),
        }
        rows.append(row)
        print(
            f"{static['player']:>10} {static['estimator']:>4} batch {row['batch']:4d} x {row['chunks']}:"
            f" trace {row['trace_wall']:6.1f} s ({row['trace_cpu']:6.1f} cpu)"
            f"  compile {row['compile_wall']:6.1f} s ({row['compile_cpu']:6.1f} cpu)"
            f"  run {row['run_wall']:6.1f} s ({row['run_cpu']:6.1f} cpu)"
            f"  returned {row['returned']}/{row['trials']}",
            flush=True,
        )
    end = _clock()
    print(json.dumps({"total_wall": end[0] - start[0], "total_cpu": end[1] - start[1], "groups": rows}, indent=1))


if __name__ == "__main__":
    main()
