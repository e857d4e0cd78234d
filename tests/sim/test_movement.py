"""How a plan is executed: its own hold/cubic movement or [M11]'s four quintic stages (SimConfig.movement,
verify_plan(movement=...)); a four-stage movement over the joint limits says so."""

import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import sim
from ttjax.params import Params
from ttjax.planning.players import hold, vhp_stages
from ttjax.planning.types import PlanStatus
from ttjax.planning.verify import verify_plan

Q0 = jnp.asarray(sim.INIT_POSTURES["centre"])
T = 0.8


def _plan(elbow_speed: float, elbow_extra: float = 0.0):
    """A hand-made plan from rest at the centre posture to a hitting state 0.3 rad further (the elbow
    ``elbow_extra`` more), the elbow at ``elbow_speed`` rad/s at T."""
    q_f = (Q0 + 0.3).at[3].add(elbow_extra)
    qd_f = jnp.zeros(7).at[3].set(elbow_speed)
    return hold.make_plan(Q0, jnp.zeros(7), q_f, qd_f, jnp.asarray(T), Q0, PlanStatus.CONVERGED)


def test_four_stage_movement_passes_the_hitting_state_and_rests():
    plan = _plan(4.0)
    q, qd, qdd = vhp_stages.evaluate_movement(plan, jnp.asarray([0.0, T, T + 1.0]), "four_stage")
    np.testing.assert_allclose(q[1], plan.q_f, atol=1e-12)  # the hitting state at T, as the plan's
    np.testing.assert_allclose(qd[1], plan.qd_f, atol=1e-12)
    np.testing.assert_allclose(q[2], plan.q_rest, atol=1e-12)  # at rest at T + T_rest
    np.testing.assert_allclose(qd[2], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[0], Q0, atol=1e-12)
    np.testing.assert_allclose(vhp_stages.movement_start(plan, 0.5 * T, "plan"), plan.piece_start(0.5 * T))
    with pytest.raises(ValueError, match="^movement: expected one of 'plan', 'four_stage', got 'cubic'$"):
        vhp_stages.evaluate_movement(plan, 0.0, "cubic")


def test_four_stage_limits_are_its_own():
    """The elbow at 6 rad/s at the hit, 0.9 rad from its resting 1.5 rad: the plan's cubic return brakes it
    within its 3.1 rad limit (to 2.92 rad), the four stages' quintic finishing stage (zero acceleration at the
    hit) overshoots it (3.18 rad)."""
    from ttjax.planning.limits import within_limits

    plan = _plan(6.0, 0.3)
    wam = Params().wam
    t = jnp.linspace(0.0, T + 1.0, 901)
    assert bool(jnp.all(within_limits(*vhp_stages.evaluate_movement(plan, t, "plan"), wam, 1e-6)))
    q, _, _ = vhp_stages.evaluate_movement(plan, t, "four_stage")
    assert float(jnp.max(q[:, 3])) > wam.q_max[3] + 0.05
    assert not bool(vhp_stages.chain_limits_ok(vhp_stages.four_stage(plan), wam))
    assert bool(vhp_stages.chain_limits_ok(vhp_stages.four_stage(_plan(2.0)), wam))
    # the loop's acceptance: the status says the four-stage movement is not executable
    assert int(vhp_stages.with_movement_status(plan, "four_stage", wam).status) == PlanStatus.INFEASIBLE
    assert int(vhp_stages.with_movement_status(plan, "plan", wam).status) == PlanStatus.CONVERGED
    assert int(vhp_stages.with_movement_status(_plan(2.0), "four_stage", wam).status) == PlanStatus.CONVERGED


@pytest.mark.slow
def test_verify_plan_executes_the_movement_asked():
    """verify_plan(movement="four_stage") executes the four stages: their limits, not the plan's cubics'."""
    plan = _plan(6.0, 0.3)
    ball = jnp.asarray([0.0, -3.0, -0.5]), jnp.asarray([0.0, 4.0, 1.0])
    assert bool(verify_plan(plan, *ball, movement="plan", horizon=T + 1.0).limits_ok)
    assert not bool(verify_plan(plan, *ball, movement="four_stage", horizon=T + 1.0).limits_ok)
    with pytest.raises(ValueError, match="^movement: expected one of"):
        verify_plan(plan, *ball, movement="quintic")


def test_movement_is_validated():
    with pytest.raises(ValueError, match=r"^movement: expected one of 'plan', 'four_stage', got 'quintic'$"):
        sim.SimConfig(movement="quintic").validate()


def test_backswing_stops_at_the_joint_limit():
    """The wrist hitting at 1.5 rad while turning back at 3 rad/s (a ball straight at the centre posture):
    q_f − ½ q̇_f T_hit = 1.62 rad is past its 1.6 rad limit, so the backswing stops at the limit."""
    wam = Params().wam
    q_f = Q0.at[5].set(1.5)
    qd_f = jnp.zeros(7).at[5].set(-3.0)
    plan = hold.make_plan(Q0, jnp.zeros(7), q_f, qd_f, jnp.asarray(T), Q0, PlanStatus.CONVERGED)
    chain = vhp_stages.four_stage(plan)
    np.testing.assert_allclose(chain.stages.a[2, 0, 5], wam.q_max[5], atol=1e-12)  # the hitting stage starts at q_max
    q, qd, _ = vhp_stages.evaluate_four_stage(chain, T)
    np.testing.assert_allclose((q[5], qd[5]), (1.5, -3.0), atol=1e-12)  # the hitting state is kept
    assert bool(vhp_stages.chain_limits_ok(chain, wam))
