"""`ttjax fit DATA...`: estimate ball-model parameters from recorded trials ([K18] App. A): directly through the
filter's model (``ttjax.estimation.sysid``) or through rollouts of the simulator's own stepping (``--engine rollout``,
``ttjax.estimation.rollout``), which calibrates ``ttjax.sim`` to the data."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import NoReturn

import typer

from ttjax.cli import app, configure_jax

_DATA = typer.Argument(..., help="Trial files (.csv, .npz, .mat, .h5).")
_MODEL = typer.Option("all", "--model", help="flight | bounce | racket | all")
_CONFIG = typer.Option(
    None,
    "--config",
    "--frame",
    help="Frame TOML of the recording (ttjax.data.frames.load_frame): its axes, origin (or \\[table]), units and"
    " time_units, and a \\[layout] table telling where the file keeps its trials: HDF5 per-trial groups"
    ' (groups = "trial_*"), time and position datasets or columns (time = "time_stamps", position ='
    ' "positions" or ["x", "y", "z"]), rate (Hz, without a time column), time_base (absolute | per-trial).'
    " Without it the data must be in the ttjax frame in metres; the geometry checks warn where they look wrong.",
)
_MAT_VARS = typer.Option(
    "time,ball", "--mat-vars", help="Names of the time and position variables in .mat files, as TIME,BALL."
)
_PARAMS = typer.Option(None, "--params", help="Base parameters TOML/JSON (start and fixed values).")
_ESTIMATE = typer.Option(
    None,
    "--estimate",
    help="Comma-separated dotted names to estimate instead of the model's set, or all prefixed with '+' to add"
    " to it (e.g. +ball.gravity; g and C_L are fixed by default). Names as in params.toml (ball.drag, table.z, …;"
    " the symbols C_D, mu_t, … work too); an unknown name is an error that lists the known ones.",
)
_ENGINE = typer.Option(
    "direct",
    "--engine",
    help="direct: the filter's RK4 model between the samples (ttjax.estimation.sysid); rollout: batched rollouts of the"
    " simulator's 2 ms RK4 ticks with its in-step events and racket contact (ttjax.estimation.rollout), so"
    " params.toml calibrates the simulator.",
)
_DT = typer.Option(0.002, "--dt", help="Rollout engine: the simulator's control tick, s.")
_OUT = typer.Option(Path("fit-results"), "--out", help="Output folder.")
_PLOTS = typer.Option(True, "--plots/--no-plots", help="Write PNG plots.")
_BOOTSTRAP = typer.Option(
    0, "--bootstrap", help="Refit N resamples of the trials (with replacement, --seed) and report their spread."
)
_HOLDOUT = typer.Option(
    0,
    "--holdout",
    help="K-fold by trial (--seed): the held-out error predicting each trial from its 0.2 s start, fitted vs base"
    " (the honest figure; K refits, 0: off).",
)
_SEED = typer.Option(0, "--seed", help="Seed of --bootstrap and --holdout.")


@app.command("fit")
def fit(
    data: list[Path] = _DATA,
    model: str = _MODEL,
    config: Path | None = _CONFIG,
    mat_vars: str = _MAT_VARS,
    params: Path | None = _PARAMS,
    estimate: str | None = _ESTIMATE,
    engine: str = _ENGINE,
    dt: float = _DT,
    out: Path = _OUT,
    plots: bool = _PLOTS,
    bootstrap: int = _BOOTSTRAP,
    holdout: int = _HOLDOUT,
    seed: int = _SEED,
) -> None:
    """Fit C_D, μ_t, ε_t, z_T (and κ, ε_r with racket data) to the raw observations; write params.toml,
    fit.json and plots. g and C_L stay at the base values unless named in --estimate. With --engine rollout
    the model is the simulator's own ball, and params.toml is the simulator calibrated to the data.

    Standard errors: Gauss–Newton and cluster-robust by trial (the honest one); a parameter at a fitting
    bound, at the rolling cap or unidentifiable is withheld (params.toml keeps its base value; the reason is
    printed and in fit.json). params.toml's [filter] section holds the observation noise per axis (MAD of
    the residuals) and the spin prior for the EKF (ttjax.estimation.filter_file.load_filter)."""
    configure_jax(True)
    from rich.console import Console

    from ttjax.data import DataError, check_geometry, concat_trials, load_sessions
    from ttjax.params import Params, ParamsError, load_params, save_params

    console = Console()
    variables = tuple(v.strip() for v in mat_vars.split(","))
    if len(variables) != 2 or not all(variables):
        _fail(console, f"--mat-vars: expected two names TIME,BALL, got {mat_vars!r}")
    caught: list[warnings.WarningMessage] = []
    error = None
    try:
        base = load_params(params) if params is not None else Params()
        with console.status("loading trials"), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sessions = load_sessions(data, frame=config, variables=variables, table=base.table)  # [table] frames
            trials = concat_trials(sessions)
    except (DataError, ParamsError) as e:
        error = e
    for w in caught:  # the loader's warnings (ignored text columns, dropped trials), on one line each
        _say(console, "[yellow]warning:[/yellow]", str(w.message))
    if error is not None:
        _fail(console, str(error))
    geometry = [check_geometry(s, table=base.table, ball=base.ball, frame_given=config is not None) for s in sessions]
    for report in geometry:  # what looks wrong in each file's geometry, before the fit
        _say(console, "[dim]data:[/dim]", report.summary())
        for line in report.warnings:
            _say(console, "[yellow]warning:[/yellow]", f"{report.source}: {line}")
    if model not in ("flight", "bounce", "racket", "all"):
        _fail(console, f"--model: unknown {model!r} (expected flight, bounce, racket or all)")
    if engine not in ("direct", "rollout"):
        _fail(console, f"--engine: unknown {engine!r} (expected direct or rollout)")
    if not dt > 0:
        _fail(console, f"--dt: must be positive, got {dt}")
    if bootstrap < 0 or bootstrap == 1:
        _fail(console, f"--bootstrap: expected 0 (off) or at least 2 resamples, got {bootstrap}")
    if holdout < 0 or holdout == 1:
        _fail(console, f"--holdout: expected 0 (off) or at least 2 folds, got {holdout}")

    from ttjax.estimation.filter_file import save_filter
    from ttjax.estimation.parameters import resolve
    from ttjax.estimation.sysid import fit as fit_trials

    names = None if estimate is None else [n for n in estimate.split(",") if n.strip()]
    try:
        resolve(model, names)
    except ValueError as e:
        _fail(console, f"--{e}")
    with console.status(f"fitting {trials.n_trials} trials (model {model!r}, {engine}; the first run compiles)"):
        rollout = dict(dt=dt) if engine == "rollout" else {}
        result = fit_trials(trials, engine=engine, model=model, estimate=names, params=base, **rollout)

    fit_kwargs = dict(engine=engine, model=model, estimate=names, params=base, **rollout)
    spread = None
    if bootstrap:
        from ttjax.estimation.resample import bootstrap as boot

        with console.status(f"bootstrap: {bootstrap} refits"):
            spread = boot(trials, bootstrap, seed=seed, **fit_kwargs)
    _print_table(console, result, trials, engine, dt, spread)
    spin, spin_std = result.spin_prior()
    noise = result.filter_config().obs_noise
    console.print(
        f"for the EKF (params.toml \\[filter]): ω = ({', '.join(f'{v:.0f}' for v in spin)}) ± {spin_std:.0f} rad/s,"
        f" observation σ = ({', '.join(f'{v * 1e3:.1f}' for v in noise)}) mm",
        highlight=False,
    )
    held = None
    if holdout:
        from ttjax.estimation.resample import holdout as held_out

        with console.status(f"held-out error: {holdout} folds"):
            held = held_out(trials, holdout, seed=seed, **fit_kwargs)
        console.print(
            f"held-out ({holdout} folds by trial): mean error predicting each trial from its 0.2 s start"
            f" {held['fitted_m'] * 100:.2f} cm fitted vs {held['base_m'] * 100:.2f} cm base (fitted parameters"
            f" with the default filter, without the fitted noise and spin prior: {held['fitted_params_m'] * 100:.2f} cm)",
            highlight=False,
        )

    out.mkdir(parents=True, exist_ok=True)
    save_params(result.params, out / "params.toml")
    save_filter(result.filter_config(), out / "params.toml")
    record = result.to_dict()
    if spread is not None:
        record["bootstrap"] = {"n": bootstrap, "seed": seed, "stderr": [_finite(v) for v in spread["stderr"]]}
    if held is not None:
        record["holdout"] = held
    record["engine"] = engine
    record["parameter_set"] = model
    if engine == "rollout":
        record["dt_s"] = dt
    record["data"] = [str(p) for p in data]
    record["trial_names"] = list(trials.names)
    record["geometry"] = [r.to_dict() for r in geometry]
    if plots:
        with console.status("prediction error versus observed balls; plots"):
            record["prediction_error"] = _plots(trials, result, base, out)
    (out / "fit.json").write_text(json.dumps(record, indent=2) + "\n")
    console.print(f"wrote {out / 'params.toml'}, {out / 'fit.json'}" + (", plots" if plots else ""))


def _finite(v) -> float | None:
    return float(v) if v == v else None


def se_text(free: bool, se: float) -> str:
    """A standard error as printed: "fixed" only for a fixed parameter; "n/a" for a free one without one."""
    if not free:
        return "fixed"
    return f"{se:.2g}" if se == se else "n/a"


def _print_table(console, result, trials, engine: str, dt: float, spread) -> None:
    """The estimates with both standard errors (and the bootstrap's), the value written and the flags."""
    from rich.markup import escape
    from rich.table import Table

    from ttjax.params import PARAMETERS

    how = f"rollouts at dt = {dt * 1e3:g} ms" if engine == "rollout" else "direct"
    table = Table(
        title=f"ttjax fit ({how}) — {trials.n_trials} trials, {result.n_obs} observations,"
        f" σ = {result.sigma * 1e3:.1f} mm"
    )
    cols = ["parameter", "estimate", "± SE (GN)", "± SE (trials)"] + (["± SE (boot)"] if spread else [])
    for c in cols + ["written", "note"]:
        table.add_column(c, justify="right" if c not in ("parameter", "note") else "left")
    withheld = result.withheld or {}
    for i, name in enumerate(result.names):
        free = bool(result.free[i])
        row = [f"{PARAMETERS[name].label} ({name})", f"{result.estimate[i]:.5g}", se_text(free, result.stderr[i])]
        row.append(se_text(free, result.stderr_cluster[i]))
        if spread:
            row.append(se_text(free, spread["stderr"][i]))
        written = result.base[i] if name in withheld or not free else result.estimate[i]
        row += [
            f"{written:.5g}" + (" (base)" if name in withheld else ""),
            escape("; ".join(result.flags.get(name, []))),
        ]
        table.add_row(*row)
    console.print(table)


def _say(console, label: str, message: str) -> None:
    """``label`` and ``message`` on one line: never wrapped, and ``[...]`` in the message is text, not markup."""
    from rich.markup import escape

    console.print(f"{label} {escape(message)}", highlight=False, soft_wrap=True)


def _fail(console, message: str) -> NoReturn:
    """Report a bad input as one line and exit with status 2."""
    _say(console, "[red]error:[/red]", message)
    raise typer.Exit(2)


def _plots(trials, result, base, out: Path) -> dict:
    """Observed vs fitted trajectories, residuals, and prediction error vs observed balls ([K18] Fig. 10): the
    fitted model (params, and the filter's spin prior and σ from the fit) vs the base params with the
    default filter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ttjax.estimation.ekf import predict_rest
    from ttjax.estimation.problem import FitConfig

    pos, mask, t = np.asarray(trials.pos), np.asarray(trials.mask, bool), np.asarray(trials.t)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i in range(min(trials.n_trials, 8)):
        m = mask[i]
        (line,) = axes[0].plot(pos[i, m, 1], pos[i, m, 2], ".", ms=3)
        axes[0].plot(result.fitted[i, m, 1], result.fitted[i, m, 2], "-", color=line.get_color(), lw=1)
        axes[1].plot(pos[i, m, 0], pos[i, m, 1], ".", ms=3, color=line.get_color())
        axes[1].plot(result.fitted[i, m, 0], result.fitted[i, m, 1], "-", color=line.get_color(), lw=1)
    axes[0].set(xlabel="y (m)", ylabel="z (m)", title="observed (dots) and fitted (lines)")
    axes[1].set(xlabel="x (m)", ylabel="y (m)", title="top view")
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)

    res = np.linalg.norm(pos - result.fitted, axis=-1)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(trials.n_trials):
        m = mask[i]
        ax.plot(t[i, m], res[i, m] * 1e3, ".", ms=3)
    ax.set(xlabel="t (s)", ylabel="|residual| (mm)", yscale="log", title="residuals (outliers far above)")
    fig.tight_layout()
    fig.savefig(out / "residuals.png", dpi=110)
    plt.close(fig)

    cfg = FitConfig().init
    ks = [k for k in (4, 6, 8, 12, 16, 20, 25, 30) if k < int(np.min(np.asarray(trials.lengths)))]
    fitted_cfg = result.filter_config(cfg)  # the fitted spin prior and σ, too
    # every k in one filter run: the trials repeated once per k, each copy cut at its own k
    stacked, kk = trials.select(np.tile(np.arange(trials.n_trials), len(ks))), np.repeat(ks, trials.n_trials)
    per_k = lambda p, c: predict_rest(stacked, p, kk, c).reshape(len(ks), -1).mean(1).tolist()
    fitted, default = (per_k(result.params, fitted_cfg), per_k(base, cfg)) if ks else ([], [])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ks, np.array(fitted) * 100, "o-", label="fitted parameters and spin prior")
    ax.plot(ks, np.array(default) * 100, "s--", label="base parameters")
    ax.set(xlabel="observed balls k", ylabel="mean prediction error of the rest (cm)", title="cf. [K18] Fig. 10")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "prediction_error.png", dpi=110)
    plt.close(fig)
    return {"k": ks, "fitted_m": fitted, "base_m": default}
