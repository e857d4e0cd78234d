"""`ttjax bench table2`: [K18] Table 2 / Fig. 6 in kinematic verification, and the warm-start effect (Fig. 7).

Table 2 setting: initial ball states b_init ~ N(μ, 0.1² I) (all six components of position and velocity),
μ at the opponent court's left corner. Here μ is the left ball gun of docs/frame.md: position
(0.4, −4.11, −0.76) — 0.36 m inside the court's left edge (x = +0.7625, the robot's left), 0.2 m behind
its far end, 0.15 m above the table — and the left gun's mean velocity (−1.08, 4.80, 3.84) m/s, which
sends the ball diagonally across to the robot's right half. Every ball is propagated ``delay`` = 0.2 s by
the model and planned once from its true state, the arm starting at the MPI "left" posture (docs/robot.md;
the posture of ``bench.plan`` for the left gun), landing goal the centre of the opponent's court, T_land
0.6 s. Players: VHP at y = −0.7, −0.6, −0.5, −0.4 m ([M11], ``players.vhp``), Focused and Defensive
([K18] §4). Outcomes by ``ttjax.planning.verify.verify_plan``; a plan that is not usable (status other than
CONVERGED / MAX_ITERATIONS) counts as missed. Published: VHP 31, 37, 28, 29 of 50; FP returns 26 balls
more than VHP.

``warmstart_effect``: a k-NN library ([K18] Figs. 7–8, ``ttjax.planning.warmstart``) built from ``library_balls``
balls of the same distribution (another seed) initialises FP and DP on the Table-2 balls; reported are the
mean solver iterations and the returns, cold versus warm, the returns of the library used directly as a
player (Fig. 7a), and both again for test distributions whose mean position is shifted along x (Fig. 7b).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.bench.common import report
from ttjax.params import Params
from ttjax.physics import predict as predictmod
from ttjax.planning import targets, warmstart
from ttjax.planning.planner import plan
from ttjax.planning.players import vhp
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus
from ttjax.planning.verify import Outcome, verify_plan

__all__ = ["MU_POS", "MU_VEL", "Q_START", "Y_PLANES", "sample_balls", "evaluate", "table2", "warmstart_effect", "run"]

MU_POS = (0.4, -4.11, -0.76)
"""Mean initial ball position: behind the opponent court's left corner (the left gun of docs/frame.md), m."""
MU_VEL = (-1.08, 4.80, 3.84)
"""Mean initial ball velocity: the left gun's, m/s."""
STD = 0.1
Q_START = (-1.0, 0.0, 0.0, 1.5, -1.57, 0.1, 0.3)
"""Start and rest posture: the MPI "left" posture (docs/robot.md)."""
Y_PLANES = (-0.7, -0.6, -0.5, -0.4)
PUBLISHED = {"vhp_y-0.7": 31, "vhp_y-0.6": 37, "vhp_y-0.5": 28, "vhp_y-0.4": 29}
VERIFY_HORIZON = 2.6
"""s: covers T + T_rest for balls planned 0.2 s after launch."""


def sample_balls(n: int, seed: int, shift=(0.0, 0.0, 0.0), std: float = STD, delay: float = 0.2, params=None):
    """``n`` balls b_init ~ N(μ + shift, std² I), propagated ``delay`` s: (pos, vel), each (n, 3)."""
    params = Params() if params is None else params
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    pos = jnp.asarray(MU_POS) + jnp.asarray(shift) + std * jax.random.normal(k1, (n, 3))
    vel = jnp.asarray(MU_VEL) + std * jax.random.normal(k2, (n, 3))
    pred = jax.jit(lambda x, v: predictmod.predict(x, v, None, params, horizon=delay))(pos, vel)
    return pred.pos[:, -1], pred.vel[:, -1]


def evaluate(pl: Plan, pos, vel, params: Params) -> dict:
    """Verified outcome counts of a batch of plans (unusable plans count as missed)."""
    check = verify_plan(pl, pos, vel, None, params, horizon=VERIFY_HORIZON)
    outcome, status = np.asarray(check.outcome), np.asarray(pl.status)
    usable = (status == PlanStatus.CONVERGED) | (status == PlanStatus.MAX_ITERATIONS)
    executed = np.where(usable | (outcome == Outcome.NOT_VALID), outcome, Outcome.MISSED)
    valid = outcome != Outcome.NOT_VALID
    returned = executed == Outcome.RETURNED
    return {
        "balls": int(outcome.size),
        "valid": int(valid.sum()),
        "returned": int(returned.sum()),
        "return_rate_of_valid": float(returned.sum() / max(valid.sum(), 1)),
        "usable": int((usable & valid).sum()),
        "mean_iterations": float(np.mean(np.asarray(pl.iterations)[valid])) if valid.any() else 0.0,
        "status_counts": {PlanStatus(k).name.lower(): int((status == k).sum()) for k in PlanStatus},
        "outcome_counts": {Outcome(k).name.lower(): int((executed == k).sum()) for k in Outcome},
        "mean_offset_cm": float(np.mean(np.asarray(check.offset)[returned]) * 100) if returned.any() else None,
    }


def _inputs(n: int, params: Params):
    q0 = jnp.broadcast_to(jnp.asarray(Q_START), (n, 7))
    goal = jnp.broadcast_to(targets.default_goal(params), (n, 3))
    return q0, jnp.zeros((n, 7)), goal, jnp.full((n,), 0.6)


def _timed(fn):
    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - start


def table2(
    pos, vel, *, players: Sequence[str] = ("vhp", "focused", "defensive"), config=None, params=None
) -> tuple[dict, dict]:
    """Outcome counts per player (VHP at each plane of ``Y_PLANES``) and the FP/DP plans (for reuse)."""
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    n = pos.shape[0]
    q0, qd0, goal, t_land = _inputs(n, params)
    results, plans = {}, {}
    for player in players:
        if player == "vhp":
            for y in Y_PLANES:
                pl, secs = _timed(
                    lambda y=y: vhp.plan_vhp(
                        q0, qd0, pos, vel, goal=goal, t_land=t_land, params=params, y_vhp=y, config=config
                    )
                )
                results[f"vhp_y{y}"] = {**evaluate(pl, pos, vel, params), "seconds": secs}
        else:
            pl, secs = _timed(
                lambda player=player: plan(
                    q0, qd0, pos, vel, player=player, goal=goal, t_land=t_land, params=params, config=config
                )
            )
            plans[player] = pl
            results[player] = {**evaluate(pl, pos, vel, params), "seconds": secs}
    return results, plans


def warmstart_effect(
    pos,
    vel,
    cold: dict,
    *,
    library_balls: int = 1000,
    shifts: Sequence[float] = (0.2, 0.4),
    k: int = 1,
    players: Sequence[str] = ("focused", "defensive"),
    seed: int = 11,
    config=None,
    params=None,
    save_dir: Path | None = None,
) -> dict:
    """Iterations and returns with a k-NN warm start versus cold (``cold``: the plans of ``table2``), the
    library as a player, and both under a shift of the test distribution's mean x (Fig. 7b)."""
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    n = pos.shape[0]
    q0, qd0, goal, t_land = _inputs(n, params)
    lib_pos, lib_vel = sample_balls(library_balls, seed, params=params)
    out: dict = {}
    for player in players:
        lib, build_s = _timed(
            lambda player=player: warmstart.build_library(
                lib_pos, lib_vel, jnp.asarray(Q_START), player=player, chunk=n, params=params,
                goal=targets.default_goal(params), t_land=0.6, config=config,
            )
        )  # fmt: skip
        if save_dir is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
            warmstart.save_library(lib, save_dir / f"library_{player}.npz")
        entry = {
            "library": {
                "balls": library_balls,
                "converged": int(np.sum(np.asarray(lib.status) == PlanStatus.CONVERGED)),
                "seconds": build_s,
            }
        }
        for shift in (0.0, *shifts):
            if shift == 0.0:
                tp, tv = pos, vel
            else:
                tp, tv = sample_balls(n, 5, shift=(shift, 0.0, 0.0), params=params)
            init = warmstart.knn_init(lib, tp, tv, q0, k=k)
            _, dist = warmstart.knn(lib, tp, tv, k=1)
            warm, secs = _timed(
                lambda tp=tp, tv=tv, init=init, player=player: plan(
                    q0, qd0, tp, tv, player=player, goal=goal, t_land=t_land, params=params, init=init, config=config
                )
            )
            row = {
                "nn_distance_median": float(np.median(np.asarray(dist))),
                "warm": {**evaluate(warm, tp, tv, params), "seconds": secs},
                "lookup": evaluate(init, tp, tv, params),
            }
            if shift == 0.0:
                row["cold"] = cold[player]
            else:
                pl, secs = _timed(
                    lambda tp=tp, tv=tv, player=player: plan(
                        q0, qd0, tp, tv, player=player, goal=goal, t_land=t_land, params=params, config=config
                    )
                )
                row["cold"] = {**evaluate(pl, tp, tv, params), "seconds": secs}
            entry[f"shift_x{shift:+.1f}"] = row
        out[player] = entry
    return out


def run(
    out: Path,
    balls: int = 200,
    *,
    seed: int = 3,
    players: Sequence[str] = ("vhp", "focused", "defensive"),
    library_balls: int = 1000,
    shifts: Sequence[float] = (0.2, 0.4),
    k: int = 1,
) -> dict:
    """Table 2 (returns per player) and, if ``library_balls`` > 0, the warm-start effect; table + JSON."""
    params = Params()
    config = PlannerConfig()
    pos, vel = sample_balls(balls, seed, params=params)
    results, plans = table2(pos, vel, players=players, config=config, params=params)
    record: dict = {
        "setting": {
            "mu_pos": MU_POS, "mu_vel": MU_VEL, "std": STD, "delay_s": 0.2, "q_start": Q_START,
            "goal": "centre of the opponent's court", "t_land": 0.6, "balls": balls, "seed": seed,
        },
        "published_of_50": PUBLISHED,
        "table2": results,
    }  # fmt: skip
    rows = [
        [name, f"{r['returned']}/{r['valid']}", r["return_rate_of_valid"], r["usable"], r["mean_iterations"],
         r["seconds"], PUBLISHED.get(name, "-")]
        for name, r in results.items()
    ]  # fmt: skip
    ws_players = [p for p in players if p in ("focused", "defensive")]
    if library_balls and ws_players:
        ws = warmstart_effect(
            pos, vel, results, library_balls=library_balls, shifts=shifts, players=ws_players, config=config,
            params=params, k=k, save_dir=out,
        )  # fmt: skip
        record["warmstart"] = ws
        for player, entry in ws.items():
            for key, row in entry.items():
                if not key.startswith("shift"):
                    continue
                for mode in ("cold", "warm", "lookup"):
                    r = row[mode]
                    rows.append(
                        [f"{player} {key} {mode}", f"{r['returned']}/{r['valid']}", r["return_rate_of_valid"],
                         r["usable"], r["mean_iterations"], r.get("seconds", "-"), f"nn {row['nn_distance_median']:.2f}"]
                    )  # fmt: skip
    report(
        "table2",
        ["player", "returned/valid", "rate", "usable plans", "mean iterations", "seconds", "published of 50 / note"],
        rows,
        record,
        out,
    )
    return record
