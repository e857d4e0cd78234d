"""Frames and units: the map from a recording's frame into the ttjax frame, its TOML description, and the
checks that positions are metres and times seconds.

The ttjax frame (docs/frame.md): origin at the WAM base, x across the table, y along it towards the robot,
z up, metres. A recording made in another frame or other units is described by a TOML file (``load_frame``)
rather than code; see :func:`frame_from_dict` for the keys. The transform is applied on load, also to the
racket extras (``rx,ry,rz`` as points; ``rvx,rvy,rvz`` and ball velocities ``vx,vy,vz`` as velocities;
``rnx,rny,rnz`` as directions); other extras pass through unchanged (joint speeds too: give them per
second). Positions that do not look like metres, and sample intervals that do not look like seconds, are
errors that name the likely unit and the frame-config key that declares it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ttjax.data.errors import DataError

if TYPE_CHECKING:
    from ttjax.params import TableParams

__all__ = [
    "Frame",
    "load_frame",
    "read_frame_config",
    "frame_from_dict",
    "to_ttjax_frame",
    "check_units",
    "UNITS",
    "TIME_UNITS",
]

POINT_COLUMNS = (("rx", "ry", "rz"),)
VECTOR_COLUMNS = (("rvx", "rvy", "rvz"), ("vx", "vy", "vz"))
DIRECTION_COLUMNS = (("rnx", "rny", "rnz"),)
MILLIMETRE_HINT = 20.0  # m; a median |coordinate| above this is not a table tennis scene in metres (cm or mm)
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}  # "µs" (micro sign or Greek mu) reads as "us"
MAX_SAMPLE_INTERVAL = 0.2  # s; a median step above this is no ball tracker's clock in seconds (below 5 Hz)
MIN_SAMPLE_INTERVAL = 5e-5  # s; nor is one below this (above 20 kHz)
TYPICAL_SAMPLE_INTERVAL = 0.004  # s (250 Hz, between 60 Hz cameras and 1 kHz trackers): names the time unit
TYPICAL_DISTANCE = 1.0  # m, median |coordinate| of a table tennis scene in the ttjax frame
TYPICAL_SPEED = 5.0  # m/s, median ball speed; with TYPICAL_DISTANCE it names the length unit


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


_FRAME_KEYS = ("units", "time_units", "axes", "rotation", "translation", "left_handed", "table", "layout")
_TABLE_KEYS = ("center", "toward_robot", "up", "height")
_AXIS = re.compile(r"^([+-]?)([xyz])$")


def read_frame_config(path: str | Path) -> dict[str, Any]:
    """The parsed TOML of a frame config file (its frame keys and its ``[layout]``, :mod:`ttjax.data.layout`)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except OSError as e:
        raise DataError(path, f"cannot read frame config ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise DataError(path, f"not valid TOML: {e}") from None


def load_frame(path: str | Path, *, table: TableParams | None = None) -> Frame:
    """Read a frame description from a TOML file (keys as in :func:`frame_from_dict`)."""
    return frame_from_dict(read_frame_config(path), table=table, source=Path(path))


def frame_from_dict(
    data: Mapping[str, Any], *, table: TableParams | None = None, source: str | Path = "frame config"
) -> Frame:
    """Build a :class:`Frame` from a mapping (a parsed TOML file).

    Keys (all optional; none gives the identity):
      units: ``"m"`` (default), ``"cm"`` or ``"mm"``, the recording's length unit.
      time_units: ``"s"`` (default), ``"ms"``, ``"us"`` (or ``"µs"``) or ``"ns"``, the unit of the recording's times.
      axes: three axis names such as ``["-y", "x", "z"]``: ttjax x, y, z are these recording axes.
      rotation: a 3×3 matrix (list of rows) instead of ``axes``; ``p_ttjax = rotation @ p_rec`` (+ offset).
      translation: where the recording's origin lies in the ttjax frame, m.
      left_handed: true if the recording's axes are left-handed (then ``axes``/``rotation`` is a reflection).
      [table]: instead of ``axes``/``rotation``/``translation``, the table as seen in the recording:
        ``center`` (3 numbers, recording units: the centre of the table top), ``toward_robot`` (axis name or
        vector: the table's long axis pointing to the robot's end), ``up`` (axis name or vector, default
        ``"z"``) and ``height`` (z of the table top in the ttjax frame, m; default ``table.z``). The table
        centre maps to ``(x_center, y_edge − length/2, height)`` of ``table`` (default ``TableParams()``).

      [layout]: where the file keeps its trials, times and positions (:mod:`ttjax.data.layout`; not part
        of the frame, read by :func:`ttjax.data.layout.load_layout`).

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
    name = name.replace("µ", "u").replace("μ", "u") if isinstance(name, str) else name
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


# Units and transform on load --------------------------------------------------------------------


def check_units(source: str | Path, t: np.ndarray, pos: np.ndarray, *, trial: str, row: int) -> None:
    """Times ``t`` (M,) in seconds and positions ``pos`` (M, 3) in metres, else a ``DataError`` naming
    ``source``, ``trial`` and ``row`` (the trial's first) that names the likely unit."""
    if len(t) < 2:
        return
    step = float(np.median(np.diff(t)))
    if step > MAX_SAMPLE_INTERVAL:
        unit = _nearest_unit(TYPICAL_SAMPLE_INTERVAL / step, TIME_UNITS)
        raise DataError(
            source,
            f"times look like {_UNIT_NAMES[unit]} (as seconds, the median sample interval would be {step:.4g} s,"
            f" slower than any ball tracker); set time_units = {unit!r} in the frame config",
            trial=trial,
            row=row,
            field="t",
        )
    if step < MIN_SAMPLE_INTERVAL:
        raise DataError(
            source,
            f"median sample interval {step:.4g} s, faster than any ball tracker; are the times in seconds?"
            " (check time_units in the frame config)",
            trial=trial,
            row=row,
            field="t",
        )
    median = float(np.median(np.abs(pos)))
    if median > MILLIMETRE_HINT:
        speed = float(np.median(np.linalg.norm(np.diff(pos, axis=0), axis=-1) / np.diff(t)))
        # Distances and speeds each suggest a scale; their geometric mean is robust to an unusual origin.
        unit = _nearest_unit(math.sqrt(TYPICAL_DISTANCE / median * TYPICAL_SPEED / max(speed, 1e-300)), UNITS)
        raise DataError(
            source,
            f"positions look like {_UNIT_NAMES[unit]} (as metres, the median |coordinate| would be {median:.4g} m"
            f" and the median speed {speed:.4g} m/s); set units = {unit!r} in the frame config",
            trial=trial,
            row=row,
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


def to_ttjax_frame(
    frame: Frame, t: np.ndarray, pos: np.ndarray, extra: Mapping[str, np.ndarray], *, source: str | Path, trial: str
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Time (M,), positions (M, 3) and the known vector-valued extras (each (M,), NaN = missing) of one trial
    of ``source`` into the ttjax frame; other extras pass through. Returns ``(t, pos, extra)``."""
    t = frame.time_scale * t
    pos = frame.points(pos)
    extra = dict(extra)
    kinds = [(c, frame.points) for c in POINT_COLUMNS] + [(c, frame.velocities) for c in VECTOR_COLUMNS]
    kinds += [(c, frame.directions) for c in DIRECTION_COLUMNS]
    for columns, apply in kinds:
        present = [c for c in columns if c in extra]
        if not present:
            continue
        if len(present) < 3:
            missing = next(c for c in columns if c not in extra)
            raise DataError(
                source,
                f"columns {', '.join(columns)} must come together to be transformed into the ttjax frame",
                trial=trial,
                field=missing,
            )
        # A missing (NaN) component makes all three transformed components missing: the rotation mixes them.
        v = apply(np.stack([extra[c] for c in columns], axis=-1))
        for j, c in enumerate(columns):
            extra[c] = v[:, j]
    return t, pos, extra
