"""The sweep config schema: its keys, defaults, checks and the validated ``SweepConfig`` (docs/sweep.md).

A sweep config (TOML) has four optional sections; every key is optional and an unknown key is an error naming
it. Their keys are declared once:

- ``[sim]``: the fields of ``ttjax.sim.config.SimConfig``, derived from the dataclass (``dataclasses.fields``:
  names, defaults, TOML types from the annotations), less those in ``SIM_EXCLUDED`` (each with its reason).
- ``[params.sim]`` / ``[params.model]``: the fields of ``ttjax.params.Params``, validated by
  ``ttjax.params.params_from_dict`` (its own table of ranges).
- ``[sweep]`` (``SWEEP_KEYS``) and ``[axes]`` (``AXES``): the sweep's own keys. An axis that is an argument of
  ``ttjax.sim.config.make_conditions`` or a field of ``SimConfig`` takes its default from there.
- ``[[cases]]``: named sets of axis values, one value per axis (``CASE_NAME`` and any axis not in ``[axes]``);
  the conditions are every combination of ``[axes]`` crossed with every case, and the case's name is the
  condition's ``case`` (``CASE_AXIS``), e.g. one case per model mismatch and one with all of them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import tomllib
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ttjax.experiments.checks import (
    SweepError,
    boolean,
    check_number,
    choice,
    goal,
    integer,
    number,
    player_name,
    vector,
)
from ttjax.experiments.published import Published, parse_published
from ttjax.sim import config as simconfig
from ttjax.sim.config import SimConfig

__all__ = [
    "CHUNK_LAYOUT",
    "SweepError",
    "SweepConfig",
    "Axis",
    "AXES",
    "SIM_KEYS",
    "SimKey",
    "sim_keys",
    "SIM_EXCLUDED",
    "SWEEP_KEYS",
    "SweepKey",
    "CONFIG_KEYS",
    "STATIC_AXES",
    "CASE_NAME",
    "CASE_AXIS",
    "parse_sweep",
    "load_sweep",
]

MAX_CONDITIONS = 100_000
"""Most conditions in one sweep (grid product or random samples)."""

MAX_TRIALS = 10_000_000
"""Most trials (conditions × trials per condition) in one sweep: the chunk plan is held in memory."""

MAX_CHUNK = 10_000
"""Most trials per chunk: a batch's memory and its host-side setup grow linearly with its trials."""

CHUNK_LAYOUT = 5
"""Version of the chunk plan and of the chunk files' layout, part of the fingerprint: a folder chunked or
written otherwise is not resumed (3: typed Parquet schema, vectors as fixed-size lists; 4: vectors as variable-size
lists; 5: the ``case`` column and the axes execution_delay, model_racket_restitution_factor, controller_mass_factor)."""

DEFAULT_CONFIG = Path(__file__).resolve().parent / "default_sweep.toml"
"""The packaged default sweep."""


# [sim]: derived from SimConfig ---------------------------------------------------------------------------

STATIC_AXES = ("player", "estimator")
"""The axes that pick the compiled program (the other axes are per-trial data of one program)."""

SIM_EXCLUDED: dict[str, str] = {
    "player": "an axis (it picks the compiled program per condition)",
    "estimator": "an axis (it picks the compiled program per condition)",
    "planner": "the planner's own settings (ttjax.planning), not swept: a sweep runs the players as configured",
}
"""``SimConfig`` fields that are not ``[sim]`` keys, with the reason. A field of another type than a TOML
scalar (boolean, integer, float, string, optionally None) must be listed here."""

_TOML_TYPES = {"bool": bool, "int": int, "float": float, "str": str}


class SimKey(NamedTuple):
    """A ``[sim]`` key: a ``SimConfig`` field of a TOML scalar type."""

    type: type
    default: Any


def sim_keys(cls: type = SimConfig) -> dict[str, SimKey]:
    """The ``[sim]`` keys of a ``SimConfig``-like dataclass: every field not in ``SIM_EXCLUDED``, in field
    order, with its TOML type (from the annotation; ``X | None`` is X) and default. A field of another type
    raises TypeError: give it a reason in ``SIM_EXCLUDED`` (or a sweep key of its own)."""
    keys = {}
    for f in dataclasses.fields(cls):
        if f.name in SIM_EXCLUDED:
            continue
        names = [t.strip() for t in str(f.type).split("|") if t.strip() != "None"]
        if len(names) != 1 or names[0] not in _TOML_TYPES:
            raise TypeError(
                f"{cls.__name__}.{f.name}: type {f.type} is not a TOML scalar; list it in"
                " ttjax.experiments.schema.SIM_EXCLUDED with the reason, or give it a sweep key"
            )
        keys[f.name] = SimKey(_TOML_TYPES[names[0]], f.default)
    return keys


SIM_KEYS: dict[str, SimKey] = sim_keys()
"""The ``[sim]`` keys (``SimConfig`` fields, in their order): TOML type and default."""


def _check_sim(key: str, v: Any) -> Any:
    typ = SIM_KEYS[key.removeprefix("sim.")].type
    if typ is bool:
        return boolean(key, v)
    if typ is str:
        if not isinstance(v, str):
            raise SweepError(f"{key}: expected str, got {v!r}")
        return v
    return check_number(key, v, integer=typ is int)


# [sweep] and [axes]: the sweep's own keys -----------------------------------------------------------------


class Axis(NamedTuple):
    """An ``[axes]`` key: its check, default, value kind (``bool | int | float | str | vec3 | goal``) and SI
    unit ("" if dimensionless)."""

    check: Callable
    default: Any
    kind: str
    unit: str = ""


_MAKE_CONDITIONS = inspect.signature(simconfig.make_conditions).parameters
_SIM_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SimConfig)}


def _conditions_default(name: str) -> Any:
    """The default of a ``make_conditions`` argument (the per-trial conditions' defaults live there)."""
    return _MAKE_CONDITIONS[name].default


AXES: dict[str, Axis] = {
    "player": Axis(player_name, _SIM_DEFAULTS["player"], "str"),
    "replan_rate": Axis(number(lo=0.0, hi=500.0), _conditions_default("replan_rate"), "float", "Hz"),
    "estimator": Axis(choice(typing.get_args(simconfig.Estimator)), _SIM_DEFAULTS["estimator"], "str"),
    "gun": Axis(choice(simconfig.GUN_SIDES), _conditions_default("gun"), "str"),
    "gun_pos": Axis(vector(3), _conditions_default("gun_pos"), "vec3", "m"),
    "gun_vel": Axis(vector(3), _conditions_default("gun_vel"), "vec3", "m/s"),
    "gun_pos_std": Axis(number(lo=0.0), _conditions_default("gun_pos_std"), "float", "m"),
    "gun_vel_std": Axis(number(lo=0.0), _conditions_default("gun_vel_std"), "float", "m/s"),
    "obs_noise": Axis(number(lo=0.0), _conditions_default("obs_noise"), "float", "m"),
    "outlier_prob": Axis(number(lo=0.0, hi=1.0), _conditions_default("outlier_prob"), "float"),
    "dropout_prob": Axis(number(lo=0.0, hi=1.0, hi_open=True), _conditions_default("dropout_prob"), "float"),
    "latency": Axis(number(lo=0.0), _conditions_default("latency"), "float", "s"),
    "execution_delay": Axis(number(lo=0.0), _conditions_default("execution_delay"), "float", "s"),
    "topspin": Axis(number(), _conditions_default("topspin"), "float", "rad/s"),
    "spin_known": Axis(boolean, _conditions_default("spin_known"), "bool"),
    "model_drag_factor": Axis(number(lo=0.0), 1.0, "float"),
    "model_table_restitution_factor": Axis(number(lo=0.0, lo_open=True), 1.0, "float"),
    "model_racket_restitution_factor": Axis(number(lo=0.0, lo_open=True), 1.0, "float"),
    "controller_mass_factor": Axis(
        number(lo=0.0, lo_open=True), _conditions_default("controller_mass_factor"), "float"
    ),
    "goal": Axis(goal, _conditions_default("goal"), "goal", "m"),
    "t_land": Axis(number(lo=0.05), _conditions_default("t_land"), "float", "s"),
    "posture": Axis(choice((*simconfig.INIT_POSTURES, "same", "opposite")), _conditions_default("posture"), "str"),
    "seed": Axis(integer(lo=0), 0, "int"),
}
"""Sweep axes, in the order of a condition's values (labels, result columns)."""

CASE_NAME = "name"
"""The key of a ``[[cases]]`` entry that names it (its other keys are axes, one value each)."""


def _case_name(key: str, v: Any) -> str:
    if not isinstance(v, str) or not v.strip():
        raise SweepError(f"{key}: expected a non-empty string, got {v!r}")
    return v


CASE_AXIS = Axis(_case_name, "", "str")
"""A condition's ``case``: the name of its ``[[cases]]`` entry ("" in a sweep without cases). Not an ``[axes]``
key; a results column and a key of ``[[published.figures]]``' ``where``."""


class SweepKey(NamedTuple):
    """A ``[sweep]`` key: its TOML type and default (None: computed, see ``parse_sweep``)."""

    type: type
    default: Any


SWEEP_KEYS: dict[str, SweepKey] = {
    "name": SweepKey(str, "sweep"),
    "mode": SweepKey(str, "grid"),
    "samples": SweepKey(int, 8),
    "trials": SweepKey(int, 32),
    "chunk": SweepKey(int, 64),
    "seed": SweepKey(int, 0),
    "out": SweepKey(str, None),
}
"""The ``[sweep]`` keys (``out`` defaults to ``sweep-results/NAME``)."""

CONFIG_KEYS: dict[str, tuple[str, ...]] = {"sweep": tuple(SWEEP_KEYS), "sim": tuple(SIM_KEYS), "axes": tuple(AXES)}
"""The keys each section of a sweep config accepts (``[params.sim]`` / ``[params.model]`` take the fields of
``ttjax.Params``); docs/sweep.md documents every one."""


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: settings, static loop settings, params overrides and the list of conditions."""

    name: str
    mode: str
    trials: int
    chunk: int
    seed: int
    out: str
    sim: dict
    params_sim: dict
    params_model: dict
    conditions: tuple[dict, ...]
    fingerprint: str
    published: Published = Published("", ())
    """The config's ``[published]`` table (no figures if absent)."""


def _check_table(section: str, data: Any, known) -> dict:
    if not isinstance(data, dict):
        raise SweepError(f"{section}: expected a table, got {type(data).__name__}")
    for k in data:
        if k not in known:
            raise SweepError(f"{section}.{k}: unknown key (known: {', '.join(known)})")
    return data


def _axis_values(key: str, spec: Any, mode: str) -> list | dict:
    check = AXES[key].check
    name = f"axes.{key}"
    if mode == "random" and isinstance(spec, dict):
        _check_table(name, spec, ("min", "max"))
        if "min" not in spec or "max" not in spec:
            raise SweepError(f"{name}: a range needs both min and max")
        lo, hi = check(f"{name}.min", spec["min"]), check(f"{name}.max", spec["max"])
        if not isinstance(lo, float) or lo > hi:
            raise SweepError(f"{name}: expected numeric min <= max, got {spec}")
        return {"min": lo, "max": hi}
    if not isinstance(spec, list) or not spec:
        raise SweepError(f"{name}: expected a non-empty list of values, got {spec!r}")
    return [check(f"{name}[{i}]", v) for i, v in enumerate(spec)]


def ax_estimators(data: dict) -> list:
    """The estimator values a config asks for (checked against the loop's support before running)."""
    axes = data.get("axes", {})
    default = [AXES["estimator"].default]
    values = axes.get("estimator", default) if isinstance(axes, dict) else default
    known = typing.get_args(simconfig.Estimator)
    return [v for v in values if v in known] if isinstance(values, list) else []


def _sweep_settings(data: dict) -> dict:
    sw = _check_table("sweep", data.get("sweep", {}), tuple(SWEEP_KEYS))
    for k, key in SWEEP_KEYS.items():
        if k in sw and (not isinstance(sw[k], key.type) or isinstance(sw[k], bool)):
            raise SweepError(f"sweep.{k}: expected {key.type.__name__}, got {sw[k]!r}")
    get = lambda k: sw.get(k, SWEEP_KEYS[k].default)
    name = str(get("name"))
    return {
        "name": name,
        "mode": choice(("grid", "random"))("sweep.mode", get("mode")),
        "trials": int(check_number("sweep.trials", get("trials"), lo=1, integer=True)),
        "chunk": int(check_number("sweep.chunk", get("chunk"), lo=1, hi=MAX_CHUNK, integer=True)),
        "samples": int(check_number("sweep.samples", get("samples"), lo=1, hi=MAX_CONDITIONS, integer=True)),
        "seed": int(check_number("sweep.seed", get("seed"), lo=0, integer=True)),
        "out": str(sw.get("out", f"sweep-results/{name}")),
    }


def _combinations(values: dict, mode: str, samples: int, seed: int) -> list[dict]:
    if mode == "grid":
        n_grid = math.prod(len(v) for v in values.values())
        if n_grid > MAX_CONDITIONS:
            sizes = " x ".join(str(len(v)) for v in values.values())
            raise SweepError(f"axes: the grid has {sizes} = {n_grid} conditions, at most {MAX_CONDITIONS}")
        keys = list(values)
        return [dict(zip(keys, c, strict=True)) for c in itertools.product(*(values[k] for k in keys))]
    rng = np.random.default_rng(seed)
    combos = []
    for _ in range(samples):
        c = {}
        for k, v in values.items():
            c[k] = float(rng.uniform(v["min"], v["max"])) if isinstance(v, dict) else v[rng.integers(len(v))]
        combos.append(c)
    return combos


def _cases(spec: Any, axes: dict) -> list[tuple[str, dict]]:
    """The ``[[cases]]`` entries as (name, {axis: value}); one unnamed empty case without them."""
    if spec is None:
        return [("", {})]
    if not isinstance(spec, list) or not spec or not all(isinstance(c, dict) for c in spec):
        raise SweepError("cases: expected a non-empty array of tables ([[cases]] entries)")
    out, names = [], set()
    for i, entry in enumerate(spec):
        key = f"cases[{i}]"
        _check_table(key, entry, (CASE_NAME, *AXES))
        if CASE_NAME not in entry:
            raise SweepError(f"{key}.{CASE_NAME}: every case needs a name")
        name = _case_name(f"{key}.{CASE_NAME}", entry[CASE_NAME])
        if name in names:
            raise SweepError(f"{key}.{CASE_NAME}: {name!r} names two cases")
        names.add(name)
        values = {}
        for k, v in entry.items():
            if k == CASE_NAME:
                continue
            if k in axes:
                raise SweepError(f"{key}.{k}: also an [axes] key; an axis is either crossed ([axes]) or set per case")
            values[k] = AXES[k].check(f"{key}.{k}", v)
        out.append((name, values))
    return out


def _check_condition(full: dict, base: SimConfig, where: Callable[[str], str]) -> None:
    """Checks of one condition's values against each other and the ``[sim]`` settings; ``where(axis)`` is the
    key that set the axis (named in the error)."""
    if full["latency"] * base.camera_rate >= 1.0:
        raise SweepError(
            f"{where('latency')}: must be below one camera period (1/{base.camera_rate} s), got {full['latency']}"
        )
    if full["replan_rate"] > 0 and full["replan_rate"] * base.dt > 1.0:
        raise SweepError(f"{where('replan_rate')}: at most one plan per tick, got {full['replan_rate']} Hz")
    if round(full["execution_delay"] / base.dt) > base.delay_ticks:
        raise SweepError(
            f"{where('execution_delay')}: {full['execution_delay']:g} s is longer than sim.max_execution_delay ="
            f" {base.max_execution_delay:g} s (it sizes the command queue; raise it)"
        )
    if full["controller_mass_factor"] != 1.0 and base.kinematic:
        raise SweepError(
            f"{where('controller_mass_factor')}: acts on the MJX arm's controller only (sim.kinematic = false),"
            f" got {full['controller_mass_factor']:g} with a kinematic arm"
        )


def parse_sweep(data: dict) -> SweepConfig:
    """Validate a sweep config mapping (the parsed TOML); raise ``SweepError`` naming the bad key."""
    from ttjax.params import ParamsError, params_from_dict

    _check_table("config", data, ("sweep", "sim", "params", "axes", "cases", "published"))
    sw = _sweep_settings(data)
    simd = _check_table("sim", data.get("sim", {}), tuple(SIM_KEYS))
    for k, v in simd.items():
        _check_sim(f"sim.{k}", v)
    try:
        base = SimConfig(**simd)
        base.validate()
        for est in ax_estimators(data):
            dataclasses.replace(base, estimator=est).validate()
    except (TypeError, ValueError) as e:
        raise SweepError(f"axes.{e}" if str(e).startswith("estimator") else f"sim.{e}") from None

    pr = _check_table("params", data.get("params", {}), ("sim", "model"))
    try:
        params_from_dict(pr.get("sim", {}))
        params_from_dict(pr.get("model", {}))
    except ParamsError as e:
        raise SweepError(f"params: {e}") from None

    ax = _check_table("axes", data.get("axes", {}), tuple(AXES))
    values = {k: _axis_values(k, v, sw["mode"]) for k, v in ax.items()}
    cases = _cases(data.get("cases"), ax)
    conditions = []
    for c in _combinations(values, sw["mode"], sw["samples"], sw["seed"]):
        for i, (name, case) in enumerate(cases):
            full = {"case": name} | {k: case.get(k, c.get(k, axis.default)) for k, axis in AXES.items()}
            # the key that set a value (an [[cases]] entry's or [axes]), for the errors below
            where = lambda k, i=i, case=case: f"cases[{i}].{k}" if k in case else f"axes.{k}"
            _check_condition(full, base, where)
            conditions.append(full)
    trials = sw["trials"]
    if len(conditions) * trials > MAX_TRIALS:
        raise SweepError(
            f"sweep.trials: {len(conditions)} conditions x {trials} trials = {len(conditions) * trials} trials,"
            f" at most {MAX_TRIALS} per sweep"
        )
    published = parse_published(data.get("published", {}), tuple(conditions), {"case": CASE_AXIS, **AXES})
    # The published figures do not change the trials: a folder is resumed (and re-summarised) across edits.
    run = {k: v for k, v in data.items() if k != "published"}
    text = json.dumps({"data": run, "layout": CHUNK_LAYOUT}, sort_keys=True, default=str)
    return SweepConfig(
        name=sw["name"],
        mode=sw["mode"],
        trials=trials,
        chunk=sw["chunk"],
        seed=sw["seed"],
        out=sw["out"],
        sim=dict(simd),
        params_sim=dict(pr.get("sim", {})),
        params_model=dict(pr.get("model", {})),
        conditions=tuple(conditions),
        fingerprint=hashlib.sha256(text.encode()).hexdigest()[:16],
        published=published,
    )


def load_sweep(path: str | Path | None = None, trials: int | None = None, chunk: int | None = None) -> SweepConfig:
    """Read and validate a sweep TOML (the packaged ``ttjax/experiments/default_sweep.toml`` when None);
    ``trials`` and ``chunk`` override ``sweep.trials`` and ``sweep.chunk`` (e.g. a smaller run of the same
    design; the fingerprint changes with them)."""
    path = Path(DEFAULT_CONFIG if path is None else path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise SweepError(f"{path}: cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{path}: not valid TOML: {e}") from None
    for key, value in (("trials", trials), ("chunk", chunk)):
        if value is not None:
            data.setdefault("sweep", {})[key] = value
    return parse_sweep(data)
