"""`ttjax bench robust`: mean-state against robust plans in the [K18] Fig. 9a setting (docs/gradients.md#robust-plans).

Setting ([K18] §6, Fig. 9a: σ = 2 cm observation noise, planning once, the robot opposite the gun): for each
ball-gun side (``ttjax.constants.GUN``, every launch component N(mean, ``GUN_STD``²)) ``n`` launches are
flown (RK4 at 1/600 s, no spin) and seen by the cameras at 60 Hz, frame k at k/60 s, with N(0, σ²) noise on
every coordinate. The closed loop's EKF (``ttjax.estimation.ekf`` with ``SimConfig(estimator="ekf")``'s
settings: its start fit on the first N = 12 frames, gate 3σ, σ set to the camera noise) gives the estimate
and its covariance at the 12th frame, t = 0.2 s: the planning instant, where the arm is at rest in the
posture opposite the gun (left gun → right posture, ``ttjax.constants.INIT_POSTURES``).

From that estimate the Focused Player plans once, with the mean state (``ttjax.plan``) and against the
EKF's covariance (``ttjax.plan(..., robust=cov)``); both plans are executed against the *true* ball at the
planning instant by the independent checker ``ttjax.planning.verify.verify_plan`` (the closed loop's
kinematic arm and physics). A plan that is not usable (``Plan.ok`` False) counts as not returned. Rates
are of all launches, with 95 % Wilson intervals (``ttjax.experiments.intervals.wilson``). Both modes see
the same balls and the same estimates, so the difference is paired: ``paired`` counts the balls only one
of them returned (an exact sign test of those, two-sided, is its p-value).

Recorded besides: the filter's consistency (mean NEES of the estimate error under its covariance; 6 for
a consistent filter), the plans' statuses, outcomes (returned / missed / out / net / not valid), the mean
hitting time and the expected squared racket–ball offset over the sigma points (``robust.expected_offset``)
of both plans, and the hit rate (racket contact).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.bench.common import report
from ttjax.constants import GUN, GUN_SIDES, GUN_STD, INIT_POSTURES
from ttjax.estimation.ekf import run_filter
from ttjax.experiments.intervals import wilson
from ttjax.params import Params
from ttjax.physics import predict as predictmod
from ttjax.planning import pipeline, robust, targets
from ttjax.planning import strike as strikemod
from ttjax.planning.planner import plan
from ttjax.planning.types import Plan, PlannerConfig, StrikeRequest
from ttjax.planning.verify import Outcome, verify_plan

__all__ = ["OPPOSITE", "CAMERA_RATE", "N_OBS", "Estimates", "estimates", "expected_offsets", "side_result", "run"]

OPPOSITE = {"left": "right", "centre": "centre", "right": "left"}
"""The robot's posture opposite each gun side ([K18] Fig. 9a)."""

CAMERA_RATE = 60.0
"""Camera frames per second."""

N_OBS = 12
"""Frames before the one plan ([K18] §6: N = 12)."""

_SUB = 10
"""Integration steps per camera frame of the true flight (RK4 at 1/600 s)."""


class Estimates(NamedTuple):
    """A batch of launches at the planning instant: the true state, the EKF's estimate and covariance."""

    true_pos: np.ndarray  # (n, 3)
    true_vel: np.ndarray  # (n, 3)
    mean: np.ndarray  # (n, 6)
    cov: np.ndarray  # (n, 6, 6)
    nees: np.ndarray  # (n,) (estimate − truth)ᵀ cov⁻¹ (estimate − truth)


def estimates(side: str, n: int, seed: int, noise: float, params: Params) -> Estimates:
    """``n`` launches of the ``side`` gun seen through the closed loop's EKF (module doc)."""
    from ttjax.sim.config import SimConfig

    rng = np.random.default_rng([seed, GUN_SIDES.index(side)])
    mean_pos, mean_vel = (np.asarray(a, float) for a in GUN[side])
    pos0 = mean_pos + GUN_STD * rng.normal(size=(n, 3))
    vel0 = mean_vel + GUN_STD * rng.normal(size=(n, 3))
    dt = 1.0 / (CAMERA_RATE * _SUB)
    flight = predictmod.predict(
        jnp.asarray(pos0), jnp.asarray(vel0), None, params, dt=dt, horizon=N_OBS / CAMERA_RATE, integrator="rk4"
    )
    frames = _SUB * np.arange(1, N_OBS + 1)
    t = np.asarray(flight.t)[frames]
    clean = np.asarray(flight.pos)[:, frames]
    obs = clean + noise * rng.normal(size=clean.shape)
    config = dataclasses.replace(SimConfig(estimator="ekf").filter_config(), obs_noise=noise)

    class _Frames(NamedTuple):
        t: np.ndarray
        pos: np.ndarray
        mask: np.ndarray

    res = run_filter(_Frames(np.broadcast_to(t, (n, N_OBS)).copy(), obs, np.ones((n, N_OBS), bool)), params, config)
    mean = np.asarray(res.mean)[:, -1]
    cov = np.asarray(res.cov)[:, -1]
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    true_pos, true_vel = np.asarray(flight.pos)[:, frames[-1]], np.asarray(flight.vel)[:, frames[-1]]
    err = mean - np.concatenate([true_pos, true_vel], axis=1)
    nees = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
    return Estimates(true_pos, true_vel, mean, cov, nees)


@partial(jax.jit, static_argnames=("config",))
def _offsets(plans: Plan, request: StrikeRequest, cov: jax.Array, params: Params, *, config: PlannerConfig):
    def one(p, r, c):
        prob = pipeline.prepare(r, params, config, None, c).problem._replace(face=p.face)
        return robust.expected_offset(strikemod.join(p.q_f, p.qd_f, p.T), prob)

    return jax.vmap(one)(plans._replace(multipliers=None), request, cov)


def expected_offsets(plans: Plan, request: StrikeRequest, cov, params: Params, config: PlannerConfig) -> np.ndarray:
    """E‖d‖² (m²) of each plan of a flat batch over the sigma points of its ball's estimate and covariance."""
    return np.asarray(_offsets(plans, request, jnp.asarray(cov), params, config=config))


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson(k, n)
    return {"returned": int(k), "of": int(n), "rate": k / n if n else math.nan, "low": lo, "high": hi}


def _sign_test(b: int, c: int) -> float:
    """Two-sided exact sign test of b against c discordant pairs (McNemar's exact test)."""
    from scipy.stats import binomtest

    return float(binomtest(b, b + c).pvalue) if b + c else 1.0


def side_result(side: str, n: int, seed: int, noise: float, params: Params, config: PlannerConfig) -> dict:
    """Mean-state and robust plans of one gun side's launches, verified on the true balls (module doc)."""
    est = estimates(side, n, seed, noise, params)
    q0 = np.broadcast_to(np.asarray(INIT_POSTURES[OPPOSITE[side]], float), (n, 7))
    qd0 = np.zeros((n, 7))
    pos, vel = est.mean[:, :3], est.mean[:, 3:]
    plans = {
        "mean": plan(q0, qd0, pos, vel, player="focused", config=config),
        "robust": plan(q0, qd0, pos, vel, player="focused", config=config, robust=est.cov),
    }
    request = StrikeRequest(
        jnp.asarray(q0),
        jnp.asarray(qd0),
        jnp.asarray(pos),
        jnp.asarray(vel),
        jnp.zeros((n, 3)),
        jnp.broadcast_to(jnp.asarray(targets.default_goal(params)), (n, 3)),
        jnp.full((n,), config.t_land),
        jnp.asarray(q0),
    )
    out: dict = {"side": side, "posture": OPPOSITE[side], "balls": n, "nees_mean": float(np.mean(est.nees))}
    returned = {}
    for mode, p in plans.items():
        check = verify_plan(p, est.true_pos, est.true_vel, params=params)
        ok = np.asarray(p.ok)
        outcome = np.asarray(check.outcome)
        ret = ok & (outcome == Outcome.RETURNED)
        returned[mode] = ret
        e2 = expected_offsets(p, request, est.cov, params, config)
        out[mode] = {
            **_rate(int(ret.sum()), n),
            "hit": int((ok & (outcome != Outcome.MISSED) & (outcome != Outcome.INVALID)).sum()),
            "outcomes": {o.name.lower(): int((ok & (outcome == o)).sum()) for o in Outcome},
            "not_usable": int((~ok).sum()),
            "statuses": np.bincount(np.asarray(p.status), minlength=5).tolist(),
            "mean_T": float(np.mean(np.asarray(p.T)[ok])) if ok.any() else math.nan,
            "rms_expected_offset": float(np.sqrt(np.mean(e2[ok]))) if ok.any() else math.nan,
            "mean_iterations": float(np.mean(np.asarray(p.iterations))),
        }
    only_robust = int((returned["robust"] & ~returned["mean"]).sum())
    only_mean = int((returned["mean"] & ~returned["robust"]).sum())
    out["paired"] = {"only_robust": only_robust, "only_mean": only_mean, "p_value": _sign_test(only_robust, only_mean)}
    return out


def run(
    out: Path,
    *,
    balls: int = 100,
    seed: int = 0,
    noise: float = 0.02,
    sides: tuple[str, ...] = GUN_SIDES,
    weight: float = PlannerConfig().robust_weight,
    name: str = "robust",
) -> Path:
    """Every side's ``side_result``, the pooled rates, one table; JSON to ``out/<name>.json``."""
    params = Params()
    config = PlannerConfig(robust_weight=weight)
    record: dict = {"setting": __doc__.split("\n\n")[1], "noise": noise, "seed": seed, "robust_weight": weight}
    record["sides"] = []
    rows = []
    for side in sides:
        res = side_result(side, balls, seed, noise, params, config)
        record["sides"].append(res)
        rows.append(_row(side, res))
        report(name, _COLUMNS, rows, record, out, quiet=True)
    pooled = {}
    for mode in ("mean", "robust"):
        k = sum(s[mode]["returned"] for s in record["sides"])
        pooled[mode] = _rate(k, balls * len(sides))
    b = sum(s["paired"]["only_robust"] for s in record["sides"])
    c = sum(s["paired"]["only_mean"] for s in record["sides"])
    pooled["paired"] = {"only_robust": b, "only_mean": c, "p_value": _sign_test(b, c)}
    record["pooled"] = pooled
    rows.append(_row("all", {**pooled, "balls": balls * len(sides)}))
    return report(name, _COLUMNS, rows, record, out)


_COLUMNS = ("gun", "balls", "mean returned", "mean 95 %", "robust returned", "robust 95 %", "only robust/mean")


def _row(side: str, res: dict) -> tuple:
    ci = lambda r: f"{r['low']:.2f}–{r['high']:.2f}"
    m, r, p = res["mean"], res["robust"], res["paired"]
    return (
        side,
        res["balls"],
        f"{m['returned']} ({m['rate']:.2f})",
        ci(m),
        f"{r['returned']} ({r['rate']:.2f})",
        ci(r),
        f"{p['only_robust']}/{p['only_mean']}",
    )
