"""Monte Carlo sweeps of the closed loop: validated TOML configs, chunked resumable runs, summaries, plots.

Config (TOML; every key optional, unknown keys are errors naming the key)::

    [sweep]
    name = "default"         # label in outputs
    mode = "grid"            # "grid": product of the axes; "random": `samples` draws, one value per axis
    samples = 8              # random mode only: number of conditions
    trials = 32              # balls per condition (trial i of a seed is the same ball in every condition:
                             #   common random numbers, as in [K18] Table 2)
    chunk = 64               # at most this many trials per compiled batch and per Parquet file (a player ×
                             #   estimator group of G trials is cut into ceil(G / chunk) near-equal chunks)
    seed = 0                 # seed of the random-mode draws
    out = "sweep-results/default"

    [sim]                    # static loop settings (ttjax.sim.SimConfig fields except player/estimator)
    kinematic = true
    duration = 2.2
    ekf_process_noise = 0.1  # EKF settings when the estimator axis holds "ekf" (also ekf_obs_noise,
                             #   ekf_gate, ekf_estimate_spin)

    [params.sim]             # overrides of ttjax.params for the true physics (e.g. ball.drag = 0.15)
    [params.model]           # overrides for the physics the estimator and planner assume

    [axes]                   # lists (grid: every combination; random: uniform choice, or {min, max})
    player = ["plane"]       # names of ttjax.sim.players.get_player ("vhp@-0.6": VHP with its plane at y)
    replan_rate = [0.0]      # Hz, 0 = plan once
    estimator = ["true"]
    gun = ["centre"]         # left | centre | right (SCIENCE.md §1)
    gun_pos = [[x, y, z]]    # overrides the gun side's mean position (m) / gun_vel its velocity (m/s)
    gun_pos_std = [0.05]     # m;  gun_vel_std = [0.05] m/s
    obs_noise = [0.0]        # m;  outlier_prob, dropout_prob in [0, 1];  latency in s (< 1/camera_rate)
    topspin = [0.0]          # rad/s (3000 rpm ≈ 314);  spin_known = [true]
    model_drag_factor = [1.0]          # model C_D = factor × true C_D (mismatch)
    model_table_restitution_factor = [1.0]
    goal = [[x, y]]          # landing goal on the opponent's court (m); t_land = [0.6] s
    posture = ["centre"]     # initial posture (SCIENCE.md §3): left | centre | right, or "same" / "opposite"
                             #   to the gun's side
    seed = [0]               # ball seeds: each is a fresh set of `trials` balls

Outputs in ``out``: ``chunk-NNNNN.parquet`` (one per chunk, written to a temporary name and renamed, so a
file exists only when complete), ``manifest.json`` (config fingerprint, conditions, finished chunks), and
after the run ``summary.csv`` / ``summary.json`` (return rate per condition with a Wilson 95 % interval) and
PNG plots, each written atomically too. Re-running the same config in the same folder skips finished chunks:
a killed sweep resumes with nothing lost or duplicated. A run holds ``out/.lock`` (an advisory lock holding
its pid, released by the OS when the process dies), so a second run into the same folder is refused.

On the CPU the static groups (player × estimator: one compiled program each) run concurrently, one per core
(``parallel_groups``): XLA compiles and runs such a program on about one core, and compiling dominates a
small sweep.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import threading
import tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "SweepError",
    "SweepConfig",
    "load_sweep",
    "parse_sweep",
    "plan_chunks",
    "chunk_inputs",
    "condition_labels",
    "landing_figure",
    "check_destination",
    "folder_lock",
    "run_sweep",
    "parallel_groups",
    "read_results",
    "summarize",
    "wilson",
]


MAX_CACHED_SIMULATORS = 12
"""Compiled simulators a ``run_sweep`` cache keeps (one per player × estimator × [sim] settings)."""

MAX_CONDITIONS = 100_000
"""Most conditions in one sweep (grid product or random samples)."""

MAX_TRIALS = 10_000_000
"""Most trials (conditions × trials per condition) in one sweep: the chunk plan is held in memory."""

MAX_CHUNK = 10_000
"""Most trials per chunk: a batch's memory and its host-side setup grow linearly with its trials."""

CHUNK_LAYOUT = 2
"""Version of ``plan_chunks``' layout, part of the fingerprint: a folder chunked otherwise is not resumed."""

LOCK_NAME = ".lock"
"""The lock file a running sweep holds in its output folder."""


class SweepError(ValueError):
    """An invalid sweep configuration; the message names the key."""


_SWEEP_KEYS = {"name": str, "mode": str, "samples": int, "trials": int, "chunk": int, "seed": int, "out": str}
_SIM_KEYS = {
    "kinematic": bool,
    "contacts": bool,
    "dt": float,
    "duration": float,
    "camera_rate": float,
    "n_obs_start": int,
    "check_rate": float,
    "min_hit_time": float,
    "kp": float,
    "kd": float,
    "ekf_obs_noise": float,
    "ekf_process_noise": float,
    "ekf_gate": float,
    "ekf_estimate_spin": bool,
}
_STATIC_AXES = ("player", "estimator")


def _check_number(key, v, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise SweepError(f"{key}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(v):
        raise SweepError(f"{key}: must be finite, got {v}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise SweepError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise SweepError(f"{key}: must be {'<' if hi_open else '<='} {hi}, got {v}")
    return v


def _vec(n):
    def check(key, v):
        if not isinstance(v, list) or len(v) != n:
            raise SweepError(f"{key}: expected a list of {n} numbers, got {v!r}")
        return tuple(float(_check_number(f"{key}[{i}]", x)) for i, x in enumerate(v))

    return check


def _choice(options):
    def check(key, v):
        if v not in options:
            raise SweepError(f"{key}: expected one of {', '.join(map(str, options))}, got {v!r}")
        return v

    return check


def _player(key, v):
    from ttjax.sim.players import is_player, player_names

    if not isinstance(v, str) or not is_player(v):
        known = ", ".join([*player_names(), "vhp@Y (plane at y = Y m)"])
        raise SweepError(f"{key}: unknown player {v!r} (expected one of {known})")
    return v


def _boolean(key, v):
    if not isinstance(v, bool):
        raise SweepError(f"{key}: expected true or false, got {v!r}")
    return v


def _num(**kw):
    return lambda key, v: float(_check_number(key, v, **kw))


def _goal(key, v):
    if not isinstance(v, list) or len(v) not in (2, 3):
        raise SweepError(f"{key}: expected [x, y] (or [x, y, z]) in m, got {v!r}")
    return tuple(float(_check_number(f"{key}[{i}]", x)) for i, x in enumerate(v))


AXES: dict[str, tuple[Callable, Any]] = {
    "player": (_player, "plane"),
    "replan_rate": (_num(lo=0.0, hi=500.0), 0.0),
    "estimator": (_choice(("true", "ekf")), "true"),
    "gun": (_choice(("left", "centre", "right")), "centre"),
    "gun_pos": (_vec(3), None),
    "gun_vel": (_vec(3), None),
    "gun_pos_std": (_num(lo=0.0), 0.05),
    "gun_vel_std": (_num(lo=0.0), 0.05),
    "obs_noise": (_num(lo=0.0), 0.0),
    "outlier_prob": (_num(lo=0.0, hi=1.0), 0.0),
    "dropout_prob": (_num(lo=0.0, hi=1.0, hi_open=True), 0.0),
    "latency": (_num(lo=0.0), 0.0),
    "topspin": (_num(), 0.0),
    "spin_known": (_boolean, True),
    "model_drag_factor": (_num(lo=0.0), 1.0),
    "model_table_restitution_factor": (_num(lo=0.0, lo_open=True), 1.0),
    "goal": (_goal, None),
    "t_land": (_num(lo=0.05), 0.6),
    "posture": (_choice(("left", "centre", "right", "same", "opposite")), "centre"),
    "seed": (lambda k, v: int(_check_number(k, v, lo=0, integer=True)), 0),
}
"""Sweep axes: validator and default value."""

CONFIG_KEYS: dict[str, tuple[str, ...]] = {"sweep": tuple(_SWEEP_KEYS), "sim": tuple(_SIM_KEYS), "axes": tuple(AXES)}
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


def _check_table(section: str, data: Any, known) -> dict:
    if not isinstance(data, dict):
        raise SweepError(f"{section}: expected a table, got {type(data).__name__}")
    for k in data:
        if k not in known:
            raise SweepError(f"{section}.{k}: unknown key (known: {', '.join(known)})")
    return data


def _axis_values(key: str, spec: Any, mode: str) -> list | dict:
    check = AXES[key][0]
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
    values = axes.get("estimator", ["true"]) if isinstance(axes, dict) else ["true"]
    return [v for v in values if v in ("true", "ekf")] if isinstance(values, list) else []


def parse_sweep(data: dict) -> SweepConfig:
    """Validate a sweep config mapping (the parsed TOML); raise ``SweepError`` naming the bad key."""
    from ttjax.params import ParamsError, params_from_dict
    from ttjax.sim.config import SimConfig

    _check_table("config", data, ("sweep", "sim", "params", "axes"))
    sw = _check_table("sweep", data.get("sweep", {}), tuple(_SWEEP_KEYS))
    for k, typ in _SWEEP_KEYS.items():
        if k in sw and (not isinstance(sw[k], typ) or isinstance(sw[k], bool)):
            raise SweepError(f"sweep.{k}: expected {typ.__name__}, got {sw[k]!r}")
    mode = _choice(("grid", "random"))("sweep.mode", sw.get("mode", "grid"))
    trials = int(_check_number("sweep.trials", sw.get("trials", 32), lo=1, integer=True))
    chunk = int(_check_number("sweep.chunk", sw.get("chunk", 64), lo=1, hi=MAX_CHUNK, integer=True))
    samples = int(_check_number("sweep.samples", sw.get("samples", 8), lo=1, hi=MAX_CONDITIONS, integer=True))
    seed = int(_check_number("sweep.seed", sw.get("seed", 0), lo=0, integer=True))

    simd = _check_table("sim", data.get("sim", {}), tuple(_SIM_KEYS))
    for k, v in simd.items():
        typ = _SIM_KEYS[k]
        if typ is bool:
            _boolean(f"sim.{k}", v)
        else:
            _check_number(f"sim.{k}", v, integer=typ is int)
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
    values = {k: _axis_values(k, v, mode) for k, v in ax.items()}
    n_grid = math.prod(len(v) for v in values.values())
    if mode == "grid" and n_grid > MAX_CONDITIONS:
        sizes = " x ".join(str(len(v)) for v in values.values())
        raise SweepError(f"axes: the grid has {sizes} = {n_grid} conditions, at most {MAX_CONDITIONS}")
    if mode == "grid":
        keys = list(values)
        combos = [dict(zip(keys, c, strict=True)) for c in itertools.product(*(values[k] for k in keys))]
    else:
        rng = np.random.default_rng(seed)
        combos = []
        for _ in range(samples):
            c = {}
            for k, v in values.items():
                c[k] = float(rng.uniform(v["min"], v["max"])) if isinstance(v, dict) else v[rng.integers(len(v))]
            combos.append(c)
    conditions = []
    for c in combos:
        full = {k: c.get(k, default) for k, (_, default) in AXES.items()}
        if full["latency"] * base.camera_rate >= 1.0:
            raise SweepError(
                f"axes.latency: must be below one camera period (1/{base.camera_rate} s), got {full['latency']}"
            )
        if full["replan_rate"] > 0 and full["replan_rate"] * base.dt > 1.0:
            raise SweepError(f"axes.replan_rate: at most one plan per tick, got {full['replan_rate']} Hz")
        conditions.append(full)
    if len(conditions) * trials > MAX_TRIALS:
        raise SweepError(
            f"sweep.trials: {len(conditions)} conditions x {trials} trials = {len(conditions) * trials} trials,"
            f" at most {MAX_TRIALS} per sweep"
        )
    text = json.dumps({"data": data, "layout": CHUNK_LAYOUT}, sort_keys=True, default=str)
    return SweepConfig(
        name=str(sw.get("name", "sweep")),
        mode=mode,
        trials=trials,
        chunk=chunk,
        seed=seed,
        out=str(sw.get("out", f"sweep-results/{sw.get('name', 'sweep')}")),
        sim=dict(simd),
        params_sim=dict(pr.get("sim", {})),
        params_model=dict(pr.get("model", {})),
        conditions=tuple(conditions),
        fingerprint=hashlib.sha256(text.encode()).hexdigest()[:16],
    )


def load_sweep(path: str | Path | None = None, trials: int | None = None, chunk: int | None = None) -> SweepConfig:
    """Read and validate a sweep TOML (the packaged ``ttjax/experiments/default_sweep.toml`` when None);
    ``trials`` and ``chunk`` override ``sweep.trials`` and ``sweep.chunk`` (e.g. a smaller run of the same
    design; the fingerprint changes with them)."""
    if path is None:
        path = Path(__file__).resolve().parent / "default_sweep.toml"
    path = Path(path)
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


# Running ------------------------------------------------------------------------------------------------


def _batch_size(n_items: int, chunk: int) -> int:
    """Trials per batch of a group of ``n_items`` trials cut into chunks of at most ``chunk``: the group is
    cut into ceil(n / chunk) near-equal chunks, so the last one is padded by fewer trials than there are
    chunks, and never beyond the trials asked."""
    return math.ceil(n_items / math.ceil(n_items / chunk))


def plan_chunks(cfg: SweepConfig) -> list[dict]:
    """Chunks of (condition, trial) pairs: ``{"static", "items", "batch"}``.

    The pairs of one static group (player × estimator: one compiled program) are cut into chunks of ``batch``
    = ``_batch_size(G, cfg.chunk)`` ≤ ``cfg.chunk`` pairs (the last may hold fewer); every chunk of a group is
    simulated as one batch of that size, so a group compiles once.
    """
    groups: dict[tuple, list[tuple[int, int]]] = {}
    for ci, c in enumerate(cfg.conditions):
        key = tuple(c[k] for k in _STATIC_AXES)
        groups.setdefault(key, []).extend((ci, i) for i in range(cfg.trials))
    chunks = []
    for key, items in groups.items():
        batch = _batch_size(len(items), cfg.chunk)
        static = dict(zip(_STATIC_AXES, key, strict=True))
        for s in range(0, len(items), batch):
            chunks.append({"static": static, "items": items[s : s + batch], "batch": batch})
    return chunks


def chunk_inputs(cfg: SweepConfig, chunk: dict, dtype) -> tuple:
    """The ``(keys, conditions)`` batch that simulates a chunk of ``plan_chunks``.

    Trial i of a seed gets the key fold_in(PRNGKey(seed), i) whatever its chunk or place in it (the same ball
    in every condition and every chunking); the batch is padded to ``chunk["batch"]`` by repeating the last
    trial (padding rows are dropped from the results).
    """
    import jax
    import jax.numpy as jnp

    from ttjax.sim import batch_conditions, trial_keys

    items = chunk["items"]
    pad = items + [items[-1]] * (chunk["batch"] - len(items))
    per_condition = {c: _conditions_for(cfg, cfg.conditions[c], dtype) for c in dict.fromkeys(c for c, _ in pad)}
    conds = batch_conditions([per_condition[c] for c, _ in pad])
    seeds = jnp.asarray([cfg.conditions[c]["seed"] for c, _ in pad])
    index = jnp.asarray([i for _, i in pad])
    keys = jax.vmap(lambda seed, i: trial_keys(seed, 1, start=i)[0])(seeds, index)
    return keys, conds


_OPPOSITE = {"left": "right", "centre": "centre", "right": "left"}


def _posture(posture: str, gun: str) -> str:
    """The initial posture of a condition: a named one, or the gun's side ("same") or the other ("opposite",
    as in [K18] Fig. 9a)."""
    return {"same": gun, "opposite": _OPPOSITE[gun]}.get(posture, posture)


def _conditions_for(cfg: SweepConfig, cond: dict, dtype):
    from ttjax.params import params_from_dict
    from ttjax.sim.config import make_conditions

    sim_p = params_from_dict(cfg.params_sim)
    model_p = params_from_dict(cfg.params_model)
    model_p = dataclasses.replace(
        model_p,
        ball=dataclasses.replace(
            model_p.ball,
            drag=model_p.ball.drag * cond["model_drag_factor"],
            table_restitution=min(1.0, model_p.ball.table_restitution * cond["model_table_restitution_factor"]),
        ),
    )
    goal = cond["goal"]
    if goal is not None and len(goal) == 2:
        goal = (goal[0], goal[1], model_p.table.z + model_p.ball.ball_radius)
    return make_conditions(
        gun=cond["gun"],
        gun_pos=cond["gun_pos"],
        gun_vel=cond["gun_vel"],
        gun_pos_std=cond["gun_pos_std"],
        gun_vel_std=cond["gun_vel_std"],
        topspin=cond["topspin"],
        spin_known=cond["spin_known"],
        obs_noise=cond["obs_noise"],
        outlier_prob=cond["outlier_prob"],
        dropout_prob=cond["dropout_prob"],
        latency=cond["latency"],
        posture=_posture(cond["posture"], cond["gun"]),
        goal=goal,
        t_land=cond["t_land"],
        replan_rate=cond["replan_rate"],
        sim=sim_p,
        model=model_p,
        dtype=dtype,
    )


def _format_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        return "(" + ", ".join(_format_value(x) for x in v) + ")"
    return str(v)


def condition_labels(conditions: tuple[dict, ...] | list[dict]) -> list[str]:
    """A label per condition naming the value of every axis that varies across the sweep (defaults
    included), except the player (plots colour by it) and the seed (replicates pool); "all" if none varies."""
    varying = [
        k for k in AXES if k not in ("player", "seed") and len({json.dumps(c[k], default=list) for c in conditions}) > 1
    ]
    return [", ".join(f"{k}={_format_value(c[k])}" for k in varying) or "all" for c in conditions]


def _rows(cfg: SweepConfig, chunk_id: int, items, result) -> dict[str, list]:
    from ttjax.sim.outcome import outcome_name

    r = {k: np.asarray(v) for k, v in result._asdict().items()}
    n = len(items)
    labels = condition_labels(cfg.conditions)
    cols: dict[str, Any] = {
        "chunk": [chunk_id] * n,
        "condition": [c for c, _ in items],
        "trial": [i for _, i in items],
        "label": [labels[c] for c, _ in items],
    }
    for k in AXES:
        vals = [cfg.conditions[c][k] for c, _ in items]
        cols[k] = [json.dumps(v) if isinstance(v, (tuple, list)) or v is None else v for v in vals]
    cols["outcome"] = r["outcome"][:n].astype(np.int32)
    cols["outcome_name"] = [outcome_name(o) for o in r["outcome"][:n]]
    for k in ("valid", "hit", "limit_violation", "torque_violation"):
        cols[k] = r[k][:n].astype(bool)
    for k in ("hit_time", "hit_offset", "min_distance", "first_plan_time", "plan_est_error", "plan_T"):
        cols[k] = r[k][:n].astype(float)
    for k in ("n_replans", "n_plan_calls", "plan_iterations", "n_obs", "plan_status"):
        cols[k] = r[k][:n].astype(np.int32)
    for j, ax in enumerate("xyz"):
        cols[f"landing_{ax}"] = r["landing"][:n, j]
        cols[f"init_pos_{ax}"] = r["init_pos"][:n, j]
        cols[f"init_vel_{ax}"] = r["init_vel"][:n, j]
    for j in range(7):
        cols[f"peak_qd_{j + 1}"] = r["peak_qd"][:n, j]
        cols[f"peak_tau_{j + 1}"] = r["peak_tau"][:n, j]
    return cols


def _write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def _manifest(out: Path, cfg: SweepConfig, chunks: list[dict], done: dict) -> None:
    body = {
        "name": cfg.name,
        "fingerprint": cfg.fingerprint,
        "n_chunks": len(chunks),
        "trials_per_condition": cfg.trials,
        "conditions": [dict(c) for c in cfg.conditions],
        "done": done,
    }
    _write_atomic(out / "manifest.json", lambda p: p.write_text(json.dumps(body, indent=1, default=list) + "\n"))


def _read_manifest(out: Path) -> dict | None:
    """The manifest of a sweep folder (None if there is none); ``SweepError`` if it is not one."""
    man = out / "manifest.json"
    if not man.exists():
        return None
    try:
        body = json.loads(man.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SweepError(f"{man}: not a readable sweep manifest ({e}); delete it or use a new --out") from None
    done = body.get("done") if isinstance(body, dict) else None
    if not isinstance(done, dict) or not all(
        k.isdigit() and isinstance(v, dict) and v.get("file") == f"chunk-{int(k):05d}.parquet" for k, v in done.items()
    ):
        raise SweepError(f"{man}: not a sweep manifest (no valid 'done' table); delete it or use a new --out")
    return body


def _manifest_of(cfg: SweepConfig, out: Path) -> dict | None:
    """The manifest of ``out`` if it is this sweep's (None if there is none); ``SweepError`` otherwise."""
    old = _read_manifest(out)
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
    _manifest_of(cfg, out)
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


def run_sweep(
    cfg: SweepConfig,
    out: str | Path | None = None,
    *,
    progress: bool = True,
    stop_after: int | None = None,
    plots: bool = True,
    cache: dict | None = None,
) -> Path:
    """Run (or resume) a sweep; returns the output folder.

    ``stop_after``: stop after writing that many new chunks (used to test resumption). A folder that is a
    file, holds a corrupt manifest or a *different* config's, or is held by another live run is refused
    (``SweepError``, see ``check_destination``). ``cache``: a caller-owned dict in which compiled simulators
    are kept across calls (e.g. a resumed run in the same process). ``progress``: a progress bar over trials
    with an ETA, and a notice before each compile. Static groups run concurrently (``parallel_groups``;
    one at a time with ``stop_after``); after an error or Ctrl-C the others stop after their current chunk.
    """
    out = Path(cfg.out if out is None else out)
    check_destination(cfg, out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SweepError(f"{out}: cannot create the output folder ({e.strerror})") from None
    with folder_lock(out):
        _run_locked(cfg, out, progress, stop_after, plots, {} if cache is None else cache)
    return out


def parallel_groups() -> int:
    """How many static groups (compiled programs) a sweep runs at once: on the CPU one per available core,
    as XLA compiles and runs one small-batch program on about one core; on an accelerator one."""
    import jax

    if jax.default_backend() != "cpu":
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _run_locked(cfg: SweepConfig, out: Path, progress: bool, stop_after: int | None, plots: bool, cache: dict):
    import jax
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ttjax.sim.config import SimConfig
    from ttjax.sim.loop import make_env, make_simulator

    old = _manifest_of(cfg, out)  # read again under the lock
    chunks = plan_chunks(cfg)
    # A chunk counts as done only if its file exists (the manifest is written after the rename).
    done = {k: v for k, v in (old or {}).get("done", {}).items() if int(k) < len(chunks) and (out / v["file"]).exists()}
    _manifest(out, cfg, chunks, done)
    todo = [k for k in range(len(chunks)) if str(k) not in done]
    dtype = jax.numpy.result_type(float)
    simulators: dict = cache.setdefault("simulators", {})
    env_cache: dict = cache.setdefault("envs", {})
    written = 0

    def simulator(static: dict):
        """The jitted simulator of a static group and the batch sizes it has compiled."""
        scfg = SimConfig(player=static["player"], estimator=static["estimator"], **cfg.sim)
        skey = (scfg, str(dtype))
        if skey not in simulators:
            while len(simulators) >= MAX_CACHED_SIMULATORS:  # keep memory bounded, drop the oldest
                simulators.pop(next(iter(simulators)))
            if scfg.kinematic not in env_cache:
                env_cache[scfg.kinematic] = make_env(scfg)
            simulators[skey] = (make_simulator(scfg, env_cache[scfg.kinematic]), set())
        return simulators[skey]

    lock = threading.Lock()  # the simulator cache, the manifest and the counts, shared by the workers
    stop = threading.Event()

    def run_group(ks: list[int], advance, say):
        """Simulate and write the chunks ``ks`` of one static group, in order."""
        nonlocal written
        for k in ks:
            ch = chunks[k]
            with lock:
                if stop.is_set() or (stop_after is not None and written >= stop_after):
                    return
                sim, compiled = simulator(ch["static"])
            if ch["batch"] not in compiled:
                st = ch["static"]
                say(
                    f"compiling the simulator (player {st['player']!r}, estimator {st['estimator']!r},"
                    f" {ch['batch']} trials per batch) … later chunks reuse it"
                )
            keys, conds = chunk_inputs(cfg, ch, dtype)
            result, _ = sim(keys, conds)
            compiled.add(ch["batch"])
            table = pa.table(_rows(cfg, k, ch["items"], result))
            name = f"chunk-{k:05d}.parquet"
            _write_atomic(out / name, lambda p, t=table: pq.write_table(t, p))
            with lock:
                done[str(k)] = {"file": name, "rows": len(ch["items"])}
                _manifest(out, cfg, chunks, done)
                written += 1
                advance(len(ch["items"]))

    def work(advance, say):
        groups: dict[tuple, list[int]] = {}
        for k in todo:
            groups.setdefault(tuple(chunks[k]["static"].values()), []).append(k)
        n_workers = 1 if stop_after is not None else min(len(groups), parallel_groups())
        if n_workers <= 1:
            for ks in groups.values():
                run_group(ks, advance, say)
            return
        with ThreadPoolExecutor(n_workers) as pool:
            futures = [pool.submit(run_group, ks, advance, say) for ks in groups.values()]
            try:
                for f in futures:
                    f.result()
            except BaseException:  # Ctrl-C or a failed group: the others stop after their current chunk
                stop.set()
                raise

    if progress:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        total = sum(len(ch["items"]) for ch in chunks)
        finished = sum(len(chunks[int(k)]["items"]) for k in done)
        columns = (
            TextColumn(f"sweep {cfg.name}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("trials"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
        )
        with Progress(*columns) as bar:
            task = bar.add_task("trials", total=total, completed=finished)
            work(lambda n: bar.advance(task, n), bar.console.print)
    else:
        work(lambda n: None, lambda msg: None)
    if len(done) == len(chunks):
        summarize(out, plots=plots)


# Summaries ---------------------------------------------------------------------------------------------


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (95 % by default)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # The interval always holds p (at k = 0 or n a bound equals p up to rounding).
    return (min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


def read_results(out: str | Path):
    """All finished chunks of a sweep folder as one pyarrow Table (in chunk order)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    body = _read_manifest(out)
    if body is None:
        raise SweepError(f"{out}: no manifest.json (not a sweep folder)")
    tables = []
    for k in sorted(body["done"], key=int):
        path = out / body["done"][k]["file"]
        try:
            tables.append(pq.read_table(path))
        except (OSError, pa.ArrowException) as e:
            raise SweepError(f"{path}: unreadable chunk ({e}); delete it and re-run to simulate it again") from None
    if not tables:
        raise SweepError(f"{out}: no finished chunks")
    return pa.concat_tables(tables)


def summarize(out: str | Path, plots: bool = True) -> list[dict]:
    """Write ``summary.csv`` / ``summary.json`` (and PNG plots) for a sweep folder; return the rows."""
    import csv

    from ttjax.sim.outcome import Outcome

    out = Path(out)
    t = read_results(out).to_pydict()
    conds: dict[int, list[int]] = {}
    for i, c in enumerate(t["condition"]):
        conds.setdefault(c, []).append(i)
    rows = []
    for c in sorted(conds):
        idx = conds[c]
        oc = [t["outcome"][i] for i in idx]
        n = len(idx)
        ret = sum(o == Outcome.RETURNED for o in oc)
        valid = sum(o != Outcome.INVALID for o in oc)
        hits = sum(t["hit"][i] for i in idx)
        offs = [t["hit_offset"][i] for i in idx if t["hit"][i]]
        lo, hi = wilson(ret, n)
        row = {
            "condition": c,
            "player": t["player"][idx[0]],
            "label": t["label"][idx[0]],
            "seed": t["seed"][idx[0]],
            "trials": n,
            "valid": valid,
            "hit": hits,
            "returned": ret,
            "net": sum(o == Outcome.NET for o in oc),
            "out": sum(o == Outcome.OUT for o in oc),
            "missed": sum(o == Outcome.MISSED for o in oc),
            "return_rate": ret / n,
            "return_rate_lo": lo,
            "return_rate_hi": hi,
            "return_rate_of_valid": ret / valid if valid else float("nan"),
            "mean_hit_offset": float(np.mean(offs)) if offs else float("nan"),
            "mean_replans": float(np.mean([t["n_replans"][i] for i in idx])),
            "limit_violations": sum(t["limit_violation"][i] for i in idx),
            "torque_violations": sum(t["torque_violation"][i] for i in idx),
        }
        rows.append(row)

    def write_csv(path: Path) -> None:
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)

    _write_atomic(out / "summary.csv", write_csv)
    _write_atomic(out / "summary.json", lambda p: p.write_text(json.dumps(rows, indent=1) + "\n"))
    if plots:
        _plots(out, t, rows)
    return rows


MAX_LANDING_PANELS = 36
"""Most conditions drawn in ``landing_points.png`` (one panel each)."""


def _save(fig, path: Path) -> None:
    _write_atomic(path, lambda p: fig.savefig(p, dpi=120, format="png"))


def _draw_table(ax, tab) -> None:
    """The table (top view) and the net on a landing-points panel."""
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((tab.x_center - tab.width / 2, tab.y_far), tab.width, tab.length, fc="#1f4e79", alpha=0.3))
    half = tab.width / 2 + tab.net_overhang
    ax.plot([tab.x_center - half, tab.x_center + half], [tab.y_net] * 2, "k-", lw=2)
    ax.set_aspect("equal")
    ax.set_xlim(-1.5, 1.5)
    ax.set_ylim(tab.y_far - 0.8, tab.y_edge + 0.5)


def landing_figure(t: dict):
    """Landing points of the returns on the table ([K18] Fig. 12 style), one panel per player and condition
    label (seeds pool), at most ``MAX_LANDING_PANELS``; ``t``: ``read_results(out).to_pydict()``."""
    from matplotlib.figure import Figure

    from ttjax.params import TableParams

    tab = TableParams()
    groups = list(dict.fromkeys(zip(t["player"], t["label"], strict=True)))
    several_players = len({p for p, _ in groups}) > 1
    shown = groups[:MAX_LANDING_PANELS]
    ncol = min(4, len(shown))
    nrow = math.ceil(len(shown) / ncol)
    fig = Figure(figsize=(3 * ncol, 4.2 * nrow))
    axs = fig.subplots(nrow, ncol, squeeze=False, sharex=True, sharey=True)
    for ax, (p, lab) in zip(axs.flat, shown, strict=False):
        sel = [i for i, g in enumerate(zip(t["player"], t["label"], strict=True)) if g == (p, lab) and t["hit"][i]]
        _draw_table(ax, tab)
        ax.scatter([t["landing_x"][i] for i in sel], [t["landing_y"][i] for i in sel], s=6, color="C1")
        ax.set_title(f"{p}: {lab}" if several_players else lab, fontsize=7, wrap=True)
    for ax in axs.flat[len(shown) :]:
        ax.set_visible(False)
    for ax in axs[-1]:
        ax.set_xlabel("x (m)")
    for ax in axs[:, 0]:
        ax.set_ylabel("y (m)")
    if len(groups) > len(shown):
        fig.suptitle(f"first {len(shown)} of {len(groups)} conditions", fontsize=8)
    fig.tight_layout()
    return fig


def _plots(out: Path, t: dict, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Return rate per player and condition ([K18] Fig. 11 style); replicates (seeds) of a condition pool.
    labels = list(dict.fromkeys(r["label"] for r in rows))
    players = list(dict.fromkeys(r["player"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(labels) * len(players)), 4))
    width = 0.8 / max(1, len(players))
    for j, p in enumerate(players):
        for i, lab in enumerate(labels):
            sel = [r for r in rows if r["player"] == p and r["label"] == lab]
            if not sel:
                continue
            k = sum(r["returned"] for r in sel)
            n = sum(r["trials"] for r in sel)
            lo, hi = wilson(k, n)
            rate = k / n
            ax.bar(i + j * width, rate, width, color=f"C{j}", label=p if i == 0 else None)
            ax.errorbar(i + j * width, rate, yerr=[[rate - lo], [hi - rate]], color="k", capsize=3)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(labels))], labels, rotation=20, ha="right", fontsize=7)
    ax.set_ylabel("return rate")
    ax.set_ylim(0, 1)
    ax.legend()
    fig.tight_layout()
    _save(fig, out / "return_rates.png")
    plt.close(fig)

    _save(landing_figure(t), out / "landing_points.png")

    # Planner activity (solver wall time is not observable inside a compiled rollout).
    fig, ax = plt.subplots(figsize=(5, 3))
    for j, p in enumerate(players):
        vals = [t["n_plan_calls"][i] for i, pl in enumerate(t["player"]) if pl == p]
        ax.hist(vals, bins=20, alpha=0.5, color=f"C{j}", label=p)
    ax.set_xlabel("planner calls per trial")
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out / "plan_calls.png")
    plt.close(fig)
