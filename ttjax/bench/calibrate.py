"""`ttjax bench calibrate`: calibrating the simulator through rollouts vs the direct fit ([K18] App. A).

Closed-loop trials are recorded from ``ttjax.sim`` (kinematic arm, "plane" player, 2 ms RK4 ticks)
with hidden ball parameters different from the defaults of ``ttjax.params``, seen by a 60 Hz camera with
noise and outliers (``ttjax.estimation.record.record_trials``). The same trials are fitted

* through rollouts of the simulator's own stepping (``ttjax.estimation.rollout.calibrate``), and
* directly, through the filter's RK4 transition between the samples (``ttjax.estimation.sysid.fit``), on all samples and
  on the incoming flight only (the samples before each strike: C_D, ε_t, μ_t), which separates the flight /
  bounce discretisation from the racket model;

and the table reports estimates, standard errors, relative errors and times, and each forward model's
error against the simulator's noise-free ball at the true states and parameters.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.bench.common import report
from ttjax.params import Params

HIDDEN = {"C_D": 1.2 * 0.141, "eps_t": 0.93, "mu_t": 0.15, "eps_r": 0.75, "kappa": 0.03}
"""Hidden ball parameters of the recorded trials (defaults: C_D 0.141, ε_t 0.883, μ_t 0.102, ε_r 0.788, κ 0.02)."""


def hidden_params(values: dict[str, float] = HIDDEN, base: Params | None = None) -> Params:
    """``base`` (default ``Params()``) with the ball globals named by symbol replaced."""
    from ttjax.estimation.parameters import SYMBOLS

    base = Params() if base is None else base
    fields = {SYMBOLS[k].split(".")[1]: float(v) for k, v in values.items()}
    return dataclasses.replace(base, ball=dataclasses.replace(base.ball, **fields))


def _before_strike(trials, strike):
    """The trials cut before their strike sample (the incoming flight and bounce only)."""
    from ttjax.data.trials import make_trials

    lengths = np.asarray(trials.lengths)
    keep = [int(s) if s >= 0 else int(m) for s, m in zip(strike, lengths, strict=True)]
    t, pos = np.asarray(trials.t), np.asarray(trials.pos)
    return make_trials([t[i, :k] for i, k in enumerate(keep)], [pos[i, :k] for i, k in enumerate(keep)])


def model_errors(trials, truth, params: Params, dt: float) -> dict[str, float]:
    """RMS and max distance (m) of each forward model's positions from the simulator's noise-free ball, at the
    true initial states, spins and parameters: the rollout (simulator stepping, racket interpolated between the
    camera frames) and the direct model (RK4 over each sample interval, ``ttjax.estimation.sysid``)."""
    from ttjax.data.batching import pad_batch
    from ttjax.estimation.parameters import NAMES, get
    from ttjax.estimation.problem import FitConfig, racket_arrays
    from ttjax.estimation.rollout import predict_trials
    from ttjax.estimation.sysid import DirectModel
    from ttjax.physics.transition import RacketSample

    mask = np.asarray(trials.mask, bool)
    n, length = mask.shape
    clean = np.zeros((n, length, 3))
    for i, c in enumerate(truth["clean"]):
        clean[i, : len(c)] = c
    roll = predict_trials(trials, truth["pos0"], truth["vel0"], truth["spin"], params, dt=dt)
    config = FitConfig()
    rpos, rvel, rn, window, _ = racket_arrays(trials, params, config.strike_distance)
    t, pos, m2, rpos, rvel, rn, window = pad_batch(trials.t, trials.pos, trials.mask, rpos, rvel, rn, window)
    window = window.astype(bool) & (np.arange(t.shape[1]) < length)
    racket = RacketSample(jnp.asarray(rpos), jnp.asarray(rvel), jnp.asarray(rn), jnp.asarray(window))
    theta = jnp.asarray([float(get(params, k)) for k in NAMES])
    z = np.concatenate([truth["pos0"], truth["vel0"], truth["spin"]], axis=1)
    z = np.concatenate([z, np.repeat(z[:1], t.shape[0] - n, axis=0)])
    jparams = jax.tree.map(jnp.asarray, params)
    model = DirectModel.from_config(config)
    direct = jax.jit(jax.vmap(lambda zi, ti, pi, ri: model(zi, theta, pi, (ti, ri), jparams)[0] + pi))(
        jnp.asarray(z), jnp.asarray(t), jnp.asarray(pos), racket
    )
    direct = np.asarray(direct)[:n, :length]
    out = {}
    for name, x in (("rollout", np.asarray(roll)), ("direct", direct)):
        d = np.linalg.norm(x - clean, axis=-1)[mask]
        out[f"{name}_rms_m"], out[f"{name}_max_m"] = float(np.sqrt(np.mean(d**2))), float(np.max(d))
    return out


def run(
    *,
    out: Path,
    n_trials: int = 64,
    noise: float = 0.005,
    outliers: float = 0.03,
    seed: int = 0,
    dt: float = 0.002,
) -> dict:
    from ttjax import sim
    from ttjax.estimation import record, sysid
    from ttjax.estimation import rollout as cal
    from ttjax.estimation.parameters import NAMES, SYMBOLS, get

    truth_params = hidden_params()
    names = tuple(SYMBOLS[s] for s in HIDDEN)
    idx = [NAMES.index(n) for n in names]
    true = np.array([HIDDEN[s] for s in HIDDEN])
    cfg = sim.SimConfig(player="plane", duration=1.8, dt=dt)
    conds = record.calibration_conditions(n_trials, truth_params, seed=seed)
    start = time.perf_counter()
    trials, truth = record.record_trials(
        sim.trial_keys(seed, n_trials), conds, cfg, start=0.3, noise=noise, outliers=outliers, seed=seed + 1
    )
    t_record = time.perf_counter() - start

    def timed(fn):
        start = time.perf_counter()
        res = fn()
        return res, time.perf_counter() - start

    roll, t_roll_first = timed(lambda: cal.calibrate(trials, estimate=names, dt=dt))
    roll, t_roll = timed(lambda: cal.calibrate(trials, estimate=names, dt=dt))
    direct, t_direct_first = timed(lambda: sysid.fit(trials, estimate=names))
    direct, t_direct = timed(lambda: sysid.fit(trials, estimate=names))
    incoming_names = tuple(SYMBOLS[s] for s in ("C_D", "eps_t", "mu_t"))
    incoming, _ = timed(lambda: sysid.fit(_before_strike(trials, direct.strike), estimate=incoming_names))
    errors = model_errors(trials, truth, truth_params, dt)

    def summary(res):
        est, se = res.estimate[idx], res.stderr[idx]
        return {
            n: {
                "true": float(tv),
                "estimate": float(e),
                "stderr": float(s),
                "rel_error": float((e - tv) / tv),
                "error_in_se": float((e - tv) / s) if s > 0 else None,
                "flags": res.flags.get(n, []),
            }
            for n, tv, e, s in zip(names, true, est, se, strict=True)
        }

    incoming_summary = {}
    for n in incoming_names:
        j, tv = NAMES.index(n), float(get(truth_params, n))
        e = float(incoming.estimate[j])
        incoming_summary[n] = {"estimate": e, "stderr": float(incoming.stderr[j]), "rel_error": (e - tv) / tv}
    record = {
        "n_trials": n_trials,
        "noise_m": noise,
        "outliers": outliers,
        "dt_s": dt,
        "hit_fraction": float(np.mean(truth["hit"])),
        "n_obs": int(np.sum(trials.lengths)),
        "hidden": HIDDEN,
        "record_s": t_record,
        "rollout": {"fit_s": t_roll, "first_call_s": t_roll_first, "sigma_m": roll.sigma, "parameters": summary(roll)},
        "direct": {
            "fit_s": t_direct,
            "first_call_s": t_direct_first,
            "sigma_m": direct.sigma,
            "parameters": summary(direct),
        },
        "direct_incoming": incoming_summary,
        "model_error_at_truth": errors,
    }
    rows = []
    for j, n in enumerate(names):
        sym = list(HIDDEN)[j]
        r, d = record["rollout"]["parameters"][n], record["direct"]["parameters"][n]
        inc = record["direct_incoming"].get(n)
        rows.append(
            [
                f"{sym} ({n})",
                float(true[j]),
                r["estimate"],
                r["stderr"],
                f"{100 * r['rel_error']:+.2f}",
                d["estimate"],
                d["stderr"],
                f"{100 * d['rel_error']:+.2f}",
                f"{100 * inc['rel_error']:+.2f}" if inc else "",
            ]
        )
    rows.append(["fit time (s), after compile", "", t_roll, "", "", t_direct, "", "", ""])
    rows.append(["first call (s), with compile", "", t_roll_first, "", "", t_direct_first, "", "", ""])
    rows.append(["residual σ (mm)", "", 1e3 * roll.sigma, "", "", 1e3 * direct.sigma, "", "", ""])
    rows.append(
        [
            "model vs sim at truth, rms / max (mm)",
            "",
            f"{1e3 * errors['rollout_rms_m']:.3f} / {1e3 * errors['rollout_max_m']:.2f}",
            "",
            "",
            f"{1e3 * errors['direct_rms_m']:.3f} / {1e3 * errors['direct_max_m']:.2f}",
            "",
            "",
            "",
        ]
    )
    cols = ["parameter", "true", "rollout", "± SE", "err %", "direct", "± SE", "err %", "direct, incoming: err %"]
    report("calibrate", cols, rows, record, out)
    return record
