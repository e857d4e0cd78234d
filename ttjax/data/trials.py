"""Recorded ball trials: loading, validation, coordinate frames and padding.

Parameter estimation ([K18] App. A, SCIENCE.md §6) and the filter need many recorded ball trajectories of
different lengths. This module reads them from CSV, NPZ, MATLAB ``.mat`` (v5 and v7.3) and HDF5 files,
checks them with errors that name the file, trial, row and field, maps them from the recording's frame into
the ttjax frame (SCIENCE.md §1: origin at the WAM base, x across the table, y along it towards the robot,
z up, metres) and stores them padded to a common length in a :class:`Trials` container.

File layouts (positions are ball centres, time in seconds; trial ids are strings):

- **CSV** ``.csv``: a header line naming the columns, then one row per observation. Required columns
  ``trial,t,x,y,z`` (case-insensitive, any order); further columns are numeric *extras* (e.g. racket
  position ``rx,ry,rz``, velocity ``rvx,rvy,rvz``, normal ``rnx,rny,rnz``, joint angles ``q1..q7``); an empty
  cell or ``nan`` in an extra column means "missing". A further column holding text (a note, a label) is
  ignored with a warning. Rows of one trial are contiguous and in time order. Blank lines and lines
  starting with ``#`` are skipped. ``row`` in errors is the 1-based line number. The delimiter is the one
  of ``,``, ``;`` and tab that splits the header into the required columns (a spreadsheet's "CSV" in many
  locales is ``;``-separated with decimal commas, which are then read too). The text is UTF-8, with or
  without the byte-order mark of Excel's "CSV UTF-8", or UTF-16 with its byte-order mark.
- **NPZ** ``.npz``: the CSV's columns as 1-D arrays of one common length N (``trial`` of ints or strings,
  ``t``, ``x``, ``y``, ``z`` and any extras), rows of a trial contiguous. ``row`` is the 1-based index into
  the arrays.
- **MATLAB** ``.mat``: cell arrays ``time`` (each cell M×1 seconds) and ``ball`` (each cell M×3 positions),
  as in the MPI lab's logs; trial ids are the 0-based cell indices ``"0"``, ``"1"``, … (``time{1}`` is trial
  ``"0"``). Plain numeric ``time``/``ball`` matrices are read as one trial. ``row`` is the 1-based sample.
- **HDF5** ``.h5``/``.hdf5``: one group per trial at the root, named by its trial id, with datasets ``t``
  (M,) and ``pos`` (M, 3) and optional extra datasets of shape (M,). Trials come in the file's group order
  (creation order where tracked, else by name). ``row`` is the 1-based sample.

Frames: a recording made in another frame or other units is described by a TOML file (``load_frame``)
rather than code; see :func:`frame_from_dict` for the keys. The transform is applied on load, also to the
racket extras (``rx,ry,rz`` as points; ``rvx,rvy,rvz`` and ball velocities ``vx,vy,vz`` as velocities;
``rnx,rny,rnz`` as directions); other extras pass through unchanged (joint speeds too: give them per
second). Positions that do not look like metres, and sample intervals that do not look like seconds, are
errors that name the likely unit and the frame-config key that declares it.

Padding repeats the last valid position (and extra value) and continues time with the trial's median step,
so every padded entry is finite and time stays strictly increasing (finite differences stay finite).

Importing this module does not import JAX. ``Trials`` is a JAX pytree (arrays are leaves, ``names`` and
``source`` static) once registered: automatically for containers made after JAX was imported, and always by
:meth:`Trials.as_jax`.
"""

from __future__ import annotations

import codecs
import csv
import dataclasses
import functools
import math
import re
import sys
import tomllib
import warnings
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from ttjax.params import TableParams

__all__ = [
    "DataError",
    "Trial",
    "Trials",
    "Frame",
    "load_trials",
    "load_many",
    "save_trials",
    "make_trials",
    "concat_trials",
    "split",
    "flag_outliers",
    "load_frame",
    "frame_from_dict",
    "example_trials_path",
]

REQUIRED_COLUMNS = ("trial", "t", "x", "y", "z")
POINT_COLUMNS = (("rx", "ry", "rz"),)
VECTOR_COLUMNS = (("rvx", "rvy", "rvz"), ("vx", "vy", "vz"))
DIRECTION_COLUMNS = (("rnx", "rny", "rnz"),)
MILLIMETRE_HINT = 20.0  # m; a median |coordinate| above this is not a table tennis scene in metres (cm or mm)
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
MAX_SAMPLE_INTERVAL = 0.2  # s; a median step above this is no ball tracker's clock in seconds (below 5 Hz)
MIN_SAMPLE_INTERVAL = 5e-5  # s; nor is one below this (above 20 kHz)
TYPICAL_SAMPLE_INTERVAL = 0.004  # s (250 Hz, between 60 Hz cameras and 1 kHz trackers): names the time unit
TYPICAL_DISTANCE = 1.0  # m, median |coordinate| of a table tennis scene in the ttjax frame
TYPICAL_SPEED = 5.0  # m/s, median ball speed; with TYPICAL_DISTANCE it names the length unit


class DataError(ValueError):
    """Invalid trial data or frame configuration.

    The message reads ``"<file>, trial '<id>', row <n>, field '<name>': <what is wrong>"`` with the parts
    that apply; they are also attributes ``file``, ``trial``, ``row`` (1-based line number in a CSV, 1-based
    sample index elsewhere) and ``field``.
    """

    def __init__(
        self,
        file: str | Path,
        reason: str,
        *,
        trial: str | None = None,
        row: int | None = None,
        field: str | None = None,
    ):
        self.file, self.reason, self.trial, self.row, self.field = str(file), reason, trial, row, field
        where = [self.file]
        if trial is not None:
            where.append(f"trial {trial!r}")
        if row is not None:
            where.append(f"row {row}")
        if field is not None:
            where.append(f"field {field!r}")
        super().__init__(f"{', '.join(where)}: {reason}")

    def __reduce__(self):
        return _rebuild_error, (self.file, self.reason, self.trial, self.row, self.field)


def _rebuild_error(file, reason, trial, row, field) -> DataError:
    return DataError(file, reason, trial=trial, row=row, field=field)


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
class _Raw:
    """One trial as read, before checks: ``rows`` are the 1-based rows used in error messages."""

    name: str
    t: np.ndarray  # (M,)
    pos: np.ndarray  # (M, 3)
    rows: np.ndarray  # (M,) int
    extra: dict[str, np.ndarray]  # each (M,), NaN where missing
    label: str = ""  # how the trial is addressed in the file where not by its id, e.g. "cell 3"


# Frames ------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """Map from a recording's frame to the ttjax frame: ``p = rotation @ (scale * p_rec) + translation``,
    ``t = time_scale * t_rec``.

    Attributes:
      rotation: (3, 3) orthonormal; row i is ttjax axis i expressed in the recording's axes.
      translation: (3,) where the recording's origin lies in the ttjax frame, m.
      scale: metres per recording unit (1 for m, 0.01 for cm, 0.001 for mm).
      time_scale: seconds per recording time unit (1 for s, 0.001 for ms).
    """

    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    scale: float = 1.0
    time_scale: float = 1.0

    def __post_init__(self):
        rotation, translation = np.asarray(self.rotation, float), np.asarray(self.translation, float)
        if rotation.shape != (3, 3) or translation.shape != (3,):
            raise ValueError(
                f"Frame: rotation must be 3×3 and translation 3-vector, got {rotation.shape}, {translation.shape}"
            )
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", translation)
        for name in ("scale", "time_scale"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Frame: {name} must be a positive number, got {value}")
            object.__setattr__(self, name, value)

    def points(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) positions in recording units → (..., 3) ttjax frame, m."""
        return self.vectors(p) + self.translation

    def vectors(self, v: np.ndarray) -> np.ndarray:
        """(..., 3) displacements or velocities in recording units → ttjax frame, m (or m/s)."""
        return self.scale * np.asarray(v, float) @ self.rotation.T

    def velocities(self, v: np.ndarray) -> np.ndarray:
        """(..., 3) velocities in recording units per recording time unit → ttjax frame, m/s."""
        return self.vectors(v) / self.time_scale

    def directions(self, n: np.ndarray) -> np.ndarray:
        """(..., 3) unitless directions (normals) → ttjax frame."""
        return np.asarray(n, float) @ self.rotation.T


_FRAME_KEYS = ("units", "time_units", "axes", "rotation", "translation", "left_handed", "table")
_TABLE_KEYS = ("center", "toward_robot", "up", "height")
_AXIS = re.compile(r"^([+-]?)([xyz])$")


def load_frame(path: str | Path, *, table: TableParams | None = None) -> Frame:
    """Read a frame description from a TOML file (keys as in :func:`frame_from_dict`)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise DataError(path, f"cannot read frame config ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise DataError(path, f"not valid TOML: {e}") from None
    return frame_from_dict(data, table=table, source=path)


def frame_from_dict(
    data: Mapping[str, Any], *, table: TableParams | None = None, source: str | Path = "frame config"
) -> Frame:
    """Build a :class:`Frame` from a mapping (a parsed TOML file).

    Keys (all optional; none gives the identity):
      units: ``"m"`` (default), ``"cm"`` or ``"mm"``, the recording's length unit.
      time_units: ``"s"`` (default), ``"ms"``, ``"us"`` or ``"ns"``, the unit of the recording's times.
      axes: three axis names such as ``["-y", "x", "z"]``: ttjax x, y, z are these recording axes.
      rotation: a 3×3 matrix (list of rows) instead of ``axes``; ``p_ttjax = rotation @ p_rec`` (+ offset).
      translation: where the recording's origin lies in the ttjax frame, m.
      left_handed: true if the recording's axes are left-handed (then ``axes``/``rotation`` is a reflection).
      [table]: instead of ``axes``/``rotation``/``translation``, the table as seen in the recording:
        ``center`` (3 numbers, recording units: the centre of the table top), ``toward_robot`` (axis name or
        vector: the table's long axis pointing to the robot's end), ``up`` (axis name or vector, default
        ``"z"``) and ``height`` (z of the table top in the ttjax frame, m; default ``table.z``). The table
        centre maps to ``(x_center, y_edge − length/2, height)`` of ``table`` (default ``TableParams()``).

    Raises ``DataError`` naming ``source`` and the key for unknown keys and invalid values.
    """
    err = lambda key, reason: DataError(source, reason, field=key)
    _check_keys(data, _FRAME_KEYS, "", err)
    scale = _unit(data, "units", UNITS, err)
    time_scale = _unit(data, "time_units", TIME_UNITS, err)
    left_handed = data.get("left_handed", False)
    if not isinstance(left_handed, bool):
        raise err("left_handed", f"expected true or false, got {left_handed!r}")
    if "table" in data:
        for key in ("axes", "rotation", "translation"):
            if key in data:
                raise err(key, "cannot be combined with [table]: give one or the other")
        rotation, translation = _table_transform(data["table"], scale, left_handed, table, err)
    else:
        if "axes" in data and "rotation" in data:
            raise err("rotation", "give either axes or rotation, not both")
        if "axes" in data:
            rotation = _axes_matrix(data["axes"], err)
        elif "rotation" in data:
            rotation = _matrix(data["rotation"], "rotation", err)
        else:
            rotation = np.eye(3)
        translation = _vector(data.get("translation", [0.0, 0.0, 0.0]), "translation", err)
        _check_rotation(rotation, "axes" if "axes" in data else "rotation", left_handed, err)
    return Frame(rotation=rotation, translation=translation, scale=scale, time_scale=time_scale)


def _unit(data: Mapping[str, Any], key: str, units: Mapping[str, float], err) -> float:
    """The scale of the unit named at ``key`` (the first of ``units`` where absent)."""
    name = data.get(key, next(iter(units)))
    if not isinstance(name, str) or name not in units:
        raise err(key, f"unknown unit {name!r} (use one of {', '.join(map(repr, units))})")
    return units[name]


def _check_keys(data: Any, known: Sequence[str], prefix: str, err) -> None:
    if not isinstance(data, Mapping):
        raise err(prefix.rstrip(".") or "frame", f"expected a table of keys, got {type(data).__name__}")
    for key in data:
        if key not in known:
            raise err(f"{prefix}{key}", f"unknown key (known: {', '.join(known)})")


def _vector(value: Any, key: str, err) -> np.ndarray:
    ok = isinstance(value, (list, tuple)) and len(value) == 3
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok or not all(math.isfinite(v) for v in value):
        raise err(key, f"expected 3 finite numbers, got {value!r}")
    return np.asarray(value, float)


def _matrix(value: Any, key: str, err) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise err(key, f"expected 3 rows of 3 numbers, got {value!r}")
    return np.stack([_vector(row, f"{key}[{i}]", err) for i, row in enumerate(value)])


def _axis_vector(value: Any, key: str, err) -> np.ndarray:
    if isinstance(value, str):
        match = _AXIS.match(value.strip().lower())
        if not match:
            raise err(key, f"expected an axis name like 'x', '-y' or '+z', got {value!r}")
        v = np.zeros(3)
        v["xyz".index(match.group(2))] = -1.0 if match.group(1) == "-" else 1.0
        return v
    v = _vector(value, key, err)
    norm = np.linalg.norm(v)
    if norm == 0:
        raise err(key, "direction must not be zero")
    return v / norm


def _axes_matrix(value: Any, err) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(isinstance(a, str) for a in value):
        raise err("axes", f"expected three axis names such as ['y', '-x', 'z'], got {value!r}")
    rows = np.stack([_axis_vector(a, f"axes[{i}]", err) for i, a in enumerate(value)])
    if abs(abs(np.linalg.det(rows)) - 1) > 1e-9:
        raise err("axes", f"{list(value)} names an axis twice; each of x, y, z must appear once")
    return rows


def _check_rotation(r: np.ndarray, key: str, left_handed: bool, err) -> None:
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-3):
        raise err(key, "not orthonormal (rows must be perpendicular unit vectors)")
    det = np.linalg.det(r)
    if left_handed and det > 0:
        raise err(key, "left_handed = true but this is a proper rotation (det +1)")
    if not left_handed and det < 0:
        raise err(
            key,
            "a reflection (det −1): fix the signs, or set left_handed = true if the recording's "
            "axes really are left-handed",
        )


def _table_transform(
    spec: Any, scale: float, left_handed: bool, table: TableParams | None, err
) -> tuple[np.ndarray, np.ndarray]:
    _check_keys(spec, _TABLE_KEYS, "table.", err)
    for key in ("center", "toward_robot"):
        if key not in spec:
            raise err(f"table.{key}", "missing (needed to place the table)")
    if table is None:
        from ttjax.params import TableParams

        table = TableParams()
    center = _vector(spec["center"], "table.center", err) * scale
    up = _axis_vector(spec.get("up", "z"), "table.up", err)
    along = _axis_vector(spec["toward_robot"], "table.toward_robot", err)
    if abs(along @ up) > 0.2:
        raise err("table.toward_robot", "not perpendicular to table.up (within about 10 degrees)")
    along = along - (along @ up) * up
    along /= np.linalg.norm(along)
    across = np.cross(along, up) * (-1.0 if left_handed else 1.0)
    rotation = np.stack([across, along, up])
    height = spec.get("height", float(table.z))
    if isinstance(height, bool) or not isinstance(height, (int, float)) or not math.isfinite(height):
        raise err("table.height", f"expected a number (m), got {height!r}")
    target = np.array([float(table.x_center), float(table.y_edge) - 0.5 * float(table.length), height])
    return rotation, target - rotation @ center


# Loading -----------------------------------------------------------------------------------------------


def example_trials_path() -> Path:
    """Path of the small synthetic fixture shipped with ttjax (5 launcher balls, 60 Hz, one bounce each)."""
    return Path(str(resources.files("ttjax").joinpath("data", "example_trials.csv")))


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
      path: the file; layouts in the module docstring.
      frame: the recording's frame: a :class:`Frame`, a TOML file for :func:`load_frame`, or None if the
        file is already in the ttjax frame in metres.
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
    readers = {".csv": _read_csv, ".npz": _read_npz, ".h5": _read_h5, ".hdf5": _read_h5}
    suffix = path.suffix.lower()
    if suffix == ".mat":
        raws = _read_mat(path, variables)
    elif suffix in readers:
        raws = readers[suffix](path)
    else:
        raise DataError(path, f"unknown trial format {path.suffix!r} (use .csv, .npz, .mat, .h5 or .hdf5)")
    return _finish(raws, path, frame=frame, min_points=min_points, drop_short=drop_short)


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
        raws.append(_Raw(names[i], t, pos, np.arange(1, len(t) + 1), ex))
    return _finish(raws, source, frame=frame, min_points=min_points, drop_short=False)


def _read_csv(path: Path) -> list[_Raw]:
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
        utf16 = head.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE))  # Excel's "Unicode text"
        if b"\0" in head and not utf16:
            raise DataError(path, _BINARY)
        with open(path, newline="", encoding="utf-16" if utf16 else "utf-8-sig") as f:
            delimiter = _csv_delimiter(f)
            f.seek(0)
            header, header_line, lines, cells = None, 0, [], []
            reader = csv.reader(f, delimiter=delimiter)
            for fields in reader:
                if not any(c.strip() for c in fields) or fields[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header, header_line = _csv_header(path, fields, reader.line_num), reader.line_num
                    continue
                if len(fields) != len(header):
                    raise DataError(
                        path,
                        f"expected {len(header)} fields ({','.join(header)}), got {len(fields)}",
                        row=reader.line_num,
                        trial=fields[0].strip() or None,
                    )
                lines.append(reader.line_num)
                cells.append(fields)
    except OSError as e:
        raise DataError(path, f"cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise _not_utf8(path, path.read_bytes()) from None
    if header is None:
        raise DataError(path, "empty file (expected a header line trial,t,x,y,z and data rows)")
    if not cells:
        raise DataError(path, "no data rows after the header", row=header_line)
    rows = np.asarray(lines)
    columns = {name: [c[j].strip() for c in cells] for j, name in enumerate(header)}
    ids = np.asarray(columns.pop("trial"))
    for k in np.flatnonzero(ids == ""):
        raise DataError(path, "missing trial id", row=int(rows[k]), field="trial")
    decimal_comma = delimiter != ","  # then a comma in a number can only be a decimal comma
    values = {}
    for name, col in columns.items():
        required = name in REQUIRED_COLUMNS
        numbers = [c.replace(",", ".") for c in col] if decimal_comma else col
        text = None if required else next((k for k, c in enumerate(numbers) if c and not _is_number(c)), None)
        if text is None:
            values[name] = _parse_floats(path, numbers, col, ids, rows, name, required)
        else:
            warnings.warn(
                f"{path}: column {name!r} is not numeric (row {rows[text]}: {col[text]!r}); ignored", stacklevel=3
            )
    return _split_flat(path, ids, rows, values)


_BINARY = "a binary file, not CSV text (a spreadsheet workbook? save it as CSV UTF-8)"


def _not_utf8(path: Path, data: bytes) -> DataError:
    """The error for a file ``data`` that is not UTF-8 text, naming the line of the first bad byte."""
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        return DataError(path, f"not UTF-8 text (byte 0x{data[e.start]:02x}); save it as CSV UTF-8", row=line)
    return DataError(path, "not UTF-8 text; save it as CSV UTF-8")


def _csv_delimiter(lines: Iterable[str]) -> str:
    """The delimiter of the header (the first line with content that is not a ``#`` comment): the one of
    ``,``, ``;`` and tab that splits it into the most required columns, then the most columns."""
    header = next((line for line in lines if line.strip() and not line.lstrip().startswith("#")), "")

    def score(delimiter: str) -> tuple[int, int]:
        names = [c.strip().lower() for c in next(csv.reader([header], delimiter=delimiter), [])]
        return sum(c in names for c in REQUIRED_COLUMNS), len(names)

    return max(",;\t", key=score)


def _csv_header(path: Path, fields: list[str], line: int) -> list[str]:
    header = [c.strip().lower() for c in fields]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        if all(_is_number(c) for c in header):
            raise DataError(
                path,
                f"no header line: the first line must name the columns, e.g. {','.join(REQUIRED_COLUMNS)}",
                row=line,
            )
        raise DataError(
            path,
            f"missing column {missing[0]!r} (header is {','.join(header)}; required {','.join(REQUIRED_COLUMNS)})",
            row=line,
            field=missing[0],
        )
    for j, name in enumerate(header):
        if not name:
            raise DataError(path, f"column {j + 1} has no name", row=line)
        if header.index(name) != j:
            raise DataError(path, "column named twice", row=line, field=name)
    return header


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse_floats(
    path: Path,
    cells: list[str],
    text: list[str],
    ids: np.ndarray,
    rows: np.ndarray,
    field: str,
    required: bool,
) -> np.ndarray:
    """Cells → floats (``text``: the cells as in the file, for errors); an empty cell is NaN in an extra
    column and an error in a required one."""
    if not required:
        cells = [c if c else "nan" for c in cells]
    try:
        return np.asarray(cells, dtype=float)
    except ValueError:
        pass
    for k, cell in enumerate(cells):
        if not _is_number(cell):
            reason = "missing value" if not cell else f"not a number: {text[k]!r}"
            raise DataError(path, reason, trial=str(ids[k]), row=int(rows[k]), field=field)
    raise AssertionError("unreachable")


def _split_flat(path: Path, ids: np.ndarray, rows: np.ndarray, values: dict[str, np.ndarray]) -> list[_Raw]:
    """Cut flat columns into trials at changes of the trial id; a trial id may form one run only."""
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    stops = np.r_[starts[1:], len(ids)]
    seen: dict[str, int] = {}
    raws = []
    pos = np.stack([values["x"], values["y"], values["z"]], axis=-1)
    extras = {k: v for k, v in values.items() if k not in REQUIRED_COLUMNS}
    for a, b in zip(starts, stops, strict=True):
        name = str(ids[a])
        if name in seen:
            raise DataError(
                path,
                f"rows of this trial are not contiguous (it also appears from row {seen[name]}); "
                "sort the rows by trial",
                trial=name,
                row=int(rows[a]),
                field="trial",
            )
        seen[name] = int(rows[a])
        raws.append(_Raw(name, values["t"][a:b], pos[a:b], rows[a:b], {k: v[a:b] for k, v in extras.items()}))
    return raws


def _read_npz(path: Path) -> list[_Raw]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k.lower(): data[k] for k in data.files}
    except OSError as e:
        raise DataError(path, f"cannot read ({e.strerror or e})") from None
    except (ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DataError(path, f"not a readable .npz of plain arrays ({e or 'empty file'})") from None
    if not arrays:
        raise DataError(path, "empty file (no arrays; expected trial, t, x, y, z)")
    for key in REQUIRED_COLUMNS:
        if key not in arrays:
            raise DataError(
                path,
                f"missing array {key!r} (found {', '.join(sorted(arrays))}; required {', '.join(REQUIRED_COLUMNS)})",
                field=key,
            )
    n = arrays["t"].shape[0] if arrays["t"].ndim else 0
    for key, a in arrays.items():
        if a.shape != (n,):
            raise DataError(path, f"expected a 1-D array of the length of t, ({n},); got shape {a.shape}", field=key)
        if key != "trial" and not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
            raise DataError(path, f"expected numbers, got dtype {a.dtype}", field=key)
    if n == 0:
        raise DataError(path, "no samples (the arrays are empty)")
    ids = _trial_ids(path, arrays.pop("trial"))
    rows = np.arange(1, n + 1)
    return _split_flat(path, ids, rows, {k: a.astype(float) for k, a in arrays.items()})


def _trial_ids(path: Path, a: np.ndarray) -> np.ndarray:
    if np.issubdtype(a.dtype, np.integer):
        return a.astype(str)
    if np.issubdtype(a.dtype, np.floating):
        if not np.all(np.isfinite(a) & (a == np.round(a))):
            k = int(np.flatnonzero(~(np.isfinite(a) & (a == np.round(a))))[0])
            raise DataError(path, f"trial ids must be integers or strings, got {a[k]}", row=k + 1, field="trial")
        return a.astype(np.int64).astype(str)
    if a.dtype.kind in "US":
        return np.char.strip(a.astype(str))
    raise DataError(path, f"trial ids must be integers or strings, got dtype {a.dtype}", field="trial")


_MAT_HINT = "; name the time and position variables with variables=(TIME, BALL) or ttjax fit --mat-vars TIME,BALL"


def _read_mat(path: Path, variables: tuple[str, str]) -> list[_Raw]:
    import h5py

    if not path.is_file():
        raise DataError(path, "cannot read (no such file)")
    if path.stat().st_size == 0:
        raise DataError(path, "empty file")
    if h5py.is_hdf5(path):
        return _read_mat73(path, variables)
    import scipy.io

    try:
        data = scipy.io.loadmat(path)
    except (ValueError, TypeError, OSError, NotImplementedError) as e:
        raise DataError(path, f"not a readable MATLAB file ({e})") from None
    cells = []
    for var in variables:
        if var not in data:
            found = ", ".join(k for k in data if not k.startswith("__")) or "none"
            raise DataError(path, f"no variable {var!r} (variables: {found}){_MAT_HINT}", field=var)
        value = data[var]
        cells.append(list(value.ravel(order="F")) if value.dtype == object else [value])
    return _mat_trials(path, variables, *cells)


def _read_mat73(path: Path, variables: tuple[str, str]) -> list[_Raw]:
    """MATLAB v7.3 (HDF5): cells are datasets of object references; arrays are stored transposed."""
    import h5py

    cells = []
    with h5py.File(path, "r") as f:
        for var in variables:
            if var not in f:
                found = ", ".join(k for k in f if not k.startswith("#")) or "none"
                raise DataError(path, f"no variable {var!r} (variables: {found}){_MAT_HINT}", field=var)
            obj = f[var]
            if not isinstance(obj, h5py.Dataset):
                raise DataError(path, "expected a cell array or a matrix, found a struct", field=var)
            if h5py.check_dtype(ref=obj.dtype) is not None:
                cells.append([np.asarray(f[ref][()]).T for ref in obj[()].ravel(order="F")])
            else:
                cells.append([np.asarray(obj[()]).T])
    return _mat_trials(path, variables, *cells)


def _mat_trials(path: Path, variables: tuple[str, str], times: list[Any], balls: list[Any]) -> list[_Raw]:
    tname, bname = variables
    if len(times) != len(balls):
        raise DataError(path, f"{tname} has {len(times)} cells but {bname} has {len(balls)}", field=bname)
    if not times:
        raise DataError(path, f"no trials ({tname} and {bname} are empty)", field=tname)
    raws = []
    for i, (t, b) in enumerate(zip(times, balls, strict=True)):
        name, label = str(i), f"{{{i + 1}}}"  # MATLAB's 1-based cell index
        t, b = np.asarray(t), np.asarray(b)
        for var, a in ((tname, t), (bname, b)):
            if not np.issubdtype(a.dtype, np.number):
                raise DataError(path, f"{var}{label}: expected numbers, got {a.dtype}", trial=name, field=var)
        if t.ndim > 2 or (t.ndim == 2 and min(t.shape) > 1):
            raise DataError(path, f"{tname}{label}: expected an M×1 vector, got {_shape(t)}", trial=name, field=tname)
        t = t.reshape(-1).astype(float)
        if b.ndim != 2 or b.shape[1] != 3:
            hint = " (transposed? positions are one row per sample)" if b.ndim == 2 and b.shape[0] == 3 else ""
            raise DataError(
                path, f"{bname}{label}: expected an M×3 array, got {_shape(b)}{hint}", trial=name, field=bname
            )
        if len(t) != len(b):
            raise DataError(
                path,
                f"{tname}{label} has {len(t)} samples but {bname}{label} has {len(b)}",
                trial=name,
                field=bname,
            )
        raws.append(_Raw(name, t, b.astype(float), np.arange(1, len(t) + 1), {}, label=f"cell {i + 1}"))
    return raws


def _shape(a: np.ndarray) -> str:
    return "×".join(map(str, a.shape)) or "a scalar"


def _read_h5(path: Path) -> list[_Raw]:
    import h5py

    if not path.is_file():
        raise DataError(path, "cannot read (no such file)")
    if not h5py.is_hdf5(path):
        raise DataError(path, "not an HDF5 file" + (" (empty file)" if path.stat().st_size == 0 else ""))
    raws = []
    with h5py.File(path, "r") as f:
        for name, group in f.items():
            if not isinstance(group, h5py.Group):
                raise DataError(path, f"expected one group per trial at the root, found dataset {name!r}", field=name)
            raws.append(_h5_trial(path, name, group))
    if not raws:
        raise DataError(path, "empty file (no trial groups)")
    return raws


def _h5_trial(path: Path, name: str, group: Any) -> _Raw:
    import h5py

    data = {}
    for key, ds in group.items():
        if not isinstance(ds, h5py.Dataset):
            raise DataError(path, "expected a dataset, found a group", trial=name, field=key)
        a = ds[()]
        if not isinstance(a, np.ndarray) or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
            raise DataError(
                path,
                f"expected a numeric array, got {getattr(a, 'dtype', type(a).__name__)}",
                trial=name,
                field=key,
            )
        data[key.lower()] = a
    for key in ("t", "pos"):
        if key not in data:
            raise DataError(path, f"missing dataset {key!r} (found {', '.join(data) or 'none'})", trial=name, field=key)
    t, pos = data.pop("t"), data.pop("pos")
    if t.ndim != 1:
        raise DataError(path, f"expected shape (M,), got {t.shape}", trial=name, field="t")
    m = len(t)
    if pos.shape != (m, 3):
        raise DataError(path, f"expected shape ({m}, 3), got {pos.shape}", trial=name, field="pos")
    for key, a in data.items():
        if a.shape != (m,):
            raise DataError(path, f"expected shape ({m},) like t, got {a.shape}", trial=name, field=key)
    extra = {k: a.astype(float) for k, a in data.items()}
    return _Raw(name, t.astype(float), pos.astype(float), np.arange(1, m + 1), extra)


# Checks, transform and padding -------------------------------------------------------------------------


def _finish(raws: list[_Raw], path: str | Path, *, frame: Frame | None, min_points: int, drop_short: bool) -> Trials:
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
            _transform(path, raw, frame)
        _check_units(path, raw)
        kept.append(raw)
    if not kept:
        raise DataError(path, f"no trial has at least min_points = {min_points} samples")
    return _pad(kept, str(path))


def _check_trial(path: str | Path, raw: _Raw) -> None:
    """Finite time and positions, strictly increasing time; extras may be NaN (missing) but not ±inf."""
    columns = {"t": raw.t, "x": raw.pos[:, 0], "y": raw.pos[:, 1], "z": raw.pos[:, 2]}
    for field, v in columns.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            k = int(bad[0])
            raise DataError(
                path,
                f"{raw.label and raw.label + ': '}not finite ({v[k]})",
                trial=raw.name,
                row=int(raw.rows[k]),
                field=field,
            )
    for field, v in raw.extra.items():
        bad = np.flatnonzero(np.isinf(v))
        if bad.size:
            k = int(bad[0])
            raise DataError(
                path,
                f"infinite value ({v[k]}); leave the cell empty for a missing value",
                trial=raw.name,
                row=int(raw.rows[k]),
                field=field,
            )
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


def _check_units(path: str | Path, raw: _Raw) -> None:
    """Times in seconds and positions in metres, else a ``DataError`` that names the likely unit."""
    if len(raw.t) < 2:
        return
    step = float(np.median(np.diff(raw.t)))
    if step > MAX_SAMPLE_INTERVAL:
        unit = _nearest_unit(TYPICAL_SAMPLE_INTERVAL / step, TIME_UNITS)
        raise DataError(
            path,
            f"times look like {_UNIT_NAMES[unit]} (as seconds, the median sample interval would be {step:.4g} s,"
            f" slower than any ball tracker); set time_units = {unit!r} in the frame config",
            trial=raw.name,
            row=int(raw.rows[0]),
            field="t",
        )
    if step < MIN_SAMPLE_INTERVAL:
        raise DataError(
            path,
            f"median sample interval {step:.4g} s, faster than any ball tracker; are the times in seconds?"
            " (check time_units in the frame config)",
            trial=raw.name,
            row=int(raw.rows[0]),
            field="t",
        )
    median = float(np.median(np.abs(raw.pos)))
    if median > MILLIMETRE_HINT:
        speed = float(np.median(np.linalg.norm(np.diff(raw.pos, axis=0), axis=-1) / np.diff(raw.t)))
        # Distances and speeds each suggest a scale; their geometric mean is robust to an unusual origin.
        unit = _nearest_unit(math.sqrt(TYPICAL_DISTANCE / median * TYPICAL_SPEED / max(speed, 1e-300)), UNITS)
        raise DataError(
            path,
            f"positions look like {_UNIT_NAMES[unit]} (as metres, the median |coordinate| would be {median:.4g} m"
            f" and the median speed {speed:.4g} m/s); set units = {unit!r} in the frame config",
            trial=raw.name,
            row=int(raw.rows[0]),
            field="x,y,z",
        )


_UNIT_NAMES = {
    "m": "metres",
    "cm": "centimetres",
    "mm": "millimetres",
    "s": "seconds",
    "ms": "milliseconds",
    "us": "microseconds",
    "ns": "nanoseconds",
}


def _nearest_unit(scale: float, units: Mapping[str, float]) -> str:
    """The unit of ``units`` (name → SI scale) nearest ``scale`` in log scale, the SI unit excluded."""
    return min((u for u in units if units[u] != 1.0), key=lambda u: abs(math.log(units[u] / scale)))


def _transform(path: str | Path, raw: _Raw, frame: Frame) -> None:
    """Time, positions and the known vector-valued extras of ``raw`` into the ttjax frame (in place)."""
    raw.t = frame.time_scale * raw.t
    raw.pos = frame.points(raw.pos)
    kinds = [(c, frame.points) for c in POINT_COLUMNS] + [(c, frame.velocities) for c in VECTOR_COLUMNS]
    kinds += [(c, frame.directions) for c in DIRECTION_COLUMNS]
    for columns, apply in kinds:
        present = [c for c in columns if c in raw.extra]
        if not present:
            continue
        if len(present) < 3:
            missing = next(c for c in columns if c not in raw.extra)
            raise DataError(
                path,
                f"columns {', '.join(columns)} must come together to be transformed into the ttjax frame",
                trial=raw.name,
                field=missing,
            )
        # A missing (NaN) component makes all three transformed components missing: the rotation mixes them.
        v = apply(np.stack([raw.extra[c] for c in columns], axis=-1))
        for j, c in enumerate(columns):
            raw.extra[c] = v[:, j]


def _pad(raws: list[_Raw], source: str) -> Trials:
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
    if len(set(names)) < n:
        dup = next(s for s in names if names.count(s) > 1)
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


def _fill(v: np.ndarray, width: int) -> np.ndarray:
    """(M,) with NaN gaps → (width,) finite: each gap takes the previous recorded value (the first recorded
    value before it), padding the last one; 0 if nothing was recorded."""
    ok = np.flatnonzero(~np.isnan(v))
    if not ok.size:
        return np.zeros(width)
    last = np.maximum.accumulate(np.where(np.isnan(v), -1, np.arange(len(v))))
    filled = v[np.where(last < 0, ok[0], last)]
    return np.r_[filled, np.full(width - len(v), filled[-1])]


# Operations on trials ----------------------------------------------------------------------------------


def concat_trials(parts: Sequence[Trials]) -> Trials:
    """One container of all trials of ``parts``, re-padded to the longest. Trial ids must be unique."""
    if not parts:
        raise ValueError("concat_trials: nothing to concatenate")
    raws = []
    for part in parts:
        for tr in part.to_numpy():
            ex = {k: np.where(tr.extra_mask[k], v, np.nan) for k, v in tr.extra.items()}
            raws.append(_Raw(tr.name, tr.t, tr.pos, np.arange(1, len(tr.t) + 1), ex))
    sources = ";".join(dict.fromkeys(p.source for p in parts if p.source))
    names = [r.name for r in raws]
    if len(set(names)) < len(names):
        dup = next(s for s in names if names.count(s) > 1)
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


def flag_outliers(trials: Trials, threshold: float = 0.1, *, window: int = 5) -> np.ndarray:
    """(n_trials, max_len) bool: samples farther than ``threshold`` (m) from every local quadratic fit.

    Each sample is compared with quadratics in time fitted by least squares to the ``window`` samples before
    it, the ``window`` after it, and ``window // 2`` on either side (the sample itself left out). A bounce
    breaks the two-sided fit but not the one-sided fit on the bounce's side, so only isolated jumps are
    flagged. A diagnostic: loaders keep outliers, since they are data.
    """
    if window < 3:
        raise ValueError(f"flag_outliers: window must be at least 3, got {window}")
    t, pos, lengths = np.asarray(trials.t), np.asarray(trials.pos), np.asarray(trials.lengths)
    out = np.zeros(t.shape, bool)
    h = max(window // 2, 2)
    offsets = [np.arange(-window, 0), np.arange(1, window + 1), np.r_[np.arange(-h, 0), np.arange(1, h + 1)]]
    for i, m in enumerate(lengths):
        residual = np.min([_fit_residual(t[i, :m], pos[i, :m], o) for o in offsets], axis=0)
        out[i, :m] = np.isfinite(residual) & (residual > threshold)
    return out


def _fit_residual(t: np.ndarray, p: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(M,) distance of each sample from the quadratic fitted to its neighbours at ``offsets``; inf where the
    neighbourhood leaves the trial."""
    m = len(t)
    idx = np.arange(m)[:, None] + offsets
    valid = ((idx >= 0) & (idx < m)).all(axis=1)
    idx = np.clip(idx, 0, m - 1)
    dt = t[idx] - t[:, None]
    design = np.stack([np.ones_like(dt), dt, dt**2], axis=-1)
    coef = np.linalg.pinv(design) @ p[idx]
    return np.where(valid, np.linalg.norm(p - coef[:, 0], axis=-1), np.inf)


# Saving ------------------------------------------------------------------------------------------------


def save_trials(trials: Trials, path: str | Path) -> Path:
    """Write trials (ttjax frame, metres) as .csv, .npz, .mat or .h5/.hdf5 that :func:`load_trials` reads
    back exactly; missing extra values become empty cells / NaN. .mat keeps ``time`` and ``ball`` only."""
    path = Path(path)
    trs = list(trials.to_numpy())
    suffix = path.suffix.lower()
    if suffix in (".csv", ".npz"):
        flat = _flatten(trs)
        if suffix == ".npz":
            np.savez(path, **flat)
        else:
            _write_csv(path, flat)
    elif suffix == ".mat":
        import scipy.io

        scipy.io.savemat(path, {"time": _cells([tr.t[:, None] for tr in trs]), "ball": _cells([tr.pos for tr in trs])})
    elif suffix in (".h5", ".hdf5"):
        import h5py

        with h5py.File(path, "w", track_order=True) as f:
            for tr in trs:
                g = f.create_group(tr.name, track_order=True)
                g["t"], g["pos"] = tr.t, tr.pos
                for k, v in tr.extra.items():
                    g[k] = np.where(tr.extra_mask[k], v, np.nan)
    else:
        raise DataError(path, f"unknown trial format {path.suffix!r} (use .csv, .npz, .mat, .h5 or .hdf5)")
    return path


def _cells(arrays: list[np.ndarray]) -> np.ndarray:
    """A 1-D object array (a MATLAB cell array for ``savemat``), even when all arrays share one shape."""
    out = np.empty(len(arrays), dtype=object)
    for i, a in enumerate(arrays):
        out[i] = a
    return out


def _flatten(trs: list[Trial]) -> dict[str, np.ndarray]:
    flat = {
        "trial": np.concatenate([np.full(len(tr.t), tr.name) for tr in trs]),
        "t": np.concatenate([tr.t for tr in trs]),
        **{c: np.concatenate([tr.pos[:, j] for tr in trs]) for j, c in enumerate("xyz")},
    }
    for k in dict.fromkeys(k for tr in trs for k in tr.extra):
        flat[k] = np.concatenate(
            [
                np.where(tr.extra_mask[k], tr.extra[k], np.nan) if k in tr.extra else np.full(len(tr.t), np.nan)
                for tr in trs
            ]
        )
    return flat


def _write_csv(path: Path, flat: dict[str, np.ndarray]) -> None:
    cell = lambda v: str(v) if isinstance(v, str) else ("" if math.isnan(v) else repr(float(v)))
    columns = list(flat)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in zip(*(flat[c].tolist() for c in columns), strict=True):
            writer.writerow([cell(v) for v in row])
