"""Inverse kinematics reaches reachable racket poses within 1 mm and 1e-3 in the normal."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import WAMParams
from ttjax.physics import kinematics
from ttjax.planning import ik

WAM = WAMParams()
Q_CENTRE = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])


def test_ik_reaches_random_reachable_targets():
    key = jax.random.PRNGKey(0)
    dq = 0.4 * jax.random.uniform(key, (12, 7), minval=-1, maxval=1)
    q_true = jnp.clip(Q_CENTRE + dq, jnp.array(WAM.q_min) + 0.1, jnp.array(WAM.q_max) - 0.1)
    pos, rot = jax.vmap(kinematics.racket_pose)(q_true)
    normal = kinematics.racket_normal(rot)
    solve = jax.jit(jax.vmap(lambda p, n: ik.solve_ik(p, n, Q_CENTRE, WAM, comfort_weight=1e-3, iterations=40)))
    res = solve(pos, normal)
    assert float(jnp.max(res.pos_error)) < 1e-3
    assert float(jnp.max(res.normal_error)) < 1e-3
    # and the reported errors are the true ones
    p2, r2 = jax.vmap(kinematics.racket_pose)(res.q)
    np.testing.assert_allclose(jnp.linalg.norm(p2 - pos, axis=-1), res.pos_error, atol=1e-12)
    assert bool(jnp.all(res.q >= jnp.array(WAM.q_min) - 1e-12)) and bool(jnp.all(res.q <= jnp.array(WAM.q_max) + 1e-12))


def test_velocity_ik_gives_the_wanted_racket_velocity():
    v = jnp.array([0.3, -2.0, 1.0])
    qd = ik.velocity_ik(Q_CENTRE, v, WAM, damping=0.0)
    np.testing.assert_allclose(kinematics.racket_jacobian(Q_CENTRE, WAM) @ qd, v, atol=1e-9)
