"""A sweep's output folder: atomic writes, the manifest (fingerprint, conditions, finished chunks) and the
advisory lock a run holds."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from pathlib import Path

from ttjax.experiments.checks import SweepError
from ttjax.experiments.schema import SweepConfig

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "chunk_name",
    "write_atomic",
    "write_manifest",
    "read_manifest",
    "manifest_of",
    "check_destination",
    "folder_lock",
]

LOCK_NAME = ".lock"
"""The lock file a running sweep holds in its output folder."""

MANIFEST_NAME = "manifest.json"
"""The manifest of a sweep folder."""


def chunk_name(k: int) -> str:
    """The file of chunk ``k`` in a sweep folder."""
    return f"chunk-{k:05d}.parquet"


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` through ``write(tmp)`` on a temporary name in the same folder, then rename it: the file
    exists only when complete (a crash leaves the previous version, or none)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def write_manifest(out: Path, cfg: SweepConfig, chunks: list[dict], done: dict, timing: dict | None = None) -> None:
    """Write the manifest of ``out``: the sweep's fingerprint, its conditions, the finished chunks (``done``:
    file and rows per chunk) and how each ran (``timing``: seconds, device set, host, whether it compiled;
    ``ttjax.experiments.execute.ChunkRun``)."""
    body = {
        "name": cfg.name,
        "fingerprint": cfg.fingerprint,
        "n_chunks": len(chunks),
        "trials_per_condition": cfg.trials,
        "conditions": [dict(c) for c in cfg.conditions],
        "done": done,
        "timing": {} if timing is None else timing,
    }
    write_atomic(out / MANIFEST_NAME, lambda p: p.write_text(json.dumps(body, indent=1, default=list) + "\n"))


def read_manifest(out: Path) -> dict | None:
    """The manifest of a sweep folder (None if there is none); ``SweepError`` if it is not one."""
    man = out / MANIFEST_NAME
    if not man.exists():
        return None
    try:
        body = json.loads(man.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SweepError(f"{man}: not a readable sweep manifest ({e}); delete it or use a new --out") from None
    done = body.get("done") if isinstance(body, dict) else None
    if not isinstance(done, dict) or not all(
        k.isdigit() and isinstance(v, dict) and v.get("file") == chunk_name(int(k)) for k, v in done.items()
    ):
        raise SweepError(f"{man}: not a sweep manifest (no valid 'done' table); delete it or use a new --out")
    return body


def manifest_of(cfg: SweepConfig, out: Path) -> dict | None:
    """The manifest of ``out`` if it is this sweep's (None if there is none); ``SweepError`` otherwise."""
    old = read_manifest(out)
    if old is not None and old.get("fingerprint") != cfg.fingerprint:
        raise SweepError(
            f"{out}: holds a different sweep (fingerprint {old.get('fingerprint')}, this one {cfg.fingerprint};"
            " or one planned by an older ttjax); use a new --out"
        )
    return old


def check_destination(cfg: SweepConfig, out: str | Path) -> None:
    """Raise ``SweepError`` if ``out`` cannot take this sweep: it is a file, it holds a corrupt manifest or
    another sweep's, or another live run holds it. Creates nothing (the CLI checks every folder first)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: exists and is not a folder (the output must be a folder)")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise SweepError(f"{out}: cannot create the folder, {parent} is a file")
            break
    if not out.is_dir():
        return
    manifest_of(cfg, out)
    if (out / LOCK_NAME).exists():
        with folder_lock(out):
            pass


@contextlib.contextmanager
def folder_lock(out: str | Path):
    """Hold ``out/.lock`` for the duration of a run: an advisory ``flock`` on a file holding this process's
    id. Raises ``SweepError`` naming the holder's pid if another run holds it. The OS releases the lock when
    its process dies, so a lock file left by a killed or crashed run (a dead pid) is simply taken over."""
    import fcntl

    path = Path(out) / LOCK_NAME
    try:
        f = path.open("a+")
    except OSError as e:
        raise SweepError(f"{path}: cannot open the lock file ({e.strerror})") from None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            pid = f.read().strip() or "unknown"
            raise SweepError(f"{out}: in use by pid {pid} (another sweep); wait for it or use a new --out") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        try:
            yield
        finally:
            f.seek(0)
            f.truncate()
            f.flush()
            fcntl.flock(f, fcntl.LOCK_UN)
