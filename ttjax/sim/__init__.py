"""Batched closed-loop simulation of robot table tennis: ball gun, cameras, estimator, player, tracking
controller, the WAM in MuJoCo MJX (or perfect tracking), ball flight and contacts with in-step events.

Public API::

    cfg = SimConfig(player="plane", estimator="ekf")          # static: recompiles when changed
    conds = batch_conditions([make_conditions(gun="left", obs_noise=0.02, replan_rate=25.0)] * 64)
    result, _ = simulate(trial_keys(seed=0, n=64), conds, cfg)  # TrialResult, one entry per trial
    Outcome(int(result.outcome[0]))

The loop (``ttjax.sim.loop``: the scan over ticks, ``State``, ``Trace``, ``TrialResult``) composes the physical
world (``ttjax.sim.env``: arm, ball, contacts) and the robot's side (``ttjax.sim.agent``: cameras, estimator,
player; ``ttjax.sim.control``: the tracking controller); ``ttjax.sim.render`` draws a recorded rollout. See [K18] §6 / [M11] for the
experiments it reproduces.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.sim.config import GUN_SIDES, INIT_POSTURES, Conditions, SimConfig, gun_mean, make_conditions
from ttjax.sim.loop import (
    SimEnv,
    State,
    Trace,
    TrialResult,
    control_torque,
    make_env,
    make_simulator,
    reset,
    rollout,
    simulate,
    step,
)
from ttjax.sim.outcome import Outcome, classify, outcome_name
from ttjax.sim.players import get_player, player_names

__all__ = [
    "SimConfig",
    "Conditions",
    "make_conditions",
    "batch_conditions",
    "trial_keys",
    "GUN_SIDES",
    "INIT_POSTURES",
    "gun_mean",
    "SimEnv",
    "State",
    "Trace",
    "TrialResult",
    "make_env",
    "make_simulator",
    "reset",
    "step",
    "rollout",
    "simulate",
    "control_torque",
    "Outcome",
    "classify",
    "outcome_name",
    "get_player",
    "player_names",
]


def batch_conditions(conds: list[Conditions]) -> Conditions:
    """Stack per-trial ``Conditions`` along a new leading trial axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *conds)


def trial_keys(seed: int, n: int, start: int = 0) -> jax.Array:
    """Keys of trials start … start+n−1 of a seed: trial i's key is fold_in(PRNGKey(seed), i), so results do
    not depend on how trials are chunked (``seed`` and ``start`` may be traced)."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(start + jnp.arange(n))
