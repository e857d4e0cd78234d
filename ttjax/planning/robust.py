"""Robust strike plans under the ball-state covariance: sigma points of the estimate, propagated to the hit
(docs/gradients.md#robust-plans).

A strike is planned for the estimated ball state m = (b, ḃ) (6,), which the EKF ([K18] §3.1, eq. 17, App. B;
``ttjax.estimation.ekf``) knows only up to its covariance Σ (6, 6). The Focused Player ([K18] §4.1) puts the
racket centre on the *predicted mean* ball at its hitting time T (31); under Σ the true ball passes the
racket plane somewhere else. ``ttjax.plan(..., robust=Σ)`` makes the player account for that:

1. **Sigma points** (the unscented transform, S. J. Julier and J. K. Uhlmann, "A new extension of the
   Kalman filter to nonlinear systems", Proc. SPIE 3068, 1997; "Unscented filtering and nonlinear
   estimation", Proc. IEEE 92(3), 2004): the 2n + 1 = 13 states m and m ± √(n + κ) sⱼ, sⱼ the columns of the
   symmetric square root of Σ (an eigendecomposition, so a singular or zero Σ is fine), with weights
   κ/(n + κ) and 1/(2(n + κ)). Their weighted second moments are Σ's exactly; κ = ``KAPPA`` = 0 keeps every
   weight non-negative (Julier–Uhlmann's n + κ = 3 would give the centre a negative weight for n = 6,
   and the expectation below would no longer be a sum of squares).
2. **Propagation**: each sigma point is predicted like the mean (``ttjax.physics.predict.predict``, RK4 of
   (9) on the planner's 10 ms grid with the table bounce (10–13) inside the step), once per plan. A sigma
   point without a legal bounce on the robot's court (``predict.legal_incoming``: e.g. the tail of the
   distribution that lands past the table's end) is a ball no strike may return — the checker counts it
   as not valid — so it is dropped and the other weights renormalised.
3. **The objective**: the expected squared racket–ball offset in the racket plane,
       E‖d‖² ≈ Σᵢ wᵢ ‖dᵢ‖²,   dᵢ = P⊥(Δᵢ + τᵢ wᵢ),  Δᵢ = bᵢ(T) − r,  wᵢ = ḃᵢ(T) − ṙ,
       τᵢ = (r_B − nᵀΔᵢ)/(nᵀwᵢ),
   with r, n, ṙ the racket centre, normal and velocity of the plan's hitting state, P⊥ = I − nnᵀ. dᵢ is
   the in-plane offset where sigma ball i actually meets the face (nᵀ(b − r) = r_B, the contact set (42)),
   to first order in the time shift τᵢ; it is what the contact test of the checker measures, not the
   offset at the planned T (for a racket whose normal is tilted against the ball's path the two differ
   by the ball's along-track error). The player then minimises
       ∫q̈ᵀRq̈ (30) + ``PlannerConfig.robust_weight`` · E‖d‖² / r_R²
   subject to its constraints (31–35). The term enters the solver as least-squares residuals
   √(2 wᵢ W)/r_R · (dᵢ − d₀) (``residuals``), d₀ the offset of the centre sigma point, the mean ball:
   the racket equalities (31–33) still hold at the mean, so on the feasible set d₀ = 0 and the residuals'
   squares sum to W · E‖d‖²/r_R²; and for Σ = 0 every sigma point is the mean, the residuals vanish (to
   rounding) for every x, and the solver takes the mean-state plan's steps to the mean-state plan. With Σ
   it chooses the hitting time and the arm's redundancy so that the ball's uncertainty, seen in the racket
   plane at the contact, is smallest — in practice it hits earlier, before the prediction error has grown
   (measured: docs/gradients.md#robust-plans).

Why the expectation and not a chance constraint P(‖d‖ > r_R) ≤ δ: for a zero-mean isotropic Gaussian
in-plane offset the hit probability is 1 − exp(−r_R²/E‖d‖²) (Rayleigh), a decreasing function of E‖d‖²,
so minimising E‖d‖² maximises the (approximate) expected hit; the chance constraint is the same quantity
bounded — E‖d‖² ≤ r_R²/ln(1/δ) — and is infeasible whenever the ball is too uncertain anywhere in the
window (δ = 0.1 asks for √E‖d‖² ≤ 5.0 cm; after 12 frames of 2 cm camera noise the best hitting times
reach 6.8–8.3 cm rms, docs/gradients.md#robust-plans), which would leave no plan at all, where the
expectation still returns the best strike. And it
is cheap: 12 extra predictions per plan (one batched call) and 13 interpolations per solver evaluation;
the sum of squares is smooth wherever the contact is (the crossing time's denominator is kept below
−``MIN_APPROACH``, τ within ±``MAX_SHIFT``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.physics import predict as predictmod
from ttjax.planning import targets
from ttjax.planning.strike import hit_state

__all__ = [
    "KAPPA",
    "MIN_APPROACH",
    "MAX_SHIFT",
    "STATE_DIM",
    "SigmaPaths",
    "check_covariance",
    "sigma_points",
    "propagate",
    "offsets",
    "expected_offset",
    "residuals",
    "hit_probability",
]

STATE_DIM = 6
"""The ball state (b, ḃ): position and velocity."""

KAPPA = 0.0
"""The unscented transform's κ: sigma points at ±√(n + κ) = ±√6 standard deviations, centre weight 0."""

MIN_APPROACH = 0.1
"""Smallest normal speed, m/s, at which a sigma ball is taken to approach the racket face (guards τᵢ)."""

MAX_SHIFT = 0.1
"""Largest |τᵢ|, s, the first-order shift of a sigma ball's contact from the planned hitting time."""


class SigmaPaths(NamedTuple):
    """The sigma points' predicted incoming paths on the planner's grid, for one ball (a pytree; batched by
    ``vmap``).

    Attributes:
      pos, vel: (S, K, 3) predicted positions and velocities, S = 2n + 1 sigma points, on the grid of the
        strike problem's ``HitTable`` (spacing ``table.dt``).
      weights: (S,) the unscented weights, 0 for sigma points without a legal bounce, summing to 1 over
        the rest (all 0 when none is legal: the robust term vanishes).
      penalty: W, ``PlannerConfig.robust_weight`` (scalar).
    """

    pos: jax.Array
    vel: jax.Array
    weights: jax.Array
    penalty: jax.Array


def check_covariance(cov, batch: tuple[int, ...] | None = None, name: str = "robust") -> np.ndarray:
    """The covariance as a float array (..., 6, 6), checked: ValueError naming ``name`` (one line) unless it
    has shape (..., 6, 6) (batch broadcasting to ``batch`` when given), is finite, symmetric (to 1e-9 of its
    largest entry) and positive semi-definite (smallest eigenvalue ≥ −1e-9 of the largest)."""
    if isinstance(cov, str | bytes) or cov is None:
        raise TypeError(f"{name}: expected a ball-state covariance of shape (..., 6, 6), got {type(cov).__name__}")
    try:
        a = np.asarray(cov, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a numeric array ({e})") from None
    if a.ndim < 2 or a.shape[-2:] != (STATE_DIM, STATE_DIM):
        raise ValueError(f"{name}: expected a ball-state covariance of shape (..., 6, 6) (b, ḃ), got {a.shape}")
    if batch is not None:
        try:
            np.broadcast_shapes(a.shape[:-2], batch)
        except ValueError:
            raise ValueError(f"{name}: batch shape {a.shape[:-2]} does not broadcast with the balls' {batch}") from None
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: the covariance has non-finite entries")
    scale = max(float(np.max(np.abs(a))) if a.size else 0.0, 1e-300)
    asym = float(np.max(np.abs(a - np.swapaxes(a, -1, -2)))) if a.size else 0.0
    if asym > 1e-9 * scale:
        raise ValueError(f"{name}: the covariance is not symmetric (max |Σ − Σᵀ| = {asym:.3g})")
    if a.size:
        low = float(np.min(np.linalg.eigvalsh(a)))
        if low < -1e-9 * scale:
            raise ValueError(f"{name}: the covariance is not positive semi-definite (smallest eigenvalue {low:.3g})")
    return a


def sigma_points(mean: jax.Array, cov: jax.Array, kappa: float = KAPPA) -> tuple[jax.Array, jax.Array]:
    """The unscented transform's 2n + 1 sigma points of N(mean, cov) and their weights (Julier–Uhlmann 1997).

    Args: mean (n,), cov (n, n) symmetric positive semi-definite; kappa ≥ 0 (module doc).
    Returns: (points (2n + 1, n): mean, mean + √(n+κ) sⱼ, mean − √(n+κ) sⱼ; weights (2n + 1,), summing to 1),
      sⱼ the columns of the symmetric square root V diag(√λ) of cov = V diag(λ) Vᵀ.
    """
    n = mean.shape[-1]
    lam, vec = jnp.linalg.eigh(0.5 * (cov + cov.T))
    root = vec * jnp.sqrt(jnp.maximum(lam, 0.0))  # columns sⱼ
    spread = jnp.sqrt(n + kappa) * root.T  # rows: √(n+κ) sⱼ
    points = jnp.concatenate([mean[None], mean + spread, mean - spread])
    w0 = kappa / (n + kappa)
    weights = jnp.concatenate([jnp.array([w0]), jnp.full(2 * n, 0.5 / (n + kappa))]).astype(mean.dtype)
    return points, weights


def propagate(
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array,
    cov: jax.Array,
    params: Params,
    *,
    dt: float,
    horizon: float,
    penalty: float,
) -> SigmaPaths:
    """The sigma points of N((ball_pos, ball_vel), cov) predicted like the planner's mean (step 2 of the
    module doc): RK4 every ``dt`` over ``horizon`` with the table bounce inside the step, one batched
    prediction. ``penalty``: the weight W of the robust term. Unbatched (one ball); ``vmap`` it."""
    points, weights = sigma_points(jnp.concatenate([ball_pos, ball_vel]), cov)
    pred = predictmod.predict(
        points[:, :3], points[:, 3:], spin, params, dt=dt, horizon=horizon, integrator="rk4", events="table"
    )
    legal = predictmod.legal_incoming(pred, params.table)
    w = jnp.where(legal, weights, 0.0)
    total = jnp.sum(w)
    w = jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), 0.0)
    return SigmaPaths(pred.pos, pred.vel, w, jnp.asarray(penalty, ball_pos.dtype))


def offsets(x: jax.Array, p) -> jax.Array:
    """dᵢ (S, 3): each sigma ball's in-plane offset from the racket centre where it meets the face, to first
    order in its shift from T (module doc), for the decision vector x of the strike problem ``p`` (a
    ``ttjax.planning.strike.StrikeProblem`` with ``sigma`` set)."""
    T = x[14]
    hs = hit_state(x, p)
    r, n, v = hs.racket_pos, hs.racket_normal, hs.racket_vel
    sig = p.sigma
    at = lambda path: jax.vmap(lambda a: targets.interpolate(a, T, p.table.dt))(path)
    delta = at(sig.pos) - r
    rel = at(sig.vel) - v
    approach = jnp.minimum(rel @ n, -MIN_APPROACH)
    tau = jnp.clip((p.params.ball.ball_radius - delta @ n) / approach, -MAX_SHIFT, MAX_SHIFT)
    d = delta + tau[:, None] * rel
    return d - (d @ n)[:, None] * n


def expected_offset(x: jax.Array, p) -> jax.Array:
    """E‖d‖² ≈ Σᵢ wᵢ‖dᵢ‖² over the sigma points, m² (0 where no sigma point is legal)."""
    d = offsets(x, p)
    return jnp.sum(p.sigma.weights * jnp.sum(d * d, axis=-1))


def residuals(x: jax.Array, p) -> jax.Array:
    """Least-squares residuals of the robust term, √(2 wᵢ W)/r_R · (dᵢ − d₀) (3 per sigma point; d₀ the
    centre point's, the mean ball's, offset): ½‖·‖² = W · E‖d‖²/r_R² where the racket equalities hold
    (d₀ = 0 there), and 0 for every x when Σ = 0 (module doc)."""
    d = offsets(x, p)
    scale = jnp.sqrt(2.0 * p.sigma.penalty * p.sigma.weights) / p.params.ball.racket_radius
    return (scale[:, None] * (d - d[0])).reshape(-1)


def hit_probability(expected: jax.Array, params: Params) -> jax.Array:
    """1 − exp(−r_R²/E‖d‖²): the chance that the contact lies on the racket for a zero-mean isotropic
    Gaussian in-plane offset of second moment ``expected`` (m²): the module doc's reading of E‖d‖²."""
    e = jnp.asarray(expected)
    r2 = params.ball.racket_radius**2
    return jnp.where(e > 0, -jnp.expm1(-r2 / jnp.where(e > 0, e, 1.0)), 1.0)
