"""The global parameters the fits estimate ([K18] App. A): their order, the models' sets, names and bounds.

Everything here derives from ``ttjax.params.PARAMETERS`` (units, symbols, fitting boxes, plausible ranges);
this module only fixes which fields form the estimation vector θ and in which order. Parameters are named
as in params.toml and ``ttjax fit``: dotted ``section.field`` (``ball.drag``); the ASCII symbols of the table
(``C_D``, ``mu_t``) are accepted as aliases. See docs/estimation.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ttjax.params import PARAMETERS, Params

__all__ = [
    "GLOBALS",
    "LOWER",
    "MODELS",
    "NAMES",
    "PLAUSIBLE",
    "RACKET",
    "SYMBOLS",
    "UPPER",
    "VIF_LIMIT",
    "free_mask",
    "get",
    "resolve",
    "with_globals",
]

NAMES: tuple[str, ...] = (
    "ball.drag",
    "ball.lift",
    "ball.gravity",
    "ball.table_friction",
    "ball.table_restitution",
    "table.z",
    "ball.racket_friction",
    "ball.racket_restitution",
)
"""Dotted names of the global parameters the fits know, in the order of the estimation vector θ."""

GLOBALS: tuple[tuple[str, str, str], ...] = tuple((*n.split("."), PARAMETERS[n].symbol) for n in NAMES)
"""The global parameters the fit knows: (section, field, symbol), in ``NAMES`` order."""

SYMBOLS: dict[str, str] = {PARAMETERS[n].symbol: n for n in NAMES}
"""Symbol → dotted name of the globals (``C_D`` → ``ball.drag``, ``eps_t`` → ``ball.table_restitution``, …)."""

MODELS: dict[str, tuple[str, ...]] = {
    "flight": ("ball.drag",),
    "bounce": ("ball.table_friction", "ball.table_restitution", "table.z"),
    "racket": ("ball.racket_friction", "ball.racket_restitution"),
    "all": (
        "ball.drag",
        "ball.table_friction",
        "ball.table_restitution",
        "table.z",
        "ball.racket_friction",
        "ball.racket_restitution",
    ),
}
"""The parameter sets of the models. g is known physics (−9.80 m/s² to 0.1 %) and is *not* estimated by any
model: with a free spin per trial the Magnus term trades off against it (on launcher data with strong topspin
a free g lands far from −9.8). Add it with ``estimate=("+ball.gravity",)`` to test the data against it."""

PLAUSIBLE: dict[str, tuple[float, float]] = {n: PARAMETERS[n].plausible for n in NAMES}
"""Physically plausible range of each global (``ttjax.params.PARAMETERS``; C_D in 1/m, C_L in 1/rad, g in
m/s²); ``table.z`` is relative to the base value (within 0.1 m of it). An estimate outside it is flagged: it
is absorbing model error or is confounded with something free (typically the per-trial spin)."""

VIF_LIMIT = 10.0
"""Flag a global whose variance grows more than this factor when the per-trial spins are free rather than
known (the variance inflation factor of the spin block, from the Schur-complement reduced Hessians)."""

RACKET: tuple[str, ...] = ("ball.racket_friction", "ball.racket_restitution")
"""The racket globals (κ, ε_r): estimable only where the data show a strike."""

LOWER = np.array([PARAMETERS[n].bounds[0] for n in NAMES])
"""(8,) lower bounds of θ in the fits (``NAMES`` order)."""
UPPER = np.array([PARAMETERS[n].bounds[1] for n in NAMES])
"""(8,) upper bounds of θ in the fits (``NAMES`` order)."""


def get(params: Params, name: str):
    """The value of the field ``name`` (dotted, e.g. ``ball.drag``) of ``params``."""
    section, field = name.split(".")
    return getattr(getattr(params, section), field)


def with_globals(params: Params, theta) -> Params:
    """``params`` with the eight globals (``NAMES`` order) replaced by ``theta`` (8,)."""
    ball = {f: theta[i] for i, (s, f, _) in enumerate(GLOBALS) if s == "ball"}
    table = {f: theta[i] for i, (s, f, _) in enumerate(GLOBALS) if s == "table"}
    return dataclasses.replace(
        params, ball=dataclasses.replace(params.ball, **ball), table=dataclasses.replace(params.table, **table)
    )


def _canonical(raw: str) -> str:
    name = SYMBOLS.get(raw, raw)
    if name not in NAMES:
        known = ", ".join(f"{n} ({PARAMETERS[n].symbol})" for n in NAMES)
        raise ValueError(f"estimate: unknown parameter {raw!r} (known: {known})")
    return name


def resolve(model: str | None, estimate: str | Sequence[str] | None) -> tuple[str, ...]:
    """The dotted names to estimate: the set of ``model`` (``MODELS``; None: none), replaced by ``estimate``,
    or, where all its entries start with "+", extended by them. Entries are dotted names or symbols; blanks
    and repeats are dropped. Raises ValueError naming an unknown model or parameter."""
    if model is not None and model not in MODELS:
        raise ValueError(f"model: unknown {model!r} (expected one of {sorted(MODELS)})")
    base = () if model is None else MODELS[model]
    if estimate is None:
        return tuple(base)
    if isinstance(estimate, str):
        estimate = [estimate]
    entries = [n.strip() for n in estimate if n.strip()]
    if any(n.startswith("+") for n in entries):
        if not all(n.startswith("+") for n in entries):
            raise ValueError("estimate: either all names start with '+' (add to the model's set) or none")
        entries = list(base) + [n[1:] for n in entries]
    out: list[str] = []
    for raw in entries:
        name = _canonical(raw)
        if name not in out:
            out.append(name)
    return tuple(out)


def free_mask(names: Sequence[str], has_strike: bool) -> np.ndarray:
    """(8,) 1.0 for the globals in ``names`` (the racket ones only ``has_strike``), else 0.0."""
    return np.array([n in names and (n not in RACKET or has_strike) for n in NAMES], float)
