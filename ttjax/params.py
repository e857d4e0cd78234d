"""Physical and geometric parameters of the table tennis setup, as frozen pytrees.

One place for every constant: the ball model ([K18] §3.1, Table A.3), the table and net geometry, and the
Barrett WAM (link constants, limits, racket offset). Every field is a pytree *leaf*, so a ``Params`` passes
through ``jit`` as data and can be differentiated (system identification fits ``BallParams`` by gradient).

Frame (docs/frame.md#axes, used everywhere in ttjax): origin at the WAM base, **x** across the table (along the
net), **y** along the table with the opponent at negative y (an incoming ball has v_y > 0), **z** up. SI units
throughout: metres, seconds, radians, kilograms, newton-metres.

Parameters load from and save to TOML or JSON (``load_params`` / ``save_params``). A file may give any subset
of fields; the rest keep their defaults. Unknown keys, wrong types and physically impossible values raise
``ParamsError`` naming the offending field, e.g. ``ball.table_restitution``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import jax

__all__ = [
    "BallParams",
    "TableParams",
    "WAMParams",
    "Params",
    "ParamsError",
    "Parameter",
    "PARAMETERS",
    "OTHER_SECTIONS",
    "params_from_dict",
    "params_to_dict",
    "load_params",
    "save_params",
]


class ParamsError(ValueError):
    """An invalid parameter value or file; the message names the field."""


def _pytree(cls):
    """Freeze a dataclass and register all its fields as pytree leaves (data, not static metadata)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@_pytree
class BallParams:
    """Ball flight, table rebound and racket contact model ([K18] eqs. 9–16).

    Defaults are the values fitted to real data in [K18] Table A.3; the radii from docs/models.md#parameters.

    Attributes:
      drag: C_D in b̈ = g − C_D‖ḃ‖ḃ + C_L ω×ḃ (eq. 9), 1/m.
      lift: C_L, the Magnus coefficient of eq. 9, 1/rad.
      gravity: signed vertical acceleration g (negative: down), m/s².
      table_friction: μ_t, table friction coefficient (eq. 12).
      table_restitution: ε_t, table coefficient of restitution (eq. 11), in [0, 1].
      racket_friction: κ, racket friction coefficient (eq. 15), in [0, 1].
      racket_restitution: ε_r, racket coefficient of restitution (eq. 15), in [0, 1].
      ball_radius: r_B, m.
      racket_radius: r_R, m; the racket is a disc of this radius (contact set eq. 42).
      ball_mass: kg; enters only the simulator's dynamics and energy bookkeeping.
    """

    drag: float = 0.141
    lift: float = 0.001
    gravity: float = -9.802
    table_friction: float = 0.102
    table_restitution: float = 0.883
    racket_friction: float = 0.020
    racket_restitution: float = 0.788
    ball_radius: float = 0.02
    racket_radius: float = 0.076
    ball_mass: float = 0.0027


@_pytree
class TableParams:
    """Table, net and floor geometry in the robot-base frame (docs/robot.md#racket).

    Attributes:
      width: w_T, extent along x, m.
      length: l_T, extent along y, m.
      x_center: x of the table's long centre line, m.
      y_edge: y of the table edge on the robot's side, m; the table spans [y_edge − length, y_edge].
      z: height of the table top z_T, m (−0.91 in the MPI simulator; estimable from data).
      net_height: height of the net above the table top, m.
      net_overhang: how far the net extends beyond each side of the table along x, m.
      floor_z: height of the floor, m.
      wall_height: z_wall of the net constraint (44): an upper bound for the ball's net-crossing height above
        the table top, m. 1.0 m keeps returns low enough to be hard to smash without ruling out lobs.
    """

    width: float = 1.525
    length: float = 2.76
    x_center: float = 0.0
    y_edge: float = -1.15
    z: float = -0.91
    net_height: float = 0.144
    net_overhang: float = 0.1525
    floor_z: float = -1.67
    wall_height: float = 1.0

    @property
    def y_net(self):
        """y of the net plane, y_edge − l_T/2."""
        return self.y_edge - 0.5 * self.length

    @property
    def y_far(self):
        """y of the table edge on the opponent's side."""
        return self.y_edge - self.length


@_pytree
class WAMParams:
    """Barrett WAM kinematic constants and limits (docs/robot.md#link-constants).

    Joint-space tuples have 7 entries, joint 1 first. Position limits already include the 0.05 rad slack of
    the MPI setup.

    Attributes:
      zsfe, zhr, yeb, zeb, ywr, zwr, zwfe: link constants of the transform chain, m.
      racket_offset: distance from the wrist frame to the racket centre along the last local z, m.
      q_min, q_max: joint position limits, rad.
      qd_max: joint speed limit |q̇| ≤ qd_max, rad/s.
      qdd_max: joint acceleration limit |q̈| ≤ qdd_max, rad/s².
      torque_max: joint torque limits, N·m.
    """

    zsfe: float = 0.346
    zhr: float = 0.505
    yeb: float = 0.045
    zeb: float = 0.045
    ywr: float = -0.045
    zwr: float = 0.045
    zwfe: float = 0.255
    racket_offset: float = 0.30
    q_min: tuple[float, ...] = (-2.6, -2.0, -2.8, -0.9, -4.8, -1.6, -2.2)
    q_max: tuple[float, ...] = (2.6, 2.0, 2.8, 3.1, 1.3, 1.6, 2.2)
    qd_max: tuple[float, ...] = (10.0,) * 7
    qdd_max: tuple[float, ...] = (200.0,) * 7
    torque_max: tuple[float, ...] = (75.0, 125.0, 39.0, 30.0, 3.0, 4.0, 1.0)


@_pytree
class Params:
    """Everything physical about the setup: ``ball``, ``table`` and ``wam``."""

    ball: BallParams = dataclasses.field(default_factory=BallParams)
    table: TableParams = dataclasses.field(default_factory=TableParams)
    wam: WAMParams = dataclasses.field(default_factory=WAMParams)


# Validation --------------------------------------------------------------------------------------------

_SECTIONS = {"ball": BallParams, "table": TableParams, "wam": WAMParams}
OTHER_SECTIONS = ("filter",)
"""Sections of a parameters file that ``Params`` skips: others read them (``[filter]``: the EKF's fitted
noise and spin prior, ``ttjax.estimation.filter_file``)."""


class _Range(NamedTuple):
    """The physically possible values of a field (each entry, for a joint tuple), in ``unit``."""

    low: float
    high: float
    unit: str
    open_low: bool = False  # the value must exceed ``low`` (e.g. positive)
    open_high: bool = False  # the value must stay below ``high``
    why: str = ""

    def admits(self, value: float) -> bool:
        """Whether ``value`` lies in the range."""
        above = value > self.low if self.open_low else value >= self.low
        below = value < self.high if self.open_high else value <= self.high
        return above and below

    def describe(self) -> str:
        """The range as an interval with its unit, e.g. ``(0, 100] rad/s``."""
        interval = f"{'(' if self.open_low else '['}{self.low:g}, {self.high:g}{')' if self.open_high else ']'}"
        return f"{interval} {self.unit}".rstrip()


class Parameter(NamedTuple):
    """Metadata of one field of ``Params``: the one table that validation, estimation and the CLI derive from.

    Attributes:
      name: dotted name, ``section.field`` (the path in ``Params``; the names of params.toml and ``ttjax fit``).
      range: the physically possible values (validation of loaded files, ``params_from_dict``).
      symbol: ASCII symbol of an estimable global (``C_D``, ``mu_t``), accepted as an alias by the fits; "" if none.
      label: the symbol as printed (``μ_t``); "" if none.
      bounds: (low, high) box of the least-squares fit for an estimable global ([K18] App. A); None: not estimable.
      plausible: (low, high) physically plausible range of an estimate (outside it is flagged); None if none.
      plausible_about_base: ``plausible`` is relative to the base value (``table.z``: within 0.1 m of it).
    """

    name: str
    range: _Range
    symbol: str = ""
    label: str = ""
    bounds: tuple[float, float] | None = None
    plausible: tuple[float, float] | None = None
    plausible_about_base: bool = False

    @property
    def unit(self) -> str:
        """The unit of the field (of its range)."""
        return self.range.unit


def _table(*rows: Parameter) -> dict[str, Parameter]:
    return {r.name: r for r in rows}


_P = Parameter
_INF = math.inf
PARAMETERS: dict[str, Parameter] = _table(
    _P("ball.drag", _Range(0.0, 10.0, "1/m"), "C_D", "C_D", (0.0, 2.0), (0.05, 0.3)),
    _P("ball.lift", _Range(0.0, 1.0, "1/rad"), "C_L", "C_L", (0.0, 0.1), (0.0, 0.01)),
    _P(
        "ball.gravity",
        _Range(-100.0, 0.0, "m/s²", open_high=True, why="signed: negative, since z points up"),
        "g",
        "g",
        (-30.0, -0.5),
        (-9.9, -9.7),
    ),
    _P("ball.table_friction", _Range(0.0, 5.0, ""), "mu_t", "μ_t", (0.0, 2.0), (0.0, 0.5)),
    _P("ball.table_restitution", _Range(0.0, 1.0, ""), "eps_t", "ε_t", (0.0, 1.0), (0.6, 1.0)),
    _P("ball.racket_friction", _Range(0.0, 1.0, ""), "kappa", "κ", (0.0, 1.0), (0.0, 0.5)),
    _P("ball.racket_restitution", _Range(0.0, 1.0, ""), "eps_r", "ε_r", (0.0, 1.0), (0.5, 1.0)),
    _P("ball.ball_radius", _Range(0.0, 1.0, "m", open_low=True)),
    _P("ball.racket_radius", _Range(0.0, 1.0, "m", open_low=True)),
    _P("ball.ball_mass", _Range(0.0, 10.0, "kg", open_low=True)),
    _P("table.width", _Range(0.0, 10.0, "m", open_low=True)),
    _P("table.length", _Range(0.0, 10.0, "m", open_low=True)),
    _P("table.x_center", _Range(-10.0, 10.0, "m")),
    _P("table.y_edge", _Range(-10.0, 10.0, "m")),
    _P("table.z", _Range(-10.0, 10.0, "m"), "z_T", "z_T", (-_INF, _INF), (-0.1, 0.1), plausible_about_base=True),
    _P("table.net_height", _Range(0.0, 2.0, "m")),
    _P("table.net_overhang", _Range(0.0, 2.0, "m")),
    _P("table.floor_z", _Range(-10.0, 10.0, "m")),
    _P("table.wall_height", _Range(0.0, 10.0, "m")),
    *(_P(f"wam.{k}", _Range(-2.0, 2.0, "m")) for k in ("zsfe", "zhr", "yeb", "zeb", "ywr", "zwr", "zwfe")),
    _P("wam.racket_offset", _Range(0.0, 2.0, "m", open_low=True)),
    _P("wam.q_min", _Range(-10.0, 10.0, "rad")),
    _P("wam.q_max", _Range(-10.0, 10.0, "rad")),
    _P("wam.qd_max", _Range(0.0, 100.0, "rad/s", open_low=True)),
    _P("wam.qdd_max", _Range(0.0, 1e4, "rad/s²", open_low=True)),
    _P("wam.torque_max", _Range(0.0, 1e3, "N·m", open_low=True)),
)
"""Every field of ``Params`` with its metadata (:class:`Parameter`), in field order. The physical ranges are
not a plausibility check: generous bounds that only impossible or absurd values such as ``drag = 1e308`` or
``qd_max = 0`` leave; the estimable globals also carry their fitting box and plausible range (C_D in 1/m, C_L
in 1/rad, g in m/s²; see docs/estimation.md)."""

_RANGES: dict[str, _Range] = {name: p.range for name, p in PARAMETERS.items()}


def _check_scalar(name: str, value: Any, limits: _Range) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise ParamsError(f"{name}: must be finite, got an integer too large for a float") from None
    if not math.isfinite(value):
        raise ParamsError(f"{name}: must be finite, got {value}")
    if not limits.admits(value):
        why = f" ({limits.why})" if limits.why else ""
        raise ParamsError(f"{name}: must lie in {limits.describe()}, got {value:g}{why}")
    return value


def _check_field(name: str, default: Any, value: Any) -> Any:
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ParamsError(f"{name}: expected a list of {len(default)} numbers, got {type(value).__name__}")
        if len(value) != len(default):
            raise ParamsError(f"{name}: expected {len(default)} entries (one per joint), got {len(value)}")
        return tuple(_check_scalar(f"{name}[{i}]", v, _RANGES[name]) for i, v in enumerate(value))
    return _check_scalar(name, value, _RANGES[name])


def _check_consistency(params: Params) -> None:
    wam = params.wam
    for i, (lo, hi) in enumerate(zip(wam.q_min, wam.q_max, strict=True)):
        if lo >= hi:
            raise ParamsError(f"wam.q_min[{i}]: must be below wam.q_max[{i}] ({lo} >= {hi})")
    if params.table.floor_z >= params.table.z:
        raise ParamsError(f"table.floor_z: must lie below table.z ({params.table.floor_z} >= {params.table.z})")


def params_from_dict(data: Mapping[str, Any], base: Params | None = None) -> Params:
    """Build ``Params`` from a nested mapping ``{"ball": {...}, "table": {...}, "wam": {...}}``.

    Missing sections and fields keep the values of ``base`` (the defaults if None). Raises ``ParamsError``
    naming the field for unknown keys, wrong types and out-of-range values.
    """
    base = Params() if base is None else base
    if not isinstance(data, Mapping):
        raise ParamsError(f"parameters: expected a table of sections, got {type(data).__name__}")
    sections = {}
    for section, value in data.items():
        if section in OTHER_SECTIONS:
            continue
        if section not in _SECTIONS:
            raise ParamsError(f"{section}: unknown section (expected one of {sorted(_SECTIONS)})")
        if not isinstance(value, Mapping):
            raise ParamsError(f"{section}: expected a table of fields, got {type(value).__name__}")
        current = getattr(base, section)
        fields = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        for key, v in value.items():
            if key not in fields:
                raise ParamsError(f"{section}.{key}: unknown field (known: {', '.join(fields)})")
            fields[key] = _check_field(f"{section}.{key}", fields[key], v)
        sections[section] = type(current)(**fields)
    params = dataclasses.replace(base, **sections)
    _check_consistency(params)
    return params


def params_to_dict(params: Params) -> dict[str, dict[str, Any]]:
    """Nested plain-Python dictionary of ``params`` (tuples become lists), the inverse of ``params_from_dict``."""

    def plain(v):
        if isinstance(v, tuple):
            return [float(x) for x in v]
        return float(v)

    return {
        name: {f.name: plain(getattr(getattr(params, name), f.name)) for f in dataclasses.fields(section)}
        for name, section in _SECTIONS.items()
    }


def load_params(path: str | Path, base: Params | None = None) -> Params:
    """Load parameters from a ``.toml`` or ``.json`` file; errors name the file and the field."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise ParamsError(f"{path}: unknown parameters format {path.suffix!r} (use .toml or .json)")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark, as some editors write, is fine
    except OSError as e:
        raise ParamsError(f"{path}: cannot read parameters file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ParamsError(f"{path}: not a text file (cannot decode as UTF-8)") from None
    try:
        data = json.loads(text) if suffix == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as e:  # json.JSONDecodeError, or a JSON integer too long
        raise ParamsError(f"{path}: not valid {suffix[1:].upper()}: {e}") from None
    try:
        return params_from_dict(data, base)
    except ParamsError as e:
        raise ParamsError(f"{path}: {e}") from None


def save_params(params: Params, path: str | Path) -> Path:
    """Write ``params`` to a ``.toml`` or ``.json`` file that ``load_params`` reads back exactly."""
    import tomli_w

    path = Path(path)
    data = params_to_dict(params)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(data, indent=2) + "\n")
    elif path.suffix.lower() == ".toml":
        path.write_text(tomli_w.dumps(data))
    else:
        raise ParamsError(f"{path}: unknown parameters format {path.suffix!r} (use .toml or .json)")
    return path
