"""`ttjax bench fit`: parameter estimation speed and accuracy ([K18] App. A, Table A.3, Fig. 10).

* synthetic: 100 trials from ``ttjax.estimation.synthetic.simulate_trials`` (5 mm noise, 3 % outliers, 60 Hz) with known
  parameters; time of a full fit (all parameters) after compilation, and the recovery errors;
* real data (``../shared/data`` where present): estimates next to [K18] Table A.3 (g fixed; once more with g
  freed, to show the flags), and the prediction error of held-out trials (filter on the first 12
  observations, predict the rest) with the fitted model (params, the filter's spin prior and σ from the fit)
  vs the defaults;
* held-out, per session (each recorded file): the K-fold held-out error predicting each trial from its 0.2 s
  start (``ttjax.estimation.resample.holdout``: fitted parameters, noise and spin prior vs the defaults), at the
  session's own rate and resampled to 180 Hz (``ttjax.data.resample``);
* the CLI: ``ttjax fit`` with plots on the first ``cli_trials`` recorded trials, in subprocesses sharing a fresh
  persistent compilation cache: the first run (cold), the second (cached), the cached run without plots, each
  with its wall and CPU time, the load average, and the seconds it spent tracing, lowering and compiling
  (``ttjax.compilation``).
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


PARTS = ("synthetic", "real", "holdout", "cli")
"""The parts of :func:`run`."""


def run(
    *,
    out: Path,
    n_trials: int = 100,
    data: Path | None = None,
    seed: int = 0,
    parts: tuple[str, ...] = PARTS,
    folds: int = 5,
    rates: tuple[float, ...] = (180.0,),
    cli_trials: int = 30,
) -> dict:
    """Run the ``parts`` of the benchmark (``PARTS``) and write ``out/fit.json``; ``folds``, ``rates`` (Hz,
    besides the own rate) and ``cli_trials`` set the held-out and CLI parts."""
    data = Path(__file__).resolve().parents[2].parent / "shared" / "data" if data is None else data
    rows: list[list] = []
    record: dict = {"parts": list(parts)}
    if "synthetic" in parts:
        record.update(_synthetic(rows, n_trials, seed))
    if "real" in parts:
        record.update(_real(rows, data, seed))
    if "holdout" in parts:
        record["holdout"] = holdout_sessions(rows, sessions(data), folds=folds, rates=rates, seed=seed)
    if "cli" in parts:
        record["cli"] = cli_times(rows, sessions(data), cli_trials)
    report("fit", ["quantity", "reference", "value", "± SE", "error % / note"], rows, record, out)
    return record


def sessions(data: Path) -> list[Path]:
    """The recorded sessions of ``data``: its CSV files (one session each), sorted."""
    return sorted(data.glob("*.csv"))


def holdout_sessions(rows: list, files, *, folds: int, rates, seed: int) -> list[dict]:
    """Per session and rate (its own, then each of ``rates``), the ``folds``-fold held-out prediction error from
    the 0.2 s start, fitted (parameters, noise and spin prior, ``model="all"``) vs the default parameters and
    filter; appends a row per case to ``rows``."""
    from ttjax.data import load_trials, resample
    from ttjax.estimation.resample import holdout

    out = []
    for path in files:
        recorded = load_trials(path)
        for rate in (None, *rates):
            trials = recorded if rate is None else resample(recorded, rate)
            steps = np.diff(np.asarray(trials.t), axis=1)[np.asarray(trials.mask)[:, 1:]]
            own = float(1.0 / np.median(steps))
            start = time.perf_counter()
            held = holdout(trials, folds, seed=seed, model="all")
            fitted, base = np.asarray(held["fitted_per_trial_m"]), np.asarray(held["base_per_trial_m"])
            case = {
                "session": path.stem,
                "rate": "own" if rate is None else f"{rate:g} Hz",
                "rate_hz": own,
                "n_trials": trials.n_trials,
                "n_samples": int(np.sum(trials.mask)),
                "folds": held["folds"],
                "seed": seed,
                "fitted_mean_m": held["fitted_m"],
                "base_mean_m": held["base_m"],
                "fitted_params_default_filter_mean_m": held["fitted_params_m"],
                "fitted_median_m": float(np.median(fitted)),
                "base_median_m": float(np.median(base)),
                "reduction": 1.0 - held["fitted_m"] / held["base_m"],
                "trials_better": int(np.sum(fitted < base)),
                "fitted_per_trial_m": held["fitted_per_trial_m"],
                "base_per_trial_m": held["base_per_trial_m"],
                "seconds": time.perf_counter() - start,
            }
            out.append(case)
            rows.append(
                [
                    f"held-out {path.stem} @ {own:.0f} Hz ({case['rate']}): mean error (cm), fitted",
                    f"default {100 * case['base_mean_m']:.2f}",
                    100 * case["fitted_mean_m"],
                    "",
                    f"{-100 * case['reduction']:+.0f} %, {case['trials_better']}/{case['n_trials']} trials better;"
                    f" fitted params, default filter {100 * case['fitted_params_default_filter_mean_m']:.2f}",
                ]
            )
    return out


_CLI_RUN = """
import json, resource, sys
from ttjax.compilation import count_compilations
code = 0
with count_compilations() as seen:
    from ttjax.cli import main
    sys.argv = ["ttjax", "fit", *sys.argv[1:]]
    try:
        main()
    except SystemExit as stop:
        code = stop.code
use = resource.getrusage(resource.RUSAGE_SELF)
print("BENCH-CLI " + json.dumps({"exit": code, "cpu_s": use.ru_utime + use.ru_stime,
    "traced": sum(seen.traces.values()), "compiled": sum(seen.compiles.values()),
    **{f"{k}_s": v for k, v in seen.seconds.items()}}))
"""


def cli_times(rows: list, files, n: int) -> dict:
    """``ttjax fit`` (model all, plots) on the first ``n`` trials of the sessions, in fresh subprocesses with a
    fresh persistent compilation cache: cold, cached, cached without plots. Wall times are the command's
    of the whole subprocess (interpreter start and imports included); CPU is its user + system time."""
    import json
    import os
    import subprocess
    import sys
    import tempfile

    from ttjax.data import load_many, save_trials

    trials = load_many(files)
    trials = trials.select(np.arange(min(n, trials.n_trials)))
    out: dict = {"n_trials": trials.n_trials, "sessions": [p.stem for p in files]}
    with tempfile.TemporaryDirectory(prefix="ttjax-bench-fit-") as tmp:
        path = save_trials(trials, Path(tmp) / "trials.csv")
        env = {**os.environ, "TTJAX_CACHE_DIR": str(Path(tmp) / "cache")}
        env.pop("TTJAX_NO_CACHE", None)
        for case, extra in (("cold", []), ("cached", []), ("cached_no_plots", ["--no-plots"])):
            cmd = [sys.executable, "-c", _CLI_RUN, str(path), "--out", str(Path(tmp) / case), *extra]
            load, start = os.getloadavg()[0], time.perf_counter()
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - start
            line = next((x for x in done.stdout.splitlines() if x.startswith("BENCH-CLI ")), None)
            if line is None or done.returncode != 0:
                raise RuntimeError(f"bench fit: ttjax fit failed ({case}): {done.stderr[-2000:]}")
            out[case] = {"wall_s": wall, "load_before": load, "load_after": os.getloadavg()[0]}
            out[case].update(json.loads(line[len("BENCH-CLI ") :]))
            m = out[case]
            rows.append(
                [
                    f"ttjax fit, {trials.n_trials} trials, {case.replace('_', ' ')}: wall (s)",
                    "≤ 15 cached" if case == "cached" else "",
                    m["wall_s"],
                    "",
                    f"CPU {m['cpu_s']:.1f} s, load {m['load_before']:.1f}→{m['load_after']:.1f}, {m['traced']} traces"
                    f" ({m['trace_s']:.1f} s), lower {m['lower_s']:.1f} s, compile/cache {m['compile_s']:.1f} s",
                ]
            )
    return out


def _synthetic(rows: list, n_trials: int, seed: int) -> dict:
    from ttjax.estimation import sysid
    from ttjax.estimation.parameters import get
    from ttjax.estimation.synthetic import simulate_trials

    truth = dataclasses.replace(Params(), table=dataclasses.replace(Params().table, z=-0.94))
    trials, _ = simulate_trials(n_trials, truth, seed=seed, racket=True, duration=(0.75, 0.85))
    start = time.perf_counter()
    sysid.fit(trials, model="all")
    first = time.perf_counter() - start
    start = time.perf_counter()
    res = sysid.fit(trials, model="all")
    elapsed = time.perf_counter() - start
    synthetic = {}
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
    rows.append(["synthetic fit time (s), after compile", "", elapsed, "", ""])
    return {"n_trials": n_trials, "fit_s": elapsed, "first_call_s": first, "synthetic": synthetic}


def _real(rows: list, data: Path, seed: int) -> dict:
    from ttjax.data import load_trials, split
    from ttjax.estimation import sysid
    from ttjax.estimation.ekf import predict_rest
    from ttjax.estimation.problem import FitConfig

    record: dict = {}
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
    return record


def record_spin(result) -> dict:
    mean, std = result.spin_prior()
    return {"mean_rad_s": [float(v) for v in mean], "std_rad_s": std, "sigma_m": float(result.sigma)}
