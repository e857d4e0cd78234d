"""`ttjax bench fit`: parameter estimation speed and accuracy ([K18] App. A, Table A.3, Fig. 10).

* synthetic: 100 trials from ``ttjax.estimation.synthetic.simulate_trials`` (5 mm noise, 3 % outliers, 60 Hz) with known
  parameters; time of a full fit (all parameters) after compilation, and the recovery errors;
* real data (``../shared/data`` where present): estimates next to [K18] Table A.3 (g fixed; once more with g
  freed, to show the flags), and the prediction error of held-out trials (filter on the first 12
  observations, predict the rest) with the fitted model (params, the filter's spin prior and σ from the fit)
  vs the defaults.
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
    from ttjax.data import load_trials, split
    from ttjax.estimation import sysid
    from ttjax.estimation.ekf import predict_rest
    from ttjax.estimation.parameters import get
    from ttjax.estimation.problem import FitConfig
    from ttjax.estimation.synthetic import simulate_trials

    truth = dataclasses.replace(Params(), table=dataclasses.replace(Params().table, z=-0.94))
    trials, _ = simulate_trials(n_trials, truth, seed=seed, racket=True, duration=(0.75, 0.85))
    start = time.perf_counter()
    sysid.fit(trials, model="all")
    first = time.perf_counter() - start
    start = time.perf_counter()
    res = sysid.fit(trials, model="all")
    elapsed = time.perf_counter() - start
    rows, synthetic = [], {}
    for i, name in enumerate(res.names):
        true = float(get(truth, name))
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
                se = float(fitted.stderr[i]) if fitted.free[i] else "fixed"
                note = "; ".join(fitted.flags.get(name, [])) or f"VIF {fitted.vif[i]:.2f}"
                rows.append([f"real {name}", TABLE_A3.get(name, float("nan")), float(fitted.estimate[i]), se, note])
        # g freed as well: the Magnus term of the launcher's topspin trades off against it, and the flags say so.
        free_g = sysid.fit(real, model="all", estimate=("+ball.gravity",))
        record["real_free_g"] = free_g.to_dict()
        g = free_g.names.index("ball.gravity")
        rows.append(
            [
                "real ball.gravity, freed (+ball.gravity)",
                TABLE_A3["ball.gravity"],
                float(free_g.estimate[g]),
                float(free_g.stderr[g]),
                "; ".join(free_g.flags.get("ball.gravity", [])) or "not flagged",
            ]
        )
        # Held out: fit on 60 % of the trials, predict the rest of each other trial from its first 12
        # observations; fitted = fitted params and the filter's spin prior and σ from the fit.
        train, test = split(real, 0.6, seed=seed)
        cv = sysid.fit(train, model="all")
        cfg = FitConfig().init
        e_fit = predict_rest(test, cv.params, 12, cv.filter_config(cfg))
        e_par = predict_rest(test, cv.params, 12, cfg)
        e_def = predict_rest(test, Params(), 12, cfg)
        record["heldout"] = {
            "n_train": train.n_trials,
            "n_test": test.n_trials,
            "fitted_mean_m": float(np.mean(e_fit)),
            "default_mean_m": float(np.mean(e_def)),
            "fitted_median_m": float(np.median(e_fit)),
            "default_median_m": float(np.median(e_def)),
            "fitted_params_default_filter_mean_m": float(np.mean(e_par)),
            "fitted_params_default_filter_median_m": float(np.median(e_par)),
            "spin_prior": record_spin(cv),
        }
        for tag, e in (
            ("fitted (params, spin prior, σ)", e_fit),
            ("fitted params, default filter", e_par),
            ("default", e_def),
        ):
            rows.append(
                [
                    f"held-out pred. error from 12 obs (m), {tag}",
                    "",
                    float(np.mean(e)),
                    "",
                    f"median {np.median(e):.4f}",
                ]
            )
        flight = data / "mpi2016_flight_train.csv"
        if flight.exists():
            ff = sysid.fit(load_trials(flight), model="flight", estimate=("+ball.gravity",))
            record["real_flight"] = ff.to_dict()
            for name in ("ball.drag", "ball.gravity"):
                i = ff.names.index(name)
                rows.append(
                    [
                        f"real flight-only (+g) {name}",
                        TABLE_A3[name],
                        float(ff.estimate[i]),
                        float(ff.stderr[i]),
                        "; ".join(ff.flags.get(name, [])),
                    ]
                )
    report("fit", ["quantity", "reference", "value", "± SE", "error % / note"], rows, record, out)
    return record


def record_spin(result) -> dict:
    mean, std = result.spin_prior()
    return {"mean_rad_s": [float(v) for v in mean], "std_rad_s": std, "sigma_m": float(result.sigma)}
