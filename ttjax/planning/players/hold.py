"""The "hold" player: the arm stays where it is (a converged plan with q_f = q₀, q̇_f = 0), for tests and as
the closed loop's plan before its first one."""

from __future__ import annotations

import jax.numpy as jnp

from ttjax.params import Params
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus, StrikeRequest

__all__ = ["HOLD_T", "T_REST", "make_plan", "plan_one"]

HOLD_T = 0.5
"""The hold plan's hitting time T, s."""

T_REST = 1.0
"""Return duration of a hand-made plan, s ([K18] §4)."""


def make_plan(q0, qd0, q_f, qd_f, T, q_rest, status, face=1.0) -> Plan:
    """A ``Plan`` from its cubic ends, with zero cost / violation fields (for players without a solver)."""
    z = jnp.zeros_like(jnp.asarray(T))
    return Plan(
        q0=q0,
        qd0=qd0,
        q_f=q_f,
        qd_f=qd_f,
        T=jnp.asarray(T),
        q_rest=q_rest,
        T_rest=z + T_REST,
        face=z + face,
        status=jnp.asarray(status, jnp.int32),
        cost=z,
        eq_violation=z,
        ineq_violation=z,
        iterations=jnp.zeros((), jnp.int32),
    )


def plan_one(
    request: StrikeRequest, params: Params | None = None, config: PlannerConfig | None = None, init: Plan | None = None
) -> Plan:
    """Stay at q₀: a converged plan with q_f = q₀, q̇_f = 0, T = ``HOLD_T``, returning to q₀ (``PlanFn``)."""
    del params, config, init
    q0 = request.q0
    return make_plan(
        q0, request.qd0, q0, jnp.zeros_like(request.qd0), jnp.asarray(HOLD_T, q0.dtype), q0, PlanStatus.CONVERGED
    )
