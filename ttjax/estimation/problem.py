"""What both trial fits share ([K18] App. A): the solver configuration, the recorded columns of the racket,
the strike of each trial (A.4) and the per-trial initial states. See docs/estimation.md."""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.estimation.ekf import FilterConfig
from ttjax.estimation.init_fit import fit_initial, init_count
from ttjax.optim.least_squares import LOSSES, Options
from ttjax.params import Params

__all__ = ["JOINTS", "JOINT_PIECE", "JOINT_SPEEDS", "RACKET_COLUMNS", "FitConfig", "initial_states", "racket_arrays"]

RACKET_COLUMNS = ("rx", "ry", "rz", "rvx", "rvy", "rvz", "rnx", "rny", "rnz")
"""Extra columns of a recorded racket pose per sample: centre (m), velocity (m/s), unit normal."""
JOINTS = tuple(f"q{i}" for i in range(1, 8))
"""Extra columns of recorded joint angles q1..q7, rad."""
JOINT_SPEEDS = tuple(f"qd{i}" for i in range(1, 8))
"""Extra columns of recorded joint speeds qd1..qd7, rad/s."""
JOINT_PIECE = "t_piece"
"""Extra column: time since the joint path entered its current cubic piece at the sample, s (the recorder
writes ``ttjax.sim.Trace.piece_start``); where recorded, ``ttjax.estimation.track.racket_track``
interpolates across a join."""


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """Solver configuration (static under ``jit``).

    Attributes:
      loss: "cauchy" (default, redescending: gross outliers get ≈ 0 weight), "huber" or "l2".
      loss_scale: c of the loss, in robust σ of the 3-D residual norm.
      outer: reweighting rounds; inner: Levenberg–Marquardt iterations per round.
      spin_prior_std: σ_ω of the zero-mean spin prior, rad/s.
      init: filter configuration of the per-trial initial fit (its start window).
      substeps, integrator: integration per sample interval.
      min_sigma: floor of the robust residual σ, m.
      strike_distance: a racket–ball minimum distance above this means "no strike in this trial", m.
    """

    loss: str = "cauchy"
    loss_scale: float = 3.0
    outer: int = 4
    inner: int = 6
    spin_prior_std: float = 500.0
    init: FilterConfig = FilterConfig(obs_noise=0.005)
    substeps: int = 1
    integrator: str = "rk4"
    min_sigma: float = 1e-4
    strike_distance: float = 0.25

    def options(self, partial: int = 6) -> Options:
        """The least-squares settings (``ttjax.optim.least_squares.Options``): the loss, the rounds, the spin
        prior on the nuisance (b₀, ḃ₀, ω) and the reduced Hessian with the spins known (``partial`` = 6)."""
        if self.loss not in LOSSES:
            raise ValueError(f"loss: unknown {self.loss!r} (expected one of {LOSSES})")
        return Options(
            loss=self.loss,
            loss_scale=self.loss_scale,
            outer=self.outer,
            inner=self.inner,
            min_sigma=self.min_sigma,
            prior_std=(math.inf,) * 6 + (self.spin_prior_std,) * 3,
            partial=partial,
        )


def racket_arrays(trials, params: Params, strike_distance: float = 0.25):
    """Per-sample racket position, velocity, unit normal (n, L, 3), the strike window (n, L) bool and the
    strike sample (n,) (−1: none) from ``trials.extra``: columns rx..rz, rvx..rvz, rnx..rnz, or joint angles
    q1..q7 (with qd1..qd7, else finite differences) through ``ttjax.physics.kinematics.racket_state``.

    The strike sample is argmin_j ‖b_j − r_j‖ over samples with both recorded ([K18] A.4); the contact may
    happen in the interval before or after it. Normals are oriented towards the incoming ball.
    """
    t, pos, mask = np.asarray(trials.t), np.asarray(trials.pos), np.asarray(trials.mask, bool)
    n, length = t.shape
    ex, exm = trials.extra, trials.extra_mask
    cols = lambda names: np.stack([np.asarray(ex[c], float) for c in names], axis=-1)
    have = lambda names: all(c in ex for c in names)
    zeros = np.zeros((n, length, 3))
    if have(RACKET_COLUMNS):
        rpos, rvel, rn = cols(RACKET_COLUMNS[:3]), cols(RACKET_COLUMNS[3:6]), cols(RACKET_COLUMNS[6:])
        rec = np.all([np.asarray(exm[c], bool) for c in ("rx", "ry", "rz", "rnx", "rny", "rnz")], axis=0)
    elif have(JOINTS):
        from ttjax.physics.kinematics import racket_state

        q = cols(JOINTS)
        if have(JOINT_SPEEDS):
            qd = cols(JOINT_SPEEDS)
        else:
            qd = np.gradient(q, axis=1) / np.gradient(t, axis=1)[..., None]
        st = racket_state(jnp.asarray(q), jnp.asarray(qd), params.wam)
        rpos, rvel, rn = np.asarray(st.pos), np.asarray(st.vel), np.asarray(st.normal)
        rec = np.all([np.asarray(exm[c], bool) for c in JOINTS], axis=0)
    else:
        return zeros, zeros, zeros + np.array([0.0, 0.0, 1.0]), np.zeros((n, length), bool), np.full(n, -1)
    rn = rn / np.maximum(np.linalg.norm(rn, axis=-1, keepdims=True), 1e-12)
    dist = np.where(rec & mask, np.linalg.norm(pos - rpos, axis=-1), np.inf)
    strike = np.argmin(dist, axis=1)
    ok = np.min(dist, axis=1) < strike_distance
    strike = np.where(ok, strike, -1)
    idx = np.arange(length)
    window = ok[:, None] & ((idx == strike[:, None] - 1) | (idx == strike[:, None]))
    pre = np.clip(strike - 1, 0, length - 1)
    rows = np.arange(n)
    side = np.sign(np.sum(rn[rows, pre] * (pos[rows, pre] - rpos[rows, pre]), axis=-1))
    rn = rn * np.where(side == 0, 1.0, side)[:, None, None]
    return rpos, rvel, rn, window, strike


def initial_states(t, pos, mask, params, config: FitConfig):
    """Per-trial start z₀ = (b₀, ḃ₀, ω) (n, 9) from ``ttjax.estimation.init_fit.fit_initial`` on each trial's
    start window (``config.init``: its first 0.2 s, at least 6 observations; the first position at rest where
    that fails) and whether it worked (n,)."""
    return _initial_states(t, pos, mask, params, config, init_count(np.asarray(t), np.asarray(mask), config.init))


@functools.partial(jax.jit, static_argnames=("config", "k"))
def _initial_states(t, pos, mask, params, config: FitConfig, k: int):
    init = jax.vmap(lambda a, b, c: fit_initial(a, b, c, params, config.init))(t[:, :k], pos[:, :k], mask[:, :k])
    z0 = jnp.where(init.ok[:, None], init.z, jnp.concatenate([pos[:, 0], jnp.zeros_like(pos[:, 0]), init.z[:, 6:]], 1))
    return z0, init.ok
