"""Implicit plan gradients vs central differences of re-solved plans, for gun balls (docs/gradients.md).

    python benchmarks/gradients_check.py --player defensive --balls 2 [--out record.json]

For each ball of the centre gun (seeded draws), θ = ball velocity: the Jacobian of (q_f, q̇_f, T) by
``ttjax.planning.gradients`` and by central differences (step 1e-5) of plans re-solved with the solver's
tolerances at 1e-10, all in one compiled program; prints the relative error per column, the statuses and
the compile and run times. float64, CPU or GPU.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from ttjax.constants import GUN, GUN_STD, INIT_POSTURES  # noqa: E402
from ttjax.optim.constrained import SolverConfig  # noqa: E402
from ttjax.params import Params  # noqa: E402
from ttjax.planning import gradients  # noqa: E402
from ttjax.planning.types import PlannerConfig, StrikeRequest  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--player", default="defensive", choices=gradients.PLAYERS)
    ap.add_argument("--balls", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    config = PlannerConfig(
        solver=SolverConfig(max_iterations=150, grad_tol=1e-10, feasibility_tol=1e-10), defensive_iterations=400
    )
    params, q0 = Params(), jnp.asarray(INIT_POSTURES["centre"])
    rng = np.random.default_rng(a.seed)
    mean_pos, mean_vel = map(np.asarray, GUN["centre"])
    step = 1e-5

    def x_of(pos, vel):
        req = StrikeRequest(q0, jnp.zeros(7), pos, vel, jnp.zeros(3), params_goal, jnp.asarray(0.6), q0)
        plan = gradients.plan_one(req, params, config, player=a.player)
        x = jnp.concatenate([plan.q_f, plan.qd_f, plan.T[None]])
        return x, (x, plan.status)

    from ttjax.planning.targets import default_goal

    params_goal = default_goal(params)
    run = jax.jit(jax.vmap(jax.jacrev(x_of, argnums=1, has_aux=True)))
    records = []
    for b in range(a.balls):
        pos = mean_pos + GUN_STD * rng.normal(size=3)
        vel = mean_vel + GUN_STD * rng.normal(size=3)
        vels = np.concatenate([vel[None], vel + step * np.eye(3), vel - step * np.eye(3)])
        t0 = time.perf_counter()
        jac, (x, status) = jax.block_until_ready(run(np.broadcast_to(pos, (7, 3)), vels))
        elapsed = time.perf_counter() - t0
        fd = (np.asarray(x[1:4]) - np.asarray(x[4:7])).T / (2 * step)
        err = np.linalg.norm(np.asarray(jac[0]) - fd, axis=0) / np.linalg.norm(fd, axis=0)
        rec = {"ball": b, "status": np.asarray(status).tolist(), "rel_err": err.tolist(), "seconds": elapsed}
        records.append(rec)
        print(json.dumps(rec), flush=True)
    if a.out:
        meta = {"player": a.player, "machine": platform.node(), "backend": jax.default_backend()}
        with open(a.out, "w") as f:
            json.dump({"meta": meta, "balls": records}, f, indent=2)


if __name__ == "__main__":
    main()
