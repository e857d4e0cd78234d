"""Experiments: sweeps of closed-loop simulations over conditions (docs/sweep.md).

One module per concept: ``schema`` (the TOML config, derived from ``ttjax.sim.config.SimConfig`` and
``ttjax.params.Params``), ``chunks`` (the chunk plan and its simulator inputs), ``folder`` (the output folder:
atomic writes, manifest, lock), ``results`` (the Parquet schema and reading results), ``summary`` (rates per
condition with Wilson intervals), ``plots`` and ``runner`` (chunked, resumable runs), which runs each chunk
through ``execute`` on the local devices of ``devices`` (``shard_map`` over a "trials" mesh) or as a Ray task
(``distributed``), under the bar of ``progress``. The packaged default sweep is ``default_sweep.toml``.
"""

from ttjax.experiments.checks import SweepError
from ttjax.experiments.chunks import chunk_inputs, condition_labels, plan_chunks
from ttjax.experiments.folder import check_destination, folder_lock
from ttjax.experiments.plots import landing_figure
from ttjax.experiments.results import read_results, result_schema
from ttjax.experiments.runner import parallel_groups, run_sweep
from ttjax.experiments.schema import SweepConfig, load_sweep, parse_sweep
from ttjax.experiments.summary import summarize, wilson

__all__ = [
    "SweepError",
    "SweepConfig",
    "load_sweep",
    "parse_sweep",
    "plan_chunks",
    "chunk_inputs",
    "condition_labels",
    "landing_figure",
    "check_destination",
    "folder_lock",
    "run_sweep",
    "parallel_groups",
    "read_results",
    "result_schema",
    "summarize",
    "wilson",
]
