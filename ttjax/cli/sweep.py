"""`ttjax sweep [CONFIG.toml]`: Monte Carlo evaluation of players in the closed loop (``ttjax.experiments``)."""

from __future__ import annotations

import json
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
    chunk: Annotated[
        int | None, typer.Option("--chunk", help="Override sweep.chunk (at most this many trials per batch).")
    ] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write PNG plots after the run.")] = True,
    x64: Annotated[bool, typer.Option("--x64/--x32", help="Simulate in float64 or float32.")] = True,
    check: Annotated[bool, typer.Option("--check", help="Validate the config, print the plan and exit.")] = False,
    devices: Annotated[
        str, typer.Option("--devices", help="Devices each chunk's trials are split over: all | N (first N local).")
    ] = "all",
    ray: Annotated[
        str | None,
        typer.Option("--ray", help="Run the chunks as tasks of a Ray cluster: auto | local | ADDRESS (docs/sweep.md)."),
    ] = None,
) -> None:
    """Grid or random sweep over players, ball guns, noise, spin, model mismatch, re-planning, goal, T_land and
    seeds. Writes one Parquet file per chunk (resumable), a summary CSV/JSON and plots."""
    from ttjax.experiments import SweepError, check_destination, load_sweep, plan_chunks, run_sweep

    paths = configs or [None]
    if out is not None and len(paths) > 1:
        typer.echo("ttjax sweep: --out needs a single config (each config has its own sweep.out)", err=True)
        raise typer.Exit(2)
    try:
        if ray is not None:
            from ttjax.experiments.distributed import require_ray

            require_ray()
        cfgs = [load_sweep(p, trials, chunk) for p in paths]  # every config is validated before anything runs
        dests = [Path(c.out) if out is None else out for c in cfgs]
        for cfg, dest in zip(cfgs, dests, strict=True):
            check_destination(cfg, dest)
    except SweepError as e:
        typer.echo(f"ttjax sweep: {e}", err=True)
        raise typer.Exit(2) from None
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
            run_sweep(cfg, dest, plots=plots, cache=cache, devices=devices, ray_address=ray)
        except SweepError as e:
            typer.echo(f"ttjax sweep: {e}", err=True)
            raise typer.Exit(2) from None
        print_summary(json.loads((dest / "summary.json").read_text()), f"sweep {cfg.name}", dest, plots)
        if (dest / "published.md").exists():
            from rich.console import Console
            from rich.markdown import Markdown

            Console().print(Markdown((dest / "published.md").read_text()))


MAX_TABLE_ROWS = 40
"""Conditions printed to the terminal (all of them are in summary.csv)."""


def _rate(r: dict) -> str:
    return f"{100 * r['return_rate']:.0f} % [{100 * r['return_rate_lo']:.0f}, {100 * r['return_rate_hi']:.0f}]"


def _mm(x: float) -> str:
    return "–" if x != x else f"{1000 * x:.1f}"


def print_summary(rows: list[dict], title: str, dest: Path, plots: bool = True) -> None:
    """Print a sweep's summary rows as a table (return rate with its Wilson 95 % interval per condition)."""
    from rich.console import Console
    from rich.table import Table

    players = len({r["player"] for r in rows}) > 1
    seeds = len({r["seed"] for r in rows}) > 1
    table = Table(title=title, title_justify="left")
    table.add_column("condition")
    if players:
        table.add_column("player")
    if seeds:
        table.add_column("seed", justify="right")
    for name in ("trials", "valid", "hit", "returned", "return rate (95 % CI)", "net", "out", "missed"):
        table.add_column(name, justify="right")
    table.add_column("hit offset (mm)", justify="right")
    table.add_column("replans", justify="right")
    table.add_column("limit / torque viol.", justify="right")
    for r in rows[:MAX_TABLE_ROWS]:
        cells = [r["label"]] + ([r["player"]] if players else []) + ([str(r["seed"])] if seeds else [])
        cells += [str(r[k]) for k in ("trials", "valid", "hit", "returned")]
        cells += [_rate(r)] + [str(r[k]) for k in ("net", "out", "missed")]
        cells += [_mm(r["mean_hit_offset"]), f"{r['mean_replans']:.1f}"]
        cells += [f"{r['limit_violations']} / {r['torque_violations']}"]
        table.add_row(*cells)
    console = Console()
    console.print(table)
    more = f"{len(rows) - MAX_TABLE_ROWS} more conditions and " if len(rows) > MAX_TABLE_ROWS else ""
    console.print(f"{more}every column in {dest / 'summary.csv'}" + (f"; plots: {dest}/*.png" if plots else ""))
