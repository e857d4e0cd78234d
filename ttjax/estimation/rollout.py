"""Calibrate the simulator's ball model to recorded trials by fitting batched rollouts ([K18] App. A).

The direct fit (``ttjax.fit(engine="direct")``, ``ttjax.estimation.sysid``) estimates the ball parameters through the filter's transition model (RK4 over each
sample interval). The closed loop (``ttjax.sim``) flies its ball differently: RK4 of (9) over each 2 ms
control tick with the table, net and floor events inside the tick, and the racket contact
(14–16) where the ball's signed distance to the moving racket face crosses r_B during a tick, tested against
the contact set (42). Parameters fitted through one discretisation carry its error into the other. Here the
forward model of a trial *is* the simulator's ball:

* per trial, the nuisance z = (b₀, ḃ₀, ω) at the first sample and global θ ⊂ {C_D, ε_t, μ_t, ε_r, κ, z_T, g,
  C_L} (``ttjax.estimation.parameters.NAMES``);
* a ``lax.scan`` over the ticks t₀ + k·dt of exactly the loop's per-tick ball update (``ttjax.physics.events.ball_tick``:
  RK4 with the in-step events, then ``ttjax.physics.events.racket_crossing`` and ``ttjax.physics.ball.racket_contact``); the racket between its recorded
  samples is interpolated to the ticks (cubic Hermite of the joint angles with their speeds, then the forward
  kinematics, or of the racket centre with its velocity and a normalised linear blend of the normal);
* each observation is compared at its recorded time, interpolated inside its tick (cubic Hermite of the
  tick's end states; linear in a tick with a bounce or a racket contact);
* Jacobians w.r.t. (z, θ) by forward mode (``jax.jacfwd``) through the scan, and the robust
  Levenberg–Marquardt with the Schur complement over the per-trial blocks, standard errors and
  identifiability flags of the direct fit (the solver ``ttjax.optim.least_squares`` and the report
  ``ttjax.estimation.report`` are shared: the forward model is the solver's static argument).

On data made by the simulator (``ttjax.estimation.record.record_trials``) the rollout model has no discretisation error, so
its estimates are unbiased up to the noise: the racket interpolation between camera frames is exact where
the joint path is one cubic over a frame interval, and across a join of its pieces (the strike's end at the
hit) where the trials locate it (``t_piece``, see ``ttjax.estimation.track.racket_track``), while the direct fit's RK4 model at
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
from ttjax.estimation.parameters import LOWER, NAMES, RACKET, UPPER, free_mask, get, resolve, with_globals
from ttjax.estimation.problem import FitConfig, initial_states, racket_arrays
from ttjax.estimation.report import FitResult, build_result
from ttjax.estimation.track import RACKET_SOURCES, RacketTrack, racket_source, racket_track, tick_grid
from ttjax.optim.least_squares import least_squares, robust_weights
from ttjax.params import Params
from ttjax.physics import events
from ttjax.physics.events import Racket, ball_tick, empty_flight

__all__ = [
    "DEFAULT_ESTIMATE",
    "RolloutData",
    "RolloutModel",
    "calibrate",
    "observe",
    "predict_trials",
    "resolve_names",
    "rollout_ball",
]

DEFAULT_ESTIMATE = ("C_D", "eps_t", "mu_t", "eps_r", "kappa")
"""Estimated by default by :func:`calibrate`: drag, table restitution and friction, racket restitution and
friction (``ttjax.fit(engine="rollout")`` takes the sets of ``ttjax.estimation.parameters.MODELS``)."""


def resolve_names(estimate: Sequence[str]) -> tuple[str, ...]:
    """Dotted names (``ttjax.estimation.parameters.NAMES``) of ``estimate``: dotted names or symbols (``C_D``,
    ``eps_t``, …), as ``ttjax.estimation.parameters.resolve``. Raises ValueError naming an unknown entry."""
    return resolve(None, estimate)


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
    smooth = events.hermite(x0, x1, v0 * dt, v1 * dt, u)
    return jnp.where(kink[index][:, None], x0 + u * (x1 - x0), smooth)


class RolloutData(NamedTuple):
    """Per-trial input of :class:`RolloutModel`: the racket track and each sample's tick and fraction."""

    track: RacketTrack
    index: Any
    frac: Any


@dataclasses.dataclass(frozen=True)
class RolloutModel:
    """The per-trial forward model of :func:`calibrate` (hashable: a static argument of the shared solver).

    Attributes: dt, the tick, s; n_ticks; free, indices into ``ttjax.estimation.parameters.NAMES`` of the estimated globals
    (only those get forward-mode tangents).
    """

    dt: float
    n_ticks: int
    free: tuple[int, ...]

    def positions(self, z, theta, data: RolloutData, params: Params):
        """Model positions (L, 3) of one trial for z = (b₀, ḃ₀, ω) (9,) and the globals θ (8,)."""
        prm = with_globals(params, theta)
        pos, vel, kink, _ = rollout_ball(z[:3], z[3:6], z[6:9], prm, data.track, self.dt, self.n_ticks)
        return observe(pos, vel, kink, data.index, data.frac, self.dt)

    def __call__(self, z, theta, pos, data: RolloutData, params: Params):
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
    recorded samples, see ``ttjax.estimation.track.racket_track``). E.g. to check a calibration on held-out trials."""
    params = Params() if params is None else params
    index, frac, n_ticks = tick_grid(trials.t, dt, np.asarray(trials.lengths))
    track = RacketTrack(*(jnp.asarray(a) for a in racket_track(trials, params, dt, n_ticks, racket)))
    z = jnp.asarray(np.concatenate([np.asarray(pos0), np.asarray(vel0), np.asarray(spin)], axis=1))
    theta = jnp.asarray([float(get(params, n)) for n in NAMES])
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
    config: FitConfig | None = None,
    racket: str = "auto",
) -> FitResult:
    """Fit the simulator's ball model to recorded trials through batched rollouts of its own stepping.

    Args:
      trials: ``ttjax.data.trials.Trials`` in the ttjax frame; racket data optional (joint angles q1..q7 with qd1..qd7,
        or the racket columns rx..rz, rvx..rvz, rnx..rnz, per sample).
      estimate: globals to fit, as symbols (``C_D``, ``C_L``, ``g``, ``mu_t``, ``eps_t``, ``z_T``, ``kappa``,
        ``eps_r``) or dotted names; κ and ε_r stay fixed (and flagged) when no trial shows a strike.
      params: base parameters (start values and values of the fixed ones); ``Params()`` if None.
      dt: the simulator's control tick, s (``SimConfig.dt``).
      config: the solver settings ``ttjax.estimation.problem.FitConfig`` (loss, reweighting rounds, spin prior, initial fit; default
        ``FitConfig()``); ``substeps`` and ``integrator`` do not apply (the rollout is the simulator's).
      racket: "auto", "joints", "pose" or "none" (see ``ttjax.estimation.track.racket_track``).
    Returns:
      a ``ttjax.estimation.report.FitResult`` with ``model`` "rollout"; ``result.params`` plugs into the simulator
      (``ttjax.sim.make_conditions(sim=result.params)``) and saves with ``ttjax.save_params``.
    """
    names = resolve_names(estimate)
    config = FitConfig() if config is None else config
    if not dt > 0:
        raise ValueError(f"dt: must be positive, got {dt}")
    config.options()  # checks the loss
    if racket not in RACKET_SOURCES:
        raise ValueError(f"racket: unknown source {racket!r} (expected one of {', '.join(RACKET_SOURCES)})")
    params = Params() if params is None else params
    prob = _problem(trials, names, params, dt, config, racket)
    solved, history = _two_stage(prob, config)
    return build_result(
        trials,
        solved,
        prob.init_ok,
        params=params,
        names=names,
        free=prob.free,
        base=prob.base,
        strike=prob.strike,
        model="rollout",
        history=history,
    )


class _Problem(NamedTuple):
    """A calibration problem padded for the shared solver (``ttjax.optim.least_squares``)."""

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


def _problem(trials, names, params: Params, dt: float, config: FitConfig, racket: str) -> _Problem:
    """Ticks, racket track, padding (bucketed, as the direct fit) and the initial per-trial fits."""
    n_trials = np.shape(trials.t)[0]
    has_racket = racket != "none" and racket_source(trials) != "none"
    strike = racket_arrays(trials, params, config.strike_distance)[4] if has_racket else np.full(n_trials, -1)
    free = free_mask(names, bool(np.any(strike >= 0)))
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
    z0, init_ok = initial_states(t, pos, mask, jparams, config)
    base = np.array([float(get(params, n)) for n in NAMES])
    model = RolloutModel(float(dt), n_ticks, tuple(int(i) for i in np.flatnonzero(free)))
    return _Problem(model, t, pos, mask, data, jparams, base, free, strike, before, z0, init_ok)


def _two_stage(prob: _Problem, config: FitConfig):
    """Stage 1, the incoming flight and bounce: the samples before each strike, racket globals held. A model
    ball that misses the racket (or meets it where the recorded one did not) leaves residuals of metres after
    the strike, whose linearisation would throw the globals off; once the incoming path fits, the model ball
    meets the racket where the recorded one did. Stage 2: every sample and every free global from there; its
    first round keeps stage 1's robust weights before the strikes and weighs the samples after them by their
    own robust σ (at the base racket globals those residuals are centimetres: weights from the σ of the
    incoming samples, a few percent, would leave κ and ε_r to creep over many rounds or to settle where spin
    and κ trade off, while gross outliers still get none). Both stages run one compiled program: only traced
    arrays differ. Returns stage 2's ``ttjax.optim.least_squares.Solution`` and both stages' cost history."""
    dtype = prob.pos.dtype
    racket = np.array([n in RACKET for n in NAMES])
    options = config.options()
    mask1 = prob.mask & prob.before
    common = dict(lower=LOWER, upper=UPPER, options=options)
    stage1 = least_squares(
        prob.model,
        prob.z0,
        jnp.asarray(prob.base),
        prob.pos,
        mask1,
        prob.data,
        prob.params,
        free=jnp.asarray(np.where(racket, 0.0, prob.free)),
        weights0=mask1.astype(dtype),
        sigma0=jnp.asarray(config.init.obs_noise, dtype),
        reweight=jnp.asarray(True),
        **common,
    )
    after = prob.mask & ~prob.before
    w_after, _ = robust_weights(jnp.linalg.norm(stage1.residuals, axis=-1), after, options)
    w2 = jnp.where(prob.before, stage1.weights, w_after)
    solved = least_squares(
        prob.model,
        stage1.z,
        stage1.theta,
        prob.pos,
        prob.mask,
        prob.data,
        prob.params,
        free=jnp.asarray(prob.free),
        weights0=w2,
        sigma0=stage1.sigma,
        reweight=jnp.asarray(False),
        **common,
    )
    return solved, jnp.concatenate([stage1.history, solved.history])
