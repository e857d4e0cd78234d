"""One iteration of ``ttjax.optim.constrained`` (the method is described there): a multiplier update folded
into the step, a projected trust-region Newton step on the piecewise-quadratic model of L_A, its acceptance,
the trust radius and the KKT test. ``State`` is what the ``lax.while_loop`` carries.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ttjax.optim.compact import lane_cond
from ttjax.optim.config import SolverConfig
from ttjax.optim.evaluation import Point, point_finite, secant_update
from ttjax.optim.lagrangian import kkt, local_penalty_cap, merit, mm, model, penalty_cap, weights
from ttjax.optim.trust_region import second_order_correction, trust_region_step

__all__ = ["State", "step"]


class State(NamedTuple):
    """The iteration's state for one problem (the ``lax.while_loop`` carry)."""

    point: Point
    lam: jax.Array
    mu: jax.Array
    rho: jax.Array
    radius: jax.Array  # trust-region radius (Euclidean norm in x)
    stat: jax.Array  # stationarity of L_A at the point, with the current multipliers
    inner: jax.Array  # Newton steps since the last multiplier update
    stat_ref: jax.Array  # stationarity right after the last multiplier update
    viol_ref: jax.Array  # violation measure at the last multiplier update
    k: jax.Array  # loop iterations; the first only evaluates x0, so Newton steps = k − 1
    stale: jax.Array  # the point's Hessian predates a multiplier update whose step was rejected
    curv: jax.Array  # (n, n) secant estimate of Σ wᵢ∇²cᵢ ("structured"; zeros for "exact")
    done: jax.Array
    ok: jax.Array  # False: INVALID


def _face_step(x, lower, upper, held0, radius, grad, hess, cond=lax.cond):
    """The projected trust-region step from x: solved with the variables ``held0`` held; variables that
    it carries out of the box are pinned at the bound they hit and the step is solved once more on the
    remaining face (``cond``: ``lax.cond``, or ``lane_cond`` to solve it in a batch only for the problems
    that need it). Returns the step (inside the box), whether it is finite, and the held variables."""
    zeros = jnp.zeros_like(x)
    d = trust_region_step(hess, grad + mm(hess, zeros), radius, ~held0)
    pinned = ~held0 & ((x + d <= lower) | (x + d >= upper))
    s_pinned = jnp.where(pinned, jnp.clip(x + d, lower, upper) - x, zeros)

    def on_face(op):
        hess, grad, s_pinned, radius, held, _ = op
        return trust_region_step(hess, grad + mm(hess, s_pinned), radius, ~held)

    again = jnp.any(pinned)
    held = jnp.where(again, held0 | pinned, held0)
    s_pinned = jnp.where(again, s_pinned, zeros)
    d = cond(again, on_face, lambda op: op[-1], (hess, grad, s_pinned, radius, held, d))
    d_ok = jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(s_pinned))
    return jnp.clip(x + jnp.where(d_ok, d + s_pinned, 0.0), lower, upper) - x, d_ok, held


def step(state: State, evaluate, lower, upper, config: SolverConfig, values=None) -> State:
    """One iteration: maybe update the multipliers, take one projected trust-region Newton step, test KKT.

    The very first iteration (k = 0) only evaluates the starting point (stored in ``state.point.x``), so
    the derivative code appears once in the compiled loop.
    """
    p, lam, mu, rho = state.point, state.lam, state.mu, state.rho
    first = state.k == 0
    # Re-evaluate the current point instead of stepping (as at k = 0) when the step taken with the
    # one-step-old curvature right after a multiplier update failed: the stale model, not the radius, was
    # the problem, and repeating it would only shrink the region.
    refresh = first | state.stale
    cond = lane_cond if config.compact_branches else lax.cond
    dtype = p.x.dtype
    eps = jnp.finfo(dtype).eps

    # Multiplier update, folded into this step.
    solved = state.stat <= jnp.maximum(config.grad_tol, config.inner_rtol * state.stat_ref)
    update = (solved | (state.inner >= config.max_inner)) & ~refresh
    w_h, w_g = weights(p.h, p.g, lam, mu, rho)
    viol = jnp.maximum(jnp.max(jnp.abs(p.h), initial=0.0), jnp.max(jnp.abs(jnp.maximum(p.g, -mu / rho)), initial=0.0))
    # Grow the penalty only after a real inner solve: a forced update says nothing about ρ being too small.
    # ... and only while the violation is above the tolerance: a larger ρ then buys nothing and makes the
    # tangential steps fail (a step along the curved constraints of length s costs ρ‖c(x + s)‖² ~ ρκ²s⁴).
    # (Growing down to a tenth of the tolerance took the Defensive Player's ρ to 1e5–1e7 at violations of
    # 1e-5 and left it crawling along its landing constraints to the iteration budget.)
    grow = solved & (viol > config.feasibility_decrease * state.viol_ref) & (viol > config.feasibility_tol)
    lam = jnp.where(update, jnp.clip(w_h, -config.multiplier_max, config.multiplier_max), lam)
    mu = jnp.where(update, jnp.minimum(w_g, config.multiplier_max), mu)
    rho = jnp.where(update & grow, jnp.minimum(rho * config.penalty_growth, penalty_cap(config, dtype)), rho)
    viol_ref = jnp.where(update, viol, state.viol_ref)
    inner = jnp.where(update, 0, state.inner)

    # Projected trust-region Newton step on L_A with the (possibly new) multipliers.
    grad, hess = model(p, lam, mu, rho, state.curv)
    stat_new, _, _ = kkt(p, grad, lam, mu, rho, lower, upper)
    stat_ref = jnp.where(update, stat_new, state.stat_ref)
    # Projected Newton: variables at a bound are held if the gradient pushes them out. Variables that the
    # step would carry out of the box are pinned at the bound they hit (or stay, if already there) and the
    # step is re-solved on the remaining face (a second pass, only when needed), so projection does not
    # spoil the Newton step.
    at_lower, at_upper = p.x <= lower, p.x >= upper
    held0 = (at_lower & (grad > 0.0)) | (at_upper & (grad < 0.0))

    def face_step(grad, hess):
        return _face_step(p.x, lower, upper, held0, state.radius, grad, hess, cond)

    def model_decrease(s):
        """m(0) − m(s) of the piecewise-quadratic model of L_A: the Lagrangian's curvature, the equality
        penalty, and each inequality's shifted penalty max(0, μ + ρ(g + ∇g s))² / 2ρ, exactly."""
        hl = p.hess + state.curv
        h_lin, g_lin = p.h + mm(p.jh, s), p.g + mm(p.jg, s)

        def pen(h, g):
            shifted = jnp.maximum(mu + rho * g, 0.0)
            return mm(lam, h) + 0.5 * rho * mm(h, h) + mm(shifted, shifted) / (2.0 * rho)

        return -(mm(p.df, s) + 0.5 * mm(mm(s, hl), s) + pen(h_lin, g_lin) - pen(p.h, p.g))

    s_newton, d_ok, held = face_step(grad, hess)
    # The model is piecewise quadratic (an inequality's penalty switches on where μ + ρ(g + ∇g s) > 0).
    # When the step lands on another piece than s = 0's, solve once more with that piece's quadratic and
    # keep the better step: otherwise a step that activates a nearly active constraint is mispredicted
    # by ρ/2 (g + ∇g s)², rejected, and the region shrinks to crawl along the constraint.
    active0 = mu + rho * p.g > 0.0
    active1 = mu + rho * (p.g + mm(p.jg, s_newton)) > 0.0
    switched = d_ok & jnp.any(active1 != active0)

    def second_piece(op):
        p, lam, mu, rho, curv, active, lower, upper, held0, radius, _ = op
        g2, h2 = model(p, lam, mu, rho, curv, active=active)
        return _face_step(p.x, lower, upper, held0, radius, g2, h2, cond)

    piece_op = (p, lam, mu, rho, state.curv, active1, lower, upper, held0, state.radius, (s_newton, d_ok, held))
    s2, ok2, held2 = cond(switched, second_piece, lambda op: op[-1], piece_op)
    better = switched & ok2 & (model_decrease(s2) > model_decrease(s_newton))
    s_newton = jnp.where(better, s2, s_newton)
    held = jnp.where(better, held2, held)
    # Safeguard: the projected Cauchy step (steepest descent, model-optimal length, inside the region).
    g_free = jnp.where(held0, 0.0, grad)
    gg, ghg = mm(g_free, g_free), mm(mm(g_free, hess), g_free)
    t_cauchy = state.radius / jnp.maximum(jnp.sqrt(gg), jnp.finfo(dtype).tiny)
    t_cauchy = jnp.where(ghg > 0.0, jnp.minimum(t_cauchy, gg / jnp.where(ghg > 0.0, ghg, 1.0)), t_cauchy)
    s_cauchy = jnp.clip(p.x - t_cauchy * g_free, lower, upper) - p.x

    use_newton = d_ok & (model_decrease(s_newton) >= 0.5 * model_decrease(s_cauchy))
    s = jnp.where(use_newton, s_newton, s_cauchy)
    x_trial = jnp.where(refresh, p.x, p.x + s)
    s = x_trial - p.x
    s_norm = jnp.sqrt(mm(s, s))
    predicted = model_decrease(s)

    trial = evaluate(x_trial, lam, mu, rho)
    trial_ok = point_finite(trial)
    merit_here = merit(p.f, p.h, p.g, lam, mu, rho)
    merit_trial = jnp.where(trial_ok, merit(trial.f, trial.h, trial.g, lam, mu, rho), jnp.inf)
    actual = merit_here - merit_trial
    ratio = jnp.where(predicted > 0.0, actual / jnp.where(predicted > 0.0, predicted, 1.0), -jnp.inf)
    noise = 100.0 * eps * (1.0 + jnp.abs(merit_here))  # below this, decreases are rounding
    accept = trial_ok & (s_norm > 0.0) & ((ratio > 1e-4) | ((predicted <= noise) & (actual >= -noise)))
    accept = jnp.where(refresh, trial_ok, accept)
    radius = jnp.where(
        ratio < 0.25,
        0.25 * jnp.where(s_norm > 0.0, s_norm, state.radius),
        jnp.where((ratio > 0.75) & (s_norm > 0.99 * state.radius), 2.0 * state.radius, state.radius),
    )
    radius = jnp.where(refresh | update | ((predicted <= noise) & accept), state.radius, radius)
    # A Newton step that lost to the Cauchy step on the piecewise model (it switched inequality pieces that
    # the quadratic it was solved on does not see, e.g. along negative curvature into the joint limits) says
    # that the region is too large for that quadratic: halve it to the Newton step, so that the next one is
    # solved where its quadratic holds. Otherwise an accepted Cauchy step keeps the radius and the iteration
    # crawls by steepest descent to the budget.
    discarded = ~refresh & d_ok & ~use_newton
    radius = jnp.where(discarded, jnp.minimum(radius, 0.5 * jnp.sqrt(mm(s_newton, s_newton))), radius)
    x_scale = 1.0 + jnp.max(jnp.abs(p.x))
    radius = jnp.clip(radius, eps * x_scale, config.max_radius)
    stall = jnp.maximum(config.step_tol, 100.0 * eps) * x_scale  # no progress possible at this precision
    point = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), trial, p)
    corrected = jnp.asarray(False)
    if values is not None and config.second_order_correction:
        try_soc = ~refresh & trial_ok & ~accept & use_newton & (s_norm > 0.0)
        active_in = mu + rho * p.g > 0.0

        def soc(_):
            sc = second_order_correction(p, trial, s, ~held, active_in)
            x_soc = jnp.clip(x_trial + jnp.where(jnp.all(jnp.isfinite(sc)), sc, 0.0), lower, upper)
            f_s, h_s, g_s = values(x_soc)
            m_s = merit(f_s, h_s, g_s, lam, mu, rho)
            ok_s = jnp.isfinite(m_s) & jnp.all(jnp.isfinite(h_s)) & jnp.all(jnp.isfinite(g_s))
            good = ok_s & ((merit_here - m_s) > 1e-4 * predicted) & (predicted > 0.0)
            return good, x_soc, f_s, h_s, g_s

        def no_soc(_):
            return jnp.asarray(False), p.x, p.f, p.h, p.g

        corrected, x_soc, f_s, h_s, g_s = lax.cond(try_soc, soc, no_soc, None)
        corrected = corrected & try_soc
        # values at the corrected point; its derivatives are evaluated by the next iteration (stale)
        soc_point = p._replace(x=x_soc, f=f_s, h=h_s, g=g_s)
        point = jax.tree_util.tree_map(lambda a, b: jnp.where(corrected, a, b), soc_point, point)
        radius = jnp.where(corrected, state.radius, radius)
    # Local phase: after a successful interior Newton step, take the multipliers of the step's linearised
    # KKT system, λ + ρ(c + J s) (the stabilised-SQP update), instead of waiting for an inner solve.
    newton_step = accept & ~refresh & use_newton & (s_norm < 0.99 * state.radius) & (ratio > 0.5)
    newton_step = newton_step & config.newton_multipliers
    lam_lin = jnp.clip(lam + rho * (p.h + mm(p.jh, s)), -config.multiplier_max, config.multiplier_max)
    mu_lin = jnp.minimum(jnp.maximum(mu + rho * (p.g + mm(p.jg, s)), 0.0), config.multiplier_max)
    lam = jnp.where(newton_step, lam_lin, lam)
    mu = jnp.where(newton_step, mu_lin, mu)

    curv = state.curv
    if config.hessian == "structured":
        # Secant pair of the constraints' curvature: the change of Σ wᵢ∇cᵢ along the accepted step, with
        # the weights w at the new point.
        w_h, w_g = weights(trial.h, trial.g, lam, mu, rho)
        y = mm((trial.jh - p.jh).T, w_h) + mm((trial.jg - p.jg).T, w_g)
        curv = jnp.where(accept & ~refresh & (s_norm > 0.0), secant_update(curv, s, y), curv)
    grad, _ = model(point, lam, mu, rho, curv)
    stat, viol_kkt, compl = kkt(point, grad, lam, mu, rho, lower, upper)
    converged = (stat <= config.grad_tol) & (viol_kkt <= config.feasibility_tol) & (compl <= config.feasibility_tol)
    converged = converged & ~corrected  # the corrected point's derivatives are not known yet
    # The Newton multipliers make the step one of stabilised SQP with regularisation δ = 1/ρ, which converges
    # only linearly at a fixed δ (by ≈ 0.8 a step at ρ = 10 on Focused Player balls, whose forced multiplier
    # updates then undid the progress every max_inner steps) and superlinearly with δ of the order of the KKT
    # residual r (Hager 1999, Wright 2002): after a Newton step raise ρ to 1/r, by at most ``penalty_growth``
    # a step, and only as far as the stationarity test can still see grad_tol through ρ × the rounding of
    # the constraints (``local_penalty_cap``).
    residual = jnp.maximum(jnp.maximum(stat, viol_kkt), compl)
    rho_local = jnp.minimum(1.0 / jnp.maximum(residual, jnp.finfo(dtype).tiny), config.penalty_growth * rho)
    rho_local = jnp.minimum(rho_local, local_penalty_cap(config, dtype))
    rho = jnp.where(newton_step & ~converged, jnp.maximum(rho, rho_local), rho)
    bad_start = first & ~trial_ok  # non-finite objective or derivatives at x0: INVALID
    return State(
        point=point,
        lam=lam,
        mu=mu,
        rho=rho,
        radius=radius,
        stat=stat,
        inner=jnp.where(first, 0, inner + ((accept & ~refresh) | corrected).astype(inner.dtype)),
        stat_ref=jnp.where(first, stat, stat_ref),
        viol_ref=viol_ref,
        k=state.k + 1,
        stale=(update & ~accept) | corrected,
        curv=curv,
        done=converged | bad_start | (radius <= stall),
        ok=state.ok & ~bad_start,
    )
