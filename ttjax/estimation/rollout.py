"""Calibrate the simulator's ball model to recorded trials by fitting batched rollouts ([K18] App. A).

``ttjax.estimation.sysid.fit`` estimates the ball parameters through the filter's transition model (RK4 over each
sample interval). The closed loop (``ttjax.sim``) flies its ball differently: RK4 of (9) over each 2 ms
control tick with the table, net and floor events inside the tick, and the racket contact
(14–16) where the ball's signed distance to the moving racket face crosses r_B during a tick, tested against
the contact set (42). Parameters fitted through one discretisation carry its error into the other. Here the
forward model of a trial *is* the simulator's ball:

* per trial, the nuisance z = (b₀, ḃ₀, ω) at the first sample and global θ ⊂ {C_D, ε_t, μ_t, ε_r, κ, z_T, g,
  C_L} (``ttjax.estimation.sysid.GLOBALS``);
* a ``lax.scan`` over the ticks t₀ + k·dt of exactly the loop's per-tick ball update (``ttjax.physics.contact.ball_tick``:
  RK4 with the in-step events, then ``ttjax.physics.contact.racket_crossing`` and ``ttjax.physics.ball.racket_contact``); the racket between its recorded
  samples is interpolated to the ticks (cubic Hermite of the joint angles with their speeds, then the forward
  kinematics, or of the racket centre with its velocity and a normalised linear blend of the normal);
* each observation is compared at its recorded time, interpolated inside its tick (cubic Hermite of the
  tick's end states; linear in a tick with a bounce or a racket contact);
* Jacobians w.r.t. (z, θ) by forward mode (``jax.jacfwd``) through the scan, and the robust
  Levenberg–Marquardt with the Schur complement over the per-trial blocks, standard errors and
  identifiability flags of ``ttjax.estimation.sysid`` (the solver is shared: the forward model is its static argument).

On data made by the simulator (:func:`record_trials`) the rollout model has no discretisation error, so
its estimates are unbiased up to the noise: the racket interpolation between camera frames is exact where
the joint path is one cubic over a frame interval, and across a join of its pieces (the strike's end at the
hit) where the trials locate it (``t_piece``, see :func:`racket_track`), while the direct fit's RK4 model at
60 Hz differs from the simulator's stepping.

Typical use::

    res = calibrate(trials)                                  # C_D, ε_t, μ_t, ε_r, κ
    conds = make_conditions(sim=res.params)                   # the simulator, calibrated
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.data.batching import pad_batch
from ttjax.estimation import sysid
from ttjax.params import Params
from ttjax.physics.events import Racket, ball_tick, empty_flight, hermite

__all__ = [
    "DEFAULT_ESTIMATE",
    "JOINT_PIECE",
    "SYMBOLS",
    "RacketTrack",
    "RolloutData",
    "RolloutModel",
    "calibrate",
    "calibration_conditions",
    "observe",
    "predict_trials",
    "racket_source",
    "racket_track",
    "record_trials",
    "resolve_names",
    "rollout_ball",
    "tick_grid",
]

SYMBOLS: dict[str, str] = {sym: f"{s}.{f}" for s, f, sym in sysid.GLOBALS}
"""Symbol → dotted name of the globals (``C_D`` → ``ball.drag``, ``eps_t`` → ``ball.table_restitution``, …)."""

DEFAULT_ESTIMATE = ("C_D", "eps_t", "mu_t", "eps_r", "kappa")
"""Estimated by default: drag, table restitution and friction, racket restitution and friction."""

TICK_BUCKET = 64
"""Rollout lengths are rounded up to a multiple of this many ticks, so similar data share one program."""

_RACKET_COLUMNS = ("rx", "ry", "rz", "rvx", "rvy", "rvz", "rnx", "rny", "rnz")
_JOINTS = tuple(f"q{i}" for i in range(1, 8))
_JOINT_SPEEDS = tuple(f"qd{i}" for i in range(1, 8))
JOINT_PIECE = "t_piece"
"""Extra column: time since the joint path entered its current cubic piece at the sample, s (the recorder
writes ``ttjax.sim.Trace.piece_start``); where recorded, :func:`racket_track` interpolates across a join."""
_RACKET_SOURCES = ("auto", "joints", "pose", "none")


# Names ---------------------------------------------------------------------------------------------------


def resolve_names(estimate: Sequence[str]) -> tuple[str, ...]:
    """Dotted names (``ttjax.estimation.sysid.NAMES``) of ``estimate``: symbols (``C_D``, ``eps_t``, …) or dotted names.

    Raises ValueError naming an unknown entry and listing the known ones.
    """
    if isinstance(estimate, str):
        estimate = [estimate]
    out = []
    for raw in estimate:
        name = raw.strip()
        if not name:
            continue
        dotted = SYMBOLS.get(name, name)
        if dotted not in sysid.NAMES:
            known = ", ".join(f"{s} ({d})" for s, d in SYMBOLS.items())
            raise ValueError(f"estimate: unknown parameter {name!r} (known: {known})")
        if dotted not in out:
            out.append(dotted)
    return tuple(out)


# Time grid and racket track ------------------------------------------------------------------------------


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
    if all(c in trials.extra for c in _JOINTS):
        return "joints"
    if all(c in trials.extra for c in _RACKET_COLUMNS):
        return "pose"
    return "none"


def racket_track(trials, params: Params, dt: float, n_ticks: int, source: str = "auto") -> RacketTrack:
    """The racket of each trial at its tick ends t₀ + k·dt, k = 0 … n_ticks, from the recorded samples.

    ``source`` "joints": q1..q7 (and q̇ from qd1..qd7, else finite differences) interpolated by cubic
    Hermite splines, then ``ttjax.physics.kinematics.racket_state``: exact where the joint path is one cubic over a
    sample interval (the strike and the return of ``ttjax.planning.trajectory``). An interval holding a join of two
    pieces (q̈ jumps there, e.g. the strike's end at the hit, where the racket meets the ball) is not one
    cubic; where the trials carry ``t_piece`` (:data:`JOINT_PIECE`, as :func:`record_trials` writes) the
    interval follows the previous interval's cubic up to the join and the next one's after it, exact where
    those are single pieces. "pose": the racket centre by Hermite with its velocity, the normal by a normalised linear
    blend. "auto": joints if recorded, else the pose. Outside the recorded span the track holds its ends and
    is not valid. Returns a batched :class:`RacketTrack` (n, n_ticks + 1, …) of numpy arrays.
    """
    if source not in _RACKET_SOURCES:
        raise ValueError(f"racket: unknown source {source!r} (expected one of {', '.join(_RACKET_SOURCES)})")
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
        q, rec = cols(_JOINTS), rec_of(_JOINTS)
        have_qd = all(c in ex for c in _JOINT_SPEEDS)
        qd = cols(_JOINT_SPEEDS) if have_qd else None
        have_age = JOINT_PIECE in ex
        age = np.asarray(ex[JOINT_PIECE], float) if have_age else None
        age_rec = np.asarray(exm[JOINT_PIECE], bool) if have_age else None
        q_t = np.zeros((n, n_ticks + 1, 7))
        qd_t = np.zeros((n, n_ticks + 1, 7))
        for i in range(n):
            r = rec[i] & (np.arange(t.shape[1]) < lengths[i])
            if have_qd:
                r &= rec_of(_JOINT_SPEEDS)[i]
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
        rp, rv, rn = cols(_RACKET_COLUMNS[:3]), cols(_RACKET_COLUMNS[3:6]), cols(_RACKET_COLUMNS[6:])
        rec = rec_of(_RACKET_COLUMNS)
        for i in range(n):
            r = rec[i] & (np.arange(t.shape[1]) < lengths[i])
            ts = t[i, r]
            if len(ts) == 0:
                continue
            pos[i], vel[i], valid[i] = _hermite_at(ts, rp[i, r], rv[i, r], ticks[i])
            nl = _linear_at(ts, rn[i, r], ticks[i])
            normal[i] = nl / np.maximum(np.linalg.norm(nl, axis=-1, keepdims=True), 1e-12)
    return RacketTrack(pos, normal, vel, valid)


# The simulator's ball, tick by tick ----------------------------------------------------------------------


def rollout_ball(pos0, vel0, spin, params: Params, track: RacketTrack, dt: float, n_ticks: int):
    """The simulator's ball of one trial over ``n_ticks`` ticks from (b₀, ḃ₀) with spin ω.

    Returns (pos (K+1, 3), vel (K+1, 3), kink (K,) bool: a bounce, landing or racket contact in the tick,
    contact (K,) bool).
    """

    def body(carry, k):
        flight, hit = carry
        r0 = Racket(track.pos[k], track.normal[k], track.vel[k])
        r1 = Racket(track.pos[k + 1], track.normal[k + 1], track.vel[k + 1])
        ok = track.valid[k] & track.valid[k + 1]
        tick = ball_tick(flight, hit, k * dt, spin, r0, r1, ok, params, dt)
        return (tick.flight, hit | tick.contact), (tick.flight.pos, tick.flight.vel, tick.kink, tick.contact)

    init = (empty_flight(pos0, vel0), jnp.zeros((), bool))
    _, (ps, vs, kink, contact) = jax.lax.scan(body, init, jnp.arange(n_ticks))
    return jnp.concatenate([pos0[None], ps]), jnp.concatenate([vel0[None], vs]), kink, contact


def observe(pos, vel, kink, index, frac, dt: float):
    """Model positions (L, 3) at the samples: tick ``index`` (L,) and fraction ``frac`` (L,) inside it, by the
    cubic Hermite of the tick's end states (linear where the tick holds a bounce or contact)."""
    x0, x1, v0, v1 = pos[index], pos[index + 1], vel[index], vel[index + 1]
    u = frac[:, None]
    smooth = hermite(x0, x1, v0 * dt, v1 * dt, u)
    return jnp.where(kink[index][:, None], x0 + u * (x1 - x0), smooth)


class RolloutData(NamedTuple):
    """Per-trial input of :class:`RolloutModel`: the racket track and each sample's tick and fraction."""

    track: RacketTrack
    index: Any
    frac: Any


@dataclasses.dataclass(frozen=True)
class RolloutModel:
    """The per-trial forward model of :func:`calibrate` (hashable: a static argument of the shared solver).

    Attributes: dt, the tick, s; n_ticks; free, indices into ``ttjax.estimation.sysid.GLOBALS`` of the estimated globals
    (only those get forward-mode tangents).
    """

    dt: float
    n_ticks: int
    free: tuple[int, ...]

    def positions(self, z, theta, data: RolloutData, params: Params):
        """Model positions (L, 3) of one trial for z = (b₀, ḃ₀, ω) (9,) and the globals θ (8,)."""
        prm = sysid._with_globals(params, theta)
        pos, vel, kink, _ = rollout_ball(z[:3], z[3:6], z[6:9], prm, data.track, self.dt, self.n_ticks)
        return observe(pos, vel, kink, data.index, data.frac, self.dt)

    def __call__(self, z, theta, t, pos, data: RolloutData, params: Params, config):
        """Residuals (L, 3) and their Jacobian (L, 3, 9 + 8) w.r.t. (z, θ), by ``jax.jacfwd`` through the scan."""
        idx = jnp.asarray(self.free, jnp.int32)

        def f(p):
            th = theta.at[idx].set(p[9:]) if self.free else theta
            x = self.positions(p[:9], th, data, params)
            return x, x

        jac, x = jax.jacfwd(f, has_aux=True)(jnp.concatenate([z, theta[idx]]))
        full = jnp.zeros((*jac.shape[:2], 9 + theta.shape[0]), jac.dtype).at[..., :9].set(jac[..., :9])
        if self.free:
            full = full.at[..., 9 + idx].set(jac[..., 9:])
        return x - pos, full


@functools.partial(jax.jit, static_argnames="model")
def _predict(model: RolloutModel, z, data: RolloutData, params: Params, theta):
    return jax.vmap(lambda zi, di: model.positions(zi, theta, di, params))(z, data)


def predict_trials(trials, pos0, vel0, spin, params: Params | None = None, *, dt: float = 0.002, racket: str = "auto"):
    """The simulator's ball at the samples of ``trials`` (n, L, 3), m, from each trial's state at its first
    sample: ``pos0``, ``vel0`` (n, 3), ``spin`` (n, 3), stepped exactly as ``ttjax.sim`` does (racket from the
    recorded samples, see :func:`racket_track`). E.g. to check a calibration on held-out trials."""
    params = Params() if params is None else params
    index, frac, n_ticks = tick_grid(trials.t, dt, np.asarray(trials.lengths))
    track = RacketTrack(*(jnp.asarray(a) for a in racket_track(trials, params, dt, n_ticks, racket)))
    z = jnp.asarray(np.concatenate([np.asarray(pos0), np.asarray(vel0), np.asarray(spin)], axis=1))
    theta = jnp.asarray([float(sysid._get(params, n)) for n in sysid.NAMES])
    data = RolloutData(track, jnp.asarray(index), jnp.asarray(frac))
    out = _predict(RolloutModel(float(dt), n_ticks, ()), z, data, jax.tree.map(jnp.asarray, params), theta)
    return np.asarray(out)


# Calibration ---------------------------------------------------------------------------------------------


def calibrate(
    trials,
    *,
    estimate: Sequence[str] = DEFAULT_ESTIMATE,
    params: Params | None = None,
    dt: float = 0.002,
    config: sysid.FitConfig | None = None,
    racket: str = "auto",
) -> sysid.FitResult:
    """Fit the simulator's ball model to recorded trials through batched rollouts of its own stepping.

    Args:
      trials: ``ttjax.data.trials.Trials`` in the ttjax frame; racket data optional (joint angles q1..q7 with qd1..qd7,
        or the racket columns rx..rz, rvx..rvz, rnx..rnz, per sample).
      estimate: globals to fit, as symbols (``C_D``, ``C_L``, ``g``, ``mu_t``, ``eps_t``, ``z_T``, ``kappa``,
        ``eps_r``) or dotted names; κ and ε_r stay fixed (and flagged) when no trial shows a strike.
      params: base parameters (start values and values of the fixed ones); ``Params()`` if None.
      dt: the simulator's control tick, s (``SimConfig.dt``).
      config: the solver of ``ttjax.estimation.sysid`` (loss, reweighting rounds, spin prior, initial fit; default
        ``FitConfig()``); ``substeps`` and ``integrator`` do not apply (the rollout is the simulator's).
      racket: "auto", "joints", "pose" or "none" (see :func:`racket_track`).
    Returns:
      a ``ttjax.estimation.sysid.FitResult`` with ``model`` "rollout"; ``result.params`` plugs into the simulator
      (``ttjax.sim.make_conditions(sim=result.params)``) and saves with ``ttjax.save_params``.
    """
    names = resolve_names(estimate)
    config = sysid.FitConfig() if config is None else config
    if not dt > 0:
        raise ValueError(f"dt: must be positive, got {dt}")
    if config.loss not in sysid._LOSSES:
        raise ValueError(f"loss: unknown {config.loss!r} (expected one of {sysid._LOSSES})")
    if racket not in _RACKET_SOURCES:
        raise ValueError(f"racket: unknown source {racket!r} (expected one of {', '.join(_RACKET_SOURCES)})")
    params = Params() if params is None else params
    prob = _problem(trials, names, params, dt, config, racket)
    solved = _two_stage(prob, config)
    return sysid._result(
        trials,
        solved,
        prob.init_ok,
        params=params,
        names=names,
        free=prob.free,
        base=prob.base,
        strike=prob.strike,
        model="rollout",
    )


class _Problem(NamedTuple):
    """A calibration problem padded for the shared solver (``ttjax.estimation.sysid._solve``)."""

    model: RolloutModel
    t: Any
    pos: Any
    mask: Any
    data: RolloutData
    params: Params
    base: np.ndarray
    free: np.ndarray
    strike: np.ndarray
    before: np.ndarray
    z0: Any
    init_ok: Any


def _problem(trials, names, params: Params, dt: float, config: sysid.FitConfig, racket: str) -> _Problem:
    """Ticks, racket track, padding (bucketed, as ``ttjax.estimation.sysid``) and the initial per-trial fits."""
    n_trials = np.shape(trials.t)[0]
    has_racket = racket != "none" and racket_source(trials) != "none"
    strike = sysid.racket_arrays(trials, params, config.strike_distance)[4] if has_racket else np.full(n_trials, -1)
    has_strike = bool(np.any(strike >= 0))
    free = np.array([n in names and (n not in sysid._RACKET or has_strike) for n in sysid.NAMES], float)
    index, frac, n_ticks = tick_grid(trials.t, dt, np.asarray(trials.lengths))
    track = racket_track(trials, params, dt, n_ticks, racket)
    t, pos, mask, index, frac = pad_batch(trials.t, trials.pos, trials.mask, index, frac)
    n_pad, width = mask.shape
    more = lambda a: np.concatenate([a, np.repeat(a[:1], n_pad - n_trials, axis=0)], axis=0)
    data = RolloutData(
        RacketTrack(*(jnp.asarray(more(a)) for a in track)),
        jnp.asarray(np.minimum(index, n_ticks - 1)),
        jnp.asarray(frac),
    )
    # The strike sample of [K18] A.4 (minimum racket–ball distance); the contact is in the interval before or
    # after it, so the samples before it see the incoming flight and bounce only.
    before = np.arange(width)[None, :] < np.where(strike >= 0, strike, width)[:, None]
    before = np.concatenate([before, np.ones((n_pad - n_trials, width), bool)])
    jparams = jax.tree.map(lambda a: jnp.asarray(a, jnp.asarray(pos).dtype), params)
    t, pos, mask = jnp.asarray(t), jnp.asarray(pos), jnp.asarray(mask)
    z0, init_ok = sysid._initial(t, pos, mask, jparams, config)
    base = np.array([float(sysid._get(params, n)) for n in sysid.NAMES])
    model = RolloutModel(float(dt), n_ticks, tuple(int(i) for i in np.flatnonzero(free)))
    return _Problem(model, t, pos, mask, data, jparams, base, free, strike, before, z0, init_ok)


def _two_stage(prob: _Problem, config: sysid.FitConfig):
    """Stage 1, the incoming flight and bounce: the samples before each strike, racket globals held. A model
    ball that misses the racket (or meets it where the recorded one did not) leaves residuals of metres after
    the strike, whose linearisation would throw the globals off; once the incoming path fits, the model ball
    meets the racket where the recorded one did. Stage 2: every sample and every free global from there; its
    first round keeps stage 1's robust weights before the strikes and weighs the samples after them by their
    own robust σ (at the base racket globals those residuals are centimetres: weights from the σ of the
    incoming samples, a few percent, would leave κ and ε_r to creep over many rounds or to settle where spin
    and κ trade off, while gross outliers still get none). Both stages run one compiled program: only traced
    arrays differ. Returns ``ttjax.estimation.sysid._solve``'s tuple, histories joined."""
    dtype = prob.pos.dtype
    racket = np.array([n in sysid._RACKET for n in sysid.NAMES])
    mask1 = prob.mask & prob.before
    common = (prob.model, prob.t, prob.pos)
    z1, th1, e1, w1, s1, _, hist1, _, _ = sysid._solve(
        *common,
        mask1,
        prob.data,
        prob.params,
        prob.z0,
        jnp.asarray(prob.base),
        jnp.asarray(np.where(racket, 0.0, prob.free)),
        config,
        mask1.astype(dtype),
        jnp.asarray(config.init.obs_noise, dtype),
        jnp.asarray(True),
    )
    after = prob.mask & ~prob.before
    w_after, _ = sysid._weights(jnp.linalg.norm(e1, axis=-1), after, config)
    w2 = jnp.where(prob.before, w1, w_after)
    solved = sysid._solve(
        *common, prob.mask, prob.data, prob.params, z1, th1, jnp.asarray(prob.free), config, w2, s1, jnp.asarray(False)
    )
    return (*solved[:6], jnp.concatenate([hist1, solved[6]]), *solved[7:])


# Recorded trials from the closed loop --------------------------------------------------------------------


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
        ex = {c: rpos[keep, i, j] for j, c in enumerate(_RACKET_COLUMNS[:3])}
        ex |= {c: rvel[keep, i, j] for j, c in enumerate(_RACKET_COLUMNS[3:6])}
        ex |= {c: rnorm[keep, i, j] for j, c in enumerate(_RACKET_COLUMNS[6:])}
        ex |= {c: q[keep, i, j] for j, c in enumerate(_JOINTS)}
        ex |= {c: qd[keep, i, j] for j, c in enumerate(_JOINT_SPEEDS)}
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
