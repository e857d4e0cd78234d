"""Running a sweep: chunk after chunk into its output folder, resumable, with a progress bar.

Outputs in ``out``: ``chunk-NNNNN.parquet`` (one per chunk, ``ttjax.experiments.results``' schema, written to a
temporary name and renamed, so a file exists only when complete), ``manifest.json`` (config fingerprint,
conditions, finished chunks), and after the run ``summary.csv`` / ``summary.json`` (return rate per condition
with a Wilson 95 % interval) and PNG plots, each written atomically too. Re-running the same config in the same
folder skips finished chunks: a killed sweep resumes with nothing lost or duplicated. A run holds
``out/.lock`` (an advisory lock holding its pid, released by the OS when the process dies), so a second run
into the same folder is refused.

On the CPU the static groups (player × estimator: one compiled program each) run concurrently, one per core
(``parallel_groups``): XLA compiles and runs such a program on about one core, and compiling dominates a
small sweep.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ttjax.experiments.checks import SweepError
from ttjax.experiments.chunks import chunk_inputs, plan_chunks
from ttjax.experiments.folder import (
    check_destination,
    chunk_name,
    folder_lock,
    manifest_of,
    write_atomic,
    write_manifest,
)
from ttjax.experiments.results import results_table
from ttjax.experiments.schema import SweepConfig
from ttjax.experiments.summary import summarize, write_comparison

__all__ = ["MAX_CACHED_SIMULATORS", "run_sweep", "parallel_groups"]

MAX_CACHED_SIMULATORS = 12
"""Compiled simulators a ``run_sweep`` cache keeps (one per player × estimator × [sim] settings)."""


def run_sweep(
    cfg: SweepConfig,
    out: str | Path | None = None,
    *,
    progress: bool = True,
    stop_after: int | None = None,
    plots: bool = True,
    cache: dict | None = None,
) -> Path:
    """Run (or resume) a sweep; returns the output folder.

    ``stop_after``: stop after writing that many new chunks (used to test resumption). A folder that is a
    file, holds a corrupt manifest or a *different* config's, or is held by another live run is refused
    (``SweepError``, see ``check_destination``). ``cache``: a caller-owned dict in which compiled simulators
    are kept across calls (e.g. a resumed run in the same process). ``progress``: a progress bar over trials
    with an ETA, and a notice before each compile. Static groups run concurrently (``parallel_groups``;
    one at a time with ``stop_after``); after an error or Ctrl-C the others stop after their current chunk.
    """
    out = Path(cfg.out if out is None else out)
    check_destination(cfg, out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SweepError(f"{out}: cannot create the output folder ({e.strerror})") from None
    with folder_lock(out):
        _run_locked(cfg, out, progress, stop_after, plots, {} if cache is None else cache)
    return out


def parallel_groups() -> int:
    """How many static groups (compiled programs) a sweep runs at once: on the CPU one per available core,
    as XLA compiles and runs one small-batch program on about one core; on an accelerator one."""
    import jax

    if jax.default_backend() != "cpu":
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _progress(cfg: SweepConfig, total: int, finished: int, work) -> None:
    """Run ``work(advance, say)`` under a progress bar over trials with an ETA."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn(f"sweep {cfg.name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("trials"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns) as bar:
        task = bar.add_task("trials", total=total, completed=finished)
        work(lambda n: bar.advance(task, n), bar.console.print)


def _run_locked(cfg: SweepConfig, out: Path, progress: bool, stop_after: int | None, plots: bool, cache: dict):
    import jax
    import pyarrow.parquet as pq

    from ttjax.sim.config import SimConfig
    from ttjax.sim.loop import make_env, make_simulator

    old = manifest_of(cfg, out)  # read again under the lock
    chunks = plan_chunks(cfg)
    # A chunk counts as done only if its file exists (the manifest is written after the rename).
    done = {k: v for k, v in (old or {}).get("done", {}).items() if int(k) < len(chunks) and (out / v["file"]).exists()}
    write_manifest(out, cfg, chunks, done)
    todo = [k for k in range(len(chunks)) if str(k) not in done]
    dtype = jax.numpy.result_type(float)
    simulators: dict = cache.setdefault("simulators", {})
    env_cache: dict = cache.setdefault("envs", {})
    written = 0

    def simulator(static: dict):
        """The jitted simulator of a static group and the batch sizes it has compiled."""
        scfg = SimConfig(player=static["player"], estimator=static["estimator"], **cfg.sim)
        skey = (scfg, str(dtype))
        if skey not in simulators:
            while len(simulators) >= MAX_CACHED_SIMULATORS:  # keep memory bounded, drop the oldest
                simulators.pop(next(iter(simulators)))
            if scfg.kinematic not in env_cache:
                env_cache[scfg.kinematic] = make_env(scfg)
            simulators[skey] = (make_simulator(scfg, env_cache[scfg.kinematic]), set())
        return simulators[skey]

    lock = threading.Lock()  # the simulator cache, the manifest and the counts, shared by the workers
    stop = threading.Event()

    def run_group(ks: list[int], advance, say):
        """Simulate and write the chunks ``ks`` of one static group, in order."""
        nonlocal written
        for k in ks:
            ch = chunks[k]
            with lock:
                if stop.is_set() or (stop_after is not None and written >= stop_after):
                    return
                sim, compiled = simulator(ch["static"])
            if ch["batch"] not in compiled:
                st = ch["static"]
                say(
                    f"compiling the simulator (player {st['player']!r}, estimator {st['estimator']!r},"
                    f" {ch['batch']} trials per batch) … later chunks reuse it"
                )
            keys, conds = chunk_inputs(cfg, ch, dtype)
            result, _ = sim(keys, conds)
            compiled.add(ch["batch"])
            table = results_table(cfg, k, ch["items"], result)
            name = chunk_name(k)
            write_atomic(out / name, lambda p, t=table: pq.write_table(t, p))
            with lock:
                done[str(k)] = {"file": name, "rows": len(ch["items"])}
                write_manifest(out, cfg, chunks, done)
                written += 1
                advance(len(ch["items"]))

    def work(advance, say):
        groups: dict[tuple, list[int]] = {}
        for k in todo:
            groups.setdefault(tuple(chunks[k]["static"].values()), []).append(k)
        n_workers = 1 if stop_after is not None else min(len(groups), parallel_groups())
        if n_workers <= 1:
            for ks in groups.values():
                run_group(ks, advance, say)
            return
        with ThreadPoolExecutor(n_workers) as pool:
            futures = [pool.submit(run_group, ks, advance, say) for ks in groups.values()]
            try:
                for f in futures:
                    f.result()
            except BaseException:  # Ctrl-C or a failed group: the others stop after their current chunk
                stop.set()
                raise

    if progress:
        total = sum(len(ch["items"]) for ch in chunks)
        finished = sum(len(chunks[int(k)]["items"]) for k in done)
        _progress(cfg, total, finished, work)
    else:
        work(lambda n: None, lambda msg: None)
    if len(done) == len(chunks):
        summarize(out, plots=plots)
        write_comparison(out, cfg.published, cfg.name, plots=plots)
