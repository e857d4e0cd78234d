"""Differentiable plans of the optimising players: ``jax.grad`` through a strike plan (docs/gradients.md).

A plan of the Focused or Defensive Player ([K18] §4.1–4.2) is x*(θ) = (q_f, q̇_f, T)*, the solution of a
constrained problem whose data θ — the ball's state and spin, the goal b_goal, T_land, the ball and arm
parameters, q₀, q̇₀ and the rest posture — enter through the pipeline's preparation (``pipeline.prepare``:
the prediction (9–13), the hitting window, the racket table (21, 16)), which is differentiated by plain
autodiff, and the solve, differentiated by the implicit-function theorem at its KKT point
(``ttjax.optim.implicit``): one linear system per ball, never the solver's iterations.

``plan`` (``ttjax.plan_differentiable``) is ``ttjax.plan`` for the Focused and Defensive Players with that
rule: the same ``Plan`` (same status codes, same solution up to rounding: one vmapped solve, no refilled
lanes), differentiable in reverse mode (``jax.grad``, ``jax.vjp``, ``jax.jacrev``) with respect to every
floating-point input. The gradient of a ball whose plan is not CONVERGED (MAX_ITERATIONS included: its
optimality was not certified) is zero; ``Plan.status`` flags it.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ttjax.optim import implicit
from ttjax.params import Params
from ttjax.planning import inputs, pipeline
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus, StrikeRequest

__all__ = ["plan_one", "plan", "PLAYERS"]

PLAYERS = tuple(pipeline.PROBLEMS)
"""The players with a differentiable plan: the optimising ones ("focused", "defensive")."""

_CONSTANT_FIELDS = ("status", "iterations", "face", "eq_violation", "ineq_violation", "multipliers")


def _gate(plan: Plan) -> Plan:
    """The plan, its derivatives zero where it is not CONVERGED (values unchanged)."""
    converged = plan.status == PlanStatus.CONVERGED
    keep = lambda a: jnp.where(converged, a, jax.lax.stop_gradient(a))
    fields = {
        f: keep(getattr(plan, f)) for f in Plan._fields if f not in _CONSTANT_FIELDS and getattr(plan, f) is not None
    }
    constant = {f: jax.lax.stop_gradient(getattr(plan, f)) for f in _CONSTANT_FIELDS}
    return plan._replace(**fields, **constant)


def plan_one(
    request: StrikeRequest,
    params: Params,
    config: PlannerConfig = PlannerConfig(),  # noqa: B008 (frozen, hashable)
    *,
    player: str = "focused",
) -> Plan:
    """Plan one strike (unbatched, jittable) like ``pipeline.plan_one``, differentiable in ``request`` and
    ``params`` (module doc). A cold start: the IK start and its multipliers carry no derivative."""
    if player not in PLAYERS:
        raise ValueError(f"player: {player!r} has no differentiable plan (expected one of {', '.join(PLAYERS)})")
    prep = pipeline.prepare(request, params, config)
    prep = prep._replace(x0=jax.lax.stop_gradient(prep.x0), multipliers=None)
    return _gate(pipeline.solve_prepared(prep, player, config, solve=implicit.solve))


@partial(jax.jit, static_argnames=("player", "config"))
def _plan_flat(request: StrikeRequest, params: Params, *, player: str, config: PlannerConfig) -> Plan:
    return jax.vmap(lambda r: plan_one(r, params, config, player=player))(request)


def plan(
    q0,
    qd0,
    ball_pos,
    ball_vel,
    *,
    player: str = "focused",
    spin=None,
    goal=None,
    t_land=None,
    q_rest=None,
    params: Params | None = None,
    config: PlannerConfig | None = None,
) -> Plan:
    """``ttjax.plan`` of the Focused or Defensive Player, differentiable by the implicit-function theorem.

    Arguments as for ``ttjax.plan`` (batched over leading dimensions; defaults: no spin, the centre of the
    opponent's court, ``config.t_land``, q_rest = q0), without ``init`` (a cold start). Jitted (compiled once
    per player, config and shapes); use it under ``jax.grad`` / ``jax.jacrev`` with respect to any of the
    floating-point inputs, ``params`` included. Balls whose plan is not CONVERGED have zero gradient.
    """
    if not isinstance(player, str) or player not in PLAYERS:
        raise ValueError(f"player: {player!r} has no differentiable plan (expected one of {', '.join(PLAYERS)})")
    if params is not None and not isinstance(params, Params):
        raise TypeError(f"params: expected a ttjax.Params or None, got {type(params).__name__}")
    if config is not None and not isinstance(config, PlannerConfig):
        raise TypeError(f"config: expected a PlannerConfig or None, got {type(config).__name__}")
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    f = inputs.flatten_inputs(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params, config.t_land)
    return inputs.unflatten(_plan_flat(f.request, params, player=player, config=config), f.batch)
