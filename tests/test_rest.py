"""Resting-posture optimisation ([K18] 59–63): racket on the path point, within limits, statuses."""

import jax.numpy as jnp
import numpy as np

import ttjax
from ttjax import kinematics
from ttjax.plan_types import PlanStatus
from ttjax.players import rest

P = ttjax.Params()
Q_F = jnp.array(
    [
        [-0.9, 0.6, 0.1, 1.4, -1.5, 0.3, 0.2],
        [0.4, 0.8, -0.2, 1.2, -1.7, -0.2, 0.1],
        [0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0],
    ]
)
POINTS = jnp.array([[0.35, -0.6, -0.45], [-0.2, -0.6, -0.55], [jnp.nan, -0.6, -0.5]])


def test_rest_posture_meets_its_constraints():
    q, status = rest.rest_postures(Q_F, POINTS, P)
    status = np.asarray(status)
    assert list(status) == [PlanStatus.CONVERGED, PlanStatus.CONVERGED, PlanStatus.INVALID_BALL]
    assert bool(jnp.all(jnp.isfinite(q)))
    lo, hi = jnp.asarray(P.wam.q_min), jnp.asarray(P.wam.q_max)
    assert bool(jnp.all((q >= lo - 1e-9) & (q <= hi + 1e-9)))
    racket = kinematics.racket_pose(q[:2], P.wam)[0]
    assert float(jnp.max(jnp.linalg.norm(racket - POINTS[:2], axis=-1))) < 1e-3
