"""Outcome of a closed-loop trial: ``ttjax.physics.contact``'s ``Outcome`` and ``classify`` (one copy, shared with
``ttjax.planning.verify``), under the simulator's name."""

from __future__ import annotations

from ttjax.physics.contact import Outcome, classify, outcome_name

__all__ = ["Outcome", "classify", "outcome_name"]
