"""Latency and iteration counts of ``ttjax.optim.constrained`` on a strike-like problem (not a test).

The problem has the shape of the Focused Player's ([K18] §4.1): x = (q_f, q̇_f, T), 15 variables; 9 racket
equalities (position on a moving ball path, normal, velocity: 31–33); 28 joint-limit inequalities over the
strike (38–40); box bounds; the acceleration cost (30) of strike and return. Targets come from a random
reachable hitting state, so every instance is feasible.

    python benchmarks/bench_solve.py [--balls 200] [--repeat 200] [--float32]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.optim import constrained
from ttjax.params import WAMParams
from ttjax.physics import kinematics
from ttjax.planning import limits, trajectory

WAM = WAMParams()
Q0 = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])  # centre posture of the MPI tests


def problem_data(rng: np.random.Generator, dtype) -> dict:
    q_hit = np.asarray(Q0) + rng.uniform(-0.4, 0.4, 7)
    qd_hit = rng.uniform(-1.5, 1.5, 7)
    T_hit = rng.uniform(0.35, 0.6)
    pos, rot = kinematics.racket_pose(jnp.asarray(q_hit), WAM)
    vel = kinematics.racket_jacobian(jnp.asarray(q_hit), WAM) @ qd_hit
    ball_vel = np.array([0.0, 4.0, 0.5]) + rng.normal(0, 0.3, 3)
    return {
        "ball0": jnp.asarray(pos - ball_vel * T_hit, dtype),  # ball path b(T) = ball0 + ball_vel T
        "ball_vel": jnp.asarray(ball_vel, dtype),
        "normal": jnp.asarray(kinematics.racket_normal(rot), dtype),
        "vel": jnp.asarray(vel, dtype),
    }


def split(x):
    return x[:7], x[7:14], x[14]


def segments(x):
    q_f, qd_f, T = split(x)
    return trajectory.strike_and_return(Q0.astype(x.dtype), jnp.zeros(7, x.dtype), q_f, qd_f, T)


def objective(x, d):
    strike, ret = segments(x)
    return 1e-3 * (trajectory.cost(strike) + trajectory.cost(ret))


def equalities(x, d):
    q_f, qd_f, T = split(x)
    pos, rot = kinematics.racket_pose(q_f, WAM)
    vel = kinematics.racket_jacobian(q_f, WAM) @ qd_f
    b = d["ball0"] + d["ball_vel"] * T
    return jnp.concatenate([pos - b, 0.3 * (kinematics.racket_normal(rot) - d["normal"]), 0.1 * (vel - d["vel"])])


def inequalities(x, d):
    strike, _ = segments(x)
    m = limits.limit_margins(strike, WAM)
    return jnp.concatenate([m.q_lower, m.q_upper, m.qd / jnp.asarray(WAM.qd_max), m.qdd / jnp.asarray(WAM.qdd_max)])


def bounds(dtype):
    lo = jnp.concatenate([jnp.asarray(WAM.q_min), -jnp.asarray(WAM.qd_max), jnp.array([0.2])]).astype(dtype)
    hi = jnp.concatenate([jnp.asarray(WAM.q_max), jnp.asarray(WAM.qd_max), jnp.array([1.0])]).astype(dtype)
    return lo, hi


def x_init(dtype):
    return jnp.concatenate([Q0, jnp.zeros(7), jnp.array([0.5])]).astype(dtype)


def make_solver(config: constrained.SolverConfig, dtype):
    lo, hi = bounds(dtype)

    def one(x0, d, multipliers=None):
        return constrained.solve(
            objective,
            x0,
            d,
            eq=equalities,
            ineq=inequalities,
            bounds=(lo, hi),
            config=config,
            multipliers=multipliers,
        )

    return one


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--balls", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--float32", action="store_true")
    parser.add_argument("--batch", type=int, nargs="*", default=[], help="also time vmapped batches of these sizes")
    args = parser.parse_args()
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_default_matmul_precision", "highest")  # no TF32 on GPUs
    dtype = jnp.float32 if args.float32 else jnp.float64
    config = (
        constrained.SolverConfig()
        if not args.float32
        else constrained.SolverConfig(grad_tol=1e-3, feasibility_tol=1e-5)
    )
    rng = np.random.default_rng(0)
    data = [problem_data(rng, dtype) for _ in range(args.balls)]
    x0 = x_init(dtype)
    one = jax.jit(make_solver(config, dtype))

    t = time.perf_counter()
    jax.block_until_ready(one(x0, data[0]))
    print(f"device {jax.devices()[0]}, dtype {jnp.dtype(dtype).name}; compile {time.perf_counter() - t:.1f} s")

    sols = [one(x0, d) for d in data]
    status = np.array([int(s.status) for s in sols])
    iters = np.array([int(s.iterations) for s in sols])
    print(
        f"{args.balls} cold solves: status counts {np.bincount(status, minlength=4).tolist()} "
        f"(converged, max_it, infeasible, invalid); iterations mean {iters.mean():.1f}, "
        f"median {np.median(iters):.0f}, max {iters.max()}"
    )
    warm = [one(s.x, d, s.multipliers) for s, d in zip(sols, data, strict=True)]
    print(f"re-solve from the solution: iterations mean {np.mean([int(w.iterations) for w in warm]):.2f}")
    # Online correction: the ball estimate moves by 1 cm, warm start from the previous solution.
    shifted = [dict(d, ball0=d["ball0"] + jnp.asarray([0.01, 0.0, -0.005], dtype)) for d in data]
    cold2 = [one(x0, d) for d in shifted]
    warm2 = [one(s.x, d, s.multipliers) for s, d in zip(sols, shifted, strict=True)]
    print(
        f"1 cm correction: cold iterations mean {np.mean([int(s.iterations) for s in cold2]):.1f}, "
        f"warm {np.mean([int(s.iterations) for s in warm2]):.1f} "
        f"(converged {sum(int(s.status) == 0 for s in warm2)}/{len(warm2)})"
    )

    times = []
    for i in range(args.repeat):
        d = data[i % len(data)]
        t = time.perf_counter()
        jax.block_until_ready(one(x0, d))
        times.append(time.perf_counter() - t)
    times = np.array(times) * 1e3
    print(
        f"single-ball latency (jit warm, cold start): median {np.median(times):.2f} ms, "
        f"p90 {np.percentile(times, 90):.2f} ms, min {times.min():.2f} ms"
    )
    per_iter = np.median(times) / np.mean(iters)
    print(f"  ≈ {per_iter * 1e3:.0f} µs per iteration (median latency / mean iterations)")
    times = []
    for i in range(args.repeat):
        s, d = sols[i % len(sols)], shifted[i % len(shifted)]
        t = time.perf_counter()
        jax.block_until_ready(one(s.x, d, s.multipliers))
        times.append(time.perf_counter() - t)
    times = np.array(times) * 1e3
    print(f"single-ball latency (warm start, 1 cm correction): median {np.median(times):.2f} ms")

    for size in args.batch:
        keys = data * (size // len(data) + 1)
        batch = jax.tree.map(lambda *v: jnp.stack(v), *keys[:size])
        run = jax.jit(jax.vmap(one, in_axes=(None, 0)))
        t = time.perf_counter()
        out = jax.block_until_ready(run(x0, batch))
        compile_s = time.perf_counter() - t
        reps = 5
        t = time.perf_counter()
        for _ in range(reps):
            out = jax.block_until_ready(run(x0, batch))
        dt = (time.perf_counter() - t) / reps
        print(
            f"batch of {size}: {dt * 1e3:.1f} ms ({compile_s:.0f} s compile), {size / dt:.3g} solves/s, "
            f"converged {int(jnp.sum(out.status == 0))}/{size}, iterations max {int(out.iterations.max())}"
        )


if __name__ == "__main__":
    main()
