"""The result of a trial fit ([K18] App. A) and its uncertainty report: standard errors from the reduced
Gauss–Newton Hessian, correlations, identifiability flags (zero gradients, near-null directions, relative
errors, variance inflation by the per-trial spins, implausible estimates). See docs/estimation.md."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from ttjax.data.outliers import count_outliers
from ttjax.estimation.clustered import cluster_stderr, noise_per_axis
from ttjax.estimation.ekf import FilterConfig
from ttjax.estimation.parameters import GLOBALS, MODELS, NAMES, PLAUSIBLE, VIF_LIMIT, with_globals
from ttjax.estimation.problem import FitConfig
from ttjax.estimation.validity import rolling_share, withheld
from ttjax.optim.least_squares import Solution
from ttjax.params import PARAMETERS, Params

__all__ = ["FitResult", "build_result", "plausibility_flags", "spin_inflation", "uncertainty"]


class FitResult(NamedTuple):
    """Result of a fit (``ttjax.fit``, either engine).

    Attributes:
      params: the fitted ``Params`` (fixed and withheld parameters keep the base values); write with
        ``save_params`` (and the filter's settings with ``ttjax.estimation.filter_file.save_filter``).
      names: dotted names of the global parameters (``GLOBALS`` order); free: which were estimated.
      estimate, stderr, base: (8,) values, standard errors (NaN where fixed or unidentifiable) and base values.
      flags: per name, a list of reasons it is poorly identified (empty: fine).
      correlation: (8, 8) correlation of the estimated globals (0 on fixed ones).
      vif: (8,) variance inflation of each estimated global by the free per-trial spins (variance with the
        spins free / with them known; NaN where fixed); above ``VIF_LIMIT`` it is flagged.
      state0: (n, 6) fitted initial (b, ḃ) per trial; spin: (n, 3) rad/s; fitted: (n, L, 3) positions.
      weights: (n, L) robust weights (≈ 0 for outliers); rms: (n,) weighted residual RMS per trial, m.
      sigma: robust residual σ per coordinate, m; cost: final cost; history: (iterations,) cost.
      strike: (n,) strike sample index (−1: none); trial_status: (n,) 0 ok, 1 too few observations.
      model: the model name; n_obs: observations used.
      stderr_cluster: (8,) cluster-robust (sandwich, by trial) standard errors (``ttjax.estimation.clustered``);
        the honest figure where trials differ from each other more than their noise says.
      noise: (3,) observation σ per axis (x, y, z) from the residuals (1.4826 · MAD), m; the EKF's ``obs_noise``.
      withheld: {name: reason} of the free globals that mean nothing (``ttjax.estimation.validity``): at a
        bound, at the rolling cap, unidentifiable; ``params`` keeps their base values.
      mask: (n, L) bool, the recorded samples (False: padding of a shorter trial, weight 0 but no sample).
    """

    params: Params
    names: tuple[str, ...]
    free: np.ndarray
    estimate: np.ndarray
    stderr: np.ndarray
    base: np.ndarray
    flags: dict[str, list[str]]
    correlation: np.ndarray
    vif: np.ndarray
    state0: np.ndarray
    spin: np.ndarray
    fitted: np.ndarray
    weights: np.ndarray
    rms: np.ndarray
    sigma: float
    cost: float
    history: np.ndarray
    strike: np.ndarray
    trial_status: np.ndarray
    model: str
    n_obs: int
    stderr_cluster: np.ndarray | None = None
    noise: np.ndarray | None = None
    withheld: dict[str, str] | None = None
    mask: np.ndarray | None = None

    def spin_prior(self) -> tuple[np.ndarray, float]:
        """The fitted trials' typical spin: per-axis median ω (3,) rad/s and a robust spread (the largest
        per-axis 1.4826 · MAD, at least 10 rad/s). A launcher's spin is a property of the setup, like C_D."""
        ok = self.trial_status == 0
        spin = self.spin[ok] if ok.any() else self.spin
        med = np.median(spin, axis=0)
        spread = 1.4826 * np.median(np.abs(spin - med), axis=0)
        return med, float(max(np.max(spread), 10.0))

    def filter_config(self, config: FilterConfig | None = None) -> FilterConfig:
        """``config`` (default ``FitConfig().init``) with the observation noise per axis from the residuals
        (:attr:`noise`; the gate in σ then means what it says) and the spin prior of the initial fit set to
        :meth:`spin_prior`: the filter's start then begins from the setup's spin instead of ω = 0 ± 500
        rad/s, which 0.2 s of flight cannot resolve (the Magnus term is small over it)."""
        config = FitConfig().init if config is None else config
        med, std = self.spin_prior()
        spin = tuple(float(v) for v in med)
        noise = self.noise if self.noise is not None and np.all(np.isfinite(self.noise)) else None
        obs = float(self.sigma) if noise is None else tuple(float(max(v, 1e-4)) for v in noise)
        return dataclasses.replace(config, spin_prior=spin, spin_prior_std=std, obs_noise=obs)

    def outliers(self, threshold: float = 0.1) -> list[int]:
        """Per trial, the recorded samples whose robust weight is below ``threshold`` (``count_outliers``):
        padding has weight 0 but is no sample, so it is not counted (all samples count where ``mask`` is
        None)."""
        mask = np.ones(np.shape(self.weights), bool) if self.mask is None else self.mask
        return count_outliers(self.weights, mask, threshold)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON summary (no arrays of per-sample size)."""
        sym = {f"{s}.{f}": k for s, f, k in GLOBALS}
        fin = lambda x: float(x) if np.isfinite(x) else None
        return {
            "model": self.model,
            "n_trials": int(len(self.rms)),
            "n_obs": self.n_obs,
            "sigma_m": self.sigma,
            "cost": self.cost,
            "parameters": {
                n: {
                    "symbol": sym[n],
                    "free": bool(f),
                    "estimate": float(e),
                    "stderr": fin(se),
                    "stderr_cluster": fin(sc),
                    "base": float(b),
                    "written": float(b) if n in (self.withheld or {}) else float(e),
                    "withheld": (self.withheld or {}).get(n),
                    "flags": self.flags.get(n, []),
                    "spin_vif": fin(v),
                }
                for n, f, e, se, sc, b, v in zip(
                    self.names,
                    self.free,
                    self.estimate,
                    self.stderr,
                    np.full(len(self.names), np.nan) if self.stderr_cluster is None else self.stderr_cluster,
                    self.base,
                    self.vif,
                    strict=True,
                )
            },
            "trials": {
                "rms_m": [float(r) for r in self.rms],
                "spin_rad_s": self.spin.tolist(),
                "strike_index": [int(s) for s in self.strike],
                "status": [int(s) for s in self.trial_status],
                "outliers": self.outliers(),
            },
            "noise_m": None if self.noise is None else [float(v) for v in self.noise],
            "spin_prior": {"mean_rad_s": self.spin_prior()[0].tolist(), "std_rad_s": self.spin_prior()[1]},
            "history": [float(c) for c in self.history],
        }


def build_result(
    trials, solved: Solution, init_ok, *, params: Params, names, free, base, strike, model: str, history=None
) -> FitResult:
    """A :class:`FitResult` from the (padded) ``ttjax.optim.least_squares.Solution`` of a fit: standard errors
    from the reduced Hessian scaled by the robust residual variance, identifiability flags, fitted positions,
    weights. ``history`` replaces the solution's cost history (a staged fit joins its stages')."""
    z, theta, e, w, sigma, cost = solved.z, solved.theta, solved.residuals, solved.weights, solved.sigma, solved.cost
    schur, schur_known = solved.hessian, solved.hessian_partial
    history = solved.history if history is None else history
    n_trials, length = np.shape(trials.t)
    z, e, w = (np.asarray(a)[:n_trials] for a in (z, e, w))
    theta = np.asarray(theta)
    sigma, schur, schur_known = float(sigma), np.asarray(schur), np.asarray(schur_known)
    mask_n = np.asarray(trials.mask, bool)
    w = w[:, :length]
    e = e[:, :length]
    n_obs = int(mask_n.sum())
    n_free = int(free.sum())
    dof = max(3 * n_obs - 9 * n_trials - n_free, 1)
    s2 = float(np.sum(w * np.sum(e * e, axis=-1)) / sigma**2 / dof)
    stderr, corr, flags, vif = uncertainty(schur, free.astype(bool), theta, s2, schur_known, base)
    for n, f in zip(NAMES, free, strict=True):
        if n in names and not f:
            flags.setdefault(n, []).append("no racket strike in the data: kept fixed")
    rms = np.sqrt(np.sum(w * np.sum(e * e, -1), 1) / np.maximum(np.sum(w, 1), 1e-12))
    fitted = np.asarray(trials.pos) + e
    fit_params = with_globals(params, [float(v) for v in theta])
    stderr_cluster = cluster_stderr(solved.blocks, schur, free.astype(bool), n_trials)
    noise = noise_per_axis(e, mask_n, 9 * n_trials + n_free)
    rolling = None
    if any(free[NAMES.index(n)] for n in MODELS["bounce"]):  # bounces seen, with two samples after them
        t_n = np.asarray(trials.t, float)
        durations = t_n[np.arange(n_trials), np.maximum(np.asarray(trials.lengths) - 1, 0)] - t_n[:, 0]
        step = float(np.median(np.diff(t_n, axis=1))) if t_n.shape[1] > 1 else 0.0
        rolling = rolling_share(z[:, :6], z[:, 6:], durations, fit_params, margin=1.5 * step)
    kept = withheld(theta, stderr, free.astype(bool), flags, rolling)
    for name, why in kept.items():
        flags.setdefault(name, []).append(f"withheld (base value written): {why}")
    written = np.where([n in kept for n in NAMES], base, theta)
    out_params = with_globals(params, [float(v) for v in written])
    return FitResult(
        params=out_params,
        names=NAMES,
        free=free.astype(bool),
        estimate=theta,
        stderr=stderr,
        base=base,
        flags=flags,
        correlation=corr,
        vif=vif,
        state0=z[:, :6],
        spin=z[:, 6:],
        fitted=fitted,
        weights=w,
        rms=rms,
        sigma=sigma,
        cost=float(cost),
        history=np.asarray(history),
        strike=strike,
        trial_status=np.where(np.asarray(init_ok)[:n_trials], 0, 1),
        model=model,
        n_obs=n_obs,
        stderr_cluster=stderr_cluster,
        noise=noise,
        withheld=kept,
        mask=mask_n,
    )


def plausibility_flags(theta, base, free) -> dict[str, list[str]]:
    """Flags for free globals whose estimate lies outside ``PLAUSIBLE`` (``table.z``: relative to its base value)."""
    flags: dict[str, list[str]] = {}
    for j, name in enumerate(NAMES):
        if not free[j]:
            continue
        lo, hi = PLAUSIBLE[name]
        if PARAMETERS[name].plausible_about_base:
            lo, hi = lo + base[j], hi + base[j]
        if not lo <= theta[j] <= hi:
            flags.setdefault(name, []).append(
                f"{theta[j]:.4g} outside the plausible range [{lo:.4g}, {hi:.4g}]: absorbing model error or confounded"
            )
    return flags


def spin_inflation(schur: np.ndarray, schur_known: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(8,) variance inflation of each free global by the per-trial spins: diag of the inverse reduced Hessian
    with the spins eliminated over the same with the spins known (NaN where fixed or dead)."""
    vif = np.full(len(free), np.nan)
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return vif
    h, hk = (0.5 * (m + m.T) for m in (schur[np.ix_(idx, idx)], schur_known[np.ix_(idx, idx)]))
    d = np.sqrt(np.maximum(np.diag(hk), 0.0))
    live = d > 1e-12 * max(d.max(), 1e-300)
    if not live.any():
        return vif
    sc = np.outer(d[live], d[live])
    cov = np.linalg.pinv(h[np.ix_(live, live)] / sc, rcond=1e-12, hermitian=True)
    cov_k = np.linalg.pinv(hk[np.ix_(live, live)] / sc, rcond=1e-12, hermitian=True)
    vif[idx[live]] = np.diag(cov) / np.maximum(np.diag(cov_k), 1e-300)
    return vif


def uncertainty(
    schur: np.ndarray,
    free: np.ndarray,
    theta: np.ndarray,
    s2: float,
    schur_known: np.ndarray | None = None,
    base: np.ndarray | None = None,
):
    """Standard errors, correlations, identifiability flags and spin VIFs of the globals.

    Args:
      schur: (8, 8) reduced Gauss–Newton Hessian (nuisance eliminated); free: (8,) bool; theta: (8,)
        estimates; s2: the residual variance factor; schur_known: the same Hessian with the spins known (for
        :func:`spin_inflation`); base: (8,) base values (for :func:`plausibility_flags`).
    Returns: stderr (8,) (NaN where fixed or dead), correlation (8, 8), flags {name: [reasons]}, VIF (8,).
    """
    k = len(theta)
    stderr = np.full(k, np.nan)
    corr = np.zeros((k, k))
    flags: dict[str, list[str]] = {}
    vif = np.full(k, np.nan)
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return stderr, corr, flags, vif
    h = schur[np.ix_(idx, idx)]
    h = 0.5 * (h + h.T)
    d = np.sqrt(np.maximum(np.diag(h), 0.0))
    dead = d <= 1e-12 * max(d.max(), 1e-300)
    dn = np.where(dead, 1.0, d)
    hn = h / dn[:, None] / dn[None, :]
    vals, vecs = np.linalg.eigh(hn)
    for j in np.flatnonzero(dead):
        flags.setdefault(NAMES[idx[j]], []).append("the data do not depend on it (zero gradient)")
    small = vals < 1e-6 * max(vals.max(), 1e-300)
    for v in vecs[:, small].T:
        for j in np.flatnonzero(np.abs(v) > 0.3):
            if not dead[j]:
                others = [NAMES[idx[i]] for i in np.flatnonzero(np.abs(v) > 0.3) if i != j]
                flags.setdefault(NAMES[idx[j]], []).append(
                    "near-null direction of the Hessian" + (f" with {', '.join(others)}" if others else "")
                )
    live = ~dead
    if live.any():
        hl = hn[np.ix_(live, live)]
        cov_n = np.linalg.pinv(hl, rcond=1e-12)
        sd = np.sqrt(np.maximum(np.diag(cov_n), 0.0))
        sub = idx[live]
        stderr[sub] = np.sqrt(s2) * sd / dn[live]
        c = cov_n / np.outer(np.where(sd > 0, sd, 1), np.where(sd > 0, sd, 1))
        corr[np.ix_(sub, sub)] = c
    for j in idx:
        if np.isfinite(stderr[j]) and abs(theta[j]) > 0 and stderr[j] > 0.5 * abs(theta[j]):
            flags.setdefault(NAMES[j], []).append(f"relative standard error {stderr[j] / abs(theta[j]):.0%} > 50%")
    if schur_known is not None:
        vif = spin_inflation(schur, schur_known, free)
        for j in idx:
            if vif[j] > VIF_LIMIT:
                flags.setdefault(NAMES[j], []).append(
                    f"confounded with the per-trial spins (variance inflation ×{vif[j]:.0f} > {VIF_LIMIT:g})"
                )
    if base is not None:
        for name, f in plausibility_flags(theta, base, free).items():
            flags.setdefault(name, []).extend(f)
    return stderr, corr, flags, vif
