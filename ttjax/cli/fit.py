"""`ttjax fit`."""

from __future__ import annotations

import typer

from ttjax.cli import app


@app.command("fit")
def fit() -> None:
    """Not available yet in this version."""
    typer.echo("ttjax fit: not available yet in this version", err=True)
    raise typer.Exit(2)
