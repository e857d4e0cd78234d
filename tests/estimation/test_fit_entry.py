"""``ttjax.fit``: one entry for both engines, one naming convention; wrong input is a one-line ValueError."""

import pytest

import ttjax
from ttjax.data import example_trials_path, load_trials
from ttjax.estimation import parameters
from ttjax.params import PARAMETERS


def test_unknown_engine_model_and_names_are_named():
    trials = load_trials(example_trials_path())
    with pytest.raises(ValueError, match="engine: unknown 'rollouts'"):
        ttjax.fit(trials, engine="rollouts")
    with pytest.raises(ValueError, match="model: unknown 'al'"):
        ttjax.fit(trials, model="al")
    for engine in ("direct", "rollout"):
        with pytest.raises(ValueError, match="'ball.dragg'"):
            ttjax.fit(trials, engine=engine, estimate=("ball.dragg",))
    with pytest.raises(ValueError, match="dt: only the rollout engine"):
        ttjax.fit(trials, dt=0.001)
    with pytest.raises(ValueError, match="racket: only the rollout engine"):
        ttjax.fit(trials, racket="pose")


def test_one_table_of_parameters():
    assert parameters.resolve("flight", ["+g", "+C_D"]) == ("ball.drag", "ball.gravity")
    for name, (lo, hi) in parameters.PLAUSIBLE.items():
        p = PARAMETERS[name]
        assert parameters.SYMBOLS[p.symbol] == name and p.label and p.bounds is not None
        assert p.bounds[0] <= lo <= hi <= p.bounds[1] or p.plausible_about_base
