"""What the Focused and Defensive Players' cold solves spend their iterations on (not a test).

Two modes, on the latency section's gun balls (``ttjax bench plan``: ball i from gun side i mod 3, seed 1 + i,
the arm in that side's MPI posture, no ``init``):

* ``count``: plan the balls as one cold batch and print the iteration statistics (median, mean, the latency
  section's histogram, statuses), quickly, to screen solver settings (``--set field=value`` on
  ``PlannerConfig().solver``; the per-ball iterations are those of the single-ball planner up to rounding);
* ``trace``: for a few balls, step ``ttjax.optim.iteration.step`` one jitted call at a time (via
  ``constrained.run(..., steps=1)``) and print per iteration: f, max|h|, max g⁺, the stationarity of L_A, ρ, the
  radius, the step length over the radius (``<``: interior, a Newton step; ``=``: on the boundary), whether
  it was accepted, whether the multipliers were updated (``U``: first-order update, the inner counter
  restarted; ``N``: the Newton-step multipliers λ + ρ(c + Js)) and refresh steps (``R``: k = 0 or a stale
  re-evaluation).

    python benchmarks/solver_trace.py count --player focused --balls 60 [--set penalty=100 ...]
    python benchmarks/solver_trace.py trace --player defensive --balls 0,5,7
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from ttjax.bench.plan import gun_batch  # noqa: E402
from ttjax.constants import GUN_SIDES, INIT_POSTURES  # noqa: E402
from ttjax.optim import constrained  # noqa: E402
from ttjax.params import Params  # noqa: E402
from ttjax.planning import pipeline, targets  # noqa: E402
from ttjax.planning import strike as strikemod  # noqa: E402
from ttjax.planning.planner import plan  # noqa: E402
from ttjax.planning.types import PlannerConfig, PlanStatus, StrikeRequest  # noqa: E402


def config_with(settings: list[str]) -> PlannerConfig:
    """``PlannerConfig()`` with ``field=value`` overrides of its solver settings (or of its own fields)."""
    base = PlannerConfig()
    kw, own = {}, {}
    for item in settings:
        name, value = item.split("=", 1)
        target = kw if hasattr(base.solver, name) else own
        kind = type(getattr(base.solver if target is kw else base, name))
        target[name] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(value)
    return dataclasses.replace(base, solver=dataclasses.replace(base.solver, **kw), **own)


def balls(n: int, seed: int = 1):
    """The latency section's balls 0..n−1, stacked (q0, qd0, pos, vel, spin, goal, t_land, params, q_rest)."""
    params = Params()
    cache = Path(f"/tmp/solver_trace_balls_{n}_{seed}.npz")  # gun_batch compiles its prediction per call
    if not cache.exists():
        rows = [gun_batch(GUN_SIDES[i % 3], 1, seed + i, params=params) for i in range(n)]
        np.savez(cache, **{k: np.concatenate([r[j] for r in rows]) for j, k in enumerate(("pos", "vel", "spin"))})
    data = np.load(cache)
    pos, vel, spin = (jnp.asarray(data[k]) for k in ("pos", "vel", "spin"))
    q0 = jnp.asarray([INIT_POSTURES[GUN_SIDES[i % 3]] for i in range(n)], pos.dtype)
    goal = jnp.broadcast_to(targets.default_goal(params).astype(pos.dtype), (n, 3))
    return (q0, jnp.zeros_like(q0), pos, vel, spin, goal, jnp.full((n,), 0.6, pos.dtype)), params, q0


def count(player: str, n: int, config: PlannerConfig) -> dict:
    (q0, qd0, pos, vel, spin, goal, t_land), params, q_rest = balls(n)
    out = plan(
        q0, qd0, pos, vel, player=player, spin=spin, goal=goal, t_land=t_land, q_rest=q_rest, params=params,
        config=config,
    )  # fmt: skip
    it = np.asarray(out.iterations)
    request = StrikeRequest(q0, qd0, pos, vel, spin, goal, t_land, q_rest)
    prep = jax.jit(jax.vmap(lambda r: pipeline.prepare(r, params, config)))(request)
    t0, t_lo, t_hi = np.asarray(prep.x0[:, 14]), np.asarray(prep.problem.t_lo), np.asarray(prep.problem.t_hi)
    t_star = np.asarray(out.T)
    st = np.asarray(out.status)
    edges = [0, 10, 20, 40, 80, 160, 10**6]
    hist, _ = np.histogram(it, bins=edges)
    return {
        "median": float(np.median(it)),
        "mean": float(np.mean(it)),
        "hist": {f"{a}-{b - 1}": int(h) for a, b, h in zip(edges[:-1], edges[1:], hist, strict=True)},
        "status": {PlanStatus(k).name.lower(): int((st == k).sum()) for k in PlanStatus if (st == k).any()},
        "iterations": it.tolist(),
        "T at t_hi": int(np.sum(np.isclose(t_star, t_hi, atol=1e-6))),
        "T at t_lo": int(np.sum(np.isclose(t_star, t_lo, atol=1e-6))),
        "t_hi - T0 (median)": float(np.median(t_hi - t0)),
        "|T - T0| (median)": float(np.median(np.abs(t_star - t0))),
    }


def trace(player: str, index: int, config: PlannerConfig, max_steps: int) -> None:
    (q0, qd0, pos, vel, spin, goal, t_land), params, q_rest = balls(index + 1)
    i = index
    request = StrikeRequest(q0[i], qd0[i], pos[i], vel[i], spin[i], goal[i], t_land[i], q_rest[i])
    prep = jax.jit(lambda r: pipeline.prepare(r, params, config))(request)
    call = pipeline.solver_call(player, config)
    fns = dict(eq=call.eq, ineq=call.ineq, residuals=call.residuals)
    bounds = strikemod.bounds(prep.problem)
    state = constrained.init(
        call.objective, prep.x0, prep.problem, **fns, bounds=bounds, config=call.config, valid=prep.valid
    )
    one = jax.jit(
        lambda s: constrained.run(
            call.objective, s, **fns, lagrangian_hessian=call.lagrangian_hessian, config=call.config, steps=1
        )
    )
    print(f"# {player} ball {i} ({GUN_SIDES[i % 3]}): valid {bool(prep.valid)}, T0 {float(prep.x0[14]):.4f} "
          f"in [{float(prep.problem.t_lo):.4f}, {float(prep.problem.t_hi):.4f}]")  # fmt: skip
    tally = {"rejected": 0, "refresh": 0, "boundary": 0, "interior": 0, "update": 0, "newton_mult": 0}
    print(f"{'k':>3} {'f':>10} {'|h|':>9} {'g+':>9} {'stat':>9} {'rho':>8} {'radius':>8} {'|s|/r':>6} acc mult  T")
    for _ in range(max_steps):
        before = state.iterate
        state = one(state)
        it = state.iterate
        p = it.point
        s = np.asarray(p.x - before.point.x)
        s_norm = float(np.linalg.norm(s))
        refresh = bool(before.k == 0) or bool(before.stale)
        accepted = s_norm > 0.0
        reset = int(it.inner) == 0 and not refresh and int(before.inner) > 0
        lam_moved = bool(jnp.any(it.lam != before.lam)) or bool(jnp.any(it.mu != before.mu))
        mult = "R" if refresh else ("U" if reset else ("N" if lam_moved else "-"))
        ratio = s_norm / float(before.radius)
        if before.k > 0:
            tally["refresh"] += refresh
            tally["rejected"] += (not accepted) and not refresh
            tally["boundary"] += accepted and ratio >= 0.99
            tally["interior"] += accepted and ratio < 0.99
            tally["update"] += mult == "U"
            tally["newton_mult"] += mult == "N"
        print(
            f"{int(before.k):>3} {float(p.f):>10.4f} {float(jnp.max(jnp.abs(p.h))):>9.2e} "
            f"{float(jnp.maximum(jnp.max(p.g), 0.0)):>9.2e} {float(it.stat):>9.2e} {float(it.rho):>8.1e} "
            f"{float(it.radius):>8.2e} {ratio:>6.2f} {'y' if accepted else 'n':>3} {mult:>4}  {float(p.x[14]):.4f}"
        )
        if bool(it.done) or int(it.k) > call.config.max_iterations:
            break
    sol = constrained.result(state, call.config)
    print(f"# status {constrained.Status(int(sol.status)).name}, iterations {int(sol.iterations)}; {tally}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("count", "trace"))
    ap.add_argument("--player", default="focused")
    ap.add_argument("--balls", default="60", help="count: how many; trace: comma-separated indices")
    ap.add_argument("--set", nargs="*", default=[], help="SolverConfig overrides field=value")
    ap.add_argument("--max-steps", type=int, default=200)
    args = ap.parse_args(argv)
    config = config_with(args.set)
    if args.mode == "count":
        for player in args.player.split(","):
            r = count(player, int(args.balls), config)
            print(player, args.set, "median", r["median"], "mean", round(r["mean"], 2), r["hist"], r["status"])
            print("  per ball:", r.pop("iterations"))
            print("  ", {k: v for k, v in r.items() if k.startswith(("T", "t", "|"))})
    else:
        for index in (int(b) for b in args.balls.split(",")):
            trace(args.player, index, config, args.max_steps)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
