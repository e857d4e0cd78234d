"""Resting-posture optimisation ([K18] 59–63): racket on the path point, within limits, statuses."""

import jax
import jax.numpy as jnp
import numpy as np

import ttjax
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import rest
from ttjax.planning.players import vhp
from ttjax.planning.types import Plan, PlanStatus

P = ttjax.Params()
Q_F = jnp.array(
    [
        [-0.9, 0.6, 0.1, 1.4, -1.5, 0.3, 0.2],
        [-0.6, 0.8, -0.2, 1.2, -1.7, -0.2, 0.1],
        [0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0],
    ]
)


@jax.jit
def _balls_and_points(pos, vel):
    """States 0.2 s after launch and the crossings of the VHP plane by their predicted paths."""

    def one(x, v):
        x, v = (a[-1] for a in predictmod.predict(x, v, None, P, horizon=0.2)[1:3])
        return (
            x,
            v,
            vhp.plane_crossing(predictmod.predict(x, v, None, P, horizon=1.6, integrator="rk4"), vhp.Y_VHP, P).pos,
        )

    return jax.vmap(one)(pos, vel)


def test_rest_posture_puts_the_racket_on_the_path_within_limits():
    launch_p = jnp.array([[0.4, -4.11, -0.76], [0.35, -4.11, -0.70]])
    launch_v = jnp.array([[-1.08, 4.80, 3.84], [-1.0, 4.7, 3.9]])
    x, v, points = _balls_and_points(launch_p, launch_v)
    pos = jnp.concatenate([x, jnp.array([[jnp.nan, -3.0, -0.5]])])
    vel = jnp.concatenate([v, jnp.array([[0.0, 4.0, 2.0]])])
    z3, z = jnp.zeros((3, 7)), jnp.zeros(3)
    plans = Plan(Q_F, z3, Q_F, z3, z + 0.8, Q_F, z + 1.0, z + 1.0, jnp.zeros(3, jnp.int32), z, z, z, z.astype(int))
    out, status = rest.with_rest_posture(plans, pos, vel, jnp.zeros((3, 3)), P)
    assert list(np.asarray(status)) == [PlanStatus.CONVERGED, PlanStatus.CONVERGED, PlanStatus.INVALID_BALL]
    q = out.q_rest
    assert bool(jnp.all(jnp.isfinite(q)))
    np.testing.assert_array_equal(q[2], Q_F[2])  # unchanged where the optimisation had no point
    lo, hi = jnp.asarray(P.wam.q_min), jnp.asarray(P.wam.q_max)
    assert bool(jnp.all((q >= lo - 1e-9) & (q <= hi + 1e-9)))
    racket = kinematics.racket_pose(q[:2], P.wam)[0]
    assert float(jnp.max(jnp.linalg.norm(racket - points, axis=-1))) < 1e-3
