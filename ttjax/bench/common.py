"""Shared benchmark plumbing: timing of jitted functions, machine description, table and JSON output."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax


def machine() -> dict[str, Any]:
    """Describe where a benchmark ran: backend, device names, CPU, core count, JAX version, precision."""
    devices = jax.devices()
    return {
        "backend": jax.default_backend(),
        "devices": [d.device_kind for d in devices],
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "x64": bool(jax.config.jax_enable_x64),
        # a persistent compilation cache makes compile times cache loads (set only through JAX's own settings)
        "compilation_cache": jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None,
        "python": platform.python_version(),
    }


def block(tree: Any) -> Any:
    return jax.block_until_ready(tree)


def compile_time(fn: Callable, *args) -> tuple[Callable, float]:
    """Ahead-of-time compile ``jax.jit(fn)`` for ``args``; return the executable and seconds spent."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - start


def median_time(fn: Callable, *args, repeats: int = 5) -> tuple[float, list[float]]:
    """Median wall time of ``fn(*args)`` (blocking on the result) over ``repeats`` runs after one warm-up."""
    block(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        block(fn(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def write_record(name: str, record: dict[str, Any], out: Path) -> Path:
    """Write ``record`` (plus the machine and time) to ``out/<name>.json``, replacing it atomically."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    payload = {"benchmark": name, "machine": machine(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **record}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)
    return path


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print ``rows`` under ``columns`` as a table titled ``ttjax bench <title> — <backend>: <devices>``."""
    from rich.console import Console
    from rich.table import Table

    info = machine()
    table = Table(title=f"ttjax bench {title} — {info['backend']}: {', '.join(sorted(set(info['devices'])))}")
    for c in columns:
        table.add_column(c, justify="right")
    for row in rows:
        table.add_row(*[f"{v:.4g}" if isinstance(v, float) else str(v) for v in row])
    Console().print(table)


def report(
    name: str,
    columns: Sequence[str],
    rows: Sequence[Sequence[Any]],
    record: dict[str, Any],
    out: Path,
    quiet: bool = False,
) -> Path:
    """Print ``rows`` as a table and write ``record`` (plus the machine) to ``out/<name>.json``.

    Call it after each measured row with ``quiet`` (only the last row is printed) to keep a partial record
    of a long benchmark; the file is replaced atomically.
    """

    if quiet:
        path = write_record(name, record, out)
        print(
            f"{name}: "
            + ", ".join(
                f"{c}={v:.4g}" if isinstance(v, float) else f"{c}={v}" for c, v in zip(columns, rows[-1], strict=True)
            ),
            flush=True,
        )
        return path
    print_table(name, columns, rows)
    path = write_record(name, record, out)
    print(f"wrote {path}")
    return path
