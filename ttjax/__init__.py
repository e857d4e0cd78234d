"""ttjax: differentiable, batched robot table tennis for a 7-DoF Barrett WAM, in JAX.

Plans strikes with the Focused, Defensive and VHP players of [K18] / [M11], predicts ball flight with spin,
estimates ball parameters from recorded data, and evaluates players in batched MuJoCo MJX rollouts.

``import ttjax`` is cheap: submodules (and JAX itself) load on first use of an attribute.

The public API:
  ttjax.Params, ttjax.BallParams, ttjax.TableParams, ttjax.WAMParams, ttjax.load_params, ttjax.save_params
  ttjax.physics.ball        flight, table rebound, racket contact, prediction with differentiable events
  ttjax.physics.kinematics  WAM racket pose, normal and velocity
  ttjax.plan        strike planning (see ttjax.planning.planner)
  ttjax.plan_differentiable  the same, differentiable by the implicit-function theorem (ttjax.planning.gradients)
  ttjax.tune        strategy tuning by gradient (see ttjax.strategy.tune)
  ttjax.fit         parameter estimation from recorded trials, direct or through simulator rollouts (see ttjax.estimation.sysid)
  ttjax.simulate    batched closed-loop MJX rollouts (see ttjax.sim)
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_ATTRS = {
    "Params": ("ttjax.params", "Params"),
    "BallParams": ("ttjax.params", "BallParams"),
    "TableParams": ("ttjax.params", "TableParams"),
    "WAMParams": ("ttjax.params", "WAMParams"),
    "ParamsError": ("ttjax.params", "ParamsError"),
    "load_params": ("ttjax.params", "load_params"),
    "save_params": ("ttjax.params", "save_params"),
    "plan": ("ttjax.planning.planner", "plan"),
    "Plan": ("ttjax.planning.planner", "Plan"),
    "plan_differentiable": ("ttjax.planning.gradients", "plan"),
    "tune": ("ttjax.strategy.tune", "tune"),
    "fit": ("ttjax.estimation.sysid", "fit"),
    "simulate": ("ttjax.sim", "simulate"),
}
_SUBMODULES = {
    "params",
    "physics",
    "optim",
    "planning",
    "estimation",
    "data",
    "sim",
    "experiments",
    "strategy",
}


def __getattr__(name: str) -> Any:
    if name in _ATTRS:
        module, attr = _ATTRS[name]
        return getattr(importlib.import_module(module), attr)
    if name in _SUBMODULES:
        return importlib.import_module(f"ttjax.{name}")
    raise AttributeError(f"module 'ttjax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_ATTRS, *_SUBMODULES])
