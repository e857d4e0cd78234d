"""Joint limits along cubic segments: closed-form extrema (38–40), limit terms, the sampled check, and when
to start a held strike.

The planners keep the arm inside the WAM's position, speed and acceleration limits over the whole strike and
return ([K18] 34–35, 38–40; 57–58): ``extrema`` finds each joint's extreme values in closed form (with exact
first and second derivatives, so they are constraints of ``ttjax.optim.constrained``), ``limit_margins`` and
``strike_limit_terms`` turn them into c_in ≤ 0. ``within_limits`` is the one check every player, the
resting-posture search and ``ttjax.planning.verify`` apply to executed movements: at samples, or at the
closed-form extrema (``extrema_within_limits``, the optimising players'). ``strike_start`` chooses
[M11] §III-A's awaiting stage: how long to hold before a cubic strike that must hit at T.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero
from jax.typing import ArrayLike

from ttjax.params import WAMParams
from ttjax.planning.trajectory import Cubic, cost, cubic, evaluate, strike_and_return

__all__ = [
    "Extrema",
    "LimitTerms",
    "extrema",
    "limit_margins",
    "limit_violations",
    "strike_limit_terms",
    "joint_limit_terms",
    "segment_limit_terms",
    "within_limits",
    "cubic_within_limits",
    "extrema_within_limits",
    "StrikeStart",
    "STRIKE_DURATIONS",
    "strike_start",
]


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


def interior_roots(c2: jax.Array, c1: jax.Array, c0: jax.Array, T: jax.Array):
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
    return interior_roots(3.0 * p3, 2.0 * p2, p1, T)


@jax.custom_jvp
def _critical_values(coeffs: tuple[jax.Array, ...], T: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Values of the cubic p = coeffs (highest power first) at its critical points inside (0, T).

    Returns two arrays: one value per root of p'; where a root is missing or outside (0, T) the value at
    t = 0 stands in (an endpoint is a candidate anyway, so min/max are unaffected).

    The derivative follows the envelope theorem: since p'(t*) = 0, d p(t*(c), c) = Σ_k dc_k t*^k, with no
    term in dt*/dc. That keeps first derivatives exact even where dt*/dc blows up (two critical points
    about to merge), and differentiating this rule — in which t* still depends on the coefficients — gives
    exact second derivatives for Newton-type solvers.
    """
    t1, ok1, t2, ok2 = _critical_times(coeffs, T)
    return tuple(jnp.where(ok, _horner(coeffs, t), coeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2)))


@_critical_values.defjvp
def _critical_values_jvp(primals, tangents):
    coeffs, T = primals
    dcoeffs, _ = tangents  # the roots' validity is piecewise constant in T: no T term
    t1, ok1, t2, ok2 = _critical_times(coeffs, T)
    values = tuple(jnp.where(ok, _horner(coeffs, t), coeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2)))
    dvalues = tuple(jnp.where(ok, _horner(dcoeffs, t), dcoeffs[-1]) for t, ok in ((t1, ok1), (t2, ok2)))
    return values, dvalues


def _speed_extremum(a3: jax.Array, a2: jax.Array, a1: jax.Array, T: jax.Array) -> jax.Array:
    """q̇ = 3a3 t² + 2a2 t + a1 at its extremum t* = −a2/(3a3) where t* lies inside (0, T), else q̇(0) = a1.

    There q̇(t*) = a1 − a2²/(3a3), a smooth function of the coefficients whose derivatives are those of the
    envelope theorem (q̈(t*) = 0); the division is guarded before it happens (no NaN in untaken branches).
    """
    den = 3.0 * a3
    ok = (den != 0.0) & (jnp.abs(a2) < jnp.abs(den) * T) & (a2 * den < 0.0)
    return jnp.where(ok, a1 - a2 * a2 / jnp.where(ok, den, 1.0), a1)


def _first_extreme(candidates, better) -> jax.Array:
    """The first of the candidates that no later one beats (``better(v, best)``: v strictly better), as
    ``argmax`` picks the first of equal maxima. A chain of selects: derivatives flow through the chosen
    candidate only (``jnp.max``'s rule spreads them over ties and divides by their count, which is 0/0 under
    ``jit`` when a fused recomputation rounds the candidates differently)."""
    best = candidates[0]
    for v in candidates[1:]:
        best = jnp.where(better(v, best), v, best)
    return best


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
    q_all = (c.a0, _horner(pos, T), *_critical_values(pos, T))
    qd_all = (c.a1, (3.0 * c.a3 * T + 2.0 * c.a2) * T + c.a1, _speed_extremum(c.a3, c.a2, c.a1, T))
    qdd_start, qdd_end = 2.0 * c.a2, 6.0 * c.a3 * T + 2.0 * c.a2
    return Extrema(
        q_min=_first_extreme(q_all, lambda v, best: v < best),
        q_max=_first_extreme(q_all, lambda v, best: v > best),
        qd_max=jnp.abs(_first_extreme(qd_all, lambda v, best: jnp.abs(v) > jnp.abs(best))),
        qdd_max=jnp.where(jnp.abs(qdd_end) > jnp.abs(qdd_start), jnp.abs(qdd_end), jnp.abs(qdd_start)),
    )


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


def joint_limit_terms(q0, qd0, qf, qdf, T, q_rest, T_rest, q_min, q_max, qd_max, qdd_max, include_return: bool = True):
    """Limit terms of the strike (and return) joint by joint, (4 or 8, n), ≤ 0 when met ([K18] 34–35, 38–40).

    Every argument but the durations T, T_rest (()) is a joint vector (n,): the rows of joint i depend on
    joint i's entries and the durations only, so the terms of one joint are this function with n = 1 (the
    planners' exact Hessian, ``ttjax.planning.strike.joint_hessian``, takes them segment by segment:
    ``segment_limit_terms``). No custom derivative rule at this level: autodiff sees the envelope-theorem
    rule of the extrema (``extrema``) only.
    """
    strike, ret = strike_and_return(q0, qd0, qf, qdf, T, q_rest, T_rest)
    terms = lambda c: segment_limit_terms(c, q_min, q_max, qd_max, qdd_max)
    return jnp.concatenate([terms(strike), terms(ret)]) if include_return else terms(strike)


def segment_limit_terms(c: Cubic, q_min, q_max, qd_max, qdd_max) -> jax.Array:
    """The four rows of ``joint_limit_terms`` of one segment (4, n): q_min − min q, max q − q_max (rad),
    (max |q̇| − q̇_max)/q̇_max, (max |q̈| − q̈_max)/q̈_max ([K18] 38–40); the limits are joint vectors (n,)."""
    m = limit_margins(c, _Limits(q_min, q_max, qd_max, qdd_max))
    return jnp.stack([m.q_lower, m.q_upper, m.qd / qd_max, m.qdd / qdd_max])


def _strike_limit_terms(joint, scalar, include_return: bool) -> jax.Array:
    q0, qd0, qf, qdf, q_rest, q_min, q_max, qd_max, qdd_max = joint
    T, T_rest = scalar
    return joint_limit_terms(q0, qd0, qf, qdf, T, q_rest, T_rest, q_min, q_max, qd_max, qdd_max, include_return)


@partial(jax.custom_jvp, nondiff_argnums=(2,))
def _separable_limit_terms(joint, scalar, include_return):
    return _strike_limit_terms(joint, scalar, include_return)


def _separable_limit_terms_jvp(include_return, primals, tangents):
    """Joint by joint, the terms depend on that joint's entries and the two durations only, so a tangent
    of any direction is Σ_k ∂/∂a_k ⊙ da_k over the per-joint inputs plus the durations' terms: one
    directional derivative per input (all joints at once; the inputs with a tangent in one vmapped pass),
    shared by every direction of a Jacobian."""
    joint, scalar = primals
    d_joint, d_scalar = tangents
    f = lambda j, s: _strike_limit_terms(j, s, include_return)
    out = f(joint, scalar)
    zero = lambda t: isinstance(t, SymbolicZero)
    moving = [(g, k) for g, d_args in enumerate((d_joint, d_scalar)) for k, d in enumerate(d_args) if not zero(d)]
    if not moving:
        return out, jnp.zeros_like(out)

    def unit(g, k):  # the tangent (1 in input k of group g, 0 elsewhere)
        groups = [[jnp.zeros_like(a) for a in args] for args in (joint, scalar)]
        groups[g][k] = jnp.ones_like(groups[g][k])
        return tuple(groups[0]), tuple(groups[1])

    units = [unit(g, k) for g, k in moving]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *units)
    partials = jax.vmap(lambda t: jax.jvp(f, (joint, scalar), t)[1])(stacked)  # (k, K, n)
    d_out = jnp.zeros_like(out)
    for i, (g, k) in enumerate(moving):
        d_out = d_out + partials[i] * (d_joint, d_scalar)[g][k]  # (K, n) ⊙ (n,) per joint, or ⊙ () for a duration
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


# The sampled check ------------------------------------------------------------------------------------


def within_limits(q: jax.Array, qd: jax.Array, qdd: jax.Array, wam: WAMParams, tol: float = 1e-3) -> jax.Array:
    """Whether sampled joint states respect the WAM's limits, per sample (all joints): shape q.shape[:-1].

    Positions within [q_min − tol, q_max + tol] (rad), speeds and accelerations within (1 + tol) times their
    limits. The one sampled check of ttjax (the players' dense check, ``verify``'s executed movement).
    """
    return jnp.all(
        (q >= jnp.asarray(wam.q_min) - tol)
        & (q <= jnp.asarray(wam.q_max) + tol)
        & (jnp.abs(qd) <= jnp.asarray(wam.qd_max) * (1 + tol))
        & (jnp.abs(qdd) <= jnp.asarray(wam.qdd_max) * (1 + tol)),
        axis=-1,
    )


def cubic_within_limits(c: Cubic, wam: WAMParams, samples: int = 100, tol: float = 1e-3) -> jax.Array:
    """``within_limits`` at ``samples`` uniform points of a cubic segment (unbatched): one bool."""
    u = jnp.linspace(0.0, 1.0, samples, dtype=c.T.dtype)
    return jnp.all(within_limits(*evaluate(c, u[:, None] * c.T), wam, tol))


def extrema_within_limits(c: Cubic, wam: WAMParams, tol: float = 1e-3) -> jax.Array:
    """``within_limits`` at every t ∈ [0, T] of cubic segments: their closed-form extrema (38–40) tested, so
    ``cubic_within_limits`` in the limit of infinitely many samples. Batch shape (...) → (...) bools.

    It fails wherever the sampled check fails (every sample lies between the extrema) and, beyond it, on
    an excess between samples; the optimising players' dense check (``pipeline.finish``), in a dozen
    operations instead of 100 samples per segment.
    """
    e = extrema(c)
    q = jnp.stack([e.q_min, e.q_max], axis=-2)  # each extreme position within both position limits
    speeds = lambda a: jnp.broadcast_to(a[..., None, :], q.shape)
    # non-finite coefficients fail, as every sample of them would (the extrema's selects may skip a NaN)
    finite = jnp.all(jnp.isfinite(jnp.stack([c.a3, c.a2, c.a1, c.a0], axis=-1)), axis=(-2, -1)) & jnp.isfinite(c.T)
    return jnp.all(within_limits(q, speeds(e.qd_max), speeds(e.qdd_max), wam, tol), axis=-1) & finite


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
