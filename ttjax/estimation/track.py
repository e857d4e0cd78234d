"""The racket of recorded trials at the simulator's control ticks, for the rollout calibration
(``ttjax.estimation.rollout``): the tick grid of the samples and the racket interpolated between its recorded
samples (cubic Hermite of the joint angles with their speeds, then the forward kinematics, or of the racket
centre with its velocity and a normalised linear blend of the normal). See docs/estimation.md."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ttjax.estimation.problem import JOINT_PIECE, JOINT_SPEEDS, JOINTS, RACKET_COLUMNS
from ttjax.params import Params

__all__ = ["RACKET_SOURCES", "TICK_BUCKET", "RacketTrack", "racket_source", "racket_track", "tick_grid"]

TICK_BUCKET = 64
"""Rollout lengths are rounded up to a multiple of this many ticks, so similar data share one program."""

RACKET_SOURCES = ("auto", "joints", "pose", "none")
"""Where :func:`racket_track` takes the racket from: "auto" (joints if recorded, else the pose), "joints"
(q1..q7), "pose" (rx..rz, rvx..rvz, rnx..rnz) or "none"."""


def tick_grid(t: np.ndarray, dt: float, lengths: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """The tick of each sample on the grid t₀ + k·dt of its trial and the fraction inside it.

    Args:
      t: (n, L) sample times, s (padded rows continue in time); dt: tick, s; lengths: (n,) samples per trial.
    Returns:
      index (n, L) int, the tick k with t₀ + k·dt ≤ t < t₀ + (k+1)·dt (at most n_ticks − 1); frac (n, L) ∈
      [0, 1]; n_ticks, the number of ticks that covers every recorded sample, rounded up to ``TICK_BUCKET``.
    """
    t = np.asarray(t, float)
    n, length = t.shape
    lengths = np.full(n, length) if lengths is None else np.asarray(lengths)
    s = (t - t[:, :1]) / dt
    last = s[np.arange(n), np.maximum(lengths - 1, 0)]
    n_ticks = int(np.ceil(np.max(last) - 1e-9)) + 1
    n_ticks = TICK_BUCKET * int(np.ceil(n_ticks / TICK_BUCKET))
    k = np.clip(np.floor(s + 1e-9), 0, n_ticks - 1).astype(np.int64)
    frac = np.clip(s - k, 0.0, 1.0)
    frac = np.where(frac < 1e-9, 0.0, frac)
    return k, frac, n_ticks


class RacketTrack(NamedTuple):
    """The racket at every tick end of a trial (a batch adds a leading trial axis).

    Attributes: pos (K+1, 3) m, normal (K+1, 3) unit, vel (K+1, 3) m/s, valid (K+1,) bool (inside the
    recorded span; a contact needs both ends of its tick valid).
    """

    pos: Any
    normal: Any
    vel: Any
    valid: Any


def _hermite_at(t_s, p, v, t_q):
    """Cubic Hermite interpolation of samples p (M, D) with derivatives v (M, D) at times t_s (M,) to t_q (K,):
    value and derivative (K, D) and whether t_q lies in [t_s[0], t_s[-1]] (K,)."""
    m = len(t_s)
    j = np.clip(np.searchsorted(t_s, t_q, side="right") - 1, 0, max(m - 2, 0))
    inside = (t_q >= t_s[0] - 1e-9) & (t_q <= t_s[-1] + 1e-9) & (m >= 2)
    if m < 2:
        return np.repeat(p[:1], len(t_q), 0), np.repeat(v[:1], len(t_q), 0), inside
    val, der = _hermite_piece(t_s, p, v, j, t_q, clip=True)
    return val, der, inside


def _piecewise_hermite_at(t_s, p, v, age, t_q):
    """``_hermite_at`` for a path that is one cubic between joins where q̈ jumps, ``age`` (M,) the time since
    the piece of each sample began. In an interval with a join inside, the queries up to the join follow
    the previous interval's cubic and those after it the next interval's (exact where those intervals hold
    no join); where they do, or at the span's ends, the interval's own cubic stays."""
    val, der, inside = _hermite_at(t_s, p, v, t_q)
    m = len(t_s)
    if m < 3:
        return val, der, inside
    eps = 1e-9
    join = t_s[1:] - age[1:]  # the last join at or before each sample from the second on
    split = (join > t_s[:-1] + eps) & (join < t_s[1:] - eps)  # a join inside interval j
    clean = ~split & (age[1:] >= np.diff(t_s) - eps)  # interval j is one piece (exact Hermite)
    j = np.clip(np.searchsorted(t_s, t_q, side="right") - 1, 0, m - 2)
    use = split[j] & inside
    early = use & (t_q <= join[j]) & (j >= 1) & clean[np.maximum(j - 1, 0)]
    late = use & (t_q > join[j]) & (j <= m - 3) & clean[np.minimum(j + 1, m - 2)]
    for sel, nb in ((early, j - 1), (late, j + 1)):
        if np.any(sel):
            val[sel], der[sel] = _hermite_piece(t_s, p, v, nb[sel], t_q[sel])
    return val, der, inside


def _hermite_piece(t_s, p, v, j, t_q, clip=False):
    """The cubic Hermite of interval j (K,) of samples (t_s, p, v) at t_q (K,): value and derivative (K, D);
    extrapolated outside the interval, or (``clip``) held at its ends."""
    h = (t_s[j + 1] - t_s[j])[:, None]
    u = (t_q - t_s[j])[:, None] / h
    if clip:
        u = np.clip(u, 0.0, 1.0)
        u = np.where(u < 1e-9, 0.0, np.where(u > 1 - 1e-9, 1.0, u))
    p0, p1, v0, v1 = p[j], p[j + 1], v[j], v[j + 1]
    u2, u3 = u * u, u * u * u
    val = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * v0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * h * v1
    der = (6 * u2 - 6 * u) * (p0 - p1) / h + (3 * u2 - 4 * u + 1) * v0 + (3 * u2 - 2 * u) * v1
    return val, der


def _linear_at(t_s, p, t_q):
    m = len(t_s)
    j = np.clip(np.searchsorted(t_s, t_q, side="right") - 1, 0, max(m - 2, 0))
    if m < 2:
        return np.repeat(p[:1], len(t_q), 0)
    u = np.clip((t_q - t_s[j]) / (t_s[j + 1] - t_s[j]), 0.0, 1.0)[:, None]
    return p[j] + u * (p[j + 1] - p[j])


def racket_source(trials) -> str:
    """Which racket data ``trials`` carry: "joints" (q1..q7), "pose" (rx..rz, rvx..rvz, rnx..rnz) or "none"."""
    if all(c in trials.extra for c in JOINTS):
        return "joints"
    if all(c in trials.extra for c in RACKET_COLUMNS):
        return "pose"
    return "none"


def racket_track(trials, params: Params, dt: float, n_ticks: int, source: str = "auto") -> RacketTrack:
    """The racket of each trial at its tick ends t₀ + k·dt, k = 0 … n_ticks, from the recorded samples.

    ``source`` "joints": q1..q7 (and q̇ from qd1..qd7, else finite differences) interpolated by cubic
    Hermite splines, then ``ttjax.physics.kinematics.racket_state``: exact where the joint path is one cubic over a
    sample interval (the strike and the return of ``ttjax.planning.trajectory``). An interval holding a join of two
    pieces (q̈ jumps there, e.g. the strike's end at the hit, where the racket meets the ball) is not one
    cubic; where the trials carry ``t_piece`` (``ttjax.estimation.problem.JOINT_PIECE``, as ``ttjax.estimation.record.record_trials`` writes) the
    interval follows the previous interval's cubic up to the join and the next one's after it, exact where
    those are single pieces. "pose": the racket centre by Hermite with its velocity, the normal by a normalised linear
    blend. "auto": joints if recorded, else the pose. Outside the recorded span the track holds its ends and
    is not valid. Returns a batched :class:`RacketTrack` (n, n_ticks + 1, …) of numpy arrays.
    """
    if source not in RACKET_SOURCES:
        raise ValueError(f"racket: unknown source {source!r} (expected one of {', '.join(RACKET_SOURCES)})")
    if source == "auto":
        source = racket_source(trials)
    elif source != "none" and racket_source(trials) == "none":
        raise ValueError(f"racket: source {source!r} requested but the trials have no racket columns")
    t = np.asarray(trials.t, float)
    n = t.shape[0]
    lengths = np.asarray(trials.lengths)
    ticks = t[:, :1] + dt * np.arange(n_ticks + 1)[None, :]
    pos = np.zeros((n, n_ticks + 1, 3))
    normal = np.zeros((n, n_ticks + 1, 3)) + np.array([0.0, 0.0, 1.0])
    vel = np.zeros((n, n_ticks + 1, 3))
    valid = np.zeros((n, n_ticks + 1), bool)
    if source == "none":
        return RacketTrack(pos, normal, vel, valid)
    ex, exm = trials.extra, trials.extra_mask
    cols = lambda names: np.stack([np.asarray(ex[c], float) for c in names], axis=-1)
    rec_of = lambda names: np.all([np.asarray(exm[c], bool) for c in names], axis=0)
    if source == "joints":
        q, rec = cols(JOINTS), rec_of(JOINTS)
        have_qd = all(c in ex for c in JOINT_SPEEDS)
        qd = cols(JOINT_SPEEDS) if have_qd else None
        have_age = JOINT_PIECE in ex
        age = np.asarray(ex[JOINT_PIECE], float) if have_age else None
        age_rec = np.asarray(exm[JOINT_PIECE], bool) if have_age else None
        q_t = np.zeros((n, n_ticks + 1, 7))
        qd_t = np.zeros((n, n_ticks + 1, 7))
        for i in range(n):
            r = rec[i] & (np.arange(t.shape[1]) < lengths[i])
            if have_qd:
                r &= rec_of(JOINT_SPEEDS)[i]
            ts = t[i, r]
            if len(ts) == 0:
                continue
            qi = q[i, r]
            qdi = qd[i, r] if have_qd else (np.gradient(qi, ts, axis=0) if len(ts) > 1 else np.zeros_like(qi))
            if have_qd and have_age and np.all(age_rec[i, r]):
                q_t[i], qd_t[i], valid[i] = _piecewise_hermite_at(ts, qi, qdi, age[i, r], ticks[i])
            else:
                q_t[i], qd_t[i], valid[i] = _hermite_at(ts, qi, qdi, ticks[i])
        from ttjax.physics.kinematics import racket_state

        st = racket_state(jnp.asarray(q_t), jnp.asarray(qd_t), params.wam)
        pos, normal, vel = np.asarray(st.pos), np.asarray(st.normal), np.asarray(st.vel)
    else:
        rp, rv, rn = cols(RACKET_COLUMNS[:3]), cols(RACKET_COLUMNS[3:6]), cols(RACKET_COLUMNS[6:])
        rec = rec_of(RACKET_COLUMNS)
        for i in range(n):
            r = rec[i] & (np.arange(t.shape[1]) < lengths[i])
            ts = t[i, r]
            if len(ts) == 0:
                continue
            pos[i], vel[i], valid[i] = _hermite_at(ts, rp[i, r], rv[i, r], ticks[i])
            nl = _linear_at(ts, rn[i, r], ticks[i])
            normal[i] = nl / np.maximum(np.linalg.norm(nl, axis=-1, keepdims=True), 1e-12)
    return RacketTrack(pos, normal, vel, valid)
