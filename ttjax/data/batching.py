"""Padding of batches of trials to bucketed sizes, so that batches of similar size share one compiled
program (the filter, the direct and the rollout fits). NumPy only: importing this module does not import JAX.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bucket", "pad_batch"]


def bucket(n: int, minimum: int, multiple: bool) -> int:
    """A bucketed size ≥ n: the next multiple of ``minimum`` (``multiple``) or the next power of two, at
    least ``minimum``, so that batches of similar size share one compiled program."""
    if multiple:
        return max(minimum, -(-n // minimum) * minimum)
    return max(minimum, 1 << (max(n, 1) - 1).bit_length())


def pad_batch(t, pos, mask, *extra):
    """Pad arrays of a padded batch to bucketed sizes (trials: a power of two ≥ 8; samples: a multiple of 32)
    so that batches of similar size share one compiled program. Extra trials repeat the first with an
    all-False mask; extra samples continue the last time step. Returns the padded arrays (numpy)."""
    t, pos, mask = np.asarray(t, float), np.asarray(pos, float), np.asarray(mask, bool)
    n, length = t.shape
    nb, lb = bucket(n, 8, False), bucket(length, 32, True)
    step = t[:, -1:] - t[:, -2:-1] if length > 1 else np.full((n, 1), 1 / 60)
    step = np.where(step > 0, step, 1 / 60)
    t = np.concatenate([t, t[:, -1:] + step * np.arange(1, lb - length + 1)], axis=1)
    grow = lambda a: np.concatenate([a, np.repeat(a[:, -1:], lb - length, axis=1)], axis=1)
    pos, extra = grow(pos), [grow(np.asarray(e)) for e in extra]
    mask = np.concatenate([mask, np.zeros((n, lb - length), bool)], axis=1)
    more = lambda a: np.concatenate([a, np.repeat(a[:1], nb - n, axis=0)], axis=0)
    t, pos, extra = more(t), more(pos), [more(e) for e in extra]
    mask = np.concatenate([mask, np.zeros((nb - n, lb), bool)], axis=0)
    return (t, pos, mask, *extra)
