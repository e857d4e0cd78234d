"""`ttjax bench ...`: benchmarks that print a table and write JSON (implementations in ``ttjax.bench``)."""

from __future__ import annotations

from pathlib import Path

import typer

from ttjax.cli import at_least, bench_app, choices, configure_jax, counts, fail, numbers

_OUT = typer.Option(Path("bench-results"), "--out", help="Folder for the JSON result.")
_ESTIMATOR = typer.Option("true", help="Estimator of the closed loop: true | ekf.")


@bench_app.command("ball")
def bench_ball(
    out: Path = _OUT,
    batches: str = typer.Option("1,1000,10000", help="Comma-separated batch sizes."),
    horizon: float = typer.Option(1.0, help="Prediction horizon, s."),
    dt: float = typer.Option(0.002, help="Integration step, s."),
    x64: bool = typer.Option(False, "--x64/--x32", help="Benchmark in float64 or float32."),
    repeats: int = typer.Option(5, help="Timed repetitions per batch size (median reported)."),
) -> None:
    """Ball predictions per second over a horizon, per batch size, plus compile time."""
    sizes = counts(batches, "--batches")
    at_least(horizon, "--horizon", 0.0, strict=True)
    at_least(dt, "--dt", 0.0, strict=True)
    if dt > horizon:
        fail(f"--dt: must not exceed --horizon ({horizon:g} s), got {dt:g}")
    at_least(repeats, "--repeats", 1)
    configure_jax(x64, cache=False)
    from ttjax.bench import ball

    ball.run(out=out, batches=sizes, horizon=horizon, dt=dt, repeats=repeats)


def _check_loop(player: str, estimator: str, replan_rate: float, repeats: int) -> None:
    """``fail`` naming the option unless the closed loop's options are valid (bench sim, bench sweep)."""
    choices(estimator, "--estimator", ("true", "ekf"))
    at_least(replan_rate, "--replan-rate", 0.0)
    at_least(repeats, "--repeats", 1)
    from ttjax.sim.players import is_player, player_names

    if not is_player(player):
        fail(f"--player: unknown {player!r} (expected {', '.join(player_names())} or vhp@Y)")


@bench_app.command("sim")
def bench_sim(
    out: Path = _OUT,
    batches: str = typer.Option("256,1024,4096,16384,65536", help="Comma-separated batch sizes (trials)."),
    steps: int = typer.Option(0, help="Control ticks (2 ms) timed per batch (0: whole trials)."),
    player: str = typer.Option("plane", help="Player of the closed loop (see ttjax.sim.players)."),
    kinematic: bool = typer.Option(False, "--kinematic/--mjx", help="Perfect tracking instead of MJX stepping."),
    estimator: str = _ESTIMATOR,
    replan_rate: float = typer.Option(25.0, help="Re-planning rate of every trial, Hz (0: plan once)."),
    bare: bool = typer.Option(True, "--bare/--no-bare", help="Also time bare vmap(mjx.step) per batch."),
    x64: bool = typer.Option(False, "--x64/--x32", help="Benchmark in float64 or float32."),
    repeats: int = typer.Option(3, help="Timed repetitions per batch size (median reported)."),
) -> None:
    """Closed-loop trials per minute and env-steps per second per batch size, with bare vmap(mjx.step)."""
    sizes = counts(batches, "--batches")
    at_least(steps, "--steps", 0)
    _check_loop(player, estimator, replan_rate, repeats)
    configure_jax(x64, cache=False)
    from ttjax.bench import sim

    sim.run(
        out=out,
        batches=sizes,
        steps=steps,
        player=player,
        kinematic=kinematic,
        repeats=repeats,
        estimator=estimator,
        replan_rate=replan_rate,
        bare=bare,
    )


@bench_app.command("plan")
def bench_plan(
    out: Path = _OUT,
    players: str = typer.Option("focused,defensive", help="Comma-separated players."),
    latency_balls: int = typer.Option(500, help="Balls for the single-ball latency (0 to skip)."),
    phase_balls: int = typer.Option(50, help="Gun balls for the per-phase times of the preparation (0 to skip)."),
    batches: str = typer.Option("1,100,1000", help="Comma-separated batch sizes for throughput ('' to skip)."),
    success_balls: int = typer.Option(200, help="Balls per gun side for the verified success rate (0 to skip)."),
    repeats: int = typer.Option(3, help="Timed repetitions per batch size (median reported)."),
    topspin: bool = typer.Option(True, "--topspin/--no-topspin", help="Also measure success with 3000 rpm topspin."),
    x64: bool = typer.Option(True, "--x64/--x32", help="Benchmark in float64 or float32."),
    hessian: str = typer.Option(
        "default", help="Comma-separated solver curvatures to compare: default, structured, exact."
    ),
    lanes: str = typer.Option(
        "default",
        help="Comma-separated batched-solve modes to compare: default (PlannerConfig.batch_solve 'auto': one "
        "ball after the other on the CPU, refilled lanes elsewhere), sequential, lanes (refilled lanes, a quarter "
        "of the batch), off (one vmap per batch).",
    ),
    branches: str = typer.Option(
        "default",
        help="Comma-separated forms of the iteration's rare second solves under vmap to compare: default "
        "(compacted chunks, lane_cond), select (computed for every ball).",
    ),
) -> None:
    """Planner latency (median/p90), throughput (strikes/s) and verified success per gun side."""
    hessians = choices(hessian, "--hessian", ("default", "structured", "exact"))
    lane_modes = choices(lanes, "--lanes", ("default", "sequential", "lanes", "off"))
    branch_modes = choices(branches, "--branches", ("default", "select"))
    names = choices(players, "--players", ("focused", "defensive"))
    at_least(latency_balls, "--latency-balls", 0)
    at_least(phase_balls, "--phase-balls", 0)
    sizes = counts(batches, "--batches", allow_empty=True)
    at_least(success_balls, "--success-balls", 0)
    at_least(repeats, "--repeats", 1)
    configure_jax(x64, cache=False)
    from ttjax.bench import plan

    plan.run(
        out=out,
        players=names,
        latency_balls=latency_balls,
        batches=sizes,
        success_balls=success_balls,
        repeats=repeats,
        topspin=topspin,
        phase_balls=phase_balls,
        hessians=hessians,
        lane_modes=lane_modes,
        branch_modes=branch_modes,
    )


_FIT_DATA = typer.Option(None, help="Folder with the recorded trials (default ../shared/data).")


@bench_app.command("fit")
def bench_fit(
    out: Path = _OUT,
    trials: int = typer.Option(100, help="Synthetic trials to fit."),
    data: Path | None = _FIT_DATA,
    parts: str = typer.Option(
        "synthetic,real,holdout,cli",
        help="Comma-separated parts: synthetic (fit time, recovery), real (estimates vs [K18] Table A.3), holdout"
        " (per session, K-fold held-out error at the own rate and --rates), cli (ttjax fit cold and cached).",
    ),
    folds: int = typer.Option(5, help="Folds of the held-out part (by trial)."),
    rates: str = typer.Option(
        "180", help="Comma-separated rates (Hz) the sessions are resampled to, besides their own."
    ),
    cli_trials: int = typer.Option(30, help="Recorded trials of the cli part (the first of the sessions)."),
    seed: int = typer.Option(0, help="Seed of the folds."),
) -> None:
    """Fit time for synthetic trials, recovery errors, real-data estimates vs [K18] Table A.3, per-session
    held-out error (own rate and resampled), and the time of `ttjax fit` cold and with the compilation cache."""
    from ttjax.bench.fit import PARTS

    at_least(trials, "--trials", 1)
    at_least(folds, "--folds", 2)
    at_least(cli_trials, "--cli-trials", 1)
    if data is not None and not data.is_dir():
        fail(f"--data: no folder {str(data)!r}")
    chosen = tuple(choices(parts, "--parts", PARTS))
    resampled = tuple(numbers(rates, "--rates"))
    for r in resampled:
        at_least(r, "--rates", 0, strict=True)
    configure_jax(True, cache=False)
    from ttjax.bench import fit

    fit.run(
        out=out,
        n_trials=trials,
        data=data,
        parts=chosen,
        folds=folds,
        rates=resampled,
        cli_trials=cli_trials,
        seed=seed,
    )


@bench_app.command("table2")
def bench_table2(
    out: Path = _OUT,
    balls: int = typer.Option(200, help="Balls b_init ~ N(mu, 0.1^2 I), mu = left gun (docs/frame.md#ball-guns)."),
    players: str = typer.Option("vhp,focused,defensive", help="Comma-separated players (vhp: y = -0.7..-0.4)."),
    library_balls: int = typer.Option(1000, help="k-NN warm-start library size per player (0 to skip)."),
    shifts: str = typer.Option("0.2,0.4", help="Shifts of the test mean x, m (Fig. 7b)."),
    k: int = typer.Option(1, help="Neighbours of the warm start."),
    seed: int = typer.Option(3, help="Seed of the Table-2 balls."),
    x64: bool = typer.Option(True, "--x64/--x32", help="Benchmark in float64 or float32."),
) -> None:
    """[K18] Table 2: verified returns of VHP (4 planes), FP, DP; warm-start effect of a k-NN library."""
    at_least(balls, "--balls", 1)
    names = choices(players, "--players", ("vhp", "focused", "defensive"))
    at_least(library_balls, "--library-balls", 0)
    offsets = numbers(shifts, "--shifts")
    at_least(k, "--k", 1)
    if library_balls and k > library_balls:
        fail(f"--k: at most --library-balls ({library_balls}) neighbours, got {k}")
    configure_jax(x64, cache=False)
    from ttjax.bench import table2

    table2.run(
        out,
        balls=balls,
        seed=seed,
        players=names,
        library_balls=library_balls,
        shifts=offsets,
        k=k,
    )


@bench_app.command("robust")
def bench_robust(
    out: Path = _OUT,
    balls: int = typer.Option(100, help="Launches per gun side."),
    sides: str = typer.Option("left,centre,right", help="Comma-separated gun sides (robot in the opposite posture)."),
    noise: float = typer.Option(0.02, help="Camera noise per coordinate, m ([K18] Fig. 9a: 0.02)."),
    weight: float = typer.Option(1.0, help="PlannerConfig.robust_weight W of the robust plans."),
    seed: int = typer.Option(0, help="Seed of the launches and the camera noise."),
) -> None:
    """[K18] Fig. 9a: returns of mean-state vs robust (EKF covariance) Focused-Player plans, planning once."""
    at_least(balls, "--balls", 1)
    names = choices(sides, "--sides", ("left", "centre", "right"))
    at_least(noise, "--noise", 0.0, strict=True)
    at_least(weight, "--weight", 0.0)
    configure_jax(True)  # counts returned balls, no timing: the persistent compilation cache stays on
    from ttjax.bench import robust

    robust.run(out, balls=balls, seed=seed, noise=noise, sides=tuple(names), weight=weight)


@bench_app.command("calibrate")
def bench_calibrate(
    out: Path = _OUT,
    trials: int = typer.Option(64, help="Closed-loop trials recorded with hidden ball parameters."),
    noise: float = typer.Option(0.005, help="Camera noise per coordinate, m."),
    outliers: float = typer.Option(0.03, help="Fraction of frames displaced by 0.1-0.5 m."),
    seed: int = typer.Option(0, help="Seed of the launches and the camera noise."),
) -> None:
    """Simulator calibration through rollouts vs the direct fit: recovery errors, SEs, times, model errors."""
    at_least(trials, "--trials", 1)
    at_least(noise, "--noise", 0.0)
    if not 0.0 <= outliers < 1.0:
        fail(f"--outliers: must be a fraction in [0, 1), got {outliers:g}")
    configure_jax(True, cache=False)
    from ttjax.bench import calibrate

    calibrate.run(out=out, n_trials=trials, noise=noise, outliers=outliers, seed=seed)


@bench_app.command("sweep")
def bench_sweep(
    out: Path = _OUT,
    devices: str = typer.Option("", help="Comma-separated device counts (default: 1, 2, 4, … up to all local)."),
    batch_per_device: int = typer.Option(256, help="Trials per device (weak scaling: batch = this x devices)."),
    player: str = typer.Option("focused", help="Player of the closed loop ('hold' is the cheapest)."),
    kinematic: bool = typer.Option(True, "--kinematic/--mjx", help="Perfect tracking (a sweep's default) or MJX."),
    estimator: str = _ESTIMATOR,
    replan_rate: float = typer.Option(0.0, help="Re-planning rate of every trial, Hz (0: plan once)."),
    x64: bool = typer.Option(True, "--x64/--x32", help="Benchmark in float64 (a sweep's default) or float32."),
    repeats: int = typer.Option(2, help="Timed repetitions per device count (median reported)."),
) -> None:
    """Closed-loop trials per minute against the number of devices a sweep's chunk is split over, with the
    scaling efficiency (ttjax.bench.sweep)."""
    at_least(batch_per_device, "--batch-per-device", 1)
    _check_loop(player, estimator, replan_rate, repeats)
    configure_jax(x64, cache=False)
    import jax

    n_local = len(jax.local_devices())
    sizes = counts(devices, "--devices") if devices else None
    if sizes is not None and max(sizes) > n_local:
        fail(f"--devices: {max(sizes)} asked, this host has {n_local} {jax.default_backend()} device(s)")
    from ttjax.bench import sweep

    sweep.run(
        out=out,
        counts=sizes,
        batch_per_device=batch_per_device,
        player=player,
        kinematic=kinematic,
        estimator=estimator,
        replan_rate=replan_rate,
        repeats=repeats,
    )
