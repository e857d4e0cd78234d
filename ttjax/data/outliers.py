"""Outlier diagnostics for recorded trials: isolated jumps away from every local quadratic fit."""

from __future__ import annotations

import numpy as np

from ttjax.data.trials import Trials

__all__ = ["flag_outliers", "count_outliers"]


def flag_outliers(trials: Trials, threshold: float = 0.1, *, window: int = 5) -> np.ndarray:
    """(n_trials, max_len) bool: samples farther than ``threshold`` (m) from every local quadratic fit.

    Each sample is compared with quadratics in time fitted by least squares to the ``window`` samples before
    it, the ``window`` after it, and ``window // 2`` on either side (the sample itself left out). A bounce
    breaks the two-sided fit but not the one-sided fit on the bounce's side, so only isolated jumps are
    flagged. A diagnostic: loaders keep outliers, since they are data.
    """
    if window < 3:
        raise ValueError(f"flag_outliers: window must be at least 3, got {window}")
    t, pos, lengths = np.asarray(trials.t), np.asarray(trials.pos), np.asarray(trials.lengths)
    out = np.zeros(t.shape, bool)
    h = max(window // 2, 2)
    offsets = [np.arange(-window, 0), np.arange(1, window + 1), np.r_[np.arange(-h, 0), np.arange(1, h + 1)]]
    for i, m in enumerate(lengths):
        residual = np.min([_fit_residual(t[i, :m], pos[i, :m], o) for o in offsets], axis=0)
        out[i, :m] = np.isfinite(residual) & (residual > threshold)
    return out


def count_outliers(weights, mask, threshold: float = 0.1) -> list[int]:
    """Per trial, the recorded samples (``mask`` (n, L), True where recorded) whose robust weight
    (``weights`` (n, ≥L), e.g. a fit's, ≈ 0 for outliers) is below ``threshold``. Padding has weight 0 but
    is no sample, so it is not counted; weights beyond the mask's width (a bucketed batch) are ignored."""
    mask = np.asarray(mask, bool)
    n, length = mask.shape
    w = np.asarray(weights)[:n, :length]
    return [int(c) for c in np.sum(mask & (w < threshold), axis=1)]


def _fit_residual(t: np.ndarray, p: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(M,) distance of each sample from the quadratic fitted to its neighbours at ``offsets``; inf where the
    neighbourhood leaves the trial."""
    m = len(t)
    idx = np.arange(m)[:, None] + offsets
    valid = ((idx >= 0) & (idx < m)).all(axis=1)
    idx = np.clip(idx, 0, m - 1)
    dt = t[idx] - t[:, None]
    design = np.stack([np.ones_like(dt), dt, dt**2], axis=-1)
    coef = np.linalg.pinv(design) @ p[idx]
    return np.where(valid, np.linalg.norm(p - coef[:, 0], axis=-1), np.inf)
