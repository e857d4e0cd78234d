"""`ttjax sweep`."""

from __future__ import annotations

import typer

from ttjax.cli import app


@app.command("sweep")
def sweep() -> None:
    """Not available yet in this version."""
    typer.echo("ttjax sweep: not available yet in this version", err=True)
    raise typer.Exit(2)
