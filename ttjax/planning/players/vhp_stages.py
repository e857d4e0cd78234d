"""[M11] §III-A's four-stage movement of the VHP player as quintics (7–9), through a plan's hitting state.

For comparison with the executed movement (``Plan.evaluate``: hold, cubic strike, cubic return); not
executed by the closed loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.params import WAMParams
from ttjax.planning import limits, quintic
from ttjax.planning.players.vhp import VHPConfig
from ttjax.planning.types import Plan

__all__ = ["four_stage", "evaluate_four_stage", "chain_limits_ok"]


def four_stage(plan: Plan, vhp: VHPConfig = VHPConfig()) -> quintic.QuinticChain:  # noqa: B008
    """[M11] §III-A's movement as quintics (7–9) through the plan's hitting state.

    Stages (absolute time from the plan's start, knots t_0 … t_4):
      awaiting [0, t_1]: from (q₀, q̇₀, 0) to (q₀, 0, 0), waiting until the hitting point is well known;
      preparation [t_1, t_2]: to the backswing posture q_b = q_f − ½ q̇_f T_hit at rest (zero velocity and
        acceleration), t_2 = T − T_hit;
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
    q_b = plan.q_f - 0.5 * plan.qd_f * t_hit[..., None]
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
