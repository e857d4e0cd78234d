"""Strategy tuning (ttjax.strategy.tune): a deliberately bad Focused Player strategy — the goal 0.4 m beyond
the far edge of the opponent's court — is improved by the tuner on a small synthetic ball-gun distribution,
in the surrogate and in the closed-loop return rate on held-out balls (planned by ``ttjax.plan``, executed by
``ttjax.planning.verify``). Compiling the gradient program takes minutes on a 2-core CPU: ``slow``; the
configuration checks run in the default suite."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.params import Params
from ttjax.strategy import tune as tunemod

BAD = tunemod.Strategy(jnp.array([0.0, -4.3]), jnp.array(0.6))  # y_far = −3.89: lands 0.41 m long


@pytest.mark.slow
def test_tuner_improves_a_goal_off_the_table():
    params = Params()
    config = tunemod.TuneConfig(steps=10, batch=4, learning_rate=0.08, seed=0)
    result = tunemod.tune(BAD, config, params)
    losses = np.array([s.loss for s in result.history])
    assert np.mean(losses[-3:]) < 0.5 * losses[0], losses
    far_edge = params.table.y_far
    assert float(result.strategy.goal_xy[1]) > far_edge  # the goal moved onto the court
    before = tunemod.evaluate(BAD, 20, 1, params, config)
    after = tunemod.evaluate(result.strategy, 20, 1, params, config)
    assert after.returned > before.returned + 5, (before, after)
    assert before.low <= before.rate <= before.high and after.low <= after.rate <= after.high


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("steps", 0, "steps: expected a positive int"),
        ("batch", 1.5, "batch: expected a positive int"),
        ("learning_rate", 0.0, "learning_rate: must be > 0"),
        ("noise_pos", -0.1, "noise_pos: must be >= 0"),
        ("gun", "middle", "gun: unknown side 'middle'"),
    ],
)
def test_config_errors_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        tunemod.TuneConfig(**{field: value})


def test_balls_are_seeded_and_noisy():
    import jax

    config = tunemod.TuneConfig(noise_pos=0.01, noise_vel=0.0)
    a = tunemod.sample_balls(jax.random.PRNGKey(3), 5, config)
    b = tunemod.sample_balls(jax.random.PRNGKey(3), 5, config)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.vel, a.est_vel)  # no velocity noise
    assert 0.001 < float(np.std(a.est_pos - a.pos)) < 0.05
