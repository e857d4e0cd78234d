"""Solver iterations per planner call in the closed loop, re-plans warm-started from the current plan
(the loop's default) against cold re-plans, for the Focused and Defensive Players.

    python benchmarks/warmstart_loop.py [--players focused,defensive] [--trials 16] [--rate 25] [--variants ...]

Both variants see the same balls (three gun sides, 1 cm camera noise, "true" estimator, kinematic arm,
re-planning at ``--rate`` Hz). The cold variant is the same player with its ``init`` dropped. Every call is
logged per trial (first plan or re-plan, iterations, status); a batch call costs its slowest trial, so the
per-call maximum over the trials that want a plan is reported too, with the run's wall time.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", default="focused,defensive")
    ap.add_argument("--trials", type=int, default=16, help="balls per gun side")
    ap.add_argument("--rate", type=float, default=25.0)
    ap.add_argument(
        "--variants",
        default="warm,cold",
        help="warm: plan and multipliers (the loop's); x: the plan only (multipliers reset); cold: neither",
    )
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from ttjax import sim
    from ttjax.planning import planner
    from ttjax.planning.types import PlanStatus

    guns = ("left", "centre", "right")
    conds = sim.batch_conditions(
        [sim.make_conditions(gun=g, obs_noise=0.01, replan_rate=args.rate) for g in guns for _ in range(args.trials)]
    )
    n = len(conds.goal)
    keys = sim.trial_keys(0, n)
    out = {}
    for name in args.players.split(","):
        for variant in args.variants.split(","):
            log: list = []

            def record(replan, wanted, iterations, status, init_status, log=log):
                log.append((bool(replan), bool(wanted), int(iterations), int(status), int(init_status)))

            def player(
                q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params, init=None, variant=variant, name=name
            ):
                start = None if variant == "cold" else init
                if variant == "x" and init is not None:
                    start = init._replace(multipliers=jax.tree.map(jnp.zeros_like, init.multipliers))
                p = planner.plan(
                    q0,
                    qd0,
                    ball_pos,
                    ball_vel,
                    player=name,
                    spin=spin,
                    goal=goal,
                    t_land=t_land,
                    params=params,
                    init=start,
                )
                if init is not None:  # (None: the loop sizing its placeholder plan)
                    replan = init.status != PlanStatus.INVALID_BALL
                    wanted = jnp.all(jnp.isfinite(ball_pos))
                    jax.debug.callback(record, replan, wanted, p.iterations, p.status, init.status)
                return p

            f = sim.make_simulator(sim.SimConfig(player=player))
            exe = f.lower(keys, conds).compile()
            t0 = time.perf_counter()
            res, _ = exe(keys, conds)
            jax.block_until_ready(res)
            wall = time.perf_counter() - t0
            rec = np.array(log, dtype=np.int64).reshape(-1, n, 5)  # (calls, trials, fields), in call order
            replan, wanted, its = rec[..., 0].astype(bool), rec[..., 1].astype(bool), rec[..., 2]
            first = wanted & ~replan
            again = wanted & replan
            per_call_max = np.where(wanted, its, 0).max(axis=1)
            from_converged = again & (rec[..., 4] == PlanStatus.CONVERGED)
            row = {
                "player": name,
                "variant": variant,
                "batch_calls": int(rec.shape[0]),
                "first_plans": int(first.sum()),
                "first_mean_iterations": float(its[first].mean()),
                "replans": int(again.sum()),
                "replan_mean_iterations": float(its[again].mean()),
                "replan_median_iterations": float(np.median(its[again])),
                "replan_p90_iterations": float(np.percentile(its[again], 90)),
                "replans_from_converged": int(from_converged.sum()),
                "their_mean_iterations": float(its[from_converged].mean()),
                "replans_from_max_iterations": int((again & ~from_converged).sum()),
                "their_mean_iterations_": float(its[again & ~from_converged].mean()),
                "replan_statuses": np.bincount(rec[..., 3][again], minlength=4).tolist(),
                "per_call_max_iterations_sum": int(per_call_max.sum()),
                "returned": int(np.sum(np.asarray(res.outcome) == sim.Outcome.RETURNED)),
                "trials": n,
                "run_wall_s": wall,
            }
            out[f"{name}-{variant}"] = row
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
