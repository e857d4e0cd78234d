"""What ``ttjax.optim.constrained`` knows at a point: values, first derivatives and the Lagrangian's curvature.

Three ways to get the curvature (``SolverConfig.hessian`` and the problem's ``lagrangian_hessian``):

* ``evaluate`` ("exact", the default): the Hessian of f + ½‖r‖² + wᵀc by forward-over-reverse autodiff of
  the whole problem (one batched pass of about n gradients, which also yields f, c and their Jacobians);
* ``evaluate_supplied`` ("exact" with a ``lagrangian_hessian``): values and Jacobians by one forward-mode
  pass, the Hessian from the problem, which knows its structure (block-sparse, separable, affine in some
  variables) and supplies the same matrix for a fraction of the dense pass — e.g. the strike problems of
  ``ttjax.planning.players``, joint by joint;
* ``evaluate_structured`` ("structured"): ∇²f exactly, Gauss–Newton J_rᵀJ_r for the residuals; the
  constraints' curvature is the solver state's secant matrix (``secant_update``).

The weights w of the exact Hessians are the first-order multipliers at the point,
``lagrangian.weights(c_eq, c_in, λ, μ, ρ)`` (a multiplier update folded into the next step sees them).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ttjax.optim.config import Hessian, Part
from ttjax.optim.lagrangian import mm, weights

__all__ = [
    "Point",
    "problem_functions",
    "evaluate",
    "evaluate_supplied",
    "evaluate_structured",
    "secant_update",
    "point_finite",
    "args_have_nan",
]


class Point(NamedTuple):
    """Everything known at one point: values, first derivatives and the Lagrangian's Hessian."""

    x: jax.Array  # (n,)
    f: jax.Array  # (): f + ½‖r‖²
    h: jax.Array  # (m_eq,)
    g: jax.Array  # (m_in,)
    df: jax.Array  # (n,)
    jh: jax.Array  # (m_eq, n)
    jg: jax.Array  # (m_in, n)
    hess: jax.Array  # (n, n): ∇²(f + ½‖r‖² + w_eqᵀc_eq + w_inᵀc_in) with the multipliers then current
    # ("exact"), or ∇²f + J_rᵀJ_r ("structured": the constraint curvature is the state's secant matrix)


def problem_functions(objective, eq, ineq, residuals, args, dtype):
    """f, (r, c_eq, c_in), their union fc and the merit's values (f + ½‖r‖², c_eq, c_in), for ``args``.

    r, c_eq and c_in that are ``Part``s of one function are computed by one call of it."""

    def fobj(x):
        f = jnp.asarray(objective(x, args), dtype)
        if f.shape != ():
            raise ValueError(f"objective: must return a scalar, got shape {f.shape}")
        return f

    given = [fn for fn in (residuals, eq, ineq) if fn is not None]
    shared = bool(given) and all(isinstance(fn, Part) and fn.vectors is given[0].vectors for fn in given)

    def fres(x):
        out = given[0].vectors(x, args) if shared else None  # parts of one function: one call for all
        call = (lambda fn: out[fn.index]) if shared else (lambda fn: fn(x, args))
        vec = lambda fn: jnp.zeros(0, dtype) if fn is None else jnp.atleast_1d(jnp.asarray(call(fn), dtype))
        r, h, g = vec(residuals), vec(eq), vec(ineq)
        if r.ndim != 1 or h.ndim != 1 or g.ndim != 1:
            raise ValueError(f"residuals/eq/ineq: must return vectors, got shapes {r.shape}, {h.shape}, {g.shape}")
        return r, h, g

    def fc(x):
        return (fobj(x), *fres(x))

    def values(x):
        f, r, h, g = fc(x)
        return f + 0.5 * mm(r, r), h, g

    return fobj, fres, fc, values


def evaluate(fc, x, lam, mu, rho) -> Point:
    """Values, Jacobians and the Hessian of f + ½‖r‖² + wᵀc at x, with w the AL weights at x (one jacfwd pass)."""

    def total(x):
        f, r, h, g = fc(x)
        return f + 0.5 * mm(r, r), h, g

    def grad_lagrangian(x):
        (f, h, g), vjp = jax.vjp(total, x)
        w_h, w_g = jax.lax.stop_gradient(weights(h, g, lam, mu, rho))
        (grad,) = vjp((jnp.ones_like(f), w_h, w_g))
        out = (grad, f, h, g)
        return out, out

    (hess, df, jh, jg), (_, f, h, g) = jax.jacfwd(grad_lagrangian, has_aux=True)(x)
    return Point(x=x, f=f, h=h, g=g, df=df, jh=jh, jg=jg, hess=0.5 * (hess + hess.T))


def evaluate_supplied(fc, lagrangian_hessian: Hessian, args, x, lam, mu, rho) -> Point:
    """``evaluate`` with the problem's own Hessian of the Lagrangian: f, r, c and their Jacobians by one
    forward-mode pass, then ``lagrangian_hessian(x, args, w_eq, w_in)`` with the AL weights at x."""
    (f, r, h, g), (df, jr, jh, jg) = _values_and_jacobians(fc, x)
    w_h, w_g = weights(h, g, lam, mu, rho)
    hess = jnp.asarray(lagrangian_hessian(x, args, w_h, w_g), x.dtype)
    if hess.shape != (x.shape[0],) * 2:
        raise ValueError(f"lagrangian_hessian: must return an (n, n) matrix, got shape {hess.shape}")
    return _with_residuals(x, f, r, h, g, df, jr, jh, jg, 0.5 * (hess + hess.T))


def evaluate_structured(fobj, fres, x) -> Point:
    """f with its exact gradient and Hessian; r, c_eq, c_in with their Jacobians by one forward-mode pass.

    The stored curvature is ∇²f + J_rᵀJ_r (Gauss–Newton for ½‖r‖²); the constraints' curvature is the
    solver state's secant matrix.
    """
    (f, df), hess_f = _value_grad_hessian(fobj, x)
    (r, h, g), (jr, jh, jg) = _values_and_jacobians(fres, x)
    return _with_residuals(x, f, r, h, g, df, jr, jh, jg, 0.5 * (hess_f + hess_f.T) + mm(jr.T, jr))


def _with_residuals(x, f, r, h, g, df, jr, jh, jg, hess) -> Point:
    """The ``Point`` of f + ½‖r‖² (value and gradient) with the constraints and the given curvature."""
    return Point(x=x, f=f + 0.5 * mm(r, r), h=h, g=g, df=df + mm(jr.T, r), jh=jh, jg=jg, hess=hess)


def _value_grad_hessian(fobj, x):
    def grad_aux(x):
        f, grad = jax.value_and_grad(fobj)(x)
        return grad, (f, grad)

    hess, (f, grad) = jax.jacfwd(grad_aux, has_aux=True)(x)
    return (f, grad), hess


def _values_and_jacobians(fn, x):
    def with_aux(x):
        out = fn(x)
        return out, out

    jac, out = jax.jacfwd(with_aux, has_aux=True)(x)
    return out, jac


def secant_update(curv, s, y, skip: float = 1e-8):
    """Symmetric rank-one update of B ≈ Σ wᵢ∇²cᵢ so that B s = y, skipped when ill-defined (|vᵀs| small)."""
    v = y - mm(curv, s)
    vs = mm(v, s)
    ok = jnp.abs(vs) > skip * jnp.sqrt(mm(s, s) * mm(v, v)) + jnp.finfo(s.dtype).tiny
    upd = jnp.outer(v, v) / jnp.where(ok, vs, 1.0)
    new = curv + jnp.where(ok, upd, 0.0)
    return jnp.where(jnp.all(jnp.isfinite(new)), new, curv)


def point_finite(p: Point) -> jax.Array:
    """Whether every value and derivative stored at p is finite."""
    return jnp.all(jnp.asarray([jnp.all(jnp.isfinite(leaf)) for leaf in p]))


def args_have_nan(args) -> jax.Array:
    """Whether any floating-point leaf of a problem's ``args`` holds a NaN."""
    leaves = [jnp.asarray(a) for a in jax.tree_util.tree_leaves(args)]
    bad = [jnp.any(jnp.isnan(a)) for a in leaves if jnp.issubdtype(a.dtype, jnp.inexact)]
    return jnp.any(jnp.asarray(bad)) if bad else jnp.asarray(False)
