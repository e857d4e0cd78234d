"""`ttjax sweep [CONFIG.toml]`: Monte Carlo evaluation of players in the closed loop (``ttjax.sim.sweep``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ttjax.cli import app, configure_jax


@app.command("sweep")
def sweep(
    configs: Annotated[
        list[Path] | None,
        typer.Argument(help="Sweep TOMLs, run in turn sharing compiled simulators (default: the packaged default)."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Output folder (one config only; default: the config's sweep.out).")
    ] = None,
    trials: Annotated[
        int | None, typer.Option("--trials", help="Override sweep.trials (balls per condition) of every config.")
    ] = None,
    chunk: Annotated[int | None, typer.Option("--chunk", help="Override sweep.chunk (trials per batch).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write PNG plots after the run.")] = True,
    x64: Annotated[bool, typer.Option("--x64/--x32", help="Simulate in float64 or float32.")] = True,
    check: Annotated[bool, typer.Option("--check", help="Validate the config, print the plan and exit.")] = False,
) -> None:
    """Grid or random sweep over players, ball guns, noise, spin, model mismatch, re-planning, goal, T_land and
    seeds. Writes one Parquet file per chunk (resumable), a summary CSV/JSON and plots."""
    from ttjax.sim.sweep import SweepError, load_sweep, plan_chunks, run_sweep

    paths = configs or [None]
    if out is not None and len(paths) > 1:
        typer.echo("ttjax sweep: --out needs a single config (each config has its own sweep.out)", err=True)
        raise typer.Exit(2)
    try:
        cfgs = [load_sweep(p, trials, chunk) for p in paths]  # every config is validated before anything runs
    except SweepError as e:
        typer.echo(f"ttjax sweep: {e}", err=True)
        raise typer.Exit(2) from None
    dests = [Path(c.out) if out is None else out for c in cfgs]
    for cfg, dest in zip(cfgs, dests, strict=True):
        chunks = plan_chunks(cfg)
        typer.echo(
            f"sweep {cfg.name}: {len(cfg.conditions)} conditions x {cfg.trials} trials in {len(chunks)} chunks"
            f" -> {dest}"
        )
    if check:
        return
    configure_jax(x64)
    cache: dict = {}
    for cfg, dest in zip(cfgs, dests, strict=True):
        try:
            run_sweep(cfg, dest, plots=plots, cache=cache)
        except SweepError as e:
            typer.echo(f"ttjax sweep: {e}", err=True)
            raise typer.Exit(2) from None
        summary = (dest / "summary.csv").read_text().splitlines()
        typer.echo("\n".join(summary[:40]))
