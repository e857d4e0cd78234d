"""Outcome of a closed-loop trial ([K18] §7 counts returned balls; [M11] counts hits and returns).

``classify`` is a pure function of what the rollout records: whether the incoming ball was legal, whether
the racket met it, and the events of the ball's flight after the hit (net-plane crossing, first landing on
the table-top plane).
"""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp

from ttjax import ball as ballmod
from ttjax.params import Params

__all__ = ["Outcome", "classify", "outcome_name"]


class Outcome(enum.IntEnum):
    """Stable integer codes (written to result files)."""

    INVALID = 0  # the incoming ball has no legal bounce on the robot's court: not counted against a player
    MISSED = 1  # legal ball, the racket never met it
    NET = 2  # hit, but the return met the net
    OUT = 3  # hit, cleared the net (or not) but did not land on the opponent's court
    RETURNED = 4  # hit and landed on the opponent's court after crossing above the net


def outcome_name(code: int) -> str:
    return Outcome(int(code)).name.lower()


def classify(
    valid: jax.Array,
    hit: jax.Array,
    net: ballmod.Event,
    landing: ballmod.Event,
    params: Params,
) -> jax.Array:
    """Outcome code (int32, shape of ``valid``).

    Args:
      valid: the incoming ball bounced legally on the robot's court (...,).
      hit: the racket met the ball (...,).
      net: first net-plane crossing after the hit; landing: first downward crossing of the table-top
        plane z_T + r_B after the hit (``ball.Event``, batch (...)).
      params: the true setup (table, net geometry).
    """
    table, r = params.table, params.ball.ball_radius
    met_net = (
        net.occurred
        & (net.pos[..., 2] < table.z + table.net_height + r)
        & (jnp.abs(net.pos[..., 0] - table.x_center) <= 0.5 * table.width + table.net_overhang + r)
        & (~landing.occurred | (net.time <= landing.time))
    )
    legal = (
        landing.occurred
        & (ballmod.court_side(landing.pos, table) == -1)
        & net.occurred
        & (net.time < landing.time)
        & ~met_net
    )
    code = jnp.where(legal, Outcome.RETURNED, Outcome.OUT)
    code = jnp.where(met_net, Outcome.NET, code)
    code = jnp.where(hit, code, Outcome.MISSED)
    return jnp.where(valid, code, Outcome.INVALID).astype(jnp.int32)
