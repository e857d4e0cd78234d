"""One chunk of a sweep, from its inputs to its results table, on a set of devices, timed.

``Simulators`` keeps the compiled simulator of each static group (player × estimator × ``[sim]`` settings ×
device set); ``run_chunk`` simulates one chunk of ``ttjax.experiments.chunks.plan_chunks`` with it and returns
its rows (``ttjax.experiments.results.results_table``) and a ``ChunkRun``: the seconds it took, the devices it
ran on, the host, and whether it compiled. The local runner (``ttjax.experiments.runner``) and a Ray worker
(``ttjax.experiments.distributed``) run chunks through this one path, so they give the same rows.
"""

from __future__ import annotations

import socket
import time
from dataclasses import asdict, dataclass
from typing import Any

from ttjax.experiments.chunks import chunk_inputs
from ttjax.experiments.devices import describe_devices, select_devices, shard_trials
from ttjax.experiments.results import results_table
from ttjax.experiments.schema import SweepConfig

__all__ = ["MAX_CACHED_SIMULATORS", "ChunkRun", "Simulators", "run_chunk"]

MAX_CACHED_SIMULATORS = 12
"""Compiled simulators a ``Simulators`` keeps (one per player × estimator × [sim] settings × device set)."""


@dataclass(frozen=True)
class ChunkRun:
    """How a chunk ran: wall ``seconds`` of its simulator call (compiling included when ``compiled``), the
    ``device`` set (``ttjax.experiments.devices.describe_devices``), the ``host`` and its ``trials``."""

    seconds: float
    device: str
    host: str
    compiled: bool
    trials: int

    def manifest_entry(self) -> dict[str, Any]:
        """The fields the manifest records for a finished chunk (next to its file and row count)."""
        return {k: v for k, v in asdict(self).items() if k != "trials"}


class Simulators:
    """Compiled simulators by static group and device set, at most ``MAX_CACHED_SIMULATORS`` (the oldest is
    dropped), with the MJX/kinematic environments they share and the batch sizes each has compiled.

    ``store``: a caller-owned dict to keep them in (e.g. ``run_sweep``'s ``cache``, kept across calls)."""

    def __init__(self, store: dict | None = None):
        store = {} if store is None else store
        self._sims: dict = store.setdefault("simulators", {})
        self._envs: dict = store.setdefault("envs", {})

    def get(self, cfg: SweepConfig, static: dict, devices, dtype) -> tuple[Any, set]:
        """``(simulate, compiled_batches)`` of a static group on ``devices``; ``simulate(keys, conds)`` returns
        ``(TrialResult, _)`` of the batch's length."""
        from ttjax.sim.config import SimConfig
        from ttjax.sim.loop import make_env, make_simulator

        scfg = SimConfig(player=static["player"], estimator=static["estimator"], **cfg.sim)
        key = (scfg, str(dtype), tuple((d.platform, d.id) for d in devices))
        if key not in self._sims:
            while len(self._sims) >= MAX_CACHED_SIMULATORS:  # keep memory bounded, drop the oldest
                self._sims.pop(next(iter(self._sims)))
            if scfg.kinematic not in self._envs:
                self._envs[scfg.kinematic] = make_env(scfg)
            sim = make_simulator(scfg, self._envs[scfg.kinematic])
            self._sims[key] = (shard_trials(sim, devices), set())
        return self._sims[key]


def run_chunk(
    cfg: SweepConfig,
    k: int,
    chunk: dict,
    simulators: Simulators,
    devices=None,
    say=None,
):
    """Simulate chunk ``k`` (``plan_chunks(cfg)[k]``) on ``devices`` (``select_devices``' spec; default: every
    local device); returns ``(pyarrow.Table, ChunkRun)``. ``say(msg)`` is told before a compile."""
    import jax

    devices = select_devices(devices)
    dtype = jax.numpy.result_type(float)
    sim, compiled = simulators.get(cfg, chunk["static"], devices, dtype)
    compiling = chunk["batch"] not in compiled
    if compiling and say is not None:
        st = chunk["static"]
        say(
            f"compiling the simulator (player {st['player']!r}, estimator {st['estimator']!r},"
            f" {chunk['batch']} trials per batch on {describe_devices(devices)}) … later chunks reuse it"
        )
    start = time.perf_counter()
    keys, conds = chunk_inputs(cfg, chunk, dtype)
    result = jax.block_until_ready(sim(keys, conds)[0])
    seconds = time.perf_counter() - start
    compiled.add(chunk["batch"])
    table = results_table(cfg, k, chunk["items"], result)
    run = ChunkRun(round(seconds, 4), describe_devices(devices), socket.gethostname(), compiling, len(chunk["items"]))
    return table, run
