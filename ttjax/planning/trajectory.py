"""Joint-space cubic strikes and returns of [K18] §4 (eqs. 7–8, 36–37) and their acceleration cost (29–30).

A strike of [K18] §4 is one cubic per joint from the current state (q₀, q̇₀) to the hitting state (q_f, q̇_f)
in time T (eqs. 7–8); the return to a rest posture is the same cubic with the ends swapped, from (q_f, q̇_f)
to (q_rest, 0) in T_rest (eqs. 36–37). The planners need, for each cubic, its acceleration cost (29–30)
(here) and its extreme positions, speeds and accelerations over the whole segment (38–40) to keep the arm
inside its limits (``ttjax.planning.limits``); all of these are closed-form and differentiable, so they can
be constraints of a Newton-type solver (``ttjax.optim.constrained``), which differentiates them twice.
[M11]'s quintic stages (7–9) are ``ttjax.planning.quintic``.

Conventions: joint vectors have shape (..., 7) (any number of joints works; the last axis is the joint axis),
durations and times have the batch shape (...). Units: rad, rad/s, rad/s², s. Everything is a pure function
of pytrees (``Cubic`` is a NamedTuple), so ``jit``, ``vmap`` and ``grad`` apply directly.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = [
    "Cubic",
    "cubic",
    "evaluate",
    "strike_and_return",
    "evaluate_strike_and_return",
    "evaluate_held_strike_and_return",
    "cost",
]


# Cubic strike and return ([K18] eqs. 7–8, 36–37) -----------------------------------------------------


class Cubic(NamedTuple):
    """One cubic per joint, q(t) = a3 t³ + a2 t² + a1 t + a0 on t ∈ [0, T] ([K18] eq. 7).

    Attributes:
      a3, a2, a1, a0: coefficients, shape (..., n_joints); units rad/s³, rad/s², rad/s, rad.
      T: duration of the segment, shape (...), s.
    """

    a3: jax.Array
    a2: jax.Array
    a1: jax.Array
    a0: jax.Array
    T: jax.Array


def cubic(q0: ArrayLike, qd0: ArrayLike, qf: ArrayLike, qdf: ArrayLike, T: ArrayLike) -> Cubic:
    """The cubic from (q0, qd0) at t = 0 to (qf, qdf) at t = T ([K18] eqs. 7–8).

    a3 = 2(q0 − qf)/T³ + (qd0 + qdf)/T², a2 = 3(qf − q0)/T² − (qdf + 2 qd0)/T, a1 = qd0, a0 = q0.

    Args:
      q0, qd0: start position (rad) and velocity (rad/s), shape (..., n).
      qf, qdf: end position and velocity, shape (..., n).
      T: duration, s, shape (...) broadcastable against the joint vectors' batch shape; must be positive.

    Returns:
      A ``Cubic`` whose leaves are broadcast to a common batch shape.
    """
    q0, qd0, qf, qdf = (jnp.asarray(v) for v in (q0, qd0, qf, qdf))
    T = jnp.asarray(T, dtype=jnp.result_type(q0, float))
    batch = jnp.broadcast_shapes(q0.shape[:-1], qd0.shape[:-1], qf.shape[:-1], qdf.shape[:-1], T.shape)
    Tj = T[..., None]
    a3 = 2.0 * (q0 - qf) / Tj**3 + (qd0 + qdf) / Tj**2
    a2 = 3.0 * (qf - q0) / Tj**2 - (qdf + 2.0 * qd0) / Tj
    shape = batch + (a3.shape[-1],)
    return Cubic(
        a3=jnp.broadcast_to(a3, shape),
        a2=jnp.broadcast_to(a2, shape),
        a1=jnp.broadcast_to(qd0, shape).astype(a3.dtype),
        a0=jnp.broadcast_to(q0, shape).astype(a3.dtype),
        T=jnp.broadcast_to(T, batch),
    )


def evaluate(c: Cubic, t: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration of the cubic at time t (not clamped to [0, T]).

    Args:
      c: the cubic, batch shape (...).
      t: time since the start of the segment, s; broadcasts against the batch shape (...) by the usual
        rules, e.g. t of shape (N,) with an unbatched cubic gives N samples; use t[:, None] for N samples of
        a cubic batched as (B,).

    Returns:
      (q, qd, qdd), each of shape broadcast(t.shape, batch) + (n,).
    """
    t = jnp.asarray(t)[..., None]
    q = ((c.a3 * t + c.a2) * t + c.a1) * t + c.a0
    qd = (3.0 * c.a3 * t + 2.0 * c.a2) * t + c.a1
    qdd = 6.0 * c.a3 * t + 2.0 * c.a2
    return q, qd, qdd


def strike_and_return(
    q0: ArrayLike,
    qd0: ArrayLike,
    qf: ArrayLike,
    qdf: ArrayLike,
    T: ArrayLike,
    q_rest: ArrayLike | None = None,
    T_rest: ArrayLike = 1.0,
) -> tuple[Cubic, Cubic]:
    """The strike (q0, qd0) → (qf, qdf) in T and the return (qf, qdf) → (q_rest, 0) in T_rest.

    [K18] eqs. 7–8 for the strike and 36–37 for the return, which is the same cubic with the ends swapped.

    Args:
      q0, qd0: state at the start of the strike, shape (..., n).
      qf, qdf: hitting state, shape (..., n).
      T: hitting time, s, shape (...).
      q_rest: rest posture to return to, shape (..., n); defaults to q0 (the arm goes back where it started).
      T_rest: duration of the return, s (1.0 s in [K18]).

    Returns:
      (strike, ret), two ``Cubic``; ret's time runs from 0 at the hit.
    """
    q_rest = q0 if q_rest is None else q_rest
    strike = cubic(q0, qd0, qf, qdf, T)
    ret = cubic(qf, qdf, q_rest, jnp.zeros_like(jnp.asarray(qdf)), T_rest)
    return strike, ret


def evaluate_strike_and_return(strike: Cubic, ret: Cubic, t: ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position, velocity and acceleration along the strike followed by the return, piecewise in time.

    t ∈ [0, T] follows the strike, t ∈ (T, T + T_rest] the return; after T + T_rest the arm holds the rest
    posture (q_rest, 0, 0) — exact, since the return ends at rest. Before 0 the strike is evaluated at t = 0.

    Args:
      strike, ret: from ``strike_and_return``, same batch shape (...).
      t: time since the start of the strike, s; broadcasts as in ``evaluate``.

    Returns:
      (q, qd, qdd), each of shape broadcast(t.shape, batch) + (n,).
    """
    t = jnp.asarray(t)
    T = strike.T
    s = evaluate(strike, jnp.clip(t, 0.0, T))
    r = evaluate(ret, jnp.clip(t - T, 0.0, ret.T))
    in_strike = (t <= T)[..., None]
    after = (t > T + ret.T)[..., None]
    q = jnp.where(in_strike, s[0], r[0])
    qd = jnp.where(in_strike, s[1], jnp.where(after, 0.0, r[1]))
    qdd = jnp.where(in_strike, s[2], jnp.where(after, 0.0, r[2]))
    return q, qd, qdd


def evaluate_held_strike_and_return(
    strike: Cubic, ret: Cubic, t_start: ArrayLike, t: ArrayLike
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The arm holding its start posture until ``t_start``, then the strike (of duration strike.T) and return.

    For 0 ≤ t < t_start the state is (q₀, 0, 0) with q₀ = strike.a0 — a hold, which is continuous with the
    strike only when the strike starts at rest (q̇₀ = 0); the players that plan a hold ensure that. From
    t_start on this is ``evaluate_strike_and_return`` at t − t_start. With t_start = 0 the values are those of
    ``evaluate_strike_and_return`` bit for bit (t − 0 = t, and no sample is held).

    Args:
      strike, ret: from ``strike_and_return``, same batch shape (...); strike.T is the strike's own duration.
      t_start: hold time before the strike begins, s, shape (...) (≥ 0).
      t: time since the start of the hold, s; broadcasts as in ``evaluate``.

    Returns:
      (q, qd, qdd), each of shape broadcast(t.shape, batch) + (n,).
    """
    t = jnp.asarray(t)
    q, qd, qdd = evaluate_strike_and_return(strike, ret, t - t_start)
    hold = ((t >= 0.0) & (t < t_start))[..., None]
    return jnp.where(hold, strike.a0, q), jnp.where(hold, 0.0, qd), jnp.where(hold, 0.0, qdd)


def cost(c: Cubic, R: ArrayLike | None = None) -> jax.Array:
    """Acceleration cost ∫₀ᵀ q̈ᵀ R q̈ dt of a cubic, in closed form ([K18] eqs. 29–30).

    With q̈ = 6 a3 t + 2 a2 the integral is exactly 12 T³ a3ᵀRa3 + 12 T² a3ᵀRa2 + 4 T a2ᵀRa2. [K18] (29)
    prints 3T³ a3ᵀRa3 + 3T² a3ᵀRa2 + T a2ᵀRa2, which is this value divided by 4 (the same minimiser, so
    the players of [K18] are unchanged). We return the exact integral so that the number has a meaning of
    its own (rad²/s³ for R = I) and can be checked by quadrature; divide by 4 to reproduce [K18]'s scale.

    Args:
      c: the cubic, batch shape (...).
      R: positive per-joint weights, shape (n,) or broadcastable to (..., n); default ones.

    Returns:
      The cost, shape (...).
    """
    R = jnp.ones(c.a3.shape[-1], c.a3.dtype) if R is None else jnp.asarray(R)
    T = c.T[..., None]
    per_joint = 12.0 * T**3 * c.a3**2 + 12.0 * T**2 * c.a3 * c.a2 + 4.0 * T * c.a2**2
    return jnp.sum(R * per_joint, axis=-1)
