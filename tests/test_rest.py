"""Resting-posture optimisation ([K18] 59–63): racket on the path point, within limits, statuses."""

import jax.numpy as jnp
import numpy as np

import ttjax
from ttjax import ball, kinematics
from ttjax.plan_types import Plan, PlanStatus
from ttjax.players import rest, vhp

P = ttjax.Params()
Q_F = jnp.array(
    [
        [-0.9, 0.6, 0.1, 1.4, -1.5, 0.3, 0.2],
        [-0.6, 0.8, -0.2, 1.2, -1.7, -0.2, 0.1],
        [0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0],
    ]
)


def _after_launch(pos, vel, t=0.2):
    pred = ball.predict(jnp.asarray(pos), jnp.asarray(vel), None, P, horizon=t)
    return pred.pos[-1], pred.vel[-1]


def test_rest_posture_puts_the_racket_on_the_path_within_limits():
    a = _after_launch([0.4, -4.11, -0.76], [-1.08, 4.80, 3.84])
    b = _after_launch([0.35, -4.11, -0.70], [-1.0, 4.7, 3.9])
    pos = jnp.stack([a[0], b[0], jnp.array([jnp.nan, -3.0, -0.5])])
    vel = jnp.stack([a[1], b[1], jnp.array([0.0, 4.0, 2.0])])
    z3, z = jnp.zeros((3, 7)), jnp.zeros(3)
    plans = Plan(Q_F, z3, Q_F, z3, z + 0.8, Q_F, z + 1.0, z + 1.0, jnp.zeros(3, jnp.int32), z, z, z, z.astype(int))
    out, status = rest.with_rest_posture(plans, pos, vel, jnp.zeros((3, 3)), P)
    assert list(np.asarray(status)) == [PlanStatus.CONVERGED, PlanStatus.CONVERGED, PlanStatus.INVALID_BALL]
    q = out.q_rest
    assert bool(jnp.all(jnp.isfinite(q)))
    np.testing.assert_array_equal(q[2], Q_F[2])  # unchanged where the optimisation had no point
    lo, hi = jnp.asarray(P.wam.q_min), jnp.asarray(P.wam.q_max)
    assert bool(jnp.all((q >= lo - 1e-9) & (q <= hi + 1e-9)))
    for i in (0, 1):
        pred = ball.predict(pos[i], vel[i], None, P, horizon=1.6)
        point = vhp.plane_crossing(pred, vhp.Y_VHP, P).pos
        assert float(jnp.linalg.norm(kinematics.racket_pose(q[i], P.wam)[0] - point)) < 1e-3
