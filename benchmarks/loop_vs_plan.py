"""Closed loop versus planner: the outcomes of issue #17, ball by ball.

For each player, ``n`` centre-gun balls (std 0.05, no spin, centre posture, seed 7) run through the closed
loop (kinematic arm, "true" estimator, plan once); each ball's first plan is then re-made by the planner
alone (``ttjax.plan`` / ``plan_vhp``) from the same instant and ball state and executed by
``ttjax.planning.verify.verify_plan``. Prints the loop's outcome table and the ball-by-ball agreement.

    PYTHONPATH=. python benchmarks/loop_vs_plan.py --n 30 --players focused,defensive,vhp@-0.6
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from ttjax import sim  # noqa: E402
from ttjax.planning.types import StrikeRequest  # noqa: E402
from ttjax.planning.verify import verify_plan  # noqa: E402
from ttjax.sim.outcome import Outcome  # noqa: E402
from ttjax.sim.players import get_player, plan_trial  # noqa: E402


def run(player: str, n: int, seed: int):
    cfg = sim.SimConfig(player=player, estimator="true", kinematic=True)
    conds = sim.batch_conditions([sim.make_conditions(gun="centre", posture="centre", replan_rate=0.0)] * n)
    t0 = time.perf_counter()
    res, trace = sim.make_simulator(cfg, record=True)(sim.trial_keys(seed, n), conds)
    jax.block_until_ready(res)
    t_loop = time.perf_counter() - t0
    # the ball at the loop's planning instant: trace[i] is the state after tick i, i.e. at time (i + 1) dt
    has = np.isfinite(np.asarray(res.first_plan_time))
    k = np.round(np.where(has, np.asarray(res.first_plan_time), 0.2) / cfg.dt).astype(int)
    idx = np.clip(k - 1, 0, trace.ball_pos.shape[0] - 1)
    rows = np.arange(n)
    pos = np.asarray(trace.ball_pos)[idx, rows]
    vel = np.asarray(trace.ball_vel)[idx, rows]
    q0 = np.asarray(conds.q_init)
    qd0 = np.zeros_like(q0)
    request = StrikeRequest(q0, qd0, pos, vel, conds.model_spin, conds.goal, conds.t_land, conds.q_init)
    plan = jax.vmap(lambda r, p: plan_trial(get_player(player), r, p))(request, conds.model)
    ver = verify_plan(plan, pos, vel, np.asarray(conds.spin), sim.make_conditions().sim)
    return res, plan, ver, has, t_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--players", default="focused,defensive,vhp@-0.6")
    args = ap.parse_args()
    names = [o.name.lower() for o in Outcome]
    print("| player | returned | out | net | missed | invalid | limit violations | plan-alone agrees | loop s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for player in args.players.split(","):
        res, plan, ver, has, t_loop = run(player, args.n, args.seed)
        out = np.asarray(res.outcome)
        vo = np.asarray(ver.outcome)
        agree = int(np.sum((out == vo) & has))
        c = {nm: int(np.sum(out == o.value)) for nm, o in zip(names, Outcome, strict=True)}
        print(
            f"| {player} | {c['returned']} / {args.n} | {c['out']} | {c['net']} | {c['missed']} | {c['invalid']} | "
            f"{int(np.sum(np.asarray(res.limit_violation)))} | {agree} / {int(has.sum())} | {t_loop:.0f} |"
        )
        for i in np.nonzero((out != vo) | ~has)[0]:
            print(
                f"    ball {i}: loop {names[out[i]]} (calls {int(res.n_plan_calls[i])}, plan at "
                f"{float(res.first_plan_time[i]):.3f} s, T {float(res.plan_T[i]):.3f}, hit {float(res.hit_time[i]):.3f}, "
                f"offset {float(res.hit_offset[i]):.4f}); plan alone {names[vo[i]]} "
                f"(status {int(plan.status[i])}, T {float(plan.T[i]):.3f}, hit {float(ver.hit_time[i]):.3f}, "
                f"offset {float(ver.offset[i]):.4f})"
            )


if __name__ == "__main__":
    main()
