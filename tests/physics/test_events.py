"""The simulator's per-tick ball (``ttjax.physics.events``): accurate integration of the flight (9) with its events."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics import events
from ttjax.physics import predict as predictmod

DT = 0.002
FINE = 40  # reference substeps per tick: RK4 at 50 µs


def _ticks(pos, vel, spin, params, n):
    """The ball over n ticks of ``events.ball_tick`` with no racket in reach: positions (n, 3), final flight."""
    far = events.Racket(jnp.array([0.0, 10.0, 10.0]), jnp.array([0.0, 1.0, 0.0]), jnp.zeros(3))

    def body(fl, k):
        tick = events.ball_tick(fl, jnp.zeros((), bool), k * DT, spin, far, far, True, params, DT)
        return tick.flight, tick.flight.pos

    fl, path = jax.lax.scan(body, events.empty_flight(pos, vel), jnp.arange(n))
    return path, fl


def test_free_flight_matches_a_fine_rk4_reference():
    """1 s of free flight with drag and Magnus force (no table under it): within 0.5 mm of RK4 at 50 µs at
    every tick. Symplectic Euler at 2 ms ([K18] eq. 1) is centimetres away and fails this."""
    params = Params()
    pos, vel, spin = jnp.array([0.1, -3.5, 1.0]), jnp.array([0.3, 4.5, 5.0]), jnp.array([-300.0, 20.0, 0.0])
    path, _ = _ticks(pos, vel, spin, params, 500)

    def fine(state, _):
        p, v = jax.lax.fori_loop(
            0, FINE, lambda _, s: ballmod.step_rk4(s[0], s[1], spin, DT / FINE, params.ball), state
        )
        return (p, v), p

    _, ref = jax.lax.scan(fine, (pos, vel), None, length=500)
    assert float(jnp.min(ref[:, 2])) > params.table.z + 0.1  # truly free: the table plays no part
    err = float(jnp.max(jnp.linalg.norm(path - ref, axis=-1)))
    assert err <= 5e-4, err
    # the papers' integrator over the same second is far outside that bound (the test can fail)
    p, v = pos, vel
    for _ in range(500):
        p, v = ballmod.step_symplectic(p, v, spin, DT, params.ball)
    assert float(jnp.linalg.norm(p - ref[-1])) > 5e-3


def test_bounce_time_and_path_match_a_fine_reference():
    """A centre-gun ball over 1.2 s, bouncing on the robot's court: bounce time within 0.1 ms and the path
    within 0.5 mm of the same in-step event model stepped with RK4 at 50 µs."""
    params = Params()
    pos, vel, spin = jnp.array([0.0, -4.11, -0.76]), jnp.array([0.05, 4.0, 3.84]), jnp.zeros(3)
    path, fl = _ticks(pos, vel, spin, params, 600)
    ref = predictmod.predict(pos, vel, spin, params, dt=DT / FINE, horizon=1.2, integrator="rk4")
    assert bool(fl.table.occurred) and bool(ref.bounced)
    assert abs(float(fl.table.time - ref.table.time)) < 1e-4
    np.testing.assert_allclose(path, ref.pos[FINE::FINE], rtol=0, atol=5e-4)
