"""The ``ttjax`` command line: ``sweep``, ``fit``, ``plan`` and ``bench``.

Each subcommand lives in its own module of this package and registers itself on the shared Typer app; heavy
imports (JAX, MuJoCo) happen inside the commands so that ``ttjax --help`` is instant.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="ttjax",
    help="Plan, simulate and evaluate robot table tennis strikes for a Barrett WAM (JAX + MuJoCo MJX).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks: print a table and write JSON.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


def configure_jax(x64: bool = True) -> None:
    """Configure JAX at the CLI edge: float64 unless asked otherwise (the library itself follows its inputs)."""
    import jax

    jax.config.update("jax_enable_x64", x64)


def _register() -> None:
    # Import for side effects: each module adds its commands to `app` / `bench_app`.
    from ttjax.cli import bench, fit, plan, sweep  # noqa: F401


def main() -> None:
    """Console-script entry point."""
    _register()
    app()
