"""`ttjax bench fit`: parameter estimation speed and accuracy ([K18] App. A, Table A.3, Fig. 10).

* synthetic: 100 trials from ``ttjax.sysid.simulate_trials`` (5 mm noise, 3 % outliers, 60 Hz) with known
  parameters; time of a full fit (all parameters) after compilation, and the recovery errors;
* real data (``../shared/data`` where present): estimates next to [K18] Table A.3, and the prediction error
  of held-out trials (filter on the first 12 observations, predict the rest) with fitted vs default params.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ttjax.bench.common import report
from ttjax.params import Params

TABLE_A3 = {
    "ball.drag": 0.141,
    "ball.lift": 0.001,
    "ball.gravity": -9.802,
    "ball.table_friction": 0.102,
    "ball.table_restitution": 0.883,
    "ball.racket_friction": 0.020,
    "ball.racket_restitution": 0.788,
}


def run(*, out: Path, n_trials: int = 100, data: Path | None = None, seed: int = 0) -> dict:
    from ttjax import sysid
    from ttjax.filter import predict_rest
    from ttjax.io import load_trials, split

    truth = dataclasses.replace(Params(), table=dataclasses.replace(Params().table, z=-0.94))
    trials, _ = sysid.simulate_trials(n_trials, truth, seed=seed, racket=True, duration=(0.75, 0.85))
    start = time.perf_counter()
    sysid.fit(trials, model="all")
    first = time.perf_counter() - start
    start = time.perf_counter()
    res = sysid.fit(trials, model="all")
    elapsed = time.perf_counter() - start
    rows, synthetic = [], {}
    for i, name in enumerate(res.names):
        true = float(sysid._get(truth, name))
        err = float(res.estimate[i] - true)
        synthetic[name] = {
            "true": true,
            "estimate": float(res.estimate[i]),
            "stderr": float(res.stderr[i]),
            "rel_error": err / abs(true),
            "free": bool(res.free[i]),
        }
        if res.free[i]:
            rows.append(
                [f"synthetic {name}", true, float(res.estimate[i]), float(res.stderr[i]), 100 * err / abs(true)]
            )
    record = {"n_trials": n_trials, "fit_s": elapsed, "first_call_s": first, "synthetic": synthetic}
    rows.append(["synthetic fit time (s), after compile", "", elapsed, "", ""])

    data = Path(__file__).resolve().parents[2].parent / "shared" / "data" if data is None else data
    bounce = data / "mpi2016_bounce_train.csv"
    if bounce.exists():
        real = load_trials(bounce)
        fitted = sysid.fit(real, model="all")
        record["real"] = fitted.to_dict()
        for i, name in enumerate(fitted.names):
            if fitted.free[i] or name in TABLE_A3:
                rows.append(
                    [
                        f"real {name}",
                        TABLE_A3.get(name, float("nan")),
                        float(fitted.estimate[i]),
                        float(fitted.stderr[i]),
                        "; ".join(fitted.flags.get(name, []))[:40],
                    ]
                )
        train, test = split(real, 0.6, seed=seed)
        cv = sysid.fit(train, model="all")
        cfg = sysid.FitConfig().init
        e_fit = predict_rest(test, cv.params, 12, cfg)
        e_def = predict_rest(test, Params(), 12, cfg)
        record["heldout"] = {
            "n_train": train.n_trials,
            "n_test": test.n_trials,
            "fitted_mean_m": float(np.mean(e_fit)),
            "default_mean_m": float(np.mean(e_def)),
            "fitted_median_m": float(np.median(e_fit)),
            "default_median_m": float(np.median(e_def)),
        }
        rows.append(["held-out pred. error from 12 obs (m), fitted", "", float(np.mean(e_fit)), "", ""])
        rows.append(["held-out pred. error from 12 obs (m), default", "", float(np.mean(e_def)), "", ""])
        flight = data / "mpi2016_flight_train.csv"
        if flight.exists():
            ff = sysid.fit(load_trials(flight), model="flight")
            record["real_flight"] = ff.to_dict()
            for name in ("ball.drag", "ball.gravity"):
                i = ff.names.index(name)
                rows.append(
                    [f"real flight-only {name}", TABLE_A3[name], float(ff.estimate[i]), float(ff.stderr[i]), ""]
                )
    report("fit", ["quantity", "reference", "value", "± SE", "error % / note"], rows, record, out)
    return record
