"""Which fitted parameters mean nothing, and why: they are reported, but not written as estimates.

A global is *withheld* (``FitResult.withheld``; the written ``params`` keep its base value, the reason goes to
fit.json and the CLI) when

* it sits at (within ``BOUND_TOL`` of the box width) a bound of its fitting box (``ttjax.params.PARAMETERS``
  ``bounds``): the data pushed it out of the box, the value is the box, not the data;
* it is ``ball.table_friction`` and the fitted bounces roll (α = μ_t(1+ε_t)|ḃ_z|/‖ḃ_T‖ at the 2/5 cap of
  ``ttjax.physics.ball.table_rebound``) in at least ``ROLLING_SHARE`` of them: the rebound then does not
  depend on μ_t;
* it is unidentifiable: zero gradient, a near-null direction of the (correlation-scaled) reduced Hessian
  (``ttjax.estimation.report.uncertainty``), or a standard error that is not finite.

Implausible values, large relative errors and spin confounding stay flags only (the estimate is written).
See docs/estimation.md#reported.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from ttjax.data.batching import bucket
from ttjax.estimation.parameters import LOWER, MODELS, NAMES, PLAUSIBLE, UPPER

__all__ = [
    "BOUND_TOL",
    "IDENT_FRACTION",
    "ROLLING_SHARE",
    "UNIDENTIFIABLE",
    "at_bound",
    "rolling_share",
    "withheld",
]

BOUND_TOL = 1e-3
"""An estimate within this fraction of its box width of a bound is "at the bound" (μ_t ∈ [0, 2]: 0.002)."""

ROLLING_SHARE = 0.8
"""μ_t is withheld when at least this share of the fitted bounces roll (α at the cap)."""

IDENT_FRACTION = 0.25
"""A standard error above this fraction of the plausible range (``PLAUSIBLE``) withholds the estimate."""

UNIDENTIFIABLE = ("zero gradient", "near-null direction")
"""Substrings of the identifiability flags that withhold an estimate."""


def at_bound(theta, free) -> dict[str, str]:
    """{name: reason} for the free globals within ``BOUND_TOL`` of a finite bound of ``LOWER``/``UPPER``."""
    out = {}
    for j, name in enumerate(NAMES):
        lo, hi = LOWER[j], UPPER[j]
        if not free[j] or not (np.isfinite(lo) and np.isfinite(hi)):
            continue
        tol = BOUND_TOL * (hi - lo)
        for side, bound in (("lower", lo), ("upper", hi)):
            if abs(theta[j] - bound) <= tol:
                out[name] = f"at its {side} fitting bound {bound:g} (within {tol:g}): the box, not the data"
    return out


def rolling_share(state0, spin, durations, params, margin: float = 0.0) -> tuple[int, int]:
    """(rolling, bouncing): how many of the trials' fitted flights bounce on the table at least ``margin`` s
    before the end of their recorded ``durations`` (n,) s (so that the rebound is observed), and at how many
    of those bounces the rebound rolls (α at the 2/5 cap), flown from the fitted (b₀, ḃ₀) ``state0`` (n, 6)
    and ``spin`` (n, 3) with ``params``."""
    from ttjax.physics.ball import ROLLING_CAP

    horizon = float(np.ceil(max(float(np.max(durations, initial=0.0)), 0.05) / 0.05) * 0.05)
    n = len(state0)
    # padded to a bucketed size (repeating the first trial): one program for similar numbers of trials
    pad = lambda a: np.concatenate([a, np.repeat(a[:1], bucket(n, 8, False) - n, axis=0)])
    pred_events, bounced = _table_events(pad(np.asarray(state0)), pad(np.asarray(spin)), params, horizon)
    vel, w = np.asarray(pred_events.vel)[:n], np.asarray(spin)
    bounce = np.asarray(bounced)[:n] & (np.asarray(pred_events.time)[:n] <= np.asarray(durations) - margin)
    r = float(params.ball.ball_radius)
    slip = np.hypot(vel[:, 0] - r * w[:, 1], vel[:, 1] + r * w[:, 0])
    mu, eps = float(params.ball.table_friction), float(params.ball.table_restitution)
    rolls = mu * (1.0 + eps) * np.abs(vel[:, 2]) >= ROLLING_CAP * slip * (1.0 - 1e-6)
    return int(np.sum(rolls & bounce)), int(np.sum(bounce))


def withheld(
    theta, stderr, free, flags: dict[str, list[str]], rolling: tuple[int, int] | None = None
) -> dict[str, str]:
    """{name: reason} of the free globals not to be written as estimates (see the module docstring).

    Args: theta, stderr, free (8,) in ``NAMES`` order; flags: the identifiability flags; rolling: the
    (rolling, bouncing) counts of :func:`rolling_share` (None: not known, no bounce rules).
    """
    out = at_bound(theta, free)
    no_bounce = rolling is not None and rolling[1] == 0
    for j, name in enumerate(NAMES):
        if not free[j] or name in out:
            continue
        bad = [f for f in flags.get(name, []) if any(u in f for u in UNIDENTIFIABLE)]
        width = PLAUSIBLE[name][1] - PLAUSIBLE[name][0]
        if no_bounce and name in MODELS["bounce"]:
            out[name] = "no fitted flight bounces on the table with observations after it: the data do not see it"
        elif bad:
            out[name] = "unidentifiable: " + bad[0]
        elif not np.isfinite(stderr[j]):
            out[name] = "unidentifiable: no finite standard error"
        elif stderr[j] > IDENT_FRACTION * width:
            out[name] = (
                f"unidentifiable: standard error {stderr[j]:.3g} above {IDENT_FRACTION:g} of its plausible range"
                f" ({width:g})"
            )
    mu = NAMES.index("ball.table_friction")
    n_roll, n_bounce = (0, 0) if rolling is None else rolling
    if free[mu] and "ball.table_friction" not in out and n_bounce and n_roll >= ROLLING_SHARE * n_bounce:
        out["ball.table_friction"] = (
            f"the bounce rolls (α at the 2/5 cap) in {n_roll} of {n_bounce} bounces: the rebound does not depend on μ_t"
        )
    return out


@functools.partial(jax.jit, static_argnames="horizon")
def _table_events(state0, spin, params, horizon: float):
    """The first table-top crossing of each fitted flight (RK4 at 5 ms, table events only) and whether it is
    a bounce; jitted with ``params`` as data, so every fit (each fold, each resample) reuses one program."""
    from ttjax.physics.predict import predict

    pred = predict(
        state0[:, :3], state0[:, 3:], spin, params, dt=0.005, horizon=horizon, integrator="rk4", events="table"
    )
    return pred.table, pred.bounced
