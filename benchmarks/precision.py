"""Planning in float32 against float64 on the same balls, every plan judged by the float64 checker.

Issue 10 asks for float32 on the GPU only "where its accuracy is shown to be enough (verified success within
0.5 points of float64)". A float32 process cannot run the float64 checker (JAX's precision is per process), so
the measurement takes three processes, each a stage of this script:

    python benchmarks/precision.py balls  DIR   # float64: gun balls (3 sides, 0.2 s after launch), float64 plans
    python benchmarks/precision.py plan32 DIR   # float32: the same balls rounded to float32, float32 plans
    python benchmarks/precision.py judge  DIR   # float64: both sets of plans through ttjax.planning.verify

``judge`` writes ``DIR/precision.json`` and
prints, per player and precision, returned / valid balls, usable plans and CONVERGED counts.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

STAGES = ("balls", "plan32", "judge")
PLAYERS = ("focused", "defensive")
BALLS_PER_SIDE = 100
SEED = 3

if len(sys.argv) != 3 or sys.argv[1] not in STAGES:
    sys.exit(f"usage: python benchmarks/precision.py {{{'|'.join(STAGES)}}} DIR")
stage, folder = sys.argv[1], Path(sys.argv[2])

import jax  # noqa: E402

jax.config.update("jax_enable_x64", stage != "plan32")
import jax.numpy as jnp  # noqa: E402

from ttjax.bench.plan import gun_batch  # noqa: E402
from ttjax.constants import GUN_SIDES, INIT_POSTURES  # noqa: E402
from ttjax.params import Params  # noqa: E402
from ttjax.planning.planner import plan  # noqa: E402
from ttjax.planning.targets import default_goal  # noqa: E402
from ttjax.planning.types import PlanStatus  # noqa: E402
from ttjax.planning.verify import Outcome, verify_plan  # noqa: E402


def balls(side: str) -> dict:
    """The side's balls as saved by the ``balls`` stage, in this process's precision."""
    z = np.load(folder / f"balls-{side}.npz")
    return {k: jnp.asarray(z[k], jnp.result_type(float)) for k in z.files}


def plan_side(player: str, b: dict):
    n = b["pos"].shape[0]
    q0 = jnp.broadcast_to(b["q0"], (n, 7))
    goal = jnp.broadcast_to(default_goal(Params()).astype(q0.dtype), (n, 3))
    t_land = jnp.full((n,), 0.6, q0.dtype)
    return plan(q0, jnp.zeros_like(q0), b["pos"], b["vel"], player=player, spin=b["spin"], goal=goal, t_land=t_land)


def save_plans(tag: str) -> None:
    for player in PLAYERS:
        for side in GUN_SIDES:
            leaves = jax.tree.leaves(plan_side(player, balls(side)))
            np.savez(folder / f"plans{tag}-{player}-{side}.npz", *[np.asarray(a) for a in leaves])


if stage == "balls":
    folder.mkdir(parents=True, exist_ok=True)
    for side in GUN_SIDES:
        pos, vel, spin = gun_batch(side, BALLS_PER_SIDE, SEED)
        np.savez(folder / f"balls-{side}.npz", pos=pos, vel=vel, spin=spin, q0=np.asarray(INIT_POSTURES[side]))
    save_plans("64")
elif stage == "plan32":
    save_plans("32")
else:
    result = {"balls_per_side": BALLS_PER_SIDE, "seed": SEED, "players": {}}
    for player in PLAYERS:
        for side in GUN_SIDES:
            b = balls(side)
            treedef = jax.tree.structure(plan_side(player, {k: v[:1] if v.ndim > 1 else v for k, v in b.items()}))
            for tag in ("64", "32"):
                z = np.load(folder / f"plans{tag}-{player}-{side}.npz")
                leaves = [z[f"arr_{i}"] for i in range(len(z.files))]
                leaves = [a.astype(np.float64) if np.issubdtype(a.dtype, np.floating) else a for a in leaves]
                p = jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves])
                outcome = np.asarray(verify_plan(p, b["pos"], b["vel"], b["spin"], Params()).outcome)
                status = np.asarray(p.status)
                valid = outcome != Outcome.NOT_VALID
                usable = valid & ((status == PlanStatus.CONVERGED) | (status == PlanStatus.MAX_ITERATIONS))
                row = result["players"].setdefault(player, {}).setdefault(f"float{tag}", {})
                for key, count in (
                    ("valid", valid),
                    ("usable", usable),
                    ("converged", valid & (status == PlanStatus.CONVERGED)),
                    ("returned", usable & (outcome == Outcome.RETURNED)),
                ):
                    row[key] = row.get(key, 0) + int(count.sum())
    for player, rows in result["players"].items():
        for tag, row in rows.items():
            row["returned_of_valid"] = row["returned"] / max(row["valid"], 1)
            print(
                f"{player:9s} {tag}: returned {row['returned']}/{row['valid']} ({100 * row['returned_of_valid']:.2f} %),"
                f" usable {row['usable']}, converged {row['converged']}"
            )
        gap = 100 * (rows["float64"]["returned_of_valid"] - rows["float32"]["returned_of_valid"])
        rows["float64_minus_float32_points"] = gap
        print(f"{player:9s} float64 - float32: {gap:.2f} points")
    (folder / "precision.json").write_text(json.dumps(result, indent=2))
