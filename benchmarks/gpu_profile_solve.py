"""Where the time of a batched solve goes on an accelerator (not a test): components at several batch sizes.

python benchmarks/gpu_profile_solve.py [--float32] [--sizes 4096 32768]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def timed(fn, *args, reps: int = 5) -> float:
    jax.block_until_ready(fn(*args))
    t = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - t) / reps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--float32", action="store_true")
    parser.add_argument("--sizes", type=int, nargs="*", default=[4096, 32768])
    args = parser.parse_args()
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_default_matmul_precision", "highest")
    import bench_solve as B

    from ttjax.optim import constrained as S

    dtype = jnp.float32 if args.float32 else jnp.float64
    config = S.SolverConfig() if not args.float32 else S.SolverConfig(grad_tol=1e-3, feasibility_tol=1e-5)
    rng = np.random.default_rng(0)
    data = [B.problem_data(rng, dtype) for _ in range(64)]
    x0 = B.x_init(dtype)
    lo, hi = B.bounds(dtype)
    lam, mu, rho = jnp.zeros(9, dtype), jnp.zeros(28, dtype), jnp.asarray(1.0, dtype)
    for size in args.sizes:
        batch = jax.tree.map(lambda *v: jnp.stack(v), *(data * (size // 64 + 1))[:size])
        xs = jnp.broadcast_to(x0, (size, 15))

        def fc(x, d):
            return B.objective(x, d), B.equalities(x, d), B.inequalities(x, d)

        def derivatives(x, d):  # what an exact-Hessian iteration evaluates: ∇²(f + λᵀc_eq + μᵀc_in), Jacobians
            lagrangian = lambda y: B.objective(y, d) + lam @ B.equalities(y, d) + mu @ B.inequalities(y, d)
            return jax.hessian(lagrangian)(x), jax.jacfwd(lambda y: fc(y, d))(x), jax.grad(lagrangian)(x)

        ev = jax.jit(jax.vmap(derivatives))
        t_ev = timed(ev, xs, batch)
        hess_l, _, grad_l = ev(xs, batch)
        hess = hess_l + rho * jnp.eye(15, dtype=dtype)
        t_eigh = timed(jax.jit(jnp.linalg.eigh), hess)
        t_chol = timed(jax.jit(jnp.linalg.cholesky), hess + 10 * jnp.eye(15, dtype=dtype))

        def two_iterations(x, d):  # the first evaluates x0, the second evaluates and takes one step
            fns = dict(eq=B.equalities, ineq=B.inequalities)
            state = S.init(B.objective, x, d, **fns, bounds=(lo, hi), config=config)
            return S.result(S.run(B.objective, state, **fns, config=config, steps=2), config).x

        t_tr = timed(jax.jit(jax.vmap(two_iterations)), xs, batch) - t_ev
        t_fc = timed(jax.jit(jax.vmap(fc)), xs, batch)
        solve = jax.jit(
            jax.vmap(
                lambda x, d: S.solve(
                    B.objective, x, d, eq=B.equalities, ineq=B.inequalities, bounds=(lo, hi), config=config
                )
            )
        )
        t = time.perf_counter()
        sol = jax.block_until_ready(solve(xs, batch))
        t_compile = time.perf_counter() - t
        t_solve = timed(solve, xs, batch, reps=3)
        it = int(sol.iterations.max())
        print(
            f"{jnp.dtype(dtype).name} batch {size}: f,c {t_fc * 1e3:.2f} ms | evaluate {t_ev * 1e3:.2f} ms | "
            f"eigh {t_eigh * 1e3:.2f} ms | cholesky {t_chol * 1e3:.2f} ms | two iterations − evaluate {t_tr * 1e3:.2f} ms | "
            f"solve {t_solve * 1e3:.1f} ms ({it} iterations max, {t_solve / max(it, 1) * 1e3:.2f} ms each; "
            f"compile {t_compile:.0f} s) → {size / t_solve:.3g} solves/s; "
            f"converged {int(jnp.sum(sol.status == 0))}/{size}",
            flush=True,
        )


if __name__ == "__main__":
    main()
