"""`ttjax fit` (plots on) on the first 30 recorded trials, before and after, interleaved on this machine.

Usage (from the repo root, the venv active): ``python benchmarks/fit_time_before_after.py OLD_CHECKOUT [OUT.json]``.
Each checkout gets a fresh persistent compilation cache: its first run is cold, the next two cached; the runs
alternate old, new, old, new, … so both see the same load. Records wall and CPU (user + system) time of each
subprocess and the 1-minute load average before it.
"""

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ttjax.data import load_many, save_trials

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    old, out = Path(sys.argv[1]).resolve(), Path(sys.argv[2] if len(sys.argv) > 2 else "fit-before-after.json")
    new = Path(__file__).resolve().parents[1]
    trials = load_many(sorted(DATA.glob("*.csv")))
    trials = trials.select(np.arange(30))
    commit = lambda tree: subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    record = {"n_trials": trials.n_trials, "before": commit(old), "after": commit(new), "runs": []}
    with tempfile.TemporaryDirectory(prefix="ttjax-fit-ba-") as tmp:
        path = save_trials(trials, Path(tmp) / "trials.csv")
        for run in ("cold", "cached", "cached again"):
            for tag, tree in (("before", old), ("after", new)):
                env = {**os.environ, "PYTHONPATH": str(tree), "TTJAX_CACHE_DIR": f"{tmp}/cache-{tag}"}  # and cwd=tree
                cmd = [sys.executable, "-m", "ttjax", "fit", str(path), "--out", f"{tmp}/out-{tag}"]
                load, cpu0, start = (
                    os.getloadavg()[0],
                    resource.getrusage(resource.RUSAGE_CHILDREN),
                    time.perf_counter(),
                )
                subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True)
                wall, cpu1 = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
                row = {"code": tag, "run": run, "wall_s": wall, "cpu_s": cpu, "load_before": load}
                record["runs"].append(row)
                print(f"{tag:6s} {run:6s} wall {wall:6.1f} s  CPU {cpu:6.1f} s  load {load:.1f}", flush=True)
    out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
