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
from ttjax.data.layout import Layout, apply_time_base, load_layout
from ttjax.data.trials import Trials, concat_trials, finish_trials

if TYPE_CHECKING:
    from ttjax.params import TableParams

__all__ = ["load_trials", "load_sessions", "load_many", "save_trials"]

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
    layout: Layout | str | Path | None = None,
    min_points: int = 12,
    drop_short: bool = False,
    table: TableParams | None = None,
    variables: tuple[str, str] = ("time", "ball"),
) -> Trials:
    """Load, check and pad the trials of one file (format by extension: .csv, .npz, .mat, .h5/.hdf5).

    Args:
      path: the file; layouts in :mod:`ttjax.data.formats`.
      frame: the recording's frame: a :class:`~ttjax.data.frames.Frame`, a TOML file for
        :func:`~ttjax.data.frames.load_frame` (its ``[layout]`` table, if any, is the layout), or None if
        the file is already in the ttjax frame in metres.
      layout: where the file keeps trials, times and positions (docs/data.md#layouts): a
        :class:`~ttjax.data.layout.Layout`, a TOML file with a ``[layout]`` table, or None for the
        format's default layout (or the frame file's). Times are kept as recorded (irregular steps,
        dropped frames), never resampled.
      min_points: a trial with fewer samples is an error (or dropped, with a warning, if ``drop_short``).
      drop_short: drop short trials instead of raising.
      table: table geometry for a frame config with a ``[table]`` section (default ``TableParams()``).
      variables: names of the time and position cell arrays in a .mat file (a layout's ``time`` and
        ``position`` take precedence).

    Returns: the trials, positions in metres in the ttjax frame.
    Raises: ``DataError`` naming file, trial, row and field for anything malformed.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(path, "a folder, not a trial file (give the files, e.g. folder/*.csv)")
    if layout is not None and not isinstance(layout, Layout):
        layout = load_layout(layout)
    if frame is not None and not isinstance(frame, Frame):
        layout = load_layout(frame) if layout is None else layout
        frame = load_frame(frame, table=table)
    fmt = _format(path)
    if fmt is mat:
        if layout is not None and isinstance(layout.position, tuple):
            raise DataError(path, "a .mat file holds positions as one M×3 cell array: name it", field="layout.position")
        variables = (layout.time or variables[0], layout.position or variables[1]) if layout else variables
        raws = mat.read(path, variables)
    else:
        raws = fmt.read(path, layout)
    for raw in raws:
        raw.t = apply_time_base(raw.t, layout, frame.time_scale if frame is not None else 1.0)
    return finish_trials(raws, path, frame=frame, min_points=min_points, drop_short=drop_short)


def load_sessions(paths: Iterable[str | Path], **kwargs: Any) -> list[Trials]:
    """Load several files (``kwargs`` as for :func:`load_trials`), one ``Trials`` per file (a session: the
    unit of :func:`ttjax.data.checks.check_geometry`).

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
    return parts


def load_many(paths: Iterable[str | Path], **kwargs: Any) -> Trials:
    """:func:`load_sessions`, concatenated into one ``Trials``."""
    return concat_trials(load_sessions(paths, **kwargs))


def save_trials(trials: Trials, path: str | Path) -> Path:
    """Write trials (ttjax frame, metres) as .csv, .npz, .mat or .h5/.hdf5 that :func:`load_trials` reads
    back exactly; missing extra values become empty cells / NaN. .mat keeps ``time`` and ``ball`` only."""
    path = Path(path)
    fmt = _format(path)
    fmt.write(path, list(trials.to_numpy()))
    return path
