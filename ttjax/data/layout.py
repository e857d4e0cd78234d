"""Layouts: where a lab's file keeps its trials, times and positions, told in the ``[layout]`` table of the
frame TOML (docs/data.md#layouts) instead of converted by hand.

A :class:`Layout` names the per-trial groups of an HDF5 file (a glob such as ``"session*/trial_*"``) or the
trial-id column of a flat table, the time column (or a sample rate when there is none), the position as one
(N, 3) dataset or three columns, extra columns to keep, and the time base. Units are the frame's
(``units``, ``time_units``; :mod:`ttjax.data.frames`). Times are data: irregular steps and dropped frames are
kept as recorded, never resampled (:func:`ttjax.data.resample.resample` is for experiments only).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.frames import read_frame_config

__all__ = ["Layout", "layout_from_dict", "load_layout", "apply_time_base", "TIME_BASES"]

TIME_BASES = ("absolute", "per-trial")
_KEYS = ("groups", "trial", "time", "position", "rate", "time_base", "time_offset", "extras")


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where the trials, times and positions of a file are (docs/data.md#layouts).

    Attributes:
      groups: HDF5 only: a glob of the per-trial group paths, matched part by part (``"trial_*"``,
        ``"run*/ball_*"``); the trial id is the group's path. None: the datasets form one flat table.
      trial: the column (dataset) of trial ids of a flat table; None: ``"trial"`` where the file has one,
        else the whole file (each group) is one trial.
      time: the column (dataset) of times in the recording's time unit; with ``rate`` it holds frame
        numbers (t = frame / rate). None: the format's default (``t``; ``time`` in .mat), or with ``rate``
        no time column (sample k at k / rate).
      position: one (N, 3) dataset, or three columns x, y, z; None: the format's default.
      rate: samples per second, where the times are frame numbers or absent.
      time_base: ``"absolute"`` (times as recorded) or ``"per-trial"`` (each trial starts at t = 0).
      time_offset: seconds added to every time after the time base.
      extras: further (N,) columns to keep (HDF5 layouts; CSV and NPZ keep every numeric column).
    """

    groups: str | None = None
    trial: str | None = None
    time: str | None = None
    position: str | tuple[str, str, str] | None = None
    rate: float | None = None
    time_base: str = "absolute"
    time_offset: float = 0.0
    extras: tuple[str, ...] = ()

    def flat_names(self, source: str | Path, default_time: str = "t") -> dict[str, str | None]:
        """The column names (lower case) of ``trial, t, x, y, z`` in a flat table (CSV, NPZ): None for
        ``t`` where there are no times (``rate``); ``DataError`` where ``position`` names one dataset."""
        pos = self.position if self.position is not None else ("x", "y", "z")
        if isinstance(pos, str):
            reason = f"a flat table has no (N, 3) column {pos!r}: give position = [x, y, z] column names"
            raise DataError(source, reason, field="layout.position")
        time = self.time if self.time is not None else (None if self.rate else default_time)
        names = {"trial": self.trial or "trial", "t": time, **dict(zip("xyz", pos, strict=True))}
        return {k: v.lower() if v else None for k, v in names.items()}


def load_layout(path: str | Path) -> Layout | None:
    """The ``[layout]`` table of a frame TOML file (None where it has none)."""
    path = Path(path)
    data = read_frame_config(path)
    if "layout" not in data:
        return None
    if "rate" in data["layout"] and "time_units" in data:
        raise DataError(path, "give layout.rate (samples per second) or time_units, not both", field="layout.rate")
    return layout_from_dict(data["layout"], source=path)


def layout_from_dict(data: Mapping[str, Any], *, source: str | Path = "frame config") -> Layout:
    """A :class:`Layout` from the ``[layout]`` table (keys as the attributes); ``DataError`` naming
    ``source`` and the key for unknown keys and wrong values."""
    err = lambda key, reason: DataError(source, reason, field=f"layout.{key}")
    if not isinstance(data, Mapping):
        raise DataError(source, f"expected a table of keys, got {type(data).__name__}", field="layout")
    for key in data:
        if key not in _KEYS:
            raise err(key, f"unknown key (known: {', '.join(_KEYS)})")
    text = lambda key: _name(data.get(key), key, err)
    position = data.get("position")
    if isinstance(position, list):
        if len(position) != 3:
            raise err("position", f"expected one dataset name or three column names x, y, z; got {position!r}")
        position = tuple(_name(p, f"position[{i}]", err) for i, p in enumerate(position))
    elif position is not None:
        position = _name(position, "position", err)
    rate = data.get("rate")
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0):
        raise err("rate", f"expected samples per second (a positive number), got {rate!r}")
    if rate is not None and not math.isfinite(rate):
        raise err("rate", f"expected a finite number, got {rate!r}")
    base = data.get("time_base", "absolute")
    if base not in TIME_BASES:
        raise err("time_base", f"expected one of {', '.join(map(repr, TIME_BASES))}, got {base!r}")
    offset = data.get("time_offset", 0.0)
    if isinstance(offset, bool) or not isinstance(offset, (int, float)) or not math.isfinite(offset):
        raise err("time_offset", f"expected a number of seconds, got {offset!r}")
    extras = data.get("extras", [])
    if not isinstance(extras, list):
        raise err("extras", f"expected a list of column names, got {extras!r}")
    return Layout(
        groups=text("groups"),
        trial=text("trial"),
        time=text("time"),
        position=position,
        rate=None if rate is None else float(rate),
        time_base=base,
        time_offset=float(offset),
        extras=tuple(_name(e, f"extras[{i}]", err) for i, e in enumerate(extras)),
    )


def _name(value: Any, key: str, err) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise err(key, f"expected a dataset or column name, got {value!r}")
    return value.strip()


def apply_time_base(t: np.ndarray, layout: Layout | None, time_scale: float = 1.0) -> np.ndarray:
    """Times of one trial as read (recording units; frame numbers with ``rate``, the sample numbers where
    there is no time column) → times in the recording's unit with the layout's rate,
    time base and offset applied (the frame's ``time_scale`` turns them into seconds later)."""
    t = np.asarray(t, float)
    if layout is None:
        return t
    if layout.rate is not None:
        t = t / (layout.rate * time_scale)
    if layout.time_base == "per-trial":
        t = t - t[0]
    return t + layout.time_offset / time_scale
