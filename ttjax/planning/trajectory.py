"""Joint-space polynomial trajectories: [K18] cubic strikes and returns, [M11] quintic stages.

A strike of [K18] §4 is one cubic per joint from the current state (q₀, q̇₀) to the hitting state (q_f, q̇_f)
in time T (eqs. 7–8); the return to a rest posture is the same cubic with the ends swapped, from (q_f, q̇_f)
to (q_rest, 0) in T_rest (eqs. 36–37). The planners need, for each cubic, its acceleration cost (29–30) and
its extreme positions, speeds and accelerations over the whole segment (38–40) to keep the arm inside its
limits; all of these are closed-form and differentiable here, so they can be constraints of a Newton-type
solver (``ttjax.optim.constrained``), which differentiates them twice.

[M11] (7–9) joins the stages of its biomimetic player with fifth-order polynomials that also match the
accelerations at the stage boundaries; ``quintic`` and ``quintic_chain`` build them.

Conventions: joint vectors have shape (..., 7) (any number of joints works; the last axis is the joint axis),
durations and times have the batch shape (...). Units: rad, rad/s, rad/s², s. Everything is a pure function
of pytrees (``Cubic``, ``Quintic``, ``QuinticChain`` are NamedTuples), so ``jit``, ``vmap`` and ``grad``
apply directly.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero
from jax.typing import ArrayLike

from ttjax.params import WAMParams

__all__ = [
    "Cubic",
    "Extrema",
    "LimitTerms",
    "Quintic",
    "QuinticChain",
    "cubic",
    "evaluate",
    "strike_and_return",
    "evaluate_strike_and_return",
    "evaluate_held_strike_and_return",
    "StrikeStart",
    "STRIKE_DURATIONS",
    "strike_start",
    "cost",
    "extrema",
    "limit_margins",
    "limit_violations",
    "strike_limit_terms",
    "quintic",
    "evaluate_quintic",
    "quintic_chain",
    "evaluate_chain",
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


# Extrema over a segment ([K18] eqs. 38–40) ------------------------------------------------------------


class Extrema(NamedTuple):
    """Extreme values of each joint's motion over a whole segment t ∈ [0, T], each of shape (..., n).

    Attributes:
      q_min, q_max: smallest and largest position, rad.
      qd_max: largest speed |q̇|, rad/s.
      qdd_max: largest acceleration magnitude |q̈|, rad/s².
    """

    q_min: jax.Array
    q_max: jax.Array
    qd_max: jax.Array
    qdd_max: jax.Array


class LimitTerms(NamedTuple):
    """One term per joint and kind of limit, each of shape (..., n); see ``limit_margins``.

    Attributes:
      q_lower: q_min − min_t q(t) (rad), positive when the lower position limit is crossed.
      q_upper: max_t q(t) − q_max (rad).
      qd: max_t |q̇(t)| − qd_max (rad/s).
      qdd: max_t |q̈(t)| − qdd_max (rad/s²).
    """

    q_lower: jax.Array
    q_upper: jax.Array
    qd: jax.Array
    qdd: jax.Array


def _horner(coeffs: tuple[jax.Array, ...], t: jax.Array) -> jax.Array:
    """Σ_k coeffs[k] t^(K−1−k): the polynomial with coefficients highest power first, at t."""
    out = coeffs[0]
    for a in coeffs[1:]:
        out = out * t + a
    return out


def _interior_roots(c2: jax.Array, c1: jax.Array, c0: jax.Array, T: jax.Array):
    """Real roots of c2 t² + c1 t + c0 lying strictly inside (0, T), safe for gradients.

    Uses the cancellation-free pair t₁ = u/c2, t₂ = c0/u with u = −(c1 + sign(c1)√D)/2, D = c1² − 4c2c0, so
    the linear case c2 → 0 is the limit t₂ = −c0/c1 without a special branch. A double root (D ≤ 0 up to
    rounding) is no extremum and is dropped. Every division is guarded before it happens, so the untaken
    branches carry no inf/NaN into gradients.

    Returns:
      (t1, ok1, t2, ok2): root times (0 where not valid) and validity masks, shapes of the broadcast inputs.
    """
    D = c1**2 - 4.0 * c2 * c0
    scale = c1**2 + jnp.abs(4.0 * c2 * c0)
    has = D > jnp.finfo(D.dtype).eps * scale
    sqrt_d = jnp.sqrt(jnp.where(has, D, 1.0))
    u = -0.5 * (c1 + jnp.where(c1 >= 0, 1.0, -1.0) * sqrt_d)  # |u| ≥ √D/2 > 0 where has
    u = jnp.where(has, u, 1.0)
    ok1 = has & (jnp.abs(u) < jnp.abs(c2) * T)  # |t₁| < T, which needs c2 ≠ 0
    t1 = jnp.where(ok1, u / jnp.where(ok1, c2, 1.0), 0.0)
    ok1 = ok1 & (t1 > 0.0)
    ok2 = has & (jnp.abs(c0) < jnp.abs(u) * T)
    t2 = jnp.where(ok2, c0 / u, 0.0)
    ok2 = ok2 & (t2 > 0.0)
    return jnp.where(ok1, t1, 0.0), ok1, jnp.where(ok2, t2, 0.0), ok2


def _critical_times(coeffs: tuple[jax.Array, ...], T: jax.Array):
    """Interior critical points of the cubic p = coeffs (highest power first): roots of p' in (0, T)."""
    p3, p2, p1, _ = coeffs
    return _interior_roots(3.0 * p3, 2.0 * p2, p1, T)


@jax.custom_jvp
def _critical_values(coeffs: tuple[jax.Array, ...], T: jax.Array) -> jax.Array:
    """Values of the cubic p = coeffs (highest power first) at its critical points inside (0, T).

    Returns shape (2, ...): one value per root of p'; where a root is missing or outside (0, T) the value
    at t = 0 stands in (an endpoint is a candidate anyway, so min/max are unaffected).

    The derivative follows the envelope theorem: since p'(t*) = 0, d p(t*(c), c) = Σ_k dc_k t*^k, with no
    term in dt*/dc. That keeps first derivatives exact even where dt*/dc blows up (two critical points
    about to merge), and differentiating this rule — in which t* still depends on the coefficients — gives
    exact second derivatives for Newton-type solvers.
    """
    t1, ok1, t2, ok2 = _critical_times(coeffs, T)
    return jnp.stack([jnp.where(ok, _horner(coeffs, t), coeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2))])


@_critical_values.defjvp
def _critical_values_jvp(primals, tangents):
    coeffs, T = primals
    dcoeffs, _ = tangents  # the roots' validity is piecewise constant in T: no T term
    t1, ok1, t2, ok2 = _critical_times(coeffs, T)
    values = jnp.stack([jnp.where(ok, _horner(coeffs, t), coeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2))])
    dvalues = jnp.stack([jnp.where(ok, _horner(dcoeffs, t), dcoeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2))])
    return values, dvalues


def extrema(c: Cubic) -> Extrema:
    """Minimum and maximum position, maximum speed and acceleration of each joint over t ∈ [0, T].

    [K18] eqs. 38–40: the position extremes are at the endpoints or at the roots of q̇ = 3a3 t² + 2a2 t + a1
    inside the segment (roots outside [0, T] are clamped, i.e. replaced by the endpoints, which are always
    candidates); the speed extreme is at an endpoint or at t = −a2/(3a3) where q̈ = 0; the acceleration is
    linear, so its extreme is at an endpoint. For the return segment T is T_rest.

    Differentiable everywhere, with exact first and second derivatives wherever the extreme is attained at
    a single candidate, and no NaN gradients in the degenerate cases (a3 = 0, no real root, a double root,
    q_f = q_0).

    Args:
      c: the cubic, batch shape (...).

    Returns:
      ``Extrema`` with leaves of shape (..., n).
    """
    T = jnp.broadcast_to(c.T[..., None], c.a3.shape)
    pos = (c.a3, c.a2, c.a1, c.a0)
    vel = (jnp.zeros_like(c.a3), 3.0 * c.a3, 2.0 * c.a2, c.a1)  # as a cubic with a vanishing t³ term
    q_all = jnp.concatenate([jnp.stack([c.a0, _horner(pos, T)]), _critical_values(pos, T)])
    qd_all = jnp.concatenate([jnp.stack([c.a1, _horner(vel, T)]), _critical_values(vel, T)])
    qdd_start, qdd_end = 2.0 * c.a2, 6.0 * c.a3 * T + 2.0 * c.a2
    return Extrema(
        q_min=_pick(q_all, jnp.argmin(q_all, axis=0)),
        q_max=_pick(q_all, jnp.argmax(q_all, axis=0)),
        qd_max=jnp.abs(_pick(qd_all, jnp.argmax(jnp.abs(qd_all), axis=0))),
        qdd_max=jnp.where(jnp.abs(qdd_end) > jnp.abs(qdd_start), jnp.abs(qdd_end), jnp.abs(qdd_start)),
    )


def _pick(values: jax.Array, index: jax.Array) -> jax.Array:
    """values[index] along the candidates' axis 0. Derivatives flow through the chosen candidate only:
    ``jnp.max``'s rule spreads them over the candidates equal to the maximum and divides by their count,
    which is 0/0 under ``jit`` when a fused recomputation rounds the candidates differently."""
    return jnp.take_along_axis(values, index[None], axis=0)[0]


def limit_margins(c: Cubic, wam: WAMParams) -> LimitTerms:
    """Signed limit terms of a segment: ≤ 0 where the whole segment respects the WAM's limits.

    The natural inequality constraints ``c_in ≤ 0`` of the planners ([K18] eqs. 38–40); stack them with
    ``jnp.concatenate(tuple(limit_margins(c, wam)), axis=-1)`` (4 n values).

    Args:
      c: the cubic (strike or return), batch shape (...).
      wam: limits q_min, q_max (rad), qd_max (rad/s), qdd_max (rad/s²), n-tuples.

    Returns:
      ``LimitTerms`` with leaves of shape (..., n).
    """
    e = extrema(c)
    dtype = c.a3.dtype
    return LimitTerms(
        q_lower=jnp.asarray(wam.q_min, dtype) - e.q_min,
        q_upper=e.q_max - jnp.asarray(wam.q_max, dtype),
        qd=e.qd_max - jnp.asarray(wam.qd_max, dtype),
        qdd=e.qdd_max - jnp.asarray(wam.qdd_max, dtype),
    )


def limit_violations(c: Cubic, wam: WAMParams) -> LimitTerms:
    """Non-negative per-joint violations of the WAM's position, speed and acceleration limits (0 inside).

    ``max(0, limit_margins(c, wam))`` leaf by leaf; see ``limit_margins`` for shapes and units.
    """
    return LimitTerms(*(jnp.maximum(m, 0.0) for m in limit_margins(c, wam)))


class _Limits(NamedTuple):
    """The limit fields of ``WAMParams`` that ``limit_margins`` reads, as arrays."""

    q_min: jax.Array
    q_max: jax.Array
    qd_max: jax.Array
    qdd_max: jax.Array


def _strike_limit_terms(joint, scalar, include_return: bool) -> jax.Array:
    q0, qd0, qf, qdf, q_rest, q_min, q_max, qd_max, qdd_max = joint
    T, T_rest = scalar
    limits = _Limits(q_min, q_max, qd_max, qdd_max)

    def terms(c):
        m = limit_margins(c, limits)
        return [m.q_lower, m.q_upper, m.qd / qd_max, m.qdd / qdd_max]

    strike, ret = strike_and_return(q0, qd0, qf, qdf, T, q_rest, T_rest)
    return jnp.stack(terms(strike) + (terms(ret) if include_return else []))


@partial(jax.custom_jvp, nondiff_argnums=(2,))
def _separable_limit_terms(joint, scalar, include_return):
    return _strike_limit_terms(joint, scalar, include_return)


def _separable_limit_terms_jvp(include_return, primals, tangents):
    """Joint by joint, the terms depend on that joint's entries and the two durations only, so a tangent
    of any direction is Σ_k ∂/∂a_k ⊙ da_k over the per-joint inputs plus the durations' terms: one
    directional derivative per input (all joints at once), shared by every direction of a Jacobian."""
    joint, scalar = primals
    d_joint, d_scalar = tangents
    f = lambda j, s: _strike_limit_terms(j, s, include_return)
    out = f(joint, scalar)
    zero = lambda t: isinstance(t, SymbolicZero)
    d_out = jnp.zeros_like(out)
    for group, (args, d_args) in enumerate(((joint, d_joint), (scalar, d_scalar))):
        for k, d in enumerate(d_args):
            if zero(d):
                continue
            unit = [jnp.zeros_like(a) for a in args]
            unit[k] = jnp.ones_like(args[k])
            tj = (
                (tuple(unit), tuple(jnp.zeros_like(a) for a in scalar))
                if group == 0
                else (tuple(jnp.zeros_like(a) for a in joint), tuple(unit))
            )
            _, partial_k = jax.jvp(f, (joint, scalar), tj)
            d_out = d_out + partial_k * d  # (K, n) ⊙ (n,) per joint, or ⊙ () for a duration
    return out, d_out


_separable_limit_terms.defjvp(_separable_limit_terms_jvp, symbolic_zeros=True)


def strike_limit_terms(q0, qd0, qf, qdf, T, q_rest, T_rest, wam: WAMParams, include_return: bool = True) -> jax.Array:
    """Limit terms of the strike (and the return) as fractions of the limits, (4 or 8, n), ≤ 0 when met.

    Rows: q_min − min q, max q − q_max (rad), (max |q̇| − q̇_max)/q̇_max, (max |q̈| − q̈_max)/q̈_max for the
    strike (7–8) and then the return (36–37) — [K18] (34–35, 38–40). Unbatched: joint vectors (n,),
    durations (). Derivatives use the joint-by-joint separability of the extrema (``_separable_limit_terms``),
    so a 15-direction Jacobian costs about as much as a few evaluations.
    """
    dtype = jnp.result_type(qf, float)
    vec = lambda a: jnp.asarray(a, dtype)
    joint = (
        vec(q0),
        vec(qd0),
        vec(qf),
        vec(qdf),
        vec(q_rest),
        vec(wam.q_min),
        vec(wam.q_max),
        vec(wam.qd_max),
        vec(wam.qdd_max),
    )
    return _separable_limit_terms(joint, (vec(T), vec(T_rest)), include_return)


# Held strike: when to start the cubic ([M11] §III-A's awaiting stage) -----------------------------------


STRIKE_DURATIONS = (0.9, 0.8, 0.7, 0.6, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2, 0.15)
"""Default candidate strike durations after a hold, s (``strike_start``). Down to 0.15 s: a shorter cubic
from rest to a hitting speed of a few rad/s exceeds the WAM's accelerations."""


class StrikeStart(NamedTuple):
    """A strike cubic started after a hold, as chosen by ``strike_start`` (batch shape ``...``).

    Attributes:
      t_start: hold before the strike, s (0: the strike starts at once).
      strike: the cubic from (q₀, q̇₀) to (q_f, q̇_f) over T − t_start.
      limits_ok: the strike's closed-form extrema (38–40) within the limits, up to ``tol``.
      excess: largest limit excess of the strike, rad for positions and relative to the limit for speeds
        and accelerations (≤ ``tol`` where ``limits_ok``).
      cost: the strike's acceleration cost (29).
    """

    t_start: jax.Array
    strike: Cubic
    limits_ok: jax.Array
    excess: jax.Array
    cost: jax.Array


def strike_start(
    q0: ArrayLike,
    qd0: ArrayLike,
    qf: ArrayLike,
    qdf: ArrayLike,
    T: ArrayLike,
    wam: WAMParams,
    durations: tuple[float, ...],
    R: ArrayLike | None = None,
    tol: float = 1e-3,
) -> StrikeStart:
    """When to start a cubic strike that must hit at T: hold q₀ for T − τ, then strike over τ ≤ T.

    A cubic from rest over the whole time to the hit (often ≈ 1 s) to a fast hitting state swings far back
    first (a2 < 0 once q̇_f τ > 3 (q_f − q₀)) and may cross the joint limits; a shorter strike, started
    after [M11]'s awaiting stage, swings back less but accelerates harder. The candidates are τ = T (no
    hold) and τ = min(d, T) for d in ``durations``; a hold (τ < T) is allowed only when the arm is at rest
    (q̇₀ = 0), since holding q₀ while moving would jump in velocity. Among the candidates within the limits
    the one of least acceleration cost (29) is chosen — for a strike from rest the longest one, as the cost
    falls with τ (4 q̇_f²/τ when q_f = q₀) — else the one of least excess. Unbatched: q0, qd0, qf, qdf (n,),
    T (); vmap for batches.

    Args:
      q0, qd0: state at the start (rad, rad/s); qf, qdf: hitting state; T: time to the hit from now, s.
      wam: limits; durations: candidate strike durations, s; R: cost weights (n,), default ones.
      tol: accepted limit excess (rad, or relative for speeds and accelerations).

    Returns:
      ``StrikeStart`` of the chosen candidate.
    """
    q0, qd0, qf, qdf = (jnp.asarray(v) for v in (q0, qd0, qf, qdf))
    T = jnp.asarray(T, q0.dtype)
    tau = jnp.concatenate([T[None], jnp.minimum(jnp.asarray(durations, q0.dtype), T)])
    at_rest = jnp.all(qd0 == 0.0)
    allowed = (jnp.arange(tau.shape[0]) == 0) | at_rest
    c = cubic(q0[None], qd0[None], qf[None], qdf[None], tau)
    m = limit_margins(c, wam)
    rel = lambda x, lim: x / jnp.asarray(lim, q0.dtype)
    excess = jnp.max(
        jnp.stack([m.q_lower, m.q_upper, rel(m.qd, wam.qd_max), rel(m.qdd, wam.qdd_max)], axis=-1), axis=(-2, -1)
    )
    excess = jnp.where(jnp.isfinite(excess), excess, jnp.inf)
    ok = allowed & (excess <= tol)
    costs = cost(c, R)
    costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
    k = jnp.where(
        jnp.any(ok), jnp.argmin(jnp.where(ok, costs, jnp.inf)), jnp.argmin(jnp.where(allowed, excess, jnp.inf))
    )
    return StrikeStart(
        t_start=T - tau[k],
        strike=jax.tree_util.tree_map(lambda a: a[k], c),
        limits_ok=ok[k],
        excess=excess[k],
        cost=costs[k],
    )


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
      tau: time since the stage began, s; broadcasts against (...) as in ``evaluate``.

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
      t: absolute time, s; broadcasts against (...) as in ``evaluate``.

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
