"""Cluster-robust (sandwich) standard errors of the globals, clustered by trial, and the observation noise
per axis from a fit's residuals. See docs/estimation.md#honest-uncertainty.

The Gauss–Newton standard errors (``ttjax.estimation.report.uncertainty``) assume independent residuals of
one common variance. Recorded trials are not that: each launch has its own small deviations from the model
(spin changes in flight, a ball's drag, the launcher's wear), which are shared by all samples of a trial, so
the samples of a trial are correlated and the Gauss–Newton figure understates the spread from session to
session. The sandwich estimator with trials as clusters does not assume it:

    Cov(θ) = H⁻¹ (n/(n−1) Σᵢ gᵢ gᵢᵀ) H⁻¹,   gᵢ = cᵢ − Bᵢᵀ Aᵢ⁻¹ aᵢ,

with H the reduced (Schur-complement) Gauss–Newton Hessian of θ and gᵢ trial i's score for θ with its own
nuisance (b₀, ḃ₀, ω) profiled out (the blocks A, B, C, a, c of ``ttjax.optim.least_squares.NormalBlocks``,
in units of the robust σ); n/(n−1) is the usual small-sample factor (CR1).
"""

from __future__ import annotations

import numpy as np

from ttjax.optim.least_squares import NormalBlocks

__all__ = ["MAD_SCALE", "cluster_stderr", "noise_per_axis"]

MAD_SCALE = 1.4826
"""σ of a Gaussian per median absolute deviation."""


def cluster_stderr(blocks: NormalBlocks, hessian, free, n_trials: int) -> np.ndarray:
    """(K,) cluster-robust standard errors of the globals (NaN where fixed or without curvature).

    Args: blocks: the solution's normal blocks (leading axis: trials, padded ones all zero); hessian (K, K)
    the reduced Gauss–Newton Hessian; free (K,) bool; n_trials: the real trials (clusters).
    """
    a, b, a_vec, c_vec = (np.asarray(x, float) for x in (blocks.a_mat, blocks.b_mat, blocks.a_vec, blocks.c_vec))
    a, b, a_vec, c_vec = a[:n_trials], b[:n_trials], a_vec[:n_trials], c_vec[:n_trials]
    eye = np.eye(a.shape[-1])
    g = c_vec - np.einsum("nij,ni->nj", b, np.linalg.solve(a + 1e-9 * eye, a_vec[..., None])[..., 0])
    out = np.full(len(free), np.nan)
    idx = np.flatnonzero(free)
    if idx.size == 0 or n_trials < 2:
        return out
    h = np.asarray(hessian, float)[np.ix_(idx, idx)]
    h = 0.5 * (h + h.T)
    d = np.sqrt(np.maximum(np.diag(h), 0.0))
    live = d > 1e-12 * max(d.max(), 1e-300)
    if not live.any():
        return out
    sub, dl = idx[live], d[live]
    hinv = np.linalg.pinv(h[np.ix_(live, live)] / np.outer(dl, dl), rcond=1e-12, hermitian=True)
    gn = g[:, sub] / dl
    meat = n_trials / (n_trials - 1) * gn.T @ gn
    cov = hinv @ meat @ hinv
    out[sub] = np.sqrt(np.maximum(np.diag(cov), 0.0)) / dl
    return out


def noise_per_axis(residuals, mask, n_params: int) -> np.ndarray:
    """(3,) observation noise σ per axis (x, y, z), m, from a fit's residuals (n, L, 3) at the observed samples
    ``mask`` (n, L): 1.4826 · MAD (robust to the outliers), scaled up by √(N / (N − p/3)) for the ``n_params``
    fitted numbers (N observations per axis)."""
    e = np.asarray(residuals, float)[np.asarray(mask, bool)]
    if e.shape[0] == 0:
        return np.full(3, np.nan)
    med = np.median(e, axis=0)
    mad = MAD_SCALE * np.median(np.abs(e - med), axis=0)
    n = e.shape[0]
    return mad * np.sqrt(n / max(n - n_params / 3.0, 1.0))
