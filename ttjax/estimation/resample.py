"""Honest figures of a fit by resampling the trials: a bootstrap over trials (the spread of the estimates
from launch to launch) and the held-out prediction error (k-fold by trial). Both seeded; both reuse one
compiled fit (the bootstrap keeps the number of trials, the folds hide trials by their mask, so the padded
shapes never change). See docs/estimation.md#honest-uncertainty."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ttjax.estimation.ekf import predict_rest, start_samples
from ttjax.estimation.problem import FitConfig
from ttjax.estimation.sysid import fit
from ttjax.params import Params

__all__ = ["bootstrap", "holdout"]


def bootstrap(trials, n: int, *, seed: int = 0, **fit_kwargs) -> dict[str, Any]:
    """Refit ``n`` resamples of the trials drawn with replacement (seeded) with ``ttjax.fit(**fit_kwargs)``.

    Returns {"estimates": (n, 8) the globals of each refit (``NAMES`` order), "stderr": (8,) their standard
    deviation (NaN where fixed), "n": n, "seed": seed}.
    """
    if n < 2:
        raise ValueError(f"bootstrap: needs at least 2 resamples, got {n}")
    rng = np.random.default_rng(seed)
    est = []
    for _ in range(n):
        idx = rng.integers(0, trials.n_trials, trials.n_trials)
        res = fit(trials.select(idx), **fit_kwargs)
        est.append(np.where(res.free, res.estimate, np.nan))
    est = np.asarray(est)
    return {"estimates": est, "stderr": np.std(est, axis=0, ddof=1), "n": n, "seed": seed}


def holdout(trials, folds: int = 5, *, seed: int = 0, params: Params | None = None, **fit_kwargs) -> dict[str, Any]:
    """The held-out prediction error of a fit: the trials split into ``folds`` groups (seeded); each group's
    trials predicted from their start window (``ttjax.estimation.ekf.start_samples``) by the EKF with the
    parameters, noise and spin prior fitted on the other groups, against the base ``params`` with the default
    filter (``FitConfig().init``).

    Returns {"fitted_m", "base_m": mean errors over all held-out trials, m; "fitted_params_m": the same with
    the fitted parameters but the default filter (without the fitted noise and spin prior: what the prior
    adds); "fitted_per_trial_m", "fitted_params_per_trial_m", "base_per_trial_m": (n,); "folds", "seed"}.
    """
    n = trials.n_trials
    folds = int(min(max(folds, 2), n))
    base_params = Params() if params is None else params
    group = np.random.default_rng(seed).permutation(np.arange(n) % folds)
    cfg = (fit_kwargs.get("config") or FitConfig()).init
    k = start_samples(trials, cfg)
    fitted, fitted_params, base = np.zeros(n), np.zeros(n), predict_rest(trials, base_params, k, cfg)
    mask = np.asarray(trials.mask, bool)
    for g in range(folds):
        test = group == g
        train = dataclasses.replace(trials, mask=mask & ~test[:, None])
        res = fit(train, params=base_params, **fit_kwargs)
        err = predict_rest(trials, res.params, k, res.filter_config(cfg))
        fitted[test] = err[test]
        fitted_params[test] = predict_rest(trials, res.params, k, cfg)[test]
    return {
        "fitted_m": float(np.mean(fitted)),
        "base_m": float(np.mean(base)),
        "fitted_params_m": float(np.mean(fitted_params)),
        "fitted_per_trial_m": fitted.tolist(),
        "fitted_params_per_trial_m": fitted_params.tolist(),
        "base_per_trial_m": base.tolist(),
        "folds": folds,
        "seed": seed,
    }
