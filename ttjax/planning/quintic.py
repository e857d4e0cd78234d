"""[M11]'s quintic stages (eqs. 7–9): fifth-order polynomials that match position, velocity and acceleration
at the stage boundaries, and chains of them (the biomimetic player's four-stage movement,
``ttjax.planning.players.vhp_stages``).

Conventions as ``ttjax.planning.trajectory``: joint vectors (..., n), times (...); rad, rad/s, rad/s², s.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = ["Quintic", "QuinticChain", "quintic", "evaluate_quintic", "quintic_chain", "evaluate_chain"]


# Quintic stages ([M11] eqs. 7–9) ----------------------------------------------------------------------


class Quintic(NamedTuple):
    """One quintic per joint, q(τ) = Σ_k a[k] τ^k with τ ∈ [0, T] the time since the stage began.

    Attributes:
      a: coefficients, lowest power first, shape (..., 6, n); a[..., k, :] in rad/s^k.
      T: stage duration, shape (...), s.
    """

    a: jax.Array
    T: jax.Array


def quintic(
    q0: ArrayLike,
    qd0: ArrayLike,
    qdd0: ArrayLike,
    q1: ArrayLike,
    qd1: ArrayLike,
    qdd1: ArrayLike,
    T: ArrayLike,
) -> Quintic:
    """The quintic meeting position, velocity and acceleration at both ends of a stage ([M11] eqs. 7–9).

    [M11] writes the six boundary conditions as M(t_i, t_f) α = b in absolute time. In the stage's own time
    τ = t − t_i the system is triangular in (a0, a1, a2) and the remaining 3×3 block has the closed-form
    inverse used here (h = q1 − q0):
      a3 = (20h − (8 qd1 + 12 qd0) T − (3 qdd0 − qdd1) T²) / (2T³)
      a4 = (−30h + (14 qd1 + 16 qd0) T + (3 qdd0 − 2 qdd1) T²) / (2T⁴)
      a5 = (12h − 6 (qd1 + qd0) T + (qdd1 − qdd0) T²) / (2T⁵)
    which is the same polynomial, better conditioned (no powers of large absolute times).

    Args:
      q0, qd0, qdd0: state at the start of the stage, shape (..., n); rad, rad/s, rad/s².
      q1, qd1, qdd1: state at its end, shape (..., n).
      T: stage duration t_f − t_i, s, shape (...); positive.

    Returns:
      A ``Quintic`` with a of shape (..., 6, n) and T of shape (...).
    """
    q0, qd0, qdd0, q1, qd1, qdd1 = (jnp.asarray(v) for v in (q0, qd0, qdd0, q1, qd1, qdd1))
    T = jnp.asarray(T, dtype=jnp.result_type(q0, float))
    Tj = T[..., None]
    h = q1 - q0
    a3 = (20.0 * h - (8.0 * qd1 + 12.0 * qd0) * Tj - (3.0 * qdd0 - qdd1) * Tj**2) / (2.0 * Tj**3)
    a4 = (-30.0 * h + (14.0 * qd1 + 16.0 * qd0) * Tj + (3.0 * qdd0 - 2.0 * qdd1) * Tj**2) / (2.0 * Tj**4)
    a5 = (12.0 * h - 6.0 * (qd1 + qd0) * Tj + (qdd1 - qdd0) * Tj**2) / (2.0 * Tj**5)
    coeffs = jnp.broadcast_arrays(q0, qd0, 0.5 * qdd0, a3, a4, a5)
    a = jnp.stack(coeffs, axis=-2).astype(a3.dtype)
    return Quintic(a=a, T=jnp.broadcast_to(T, a.shape[:-2]))


def evaluate_quintic(p: Quintic, tau: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration of a quintic at stage time tau (not clamped to [0, T]).

    Args:
      p: the quintic, batch shape (...).
      tau: time since the stage began, s; broadcasts against (...) as in ``trajectory.evaluate``.

    Returns:
      (q, qd, qdd), each of shape broadcast(tau.shape, batch) + (n,).
    """
    tau = jnp.asarray(tau)[..., None]
    a = [p.a[..., k, :] for k in range(6)]
    q = a[5]
    for k in range(4, -1, -1):
        q = q * tau + a[k]
    qd = 5.0 * a[5]
    for k in range(4, 0, -1):
        qd = qd * tau + k * a[k]
    qdd = 20.0 * a[5]
    for k in range(4, 1, -1):
        qdd = qdd * tau + k * (k - 1) * a[k]
    return q, qd, qdd


class QuinticChain(NamedTuple):
    """Consecutive quintic stages, e.g. [M11]'s preparation, hitting and finishing stages.

    Attributes:
      stages: a ``Quintic`` with a leading stage axis: a of shape (m, ..., 6, n), T of shape (m, ...).
      times: knot times t_0 < t_1 < … < t_m, shape (m + 1, ...), s; stage k spans [t_k, t_{k+1}].
    """

    stages: Quintic
    times: jax.Array


def quintic_chain(q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, times: ArrayLike) -> QuinticChain:
    """Quintic stages through m + 1 waypoints, continuous in position, velocity and acceleration ([M11] 7–9).

    Args:
      q, qd, qdd: waypoint states, shape (m + 1, ..., n); rad, rad/s, rad/s².
      times: waypoint times, strictly increasing along the first axis, shape (m + 1, ...), s.

    Returns:
      A ``QuinticChain`` of m stages.
    """
    q, qd, qdd, times = (jnp.asarray(v) for v in (q, qd, qdd, times))
    stages = quintic(q[:-1], qd[:-1], qdd[:-1], q[1:], qd[1:], qdd[1:], times[1:] - times[:-1])
    return QuinticChain(stages=stages, times=times)


def evaluate_chain(chain: QuinticChain, t: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration along a chain of quintic stages at absolute time t.

    Stage k is used on [t_k, t_{k+1}); t is clamped to [t_0, t_m], so outside the chain the state of the
    nearest end is returned (including its velocity and acceleration).

    Args:
      chain: from ``quintic_chain``, batch shape (...).
      t: absolute time, s; broadcasts against (...) as in ``trajectory.evaluate``.

    Returns:
      (q, qd, qdd), each of shape broadcast(t.shape, batch) + (n,).
    """
    times = chain.times
    t = jnp.clip(jnp.asarray(t), times[0], times[-1])
    m = times.shape[0] - 1
    stage = jnp.sum(jnp.stack([t >= times[k] for k in range(1, m)] or [jnp.zeros_like(t, bool)]), axis=0)
    out = None
    for k in range(m):
        p = jax.tree_util.tree_map(lambda leaf, k=k: leaf[k], chain.stages)
        vals = evaluate_quintic(p, t - times[k])
        sel = (stage == k)[..., None]
        out = vals if out is None else tuple(jnp.where(sel, v, o) for v, o in zip(vals, out, strict=True))
    return out
