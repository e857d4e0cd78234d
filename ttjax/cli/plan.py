"""`ttjax plan`."""

from __future__ import annotations

import typer

from ttjax.cli import app


@app.command("plan")
def plan() -> None:
    """Not available yet in this version."""
    typer.echo("ttjax plan: not available yet in this version", err=True)
    raise typer.Exit(2)
