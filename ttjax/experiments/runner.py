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
small sweep. A chunk's trials are split over the local devices (``devices``, default all of the default backend:
``ttjax.experiments.devices``), and with ``ray_address`` each chunk is a task of a Ray cluster
(``ttjax.experiments.distributed``); either way only this process writes the folder, a chunk once, and the
manifest's ``timing`` records each chunk's seconds, devices and host (docs/sweep.md#devices-and-clusters).
"""

from __future__ import annotations

import contextlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ttjax.experiments.checks import SweepError
from ttjax.experiments.chunks import plan_chunks
from ttjax.experiments.devices import select_devices
from ttjax.experiments.execute import MAX_CACHED_SIMULATORS, ChunkRun, Simulators, run_chunk
from ttjax.experiments.folder import (
    check_destination,
    chunk_name,
    folder_lock,
    manifest_of,
    write_atomic,
    write_manifest,
)
from ttjax.experiments.progress import sweep_bar
from ttjax.experiments.schema import SweepConfig
from ttjax.experiments.summary import summarize, write_comparison

__all__ = ["MAX_CACHED_SIMULATORS", "run_sweep", "parallel_groups"]


def run_sweep(
    cfg: SweepConfig,
    out: str | Path | None = None,
    *,
    progress: bool = True,
    stop_after: int | None = None,
    plots: bool = True,
    cache: dict | None = None,
    devices=None,
    ray_address: str | None = None,
) -> Path:
    """Run (or resume) a sweep; returns the output folder.

    ``stop_after``: stop after writing that many new chunks (used to test resumption). A folder that is a
    file, holds a corrupt manifest or a *different* config's, or is held by another live run is refused
    (``SweepError``, see ``check_destination``). ``cache``: a caller-owned dict in which compiled simulators
    are kept across calls (e.g. a resumed run in the same process). ``progress``: a progress bar over trials
    with an ETA, and a notice before each compile. Static groups run concurrently (``parallel_groups``;
    one at a time with ``stop_after``); after an error or Ctrl-C the others stop after their current chunk.
    ``devices``: the devices each chunk is split over (``ttjax.experiments.devices.select_devices``: None or
    "all", a count, or a list of devices); the results do not depend on it. ``ray_address``: run the chunks
    as tasks of a Ray cluster (``"auto"``, ``"local"`` or an address; ``ttjax.experiments.distributed``), the
    results returned to this process, which writes them.
    """
    out = Path(cfg.out if out is None else out)
    check_destination(cfg, out)
    with contextlib.ExitStack() as stack:
        if ray_address is not None:  # connect first: a cluster that is not there leaves no folder behind
            from ttjax.experiments.distributed import connected

            stack.enter_context(connected(ray_address))
        else:
            devices = select_devices(devices)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SweepError(f"{out}: cannot create the output folder ({e.strerror})") from None
        with folder_lock(out):
            _run_locked(cfg, out, progress, stop_after, plots, {} if cache is None else cache, devices, ray_address)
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
    with sweep_bar(f"sweep {cfg.name}", "trials") as bar:
        task = bar.add_task("trials", total=total, completed=finished)
        work(lambda n: bar.advance(task, n), bar.console.print)


def _run_locked(
    cfg: SweepConfig,
    out: Path,
    progress: bool,
    stop_after: int | None,
    plots: bool,
    cache: dict,
    devices=None,
    ray_address: str | None = None,
):
    import jax
    import pyarrow.parquet as pq

    old = manifest_of(cfg, out)  # read again under the lock
    chunks = plan_chunks(cfg)
    # A chunk counts as done only if its file exists (the manifest is written after the rename).
    done = {k: v for k, v in (old or {}).get("done", {}).items() if int(k) < len(chunks) and (out / v["file"]).exists()}
    timing = {k: v for k, v in (old or {}).get("timing", {}).items() if k in done}
    write_manifest(out, cfg, chunks, done, timing)
    todo = [k for k in range(len(chunks)) if str(k) not in done]
    written = 0
    lock = threading.Lock()  # the simulator cache, the manifest and the counts, shared by the workers
    stop = threading.Event()

    def record(k: int, table, run: ChunkRun) -> None:
        """Write chunk ``k``'s rows atomically and add it to the manifest (once: a chunk already on disk is
        left as it is)."""
        nonlocal written
        with lock:
            if str(k) in done:
                return
        name = chunk_name(k)
        write_atomic(out / name, lambda p, t=table: pq.write_table(t, p))
        with lock:
            done[str(k)] = {"file": name, "rows": len(chunks[k]["items"])}
            timing[str(k)] = run.manifest_entry()
            write_manifest(out, cfg, chunks, done, timing)
            written += 1

    simulators = Simulators(cache)
    dtype = jax.numpy.result_type(float)

    def run_group(ks: list[int], advance, say):
        """Simulate and write the chunks ``ks`` of one static group, in order."""
        for k in ks:
            with lock:
                if stop.is_set() or (stop_after is not None and written >= stop_after):
                    return
                simulators.get(cfg, chunks[k]["static"], devices, dtype)  # build it under the lock
            table, run = run_chunk(cfg, k, chunks[k], simulators, devices, say)
            record(k, table, run)
            advance(len(chunks[k]["items"]))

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

    if ray_address is not None:  # one Ray task per chunk, with its own progress bar over chunks
        from ttjax.experiments.distributed import run_chunks_on_ray

        n_new = len(todo) if stop_after is None else min(len(todo), stop_after)
        run_chunks_on_ray(cfg, chunks, todo[:n_new], record, ray_address, devices=devices, progress=progress)
    elif progress:
        total = sum(len(ch["items"]) for ch in chunks)
        finished = sum(len(chunks[int(k)]["items"]) for k in done)
        _progress(cfg, total, finished, work)
    else:
        work(lambda n: None, lambda msg: None)
    if len(done) == len(chunks):
        summarize(out, plots=plots)
        write_comparison(out, cfg.published, cfg.name, plots=plots)
