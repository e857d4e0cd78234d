"""Trial files: ``load_trials``, ``load_many`` and ``save_trials``, the format picked by the file's extension.

The layouts are in the modules of :mod:`ttjax.data.formats` (``.csv``, ``.npz``, ``.mat``, ``.h5``/``.hdf5``);
a recording made in another frame or units is mapped into the ttjax frame on load (:mod:`ttjax.data.frames`);
checks and padding are :func:`ttjax.data.trials.finish_trials`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from ttjax.data.errors import DataError
from ttjax.data.formats import csv, hdf5, mat, npz
from ttjax.data.frames import Frame, load_frame
from ttjax.data.trials import Trials, concat_trials, finish_trials

if TYPE_CHECKING:
    from ttjax.params import TableParams

__all__ = ["load_trials", "load_many", "save_trials"]

FORMATS: dict[str, ModuleType] = {".csv": csv, ".npz": npz, ".mat": mat, ".h5": hdf5, ".hdf5": hdf5}


def _format(path: Path) -> ModuleType:
    """The module of :mod:`ttjax.data.formats` that reads and writes ``path``, by its extension."""
    try:
        return FORMATS[path.suffix.lower()]
    except KeyError:
        raise DataError(path, f"unknown trial format {path.suffix!r} (use .csv, .npz, .mat, .h5 or .hdf5)") from None


def load_trials(
    path: str | Path,
    *,
    frame: Frame | str | Path | None = None,
    min_points: int = 12,
    drop_short: bool = False,
    table: TableParams | None = None,
    variables: tuple[str, str] = ("time", "ball"),
) -> Trials:
    """Load, check and pad the trials of one file (format by extension: .csv, .npz, .mat, .h5/.hdf5).

    Args:
      path: the file; layouts in :mod:`ttjax.data.formats`.
      frame: the recording's frame: a :class:`~ttjax.data.frames.Frame`, a TOML file for
        :func:`~ttjax.data.frames.load_frame`, or None if the file is already in the ttjax frame in metres.
      min_points: a trial with fewer samples is an error (or dropped, with a warning, if ``drop_short``).
      drop_short: drop short trials instead of raising.
      table: table geometry for a frame config with a ``[table]`` section (default ``TableParams()``).
      variables: names of the time and position cell arrays in a .mat file.

    Returns: the trials, positions in metres in the ttjax frame.
    Raises: ``DataError`` naming file, trial, row and field for anything malformed.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(path, "a folder, not a trial file (give the files, e.g. folder/*.csv)")
    if frame is not None and not isinstance(frame, Frame):
        frame = load_frame(frame, table=table)
    fmt = _format(path)
    raws = mat.read(path, variables) if fmt is mat else fmt.read(path)
    return finish_trials(raws, path, frame=frame, min_points=min_points, drop_short=drop_short)


def load_many(paths: Iterable[str | Path], **kwargs: Any) -> Trials:
    """Load several files (``kwargs`` as for :func:`load_trials`) and concatenate them.

    If a trial id occurs in more than one file, every id is prefixed with its file's stem (``"run2/7"``).
    """
    parts = [load_trials(p, **kwargs) for p in paths]
    if not parts:
        raise ValueError("load_many: no files given")
    names = [n for part in parts for n in part.names]
    if len(set(names)) < len(names):
        parts = [
            dataclasses.replace(part, names=tuple(f"{Path(part.source).stem}/{n}" for n in part.names))
            for part in parts
        ]
    return concat_trials(parts)


def save_trials(trials: Trials, path: str | Path) -> Path:
    """Write trials (ttjax frame, metres) as .csv, .npz, .mat or .h5/.hdf5 that :func:`load_trials` reads
    back exactly; missing extra values become empty cells / NaN. .mat keeps ``time`` and ``ball`` only."""
    path = Path(path)
    fmt = _format(path)
    fmt.write(path, list(trials.to_numpy()))
    return path
