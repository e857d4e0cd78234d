"""Players as seen by the closed loop: the registry of ``ttjax.planning.planner``, one unbatched call per trial.

The simulator never depends on how a plan is made. ``get_player`` maps a name to a
``ttjax.planning.types.Player`` (or passes a ``Player`` through):

* "focused", "defensive": [K18] §4.1–4.2, warm-started from the current plan ([K18]'s online corrections);
* "vhp", "vhp@Y": the VHP player of [M11] §IV ([K18] §6.1) with its plane at y = −0.6 m or Y m (e.g.
  "vhp@-0.7", the planes of [K18] Table 2); "plane" names "vhp@-0.5" (see docs/players.md);
* "hold": the arm stays where it is (a plan with q_f = q₀, q̇_f = 0), for tests.

``plan_trial`` is what the loop calls per trial under its ``vmap``: the player's ``plan_one`` with the
simulator's ``SimConfig.planner``, ``init`` (a previous ``Plan`` whose T is measured from the new plan's start; status
INVALID_BALL means "no previous plan", a cold start) passed only to players with ``warm_start``.
"""

from __future__ import annotations

from ttjax.params import Params
from ttjax.planning.planner import get_player, is_player, player_names
from ttjax.planning.types import Plan, PlannerConfig, Player, StrikeRequest

__all__ = ["Player", "StrikeRequest", "get_player", "is_player", "player_names", "plan_trial"]


def plan_trial(
    player: Player,
    request: StrikeRequest,
    params: Params,
    init: Plan | None = None,
    config: PlannerConfig = PlannerConfig(),  # noqa: B008 (frozen, hashable)
) -> Plan:
    """One trial's plan (unbatched; the loop vmaps it): ``player.plan_one`` under ``config`` (the loop passes
    ``SimConfig.planner``), with ``init`` for a player that warm-starts; the plan of a player that does not
    carries no multipliers."""
    if player.warm_start:
        return player.plan_one(request, params, config, init)
    return player.plan_one(request, params, config, None)._replace(multipliers=None)
