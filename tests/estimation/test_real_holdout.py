"""The fit on the shared recorded flight session buys what docs/estimation.md#held-out-error-on-the-shared-sessions
says: the held-out error predicting each trial from its 0.2 s start, at the recorded 60 Hz and resampled to
180 Hz, fitted parameters and spin prior vs the defaults (``ttjax.estimation.resample.holdout``)."""

import pytest

from ttjax.data import load_trials, resample
from ttjax.estimation.resample import holdout


@pytest.mark.slow
@pytest.mark.parametrize("rate", [None, 180.0])
def test_fitted_model_halves_the_held_out_error(shared_data, rate):
    """Slow: 5 refits of a 10-trial session (and its compile at each rate, ≈ 1 min). Measured: 5.69 → 1.94 cm at
    60 Hz, 5.32 → 2.11 cm at 180 Hz, every trial better; the fitted parameters alone (default filter) give
    2.99 and 2.66 cm, so the fitted noise and spin prior add to them."""
    trials = load_trials(shared_data / "mpi2016_flight_train.csv")
    trials = trials if rate is None else resample(trials, rate)
    held = holdout(trials, 5, seed=0, model="all")
    assert held["fitted_m"] < 0.5 * held["base_m"], held
    assert held["fitted_m"] < held["fitted_params_m"] < held["base_m"], held
    better = sum(f < b for f, b in zip(held["fitted_per_trial_m"], held["base_per_trial_m"], strict=True))
    assert better >= 8, held
