"""The sweep schema is derived from the dataclasses: a new SimConfig field becomes a [sim] key (or is
excluded with a reason), and the axes take their defaults from ``make_conditions`` and ``SimConfig``."""

from __future__ import annotations

import dataclasses
import inspect
import math

import pytest

from ttjax.experiments.schema import AXES, SIM_EXCLUDED, SIM_KEYS, sim_keys
from ttjax.experiments.summary import wilson
from ttjax.sim.config import SimConfig, make_conditions


def test_sim_keys_are_the_simconfig_fields_less_the_excluded():
    fields = [f for f in dataclasses.fields(SimConfig) if f.name not in SIM_EXCLUDED]
    assert list(SIM_KEYS) == [f.name for f in fields]
    assert all(SIM_KEYS[f.name].default == f.default for f in fields)
    assert SIM_KEYS["n_obs_start"].type is int and SIM_KEYS["ekf_gate"].type is float
    assert SIM_KEYS["kinematic"].type is bool
    assert all(SIM_EXCLUDED.values())  # every exclusion has its reason


def test_a_new_simconfig_field_is_a_key_or_must_be_excluded():
    @dataclasses.dataclass(frozen=True)
    class Nested:
        horizon: float = 1.6

    @dataclasses.dataclass(frozen=True)
    class Grown(SimConfig):
        new_gain: float = 2.0
        planner: Nested = dataclasses.field(default_factory=Nested)  # excluded by name, with its reason

    keys = sim_keys(Grown)
    assert keys["new_gain"].default == 2.0 and "planner" not in keys

    @dataclasses.dataclass(frozen=True)
    class Unknown(SimConfig):
        solver: Nested = dataclasses.field(default_factory=Nested)

    with pytest.raises(TypeError, match="Unknown.solver.*SIM_EXCLUDED"):
        sim_keys(Unknown)


def test_axis_defaults_come_from_the_conditions_and_simconfig():
    args = inspect.signature(make_conditions).parameters
    for k, axis in AXES.items():
        if k in args:
            assert axis.default == args[k].default, k
    sim = {f.name: f.default for f in dataclasses.fields(SimConfig)}
    assert (AXES["player"].default, AXES["estimator"].default) == (sim["player"], sim["estimator"])


def test_wilson_of_no_trials_is_undefined():
    assert all(math.isnan(x) for x in wilson(0, 0))
