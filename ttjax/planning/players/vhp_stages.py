"""[M11] §III-A's four-stage movement of the VHP player as quintics (7–9), through a plan's hitting state.

A plan is executed either as it evaluates (``Plan.evaluate``: hold, cubic strike, cubic return; movement
"plan") or as [M11]'s four quintic stages through its hitting state (movement "four_stage"):
``evaluate_movement`` is what ``ttjax.planning.verify.verify_plan`` and the closed loop
(``ttjax.sim.SimConfig.movement``) execute. The four stages are not the plan's cubics, so their joint
limits are checked on their own (``chain_limits_ok``): a plan whose four-stage movement leaves the joint
ranges is not executable that way (the loop marks it INFEASIBLE).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.params import WAMParams
from ttjax.planning import limits, quintic
from ttjax.planning.players.vhp import VHPConfig
from ttjax.planning.types import Plan, PlanStatus

__all__ = [
    "MOVEMENTS",
    "four_stage",
    "evaluate_four_stage",
    "evaluate_movement",
    "movement_start",
    "chain_limits_ok",
    "with_movement_status",
]

MOVEMENTS = ("plan", "four_stage")
"""How a plan is executed: "plan" (``Plan.evaluate``) or "four_stage" ([M11]'s quintic stages, ``four_stage``)."""


def four_stage(plan: Plan, vhp: VHPConfig = VHPConfig(), wam: WAMParams | None = None) -> quintic.QuinticChain:  # noqa: B008
    """[M11] §III-A's movement as quintics (7–9) through the plan's hitting state.

    Stages (absolute time from the plan's start, knots t_0 … t_4):
      awaiting [0, t_1]: from (q₀, q̇₀, 0) to (q₀, 0, 0), waiting until the hitting point is well known;
      preparation [t_1, t_2]: to the backswing posture q_b = q_f − ½ q̇_f T_hit at rest (zero velocity and
        acceleration), t_2 = T − T_hit; q_b is clipped to the joint range of ``wam`` (default ``WAMParams()``):
        a hitting posture near a joint's end (the wrist at ±1.5 rad for balls straight at the centre
        posture) would otherwise swing back past it;
      hitting [t_2, T]: to (q_f, q̇_f, 0), T_hit = ``vhp.hitting_time`` (≈ 80 ms) — a constant-acceleration
        swing would cover ½ q̇_f T_hit, which is what the backswing provides;
      finishing [T, T + T_rest]: decelerate to the rest posture (q_rest, 0, 0).
    The preparation lasts ``vhp.preparation_time`` or what remains before the hitting stage (at least
    1 ms for the awaiting stage). Batched over the plan's shape.
    """
    T, T_rest = plan.T, jnp.broadcast_to(plan.T_rest, plan.T.shape)
    t_hit = jnp.minimum(vhp.hitting_time, 0.5 * T)
    t2 = T - t_hit
    t1 = jnp.maximum(t2 - vhp.preparation_time, jnp.minimum(1e-3, 0.5 * t2))
    zero = jnp.zeros_like(plan.q_f)
    wam = WAMParams() if wam is None else wam
    # The backswing of a hitting posture near a joint's end would leave its range: it stops at the limit
    # (a shorter, faster hitting stage for that joint).
    q_b = jnp.clip(plan.q_f - 0.5 * plan.qd_f * t_hit[..., None], jnp.asarray(wam.q_min), jnp.asarray(wam.q_max))
    q = jnp.stack([plan.q0, plan.q0, q_b, plan.q_f, plan.q_rest])
    qd = jnp.stack([plan.qd0, zero, zero, plan.qd_f, zero])
    qdd = jnp.stack([zero] * 5)
    times = jnp.stack([jnp.zeros_like(T), t1, t2, T, T + T_rest])
    return quintic.quintic_chain(q, qd, qdd, times)


def evaluate_four_stage(chain: quintic.QuinticChain, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Joint position, velocity and acceleration of a four-stage movement at absolute times t (s)."""
    return quintic.evaluate_chain(chain, t)


def chain_limits_ok(chain: quintic.QuinticChain, wam: WAMParams, samples: int = 400, tol: float = 1e-3):
    """Joint limits met at ``samples`` uniform times of an (unbatched) four-stage movement."""
    t = jnp.linspace(chain.times[0], chain.times[-1], samples)
    return jnp.all(limits.within_limits(*quintic.evaluate_chain(chain, t), wam, tol))


def evaluate_movement(plan: Plan, t: jax.Array, movement: str = "plan") -> tuple[jax.Array, jax.Array, jax.Array]:
    """Joint position, velocity and acceleration at times t (s since the plan began) of the movement that
    executes ``plan``: ``Plan.evaluate`` ("plan") or the four stages of ``four_stage`` ("four_stage"),
    whose stages end at rest at T + T_rest. Broadcasts like ``Plan.evaluate``."""
    if movement == "plan":
        return plan.evaluate(t)
    if movement != "four_stage":
        raise ValueError(f"movement: expected one of {', '.join(map(repr, MOVEMENTS))}, got {movement!r}")
    return evaluate_four_stage(four_stage(plan), t)


def movement_start(plan: Plan, t: jax.Array, movement: str = "plan") -> jax.Array:
    """Start (s since the plan began) of the piece of the movement that time t lies in (``Plan.piece_start``,
    or the four-stage knot t_k at or before t), where the joint acceleration may jump."""
    if movement == "plan":
        return plan.piece_start(t)
    times = four_stage(plan).times
    t = jnp.asarray(t)
    return jnp.max(jnp.where(times <= t, times, 0.0), axis=0)


def with_movement_status(plan: Plan, movement: str, wam: WAMParams) -> Plan:
    """``plan`` (unbatched) with the status INFEASIBLE where it is usable but its ``movement`` is not: the
    four stages are not the plan's cubics, so their joint limits (``chain_limits_ok``) are their own. A
    "plan" movement is the one its player checked: the plan is returned as it is."""
    if movement == "plan":
        return plan
    bad = plan.ok & ~chain_limits_ok(four_stage(plan), wam)
    return plan._replace(status=jnp.where(bad, PlanStatus.INFEASIBLE, plan.status).astype(plan.status.dtype))
