"""A sweep's chunks as tasks of a Ray cluster: ``ttjax sweep CONFIG --ray auto|local|ADDRESS``.

(docs/sweep.md#devices-and-clusters.) Ray (the ``distributed`` extra: ``pip install 'ttjax[distributed]'``) schedules one task per unfinished chunk,
pinned to one GPU (``num_gpus=1``) when the cluster has GPUs, else to one CPU. A task runs the chunk through
``ttjax.experiments.execute.run_chunk`` on its worker's devices (``CUDA_VISIBLE_DEVICES``: its GPU) and
*returns* the chunk's rows (a pyarrow Table, a few MB at most) and its ``ChunkRun`` to the driver. Only the
driver writes the sweep folder — each chunk once, atomically, then the manifest — so the workers need no
shared filesystem and a task that runs twice cannot write twice. A task whose worker dies is retried by Ray
(``RAY_MAX_RETRIES``); a task that still fails, or returns rows that are not its chunk's, is resubmitted by
the driver up to ``ATTEMPTS`` times in all. A restarted sweep submits only the chunks not on disk.

A worker process is reused for many tasks, so it keeps its compiled simulators (``worker_simulators``) and
takes the driver's JAX settings (``JaxSettings``: float64 or not, the persistent compilation cache folder).
"""

from __future__ import annotations

import contextlib
import functools
import time
from dataclasses import dataclass
from typing import Any

from ttjax.experiments.checks import SweepError
from ttjax.experiments.execute import Simulators, run_chunk
from ttjax.experiments.progress import sweep_bar
from ttjax.experiments.schema import SweepConfig

__all__ = [
    "ATTEMPTS",
    "RAY_MAX_RETRIES",
    "JaxSettings",
    "require_ray",
    "connected",
    "task_resources",
    "chunk_task",
    "worker_simulators",
    "run_chunks_on_ray",
]

RAY_MAX_RETRIES = 2
"""Ray's own retries of a task whose worker process died (``max_retries``)."""

ATTEMPTS = 3
"""Submissions of a chunk by the driver before the sweep fails (each with Ray's retries)."""


@dataclass(frozen=True)
class JaxSettings:
    """The driver's JAX settings a worker takes before its first chunk: float64 or not, and the persistent
    compilation cache folder (None: the worker's own settings)."""

    x64: bool
    cache_dir: str | None

    @classmethod
    def of_this_process(cls) -> JaxSettings:
        import jax

        cache = jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None
        return cls(bool(jax.config.jax_enable_x64), cache or None)

    def apply(self) -> None:
        import jax

        jax.config.update("jax_enable_x64", self.x64)
        if self.cache_dir is not None:
            jax.config.update("jax_compilation_cache_dir", self.cache_dir)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__


def require_ray():
    """The ``ray`` module; ``SweepError`` with the one-line fix when it is not installed."""
    try:
        import ray
    except ImportError:
        raise SweepError("--ray: ray is not installed; pip install 'ttjax[distributed]' (ray>=2.9)") from None
    return ray


@contextlib.contextmanager
def connected(address: str):
    """Connect this process to a Ray cluster for the duration: ``"auto"`` (the running cluster of this
    machine, ``RAY_ADDRESS``), ``"local"`` (start a private one on this machine) or an address
    (``"ray://host:10001"``, ``"host:6379"``). A process already connected (``ray.init`` called by the caller)
    is used as it is and left connected."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    try:
        if address == "local":
            ray.init(include_dashboard=False)
        else:
            ray.init(address=address)
    except (ConnectionError, ValueError, RuntimeError) as e:
        raise SweepError(f"--ray {address}: cannot connect to a Ray cluster ({_first_line(e)})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def task_resources(ray) -> dict[str, float]:
    """What one chunk's task asks of the cluster: one GPU if it has any, else one CPU."""
    return {"num_gpus": 1} if ray.cluster_resources().get("GPU", 0) > 0 else {"num_cpus": 1}


@functools.cache
def worker_simulators() -> Simulators:
    """This process's compiled simulators: Ray runs many tasks in one worker process, and a chunk after the
    first of its static group reuses the program (a memo of compiled programs; results never depend on it)."""
    return Simulators()


def chunk_task(cfg: SweepConfig, k: int, chunk: dict, settings: JaxSettings, devices=None):
    """The body of a chunk's Ray task: ``(rows, ChunkRun)`` of chunk ``k`` on this worker's devices."""
    settings.apply()
    return run_chunk(cfg, k, chunk, worker_simulators(), devices)


def _wrong_rows(cfg: SweepConfig, k: int, chunk: dict, table) -> str | None:
    """Why a returned table is not chunk ``k``'s rows (None if it is)."""
    meta = table.schema.metadata or {}
    if meta.get(b"ttjax.fingerprint", b"").decode() != cfg.fingerprint:
        return "rows of another sweep"
    if table.num_rows != len(chunk["items"]) or set(table.column("chunk").to_pylist()) != {k}:
        return f"{table.num_rows} rows, expected {len(chunk['items'])} of chunk {k}"
    return None


@contextlib.contextmanager
def _chunk_bar(cfg: SweepConfig, total: int, progress: bool):
    """A progress bar over the chunks of a cluster run; yields ``advance(trials, run)``."""
    if not progress:
        yield lambda trials, run: None
        return
    unit = "chunks · {task.fields[trials]} trials · last {task.fields[last]}"
    with sweep_bar(f"sweep {cfg.name} on Ray", unit) as bar:
        task = bar.add_task("chunks", total=total, trials=0, last="–")
        counts = {"trials": 0}

        def advance(trials: int, run) -> None:
            counts["trials"] += trials
            bar.update(task, advance=1, trials=counts["trials"], last=f"{run.seconds:.1f} s, {run.device}@{run.host}")

        yield advance


def run_chunks_on_ray(
    cfg: SweepConfig,
    chunks: list[dict],
    todo: list[int],
    record,
    address: str,
    *,
    devices=None,
    progress: bool = True,
    task=chunk_task,
    attempts: int = ATTEMPTS,
) -> None:
    """Run the chunks ``todo`` of ``chunks`` (``plan_chunks(cfg)``) as Ray tasks and hand each result to
    ``record(k, table, run)`` as it arrives (``ttjax.experiments.runner`` writes it). ``task``: the task's
    body (``chunk_task``; tests wrap it to kill a worker). ``SweepError`` when a chunk fails ``attempts``
    times or a task raises a ``SweepError`` (a bad setting, the same on every try); the other tasks are
    cancelled."""
    with connected(address) as ray:
        remote = ray.remote(max_retries=RAY_MAX_RETRIES, **task_resources(ray))(task)
        cfg_ref = ray.put(cfg)
        settings = JaxSettings.of_this_process()
        tries = dict.fromkeys(todo, 0)
        pending: dict[Any, int] = {}

        def submit(k: int) -> None:
            tries[k] += 1
            pending[remote.remote(cfg_ref, k, chunks[k], settings, devices)] = k

        for k in todo:
            submit(k)
        try:
            with _chunk_bar(cfg, len(todo), progress) as advance:
                while pending:
                    (ref,), _ = ray.wait(list(pending), num_returns=1)
                    k = pending.pop(ref)
                    try:
                        table, run = ray.get(ref)
                        why = _wrong_rows(cfg, k, chunks[k], table)
                    except SweepError as e:  # raised by the task (a RayTaskError that is also a SweepError)
                        raise SweepError(f"chunk {k}: {getattr(e, 'cause', e)}") from None
                    except Exception as e:  # a RayError: the worker died beyond its retries, or the task raised
                        why = _first_line(getattr(e, "cause", None) or e)
                    if why is not None:
                        if tries[k] >= attempts:
                            raise SweepError(f"chunk {k}: failed {tries[k]} times on the Ray cluster ({why})")
                        time.sleep(0.1 * tries[k])
                        submit(k)
                        continue
                    record(k, table, run)
                    advance(len(chunks[k]["items"]), run)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
