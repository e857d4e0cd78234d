"""Small dense linear solves written in plain array ops, for the fixed-size systems inside iterative solvers.

``jnp.linalg.solve`` on the CPU is a pivoted LU (a LAPACK call) followed by two triangular solves and a
permutation: heavy to compile and, for a 3×3 or 7×7 system inside a loop, mostly call overhead. The systems
here are symmetric positive definite (damped Gauss–Newton normal equations of ``ttjax.planning.ik``) or close to a
multiple of the identity (the Jacobians of the BVP (21) in ``ttjax.planning.targets``), for which elimination without
pivoting is stable, so a statically unrolled Gauss–Jordan elimination does: a few elementwise ops per
column that XLA fuses, batched over any leading dimensions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["solve_unpivoted"]


def solve_unpivoted(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b by Gauss–Jordan elimination without pivoting.

    Only for matrices whose leading principal minors are well away from zero: symmetric positive definite
    or diagonally dominant ones (there it is as accurate as a pivoted LU).

    Args:
      a: (..., n, n), n static and small (it is unrolled); b: (..., n).
    Returns:
      x, (..., n).
    """
    n = a.shape[-1]
    m = jnp.concatenate([a, b[..., None]], axis=-1)  # (..., n, n + 1)
    rows = jnp.arange(n)[:, None]
    for k in range(n):
        pivot_row = m[..., k, :] / m[..., k, k : k + 1]  # (..., n + 1)
        eliminated = m - m[..., :, k : k + 1] * pivot_row[..., None, :]
        m = jnp.where(rows == k, pivot_row[..., None, :], eliminated)
    return m[..., -1]
