"""The augmented Lagrangian of ``ttjax.optim.constrained`` and its local model at a point.

    L_A(x) = f + λᵀc_eq + ρ/2 ‖c_eq‖² + 1/(2ρ) Σ (max(0, μ + ρ c_in)² − μ²)

(Powell–Hestenes–Rockafellar; f includes ½‖r‖² of the least-squares residuals). Its value at a point
(``merit``), the first-order multiplier update (``weights``), its gradient and piecewise-quadratic Hessian
from the derivatives stored at a point (``model``), and the KKT measures that decide convergence (``kkt``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from ttjax.optim.config import SolverConfig

__all__ = ["mm", "penalty_cap", "local_penalty_cap", "weights", "merit", "model", "kkt"]


def mm(a, b):
    """Matrix/vector product at full precision (GPUs would otherwise use TF32 for float32)."""
    return jnp.matmul(a, b, precision=lax.Precision.HIGHEST)


def penalty_cap(config: SolverConfig, dtype) -> float:
    """ρ ≤ min(penalty_max, 1/√eps): beyond, ρ·(rounding of c) swamps the stationarity test."""
    return min(config.penalty_max, float(jnp.finfo(dtype).eps) ** -0.5)


def local_penalty_cap(config: SolverConfig, dtype) -> float:
    """The largest ρ the local (stabilised-SQP) phase raises the penalty to: grad_tol / √eps, where ρ times
    a rounding of the constraints of √eps would reach the stationarity tolerance (6.7e3 at the planners'
    grad_tol = 1e-4 in float64; below the initial ρ, i.e. no raise, at grad_tol = 1e-10 or in float32),
    and at most ``penalty_cap``."""
    return min(penalty_cap(config, dtype), config.grad_tol * float(jnp.finfo(dtype).eps) ** -0.5)


def weights(h, g, lam, mu, rho):
    """Multipliers after a first-order update at (h, g): λ + ρ c_eq and max(0, μ + ρ c_in)."""
    return lam + rho * h, jnp.maximum(mu + rho * g, 0.0)


def merit(f, h, g, lam, mu, rho):
    """The augmented Lagrangian L_A at a point with values (f, h, g)."""
    shifted = jnp.maximum(mu + rho * g, 0.0)
    return f + mm(lam, h) + 0.5 * rho * mm(h, h) + (mm(shifted, shifted) - mm(mu, mu)) / (2.0 * rho)


def model(p, lam, mu, rho, curv=None, active=None):
    """Gradient and Hessian of L_A at the point p (``evaluation.Point``: the Lagrangian's curvature as stored
    in p, plus ``curv``).

    ``active``: the inequalities whose quadratic piece ρ/2 (μ/ρ + g + ∇g s)² the model takes (default:
    those active at p, μ + ρg > 0, i.e. the piece at s = 0); another choice gives the quadratic that is
    exact on another piece of the piecewise-quadratic L_A model.
    """
    w_h, w_g = weights(p.h, p.g, lam, mu, rho)
    if active is None:
        active = mu + rho * p.g > 0.0
    w_g = jnp.where(active, mu + rho * p.g, 0.0)
    grad = p.df + mm(p.jh.T, w_h) + mm(p.jg.T, w_g)
    active = active.astype(p.x.dtype)
    hess = p.hess + rho * (mm(p.jh.T, p.jh) + mm((p.jg * active[:, None]).T, p.jg))
    if curv is not None:
        hess = hess + curv
    return grad, hess


def kkt(p, grad, lam, mu, rho, lower, upper) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(stationarity, violation, complementarity) of x with the updated multipliers."""
    _, w_g = weights(p.h, p.g, lam, mu, rho)
    stat = jnp.max(jnp.abs(p.x - jnp.clip(p.x - grad, lower, upper)), initial=0.0)
    viol = jnp.maximum(jnp.max(jnp.abs(p.h), initial=0.0), jnp.max(p.g, initial=0.0))
    compl = jnp.max(jnp.abs(jnp.minimum(-p.g, w_g)), initial=0.0)
    return stat, viol, compl
