"""The Defensive Player's task margins on the true state: verified returns, landings and effort against the FP.

    python benchmarks/defensive_margins.py [BALLS] [MARGINS ...]

BALLS (default 30) balls per gun side from ``ttjax bench plan``'s success protocol (``gun_batch`` seed 3, the
true ball 0.2 s after launch, the arm in the gun's posture), planned once by the Defensive Player under each
MARGINS triple "edge,net_line,clearance" in m (default "0.2,0.2,0.05" and "0.2,0.6,0.15": before and after
docs/players.md#defensive-player's margins) and by the Focused Player, then verified (``verify_plan``).
The margins enter the solve as data (``StrikeProblem.margins``), so every triple shares one compiled
program. Prints per triple: valid balls returned, plan statuses, the landing's distance behind the net line
and the net crossing's clearance above the net's top + r_B (median, min), m, and the effort ∫q̈ᵀq̈ of strike
and return ([K18] (29–30)), rad²/s³: median, and on how many balls (usable for both) it is below the FP's.
"""

from __future__ import annotations

import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ttjax.bench.plan import gun_batch  # noqa: E402
from ttjax.constants import GUN_SIDES, INIT_POSTURES  # noqa: E402
from ttjax.params import Params  # noqa: E402
from ttjax.planning import pipeline, targets, trajectory  # noqa: E402
from ttjax.planning.types import PlannerConfig, PlanStatus, StrikeRequest  # noqa: E402
from ttjax.planning.verify import Outcome, verify_plan  # noqa: E402

P = Params()
CONFIG = PlannerConfig()


@jax.jit
def _defensive(request: StrikeRequest, margins: jax.Array):
    def one(r):
        prep = pipeline.prepare(r, P, CONFIG)
        prep = prep._replace(problem=prep.problem._replace(margins=margins))
        return pipeline.solve_prepared(prep, "defensive", CONFIG)

    return jax.vmap(one)(request)


@jax.jit
def _focused(request: StrikeRequest):
    return jax.vmap(lambda r: pipeline.plan_one(r, P, CONFIG, player="focused"))(request)


def _effort(plan) -> np.ndarray:
    strike, ret = plan.segments()
    return np.asarray(trajectory.cost(strike) + trajectory.cost(ret))


def _requests(n: int):
    out = []
    for side in GUN_SIDES:
        pos, vel, w = gun_batch(side, n, 3)
        q0 = jnp.broadcast_to(jnp.asarray(INIT_POSTURES[side], pos.dtype), (n, 7))
        goal = jnp.broadcast_to(targets.default_goal(P).astype(pos.dtype), (n, 3))
        request = StrikeRequest(q0, jnp.zeros((n, 7)), pos, vel, w, goal, jnp.full((n,), CONFIG.t_land), q0)
        out.append((request, pos, vel, w))
    return out


def main(n: int, triples: list[tuple[float, float, float]]) -> None:
    t, r_b = P.table, P.ball.ball_radius
    requests = _requests(n)
    focused = [_focused(req) for req, *_ in requests]
    for m in triples:
        valid = returned = below = both = 0
        behind, clear, effort, status = [], [], [], []
        for (req, pos, vel, w), fp in zip(requests, focused, strict=True):
            dp = _defensive(req, jnp.asarray(m, jnp.float64))
            ver = verify_plan(dp, pos, vel, w, P)
            oc, ok = np.asarray(ver.outcome), np.asarray(dp.ok)
            ret = ok & (oc == Outcome.RETURNED)
            valid += int((oc != Outcome.NOT_VALID).sum())
            returned += int(ret.sum())
            behind.append(t.y_net - np.asarray(ver.landing)[ret, 1])
            clear.append(np.asarray(ver.net_height)[ret] - t.net_height - r_b)
            effort.append(_effort(dp)[ret])
            status.append(np.asarray(dp.status)[oc != Outcome.NOT_VALID])
            usable = ok & np.asarray(fp.ok)
            below += int((_effort(dp)[usable] < _effort(fp)[usable]).sum())
            both += int(usable.sum())
        behind, clear, effort, status = map(np.concatenate, (behind, clear, effort, status))
        counts = {PlanStatus(k).name.lower(): int((status == k).sum()) for k in np.unique(status)}
        print(
            f"margins {m} m: returned {returned}/{valid} valid, statuses {counts}; behind the net line median "
            f"{np.median(behind):.3f} min {behind.min():.3f} m; clearance median {np.median(clear):.3f} min "
            f"{clear.min():.3f} m; effort median {np.median(effort):.1f} rad²/s³, below the FP's on {below}/{both}"
        )
    fp_effort = np.concatenate([_effort(fp)[np.asarray(fp.ok)] for fp in focused])
    print(f"Focused Player: effort median {np.median(fp_effort):.1f} rad²/s³ over {fp_effort.size} usable plans")


if __name__ == "__main__":
    args = sys.argv[1:]
    balls = int(args[0]) if args else 30
    given = args[1:] or ["0.2,0.2,0.05", "0.2,0.6,0.15"]
    try:
        parsed = [tuple(float(v) for v in a.split(",")) for a in given]
    except ValueError as e:
        raise SystemExit(f"defensive_margins: MARGINS: expected edge,net_line,clearance in m, got {given}: {e}") from e
    if any(len(m) != 3 for m in parsed):
        raise SystemExit(
            f"defensive_margins: MARGINS: expected three numbers each (edge,net_line,clearance), got {given}"
        )
    main(balls, parsed)
