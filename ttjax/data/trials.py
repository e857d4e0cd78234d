"""Recorded ball trials in memory: the padded ``Trials`` container, its checks, padding and operations.

Parameter estimation ([K18] App. A, docs/estimation.md) and the filter need many recorded ball trajectories of
different lengths. The loaders (:mod:`ttjax.data.files`, formats in :mod:`ttjax.data.formats`) read them into
:class:`RawTrial` records; :func:`finish_trials` checks them with errors that name the file, trial, row and
field, maps them into the ttjax frame (:mod:`ttjax.data.frames`) and stores them padded to a common length in a
:class:`Trials` container. :func:`make_trials` does the same for trials in memory.

Padding repeats the last valid position (and extra value) and continues time with the trial's median step,
so every padded entry is finite and time stays strictly increasing (finite differences stay finite).

Importing this module does not import JAX. ``Trials`` is a JAX pytree (arrays are leaves, ``names`` and
``source`` static) once registered: automatically for containers made after JAX was imported, and always by
:meth:`Trials.as_jax`.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import warnings
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.frames import Frame, check_units, to_ttjax_frame

__all__ = [
    "DataError",
    "Trial",
    "Trials",
    "RawTrial",
    "finish_trials",
    "make_trials",
    "concat_trials",
    "split",
    "example_trials_path",
]


# Containers --------------------------------------------------------------------------------------------


class Trial(NamedTuple):
    """One unpadded trial.

    Attributes:
      name: trial id.
      t: (M,) time, s.
      pos: (M, 3) ball centre in the ttjax frame, m.
      extra: extra columns, each (M,); missing entries hold a finite filler (see ``extra_mask``).
      extra_mask: per extra column, (M,) bool, True where the value was recorded.
    """

    name: str
    t: np.ndarray
    pos: np.ndarray
    extra: dict[str, np.ndarray]
    extra_mask: dict[str, np.ndarray]

    def extra_with_gaps(self) -> dict[str, np.ndarray]:
        """The extra columns with NaN where a value was not recorded (as in a file)."""
        return {k: np.where(self.extra_mask[k], v, np.nan) for k, v in self.extra.items()}


@dataclasses.dataclass(frozen=True, eq=False)
class Trials:
    """A set of trials padded to a common length ``max_len``.

    Attributes:
      t: (n_trials, max_len) time, s; strictly increasing per trial, padding continues the median step.
      pos: (n_trials, max_len, 3) ball centre in the ttjax frame, m; padding repeats the last sample.
      mask: (n_trials, max_len) bool, True for recorded samples (the first ``lengths[i]`` of row i).
      lengths: (n_trials,) int, samples per trial.
      names: trial ids (static).
      source: the file(s) the trials came from (static), ``;``-separated after concatenation.
      extra: extra columns, each (n_trials, max_len), finite everywhere.
      extra_mask: per extra column, (n_trials, max_len) bool, True where recorded (False on padding).
    """

    t: Any
    pos: Any
    mask: Any
    lengths: Any
    names: tuple[str, ...]
    source: str = ""
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    extra_mask: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if "jax" in sys.modules:
            _register_pytree()

    @property
    def n_trials(self) -> int:
        return len(self.names)

    @property
    def max_len(self) -> int:
        return int(np.shape(self.t)[1])

    def __len__(self) -> int:
        return self.n_trials

    def index(self, name: str) -> int:
        """Position of the trial called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no trial {name!r} in {self.source or 'these trials'}") from None

    def trial(self, i: int | str) -> Trial:
        """Trial ``i`` (an index or a trial id) without padding, as numpy arrays."""
        i = self.index(i) if isinstance(i, str) else int(i)
        if not -self.n_trials <= i < self.n_trials:
            raise IndexError(f"trial index {i} out of range for {self.n_trials} trials")
        m = int(np.asarray(self.lengths)[i])
        cut = lambda a: np.asarray(a)[i, :m]
        return Trial(
            name=self.names[i],
            t=cut(self.t),
            pos=cut(self.pos),
            extra={k: cut(v) for k, v in self.extra.items()},
            extra_mask={k: cut(v) for k, v in self.extra_mask.items()},
        )

    def __iter__(self):
        return (self.trial(i) for i in range(self.n_trials))

    def select(self, indices: Sequence[int] | np.ndarray) -> Trials:
        """The trials at ``indices`` (ints or a boolean mask over trials), same padded width."""
        idx = np.arange(self.n_trials)[np.asarray(indices)]
        take = lambda a: np.asarray(a)[idx]
        return Trials(
            t=take(self.t),
            pos=take(self.pos),
            mask=take(self.mask),
            lengths=take(self.lengths),
            names=tuple(self.names[int(i)] for i in idx),
            source=self.source,
            extra={k: take(v) for k, v in self.extra.items()},
            extra_mask={k: take(v) for k, v in self.extra_mask.items()},
        )

    def to_numpy(self) -> Trials:
        """The same trials with every array a numpy array."""
        return self._map(np.asarray)

    def as_jax(self) -> Trials:
        """The same trials with every array a ``jax.Array`` (float64 only where x64 is enabled)."""
        import jax.numpy as jnp

        _register_pytree()
        return self._map(jnp.asarray)

    def _map(self, fn) -> Trials:
        return dataclasses.replace(
            self,
            t=fn(self.t),
            pos=fn(self.pos),
            mask=fn(self.mask),
            lengths=fn(self.lengths),
            extra={k: fn(v) for k, v in self.extra.items()},
            extra_mask={k: fn(v) for k, v in self.extra_mask.items()},
        )


@functools.cache
def _register_pytree() -> None:
    import jax

    jax.tree_util.register_dataclass(
        Trials,
        data_fields=["t", "pos", "mask", "lengths", "extra", "extra_mask"],
        meta_fields=["names", "source"],
    )


@dataclasses.dataclass
class RawTrial:
    """One trial as read from a file, before checks (the readers' output, :func:`finish_trials`' input).

    Attributes:
      name: trial id.
      t: (M,) time in the recording's unit.
      pos: (M, 3) ball centre in the recording's frame and unit.
      extra: extra columns, each (M,), NaN where missing.
      rows: (M,) int, the 1-based rows used in error messages (default: the sample numbers 1..M).
      label: how the trial is addressed in the file where not by its id, e.g. "cell 3".
    """

    name: str
    t: np.ndarray
    pos: np.ndarray
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    rows: np.ndarray | None = None
    label: str = ""

    def __post_init__(self):
        if self.rows is None:
            self.rows = np.arange(1, len(self.t) + 1)


# Checks and padding ------------------------------------------------------------------------------------


def finish_trials(
    raws: list[RawTrial], path: str | Path, *, frame: Frame | None, min_points: int, drop_short: bool
) -> Trials:
    """Check the trials read from ``path``, drop (``drop_short``) or reject those with fewer than
    ``min_points`` samples, map them into the ttjax frame with ``frame``, check their units and pad them.

    Raises ``DataError`` naming ``path``, trial, row and field for anything malformed.
    """
    if not raws:
        raise DataError(path, "no trials")
    kept = []
    for raw in raws:
        _check_trial(path, raw)
        if len(raw.t) < min_points:
            reason = f"only {len(raw.t)} samples, fewer than min_points = {min_points}"
            if not drop_short:
                raise DataError(
                    path,
                    reason + " (lower min_points or use drop_short)",
                    trial=raw.name,
                    row=int(raw.rows[0]),
                )
            warnings.warn(f"{path}: trial {raw.name!r}: {reason}; dropped", stacklevel=3)
            continue
        if frame is not None:
            raw.t, raw.pos, raw.extra = to_ttjax_frame(frame, raw.t, raw.pos, raw.extra, source=path, trial=raw.name)
        check_units(path, raw.t, raw.pos, trial=raw.name, row=int(raw.rows[0]))
        kept.append(raw)
    if not kept:
        raise DataError(path, f"no trial has at least min_points = {min_points} samples")
    return _pad(kept, str(path))


def _check_trial(path: str | Path, raw: RawTrial) -> None:
    """Finite time and positions, strictly increasing time; extras may be NaN (missing) but not ±inf."""

    def reject(columns: Mapping[str, np.ndarray], is_bad, reason) -> None:
        for field, v in columns.items():
            bad = np.flatnonzero(is_bad(v))
            if bad.size:
                k = int(bad[0])
                raise DataError(path, reason(v[k]), trial=raw.name, row=int(raw.rows[k]), field=field)

    required = {"t": raw.t, "x": raw.pos[:, 0], "y": raw.pos[:, 1], "z": raw.pos[:, 2]}
    reject(required, lambda v: ~np.isfinite(v), lambda x: f"{raw.label and raw.label + ': '}not finite ({x})")
    reject(raw.extra, np.isinf, lambda x: f"infinite value ({x}); leave the cell empty for a missing value")
    bad = np.flatnonzero(np.diff(raw.t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(
            path,
            f"time not increasing: t = {raw.t[k]!r} after {raw.t[k - 1]!r}",
            trial=raw.name,
            row=int(raw.rows[k]),
            field="t",
        )


def _pad(raws: list[RawTrial], source: str) -> Trials:
    """Stack trials into padded arrays (see the module docstring for the padding rule)."""
    lengths = np.array([len(r.t) for r in raws])
    n, width = len(raws), int(lengths.max())
    t = np.empty((n, width))
    pos = np.empty((n, width, 3))
    mask = np.arange(width) < lengths[:, None]
    keys = list(dict.fromkeys(k for r in raws for k in r.extra))
    extra = {k: np.zeros((n, width)) for k in keys}
    extra_mask = {k: np.zeros((n, width), bool) for k in keys}
    for i, (raw, m) in enumerate(zip(raws, lengths, strict=True)):
        step = float(np.median(np.diff(raw.t))) if m > 1 else 1.0
        t[i, :m] = raw.t
        t[i, m:] = raw.t[-1] + step * np.arange(1, width - m + 1)
        pos[i, :m] = raw.pos
        pos[i, m:] = raw.pos[-1]
        for k, v in raw.extra.items():
            ok = ~np.isnan(v)
            extra_mask[k][i, :m] = ok
            extra[k][i] = _fill(v, width)
    names = tuple(r.name for r in raws)
    dup = _first_duplicate(names)
    if dup is not None:
        raise DataError(source, "trial id used twice", trial=dup, field="trial")
    return Trials(
        t=t,
        pos=pos,
        mask=mask,
        lengths=lengths,
        names=names,
        source=source,
        extra=extra,
        extra_mask=extra_mask,
    )


def _first_duplicate(names: Sequence[str]) -> str | None:
    """The first name that occurs more than once in ``names``, or None."""
    return next((s for s in names if names.count(s) > 1), None) if len(set(names)) < len(names) else None


def _fill(v: np.ndarray, width: int) -> np.ndarray:
    """(M,) with NaN gaps → (width,) finite: each gap takes the previous recorded value (the first recorded
    value before it), padding the last one; 0 if nothing was recorded."""
    ok = np.flatnonzero(~np.isnan(v))
    if not ok.size:
        return np.zeros(width)
    last = np.maximum.accumulate(np.where(np.isnan(v), -1, np.arange(len(v))))
    filled = v[np.where(last < 0, ok[0], last)]
    return np.r_[filled, np.full(width - len(v), filled[-1])]


# Construction and operations -------------------------------------------------------------------


def example_trials_path() -> Path:
    """Path of the small synthetic fixture shipped with ttjax (5 launcher balls, 60 Hz, one bounce each)."""
    return Path(str(resources.files("ttjax").joinpath("data", "example_trials.csv")))


def make_trials(
    times: Sequence[Any],
    positions: Sequence[Any],
    *,
    names: Sequence[str] | None = None,
    extra: Sequence[Mapping[str, Any]] | None = None,
    frame: Frame | None = None,
    min_points: int = 1,
    source: str = "<memory>",
) -> Trials:
    """Check and pad in-memory trials: ``times[i]`` (M_i,) s, ``positions[i]`` (M_i, 3), ``extra[i]`` a
    mapping of (M_i,) arrays (NaN = missing). Names default to ``"0"``, ``"1"``, …"""
    n = len(times)
    if len(positions) != n or (names is not None and len(names) != n) or (extra is not None and len(extra) != n):
        raise ValueError("make_trials: times, positions, names and extra need one entry per trial")
    names = [str(i) for i in range(n)] if names is None else [str(s) for s in names]
    raws = []
    for i in range(n):
        t = np.asarray(times[i], float).reshape(-1)
        pos = np.asarray(positions[i], float)
        if pos.shape != (len(t), 3):
            raise DataError(
                source,
                f"positions: expected shape ({len(t)}, 3), got {pos.shape}",
                trial=names[i],
                field="pos",
            )
        ex = {k: np.asarray(v, float).reshape(-1) for k, v in (extra[i] if extra else {}).items()}
        for key, v in ex.items():
            if len(v) != len(t):
                raise DataError(source, f"expected {len(t)} values, got {len(v)}", trial=names[i], field=key)
        raws.append(RawTrial(names[i], t, pos, ex))
    return finish_trials(raws, source, frame=frame, min_points=min_points, drop_short=False)


def concat_trials(parts: Sequence[Trials]) -> Trials:
    """One container of all trials of ``parts``, re-padded to the longest. Trial ids must be unique."""
    if not parts:
        raise ValueError("concat_trials: nothing to concatenate")
    raws = []
    for part in parts:
        for tr in part.to_numpy():
            raws.append(RawTrial(tr.name, tr.t, tr.pos, tr.extra_with_gaps()))
    sources = ";".join(dict.fromkeys(p.source for p in parts if p.source))
    dup = _first_duplicate([r.name for r in raws])
    if dup is not None:
        raise ValueError(f"concat_trials: trial id {dup!r} occurs more than once (rename, or use load_many)")
    return _pad(raws, sources)


def split(trials: Trials, fraction: float, seed: int = 0) -> tuple[Trials, Trials]:
    """Random split into ``(first, rest)`` with ``round(fraction · n)`` trials in ``first``.

    Deterministic for a given ``seed``; both parts keep the original order and padded width. With at least two
    trials and 0 < fraction < 1 each part gets at least one trial.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"split: fraction must lie in [0, 1], got {fraction}")
    n = trials.n_trials
    k = round(fraction * n)
    if n >= 2 and 0.0 < fraction < 1.0:
        k = min(max(k, 1), n - 1)
    order = np.random.default_rng(seed).permutation(n)
    first = np.zeros(n, bool)
    first[order[:k]] = True
    return trials.select(first), trials.select(~first)
