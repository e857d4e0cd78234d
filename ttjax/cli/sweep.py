"""`ttjax sweep [CONFIG.toml]`: Monte Carlo evaluation of players in the closed loop (``ttjax.sim.sweep``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ttjax.cli import app, configure_jax


@app.command("sweep")
def sweep(
    config: Annotated[Path | None, typer.Argument(help="Sweep TOML (default: the packaged default sweep).")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Output folder (default: the config's sweep.out).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write PNG plots after the run.")] = True,
    x64: Annotated[bool, typer.Option("--x64/--x32", help="Simulate in float64 or float32.")] = True,
    check: Annotated[bool, typer.Option("--check", help="Validate the config, print the plan and exit.")] = False,
) -> None:
    """Grid or random sweep over players, ball guns, noise, spin, model mismatch, re-planning, goal, T_land and
    seeds. Writes one Parquet file per chunk (resumable), a summary CSV/JSON and plots."""
    from ttjax.sim.sweep import SweepError, load_sweep, plan_chunks, run_sweep

    try:
        cfg = load_sweep(config)
    except SweepError as e:
        typer.echo(f"ttjax sweep: {e}", err=True)
        raise typer.Exit(2) from None
    chunks = plan_chunks(cfg)
    dest = Path(cfg.out) if out is None else out
    typer.echo(
        f"sweep {cfg.name}: {len(cfg.conditions)} conditions x {cfg.trials} trials in {len(chunks)} chunks -> {dest}"
    )
    if check:
        return
    configure_jax(x64)
    try:
        run_sweep(cfg, dest, plots=plots)
    except SweepError as e:
        typer.echo(f"ttjax sweep: {e}", err=True)
        raise typer.Exit(2) from None
    summary = (dest / "summary.csv").read_text().splitlines()
    typer.echo("\n".join(summary[:40]))
