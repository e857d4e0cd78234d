"""Trials "recorded" from the closed-loop simulator with hidden ball parameters, for calibration tests and
benchmarks (``ttjax.estimation.rollout``): the launch conditions and the camera. Synthetic launcher flights
without the simulator are ``ttjax.estimation.synthetic``."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.estimation.problem import JOINT_PIECE, JOINT_SPEEDS, JOINTS, RACKET_COLUMNS
from ttjax.params import Params

__all__ = ["calibration_conditions", "record_trials"]


def calibration_conditions(
    n: int,
    sim: Params | None = None,
    *,
    seed: int = 0,
    sides: Sequence[str] = ("left", "right"),
    spin_x: tuple[float, float] = (-30.0, 30.0),
    spin_std: float = 20.0,
    **kwargs,
):
    """Batched ``Conditions`` of ``n`` launches for :func:`record_trials`: ball guns cycling over ``sides``,
    spin ω = (U(spin_x), N(0, spin_std²), N(0, spin_std²)) rad/s (mild, so the bounce slides and μ_t is
    identifiable), true physics ``sim`` (also the planner's model unless ``model=`` is passed).
    Further keyword arguments go to ``ttjax.sim.make_conditions``."""
    from ttjax.sim import batch_conditions, make_conditions

    rng = np.random.default_rng(seed)
    spins = np.stack([rng.uniform(*spin_x, n), rng.normal(0, spin_std, n), rng.normal(0, spin_std, n)], 1)
    conds = []
    for i in range(n):
        c = make_conditions(gun=sides[i % len(sides)], sim=sim, **kwargs)
        w = jnp.asarray(spins[i], c.spin.dtype)
        conds.append(dataclasses.replace(c, spin=w, model_spin=w))
    return batch_conditions(conds)


def record_trials(
    keys,
    conds,
    cfg=None,
    *,
    rate: float = 60.0,
    start: float = 0.0,
    after_hit: float = 0.3,
    noise: float = 0.0,
    outliers: float = 0.0,
    seed: int = 0,
    simulator=None,
):
    """Trials "recorded" from the closed loop: ``ttjax.sim`` rolled out with ``record=True`` and seen by a
    camera at ``rate`` Hz.

    Frames are taken at the tick ends where ``ttjax.sim.gun.frame_due`` fires (as the loop's cameras), from
    ``start`` s after the launch until ``after_hit`` s after the racket impact (or the end of the rollout),
    and never after the ball reached the floor. Gaussian ``noise`` (m) per coordinate; a fraction
    ``outliers`` of the frames (never the first) displaced by 0.1–0.5 m. Each frame carries the racket
    (rx..rz, rvx..rvz, rnx..rnz from ``ttjax.physics.kinematics.racket_state``), the joints (q1..q7, qd1..qd7) and
    ``t_piece`` (time since the joint path's current cubic piece began, ``ttjax.sim.Trace.piece_start``),
    noise-free. Times start at 0 at each trial's first frame.

    Args:
      keys, conds: trial keys and batched ``Conditions`` (``conds.sim`` holds the hidden parameters); see
        :func:`calibration_conditions`.
      cfg: ``SimConfig`` (default: the kinematic arm and the "plane" player, 2.2 s); simulator: a
        ``make_simulator(cfg, record=True)`` to reuse.
    Returns:
      (``ttjax.data.trials.Trials``, truth dict: "pos0", "vel0" (n, 3) the ball at the first frame, "spin" (n, 3),
      "hit" (n,) bool, "hit_time" (n,) s from the first frame (NaN if missed), "t_first" (n,) s after the
      launch, "clean" and "outlier" per trial, "tick0" (n,) tick index of the first frame, "result" the
      ``TrialResult``, "trace" the ``Trace``).
    """
    from ttjax.data.trials import make_trials
    from ttjax.physics.kinematics import racket_state
    from ttjax.sim import SimConfig, make_simulator
    from ttjax.sim.gun import frame_due

    cfg = SimConfig() if cfg is None else cfg
    run = make_simulator(cfg, record=True) if simulator is None else simulator
    result, trace = run(keys, conds)
    ball_pos, ball_vel = np.asarray(trace.ball_pos), np.asarray(trace.ball_vel)
    rs = jax.vmap(lambda q, qd, wam: racket_state(q, qd, wam), in_axes=(1, 1, 0), out_axes=1)(
        trace.q, trace.qd, conds.sim.wam
    )
    rpos, rvel, rnorm = np.asarray(rs.pos), np.asarray(rs.vel), np.asarray(rs.normal)
    q, qd, piece = np.asarray(trace.q), np.asarray(trace.qd), np.asarray(trace.piece_start)
    n_ticks, n = ball_pos.shape[:2]
    ticks = np.arange(n_ticks)
    t_end = (ticks + 1) * cfg.dt
    due = np.asarray(frame_due(jnp.asarray(ticks), cfg.dt, rate))
    hit = np.asarray(result.hit, bool)
    hit_time = np.asarray(result.hit_time, float)
    floor = np.asarray(conds.sim.table.floor_z) + np.asarray(conds.sim.ball.ball_radius)
    rng = np.random.default_rng(seed)
    times, positions, extras = [], [], []
    truth: dict[str, Any] = {k: [] for k in ("pos0", "vel0", "t_first", "tick0", "clean", "outlier")}
    for i in range(n):
        stop = hit_time[i] + after_hit if hit[i] else np.inf
        up = ball_pos[:, i, 2] > floor[i] + 1e-9
        up = np.cumprod(up).astype(bool)  # nothing after the floor
        keep = np.flatnonzero(due & (t_end >= start - 1e-12) & (t_end <= stop + 1e-12) & up)
        if len(keep) < 2:
            raise ValueError(f"record_trials: trial {i} has fewer than 2 frames (start, after_hit or rate?)")
        xs = ball_pos[keep, i]
        obs = xs + rng.normal(0.0, noise, xs.shape)
        bad = rng.random(len(keep)) < outliers
        bad[0] = False
        d = rng.normal(size=xs.shape)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        obs[bad] += d[bad] * rng.uniform(0.1, 0.5, (int(bad.sum()), 1))
        ex = {c: rpos[keep, i, j] for j, c in enumerate(RACKET_COLUMNS[:3])}
        ex |= {c: rvel[keep, i, j] for j, c in enumerate(RACKET_COLUMNS[3:6])}
        ex |= {c: rnorm[keep, i, j] for j, c in enumerate(RACKET_COLUMNS[6:])}
        ex |= {c: q[keep, i, j] for j, c in enumerate(JOINTS)}
        ex |= {c: qd[keep, i, j] for j, c in enumerate(JOINT_SPEEDS)}
        ex[JOINT_PIECE] = t_end[keep] - piece[keep, i]
        t0 = t_end[keep[0]]
        times.append(t_end[keep] - t0)
        positions.append(obs)
        extras.append(ex)
        truth["pos0"].append(xs[0])
        truth["vel0"].append(ball_vel[keep[0], i])
        truth["t_first"].append(t0)
        truth["tick0"].append(int(keep[0]))
        truth["clean"].append(xs)
        truth["outlier"].append(bad)
    trials = make_trials(times, positions, extra=extras, source="<closed loop>")
    for k in ("pos0", "vel0", "t_first", "tick0"):
        truth[k] = np.asarray(truth[k])
    truth["spin"] = np.asarray(conds.spin)
    truth["hit"] = hit
    truth["hit_time"] = hit_time - truth["t_first"]
    truth["result"] = result
    truth["trace"] = trace
    return trials, truth
