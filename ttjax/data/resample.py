"""Resampling of recorded trials to a fixed rate, for experiments only (e.g. "the shared sessions resampled
to 180 Hz", docs/data.md#resampling). Fitting and filtering use the recorded times: times are data, and
loaders never resample (irregular steps and dropped frames are kept as recorded).
"""

from __future__ import annotations

import numpy as np

from ttjax.data.trials import Trials, make_trials

__all__ = ["resample"]


def resample(trials: Trials, rate: float) -> Trials:
    """Each trial linearly interpolated at t₀ + k / ``rate`` (Hz) over its recorded span.

    Linear interpolation keeps a bounce's kink; it cuts the parabola of flight by at most g·Δt²/8 between
    recorded samples (0.3 mm at 60 Hz). The noise is interpolated too, so resampled samples are correlated:
    an experiment with them, not a recording. An extra value is recorded where both neighbours were.
    """
    if not rate > 0:
        raise ValueError(f"resample: rate must be positive, got {rate}")
    times, positions, extras = [], [], []
    for tr in trials:
        t = tr.t[0] + np.arange(int(np.floor((tr.t[-1] - tr.t[0]) * rate + 1e-9)) + 1) / rate
        times.append(t)
        positions.append(np.stack([np.interp(t, tr.t, tr.pos[:, j]) for j in range(3)], axis=-1))
        extra = {}
        for k, v in tr.extra.items():
            seen = np.interp(t, tr.t, tr.extra_mask[k].astype(float)) > 1 - 1e-9
            extra[k] = np.where(seen, np.interp(t, tr.t, v), np.nan)
        extras.append(extra)
    return make_trials(times, positions, names=trials.names, extra=extras, source=f"{trials.source} @ {rate:g} Hz")
