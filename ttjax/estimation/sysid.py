"""Parameter estimation from recorded ball trials ([K18] App. A), by joint robust nonlinear least squares.

One problem over all trials at once, fitted to the *raw* observations through the differentiable model of
``ttjax.physics.transition.transition`` (flight (9), table rebound (10–13) and racket contact (14–16) inside the steps):

* unknowns: per trial the initial state (b₀, ḃ₀) and a constant spin ω (nuisance, 9 each), and global
  parameters: flight C_D, table μ_t, ε_t, z_T, racket κ, ε_r (g and C_L optional, fixed by default);
* racket strikes (A.4): the strike sample is the racket–ball minimum distance; the contact itself is the
  crossing of nᵀ(b − r) = r_B inside the step, the racket moving with its recorded velocity;
* loss: Cauchy (default), Huber or L2 on each observation's 3-D residual norm, scaled by a robust residual
  σ (median); solved by iteratively reweighted Levenberg–Marquardt with the *Schur complement* over the
  per-trial 9×9 blocks, so a step costs O(n_trials · 9³ + n_globals³);
* standard errors: the global block of the inverse Gauss–Newton Hessian, scaled by the robust residual
  variance; identifiability flags from relative SEs, near-null eigenvectors of the (correlation-scaled)
  reduced Hessian, the variance inflation by the per-trial spin block (reduced Hessian with the spins
  eliminated vs with them known, ``VIF_LIMIT``) and estimates outside a physical range (``PLAUSIBLE``).

Identifiability: the Magnus term only sees C_L ω, so C_L and the spin magnitude are confounded in flight; by
default C_L is *fixed* (at the base value) and ω is free per trial with a weak Gaussian prior (σ_ω = 500 rad/s)
that removes the component of ω along ḃ that the flight cannot see. Ask for ``estimate=("+ball.lift",)`` to
free C_L anyway; the flags then report the confounding. g is known physics (−9.80 m/s² to 0.1 %) and fixed
by default too: with spin free per trial, the Magnus term C_L ω × ḃ of a launcher's strong topspin is nearly
a constant vertical acceleration per trial and trades off against g (on recorded launcher data a free g
came out at −8.2 m/s²). Add it with ``estimate=("+ball.gravity",)``. μ_t is unidentifiable when the bounce rolls (α at its
2/5 cap, e.g. under strong topspin) and is flagged as such.

:func:`fit` is the one entry (``ttjax.fit``) of both engines: ``engine="direct"`` (this module's forward model,
:func:`fit_direct`) or ``engine="rollout"`` (the simulator's own stepping, ``ttjax.estimation.rollout``). The
solver is ``ttjax.optim.least_squares``, the parameter table ``ttjax.estimation.parameters``, the report
``ttjax.estimation.report``; see docs/estimation.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.data.batching import pad_batch
from ttjax.estimation import rollout
from ttjax.estimation.parameters import LOWER, NAMES, UPPER, free_mask, get, resolve, with_globals
from ttjax.estimation.problem import FitConfig, initial_states, racket_arrays
from ttjax.estimation.report import FitResult, build_result
from ttjax.optim.least_squares import least_squares
from ttjax.params import Params
from ttjax.physics.transition import RacketSample, trajectory_jac

__all__ = ["ENGINES", "DirectModel", "fit", "fit_direct"]

ENGINES = ("direct", "rollout")
"""The forward models of :func:`fit`."""


@dataclasses.dataclass(frozen=True)
class DirectModel:
    """The direct forward model of one trial (hashable: a static argument of the solver): the model positions
    at the sample times through ``ttjax.physics.transition.trajectory_jac`` (``substeps`` steps of ``integrator``
    per sample interval, racket contact inside the steps)."""

    substeps: int = 1
    integrator: str = "rk4"

    @classmethod
    def from_config(cls, config: FitConfig) -> DirectModel:
        """The model of ``config.substeps`` and ``config.integrator``."""
        return cls(config.substeps, config.integrator)

    def __call__(self, z, theta, pos, data, params: Params):
        """Residuals e (L, 3) of the model positions against ``pos`` (L, 3) and their Jacobian (L, 3, 17)
        w.r.t. (b₀, ḃ₀, ω, θ); ``data`` = (t (L,), ``RacketSample`` of the trial, or None where no trial of
        the batch strikes)."""
        t, racket = data
        build = lambda pv: (pv[:3], with_globals(params, pv[3:]))
        xs, jac = trajectory_jac(
            z[:6],
            jnp.concatenate([z[6:], theta]),
            t,
            build,
            substeps=self.substeps,
            integrator=self.integrator,
            racket=racket,
        )
        return xs[:, :3] - pos, jac[:, :3]


def fit(
    trials,
    *,
    engine: str = "direct",
    model: str = "all",
    estimate: Sequence[str] | None = None,
    params: Params | None = None,
    config: FitConfig | None = None,
    dt: float | None = None,
    racket: str | None = None,
) -> FitResult:
    """Estimate ball-model parameters from recorded trials by joint robust nonlinear least squares.

    Args:
      trials: ``ttjax.data.trials.Trials`` (positions in the ttjax frame; racket columns or joint angles optional).
      engine: the forward model: "direct" (the filter's RK4 between the samples, :func:`fit_direct`) or
        "rollout" (the simulator's 2 ms ticks with its in-step events, ``ttjax.estimation.rollout.calibrate``:
        ``result.params`` calibrates ``ttjax.sim``).
      model: which globals to estimate: "flight" (C_D), "bounce" (μ_t, ε_t, z_T), "racket" (κ, ε_r) or
        "all" (all of them; κ, ε_r only where racket data show a strike). g and C_L stay at the base values.
      estimate: dotted names (``ttjax.estimation.parameters.NAMES``, as in params.toml; the symbols ``C_D``,
        ``mu_t``, … are accepted too) replacing the model's set, or, all prefixed with "+", added to it (e.g.
        ``("+ball.gravity",)`` to free g as well). An unknown name is a ValueError naming it.
      params: base parameters (start values and values of the fixed ones); ``Params()`` if None.
      config: solver settings (``FitConfig()`` if None).
      dt, racket: the rollout engine's control tick (s, default 0.002) and racket source ("auto", "joints",
        "pose", "none"); the direct engine takes neither.
    Returns: a ``ttjax.estimation.report.FitResult``; ``result.params`` is a ``Params`` with the estimates.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: unknown {engine!r} (expected one of {', '.join(ENGINES)})")
    names = resolve(model, estimate)
    config = FitConfig() if config is None else config
    if engine == "rollout":
        return rollout.calibrate(
            trials,
            estimate=names,
            params=params,
            dt=0.002 if dt is None else dt,
            config=config,
            racket="auto" if racket is None else racket,
        )
    for key, value in (("dt", dt), ("racket", racket)):
        if value is not None:
            raise ValueError(f"{key}: only the rollout engine takes it (engine='rollout')")
    return fit_direct(trials, names, model=model, params=params, config=config)


def fit_direct(trials, names: Sequence[str], *, model: str, params: Params | None, config: FitConfig) -> FitResult:
    """The direct engine of :func:`fit` for the resolved dotted ``names``: the per-trial nuisance (b₀, ḃ₀, ω)
    and the free globals through :class:`DirectModel`; ``model`` names the result."""
    options = config.options()
    params = Params() if params is None else params
    n_trials, length = np.shape(trials.t)
    rpos, rvel, rn, window, strike = racket_arrays(trials, params, config.strike_distance)
    free = free_mask(names, bool(np.any(strike >= 0)))
    t, pos, mask, rpos, rvel, rn, window = pad_batch(trials.t, trials.pos, trials.mask, rpos, rvel, rn, window)
    window = window.astype(bool) & (np.arange(t.shape[1]) < length)
    racket = RacketSample(jnp.asarray(rpos), jnp.asarray(rvel), jnp.asarray(rn), jnp.asarray(window))
    if not window.any():  # no strike anywhere: the model without the racket's in-step contact (a third less work)
        racket = None
    jparams = jax.tree.map(lambda a: jnp.asarray(a, jnp.asarray(pos).dtype), params)
    base = np.array([float(get(params, n)) for n in NAMES])
    t, pos, mask = jnp.asarray(t), jnp.asarray(pos), jnp.asarray(mask)
    z0, init_ok = initial_states(t, pos, mask, jparams, config)
    solved = least_squares(
        DirectModel.from_config(config),
        z0,
        jnp.asarray(base),
        pos,
        mask,
        (t, racket),
        jparams,
        free=jnp.asarray(free),
        options=options,
        lower=LOWER,
        upper=UPPER,
        sigma0=config.init.obs_noise,
    )
    return build_result(
        trials, solved, init_ok, params=params, names=names, free=free, base=base, strike=strike, model=model
    )
