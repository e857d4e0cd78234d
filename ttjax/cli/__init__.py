"""The ``ttjax`` command line: ``sweep``, ``fit``, ``plan``, ``tune``, ``render`` and ``bench``.

Each subcommand lives in its own module of this package and registers itself on the shared Typer app; heavy
imports (JAX, MuJoCo) happen inside the commands so that ``ttjax --help`` is instant.

This module is also the CLI's edge: the one-line errors of bad options (exit code 2), the parsing of
comma-separated options, and the configuration of JAX, including its persistent compilation cache
(``cache_dir``), which spares every command but the first its XLA compiles.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NoReturn

import typer

CACHE_DIR_ENV = "TTJAX_CACHE_DIR"
"""Environment variable naming the folder of the compilation cache (default: ``$XDG_CACHE_HOME/ttjax/jax``)."""

NO_CACHE_ENV = "TTJAX_NO_CACHE"
"""Environment variable that, set to 1 (true, yes), turns the compilation cache off, like ``--no-cache``."""

app = typer.Typer(
    name="ttjax",
    help="Plan, simulate and evaluate robot table tennis strikes for a Barrett WAM (JAX + MuJoCo MJX).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(
    help="Benchmarks: print a table and write JSON. They compile from scratch (ttjax's compilation cache is not used).",
    no_args_is_help=True,
)
app.add_typer(bench_app, name="bench")

_settings = {"cache": True}


@app.callback()
def _options(
    no_cache: bool = typer.Option(
        False,
        "--no-cache",
        envvar=NO_CACHE_ENV,
        help=f"Compile from scratch: do not use JAX's persistent compilation cache (folder: ${CACHE_DIR_ENV}).",
    ),
) -> None:
    """Plan, simulate and evaluate robot table tennis strikes for a Barrett WAM (JAX + MuJoCo MJX)."""
    _settings["cache"] = not no_cache


def fail(message: str) -> NoReturn:
    """Print ``error: <message>`` as one line on stderr and exit with code 2 (a usage error)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def counts(text: str, option: str, *, minimum: int = 1, allow_empty: bool = False) -> list[int]:
    """Parse a comma-separated list of integers >= ``minimum`` (e.g. ``--batches 1,100``); ``fail`` naming
    ``option`` otherwise. An empty list is accepted only with ``allow_empty`` (an option's 'skip')."""
    items = [t.strip() for t in text.split(",")]
    if items == [""]:
        items = []
    if not items and not allow_empty:
        fail(f"{option}: expected comma-separated integers, got an empty list")
    values = []
    for item in items:
        try:
            value = int(item)
        except ValueError:
            fail(f"{option}: expected comma-separated integers, got {item!r} in {text!r}")
        if value < minimum:
            fail(f"{option}: every value must be >= {minimum}, got {value}")
        values.append(value)
    return values


def numbers(text: str, option: str) -> list[float]:
    """Parse a comma-separated list of finite numbers (empty: none); ``fail`` naming ``option`` otherwise."""
    items = [t.strip() for t in text.split(",")]
    values = []
    for item in [] if items == [""] else items:
        try:
            value = float(item)
        except ValueError:
            fail(f"{option}: expected comma-separated numbers, got {item!r} in {text!r}")
        if value != value or value in (float("inf"), float("-inf")):
            fail(f"{option}: expected finite numbers, got {item!r}")
        values.append(value)
    return values


def choices(text: str, option: str, allowed: Sequence[str], *, allow_empty: bool = False) -> list[str]:
    """Parse a comma-separated list of names from ``allowed``; ``fail`` naming ``option`` otherwise."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names and not allow_empty:
        fail(f"{option}: expected one or more of {', '.join(allowed)}, got {text!r}")
    for name in names:
        if name not in allowed:
            fail(f"{option}: unknown {name!r} (expected {', '.join(allowed)})")
    return names


def at_least(value: float, option: str, minimum: float, *, strict: bool = False) -> None:
    """``fail`` naming ``option`` unless ``value`` >= ``minimum`` (> with ``strict``)."""
    ok = value > minimum if strict else value >= minimum
    if not ok:
        fail(f"{option}: must be {'>' if strict else '>='} {minimum:g}, got {value:g}")


def cache_dir() -> Path:
    """Folder of JAX's persistent compilation cache: ``$TTJAX_CACHE_DIR``, else JAX's own
    ``$JAX_COMPILATION_CACHE_DIR`` (e.g. ``benchmarks/gpu.sh``'s), else ``$XDG_CACHE_HOME/ttjax/jax``, else
    ``~/.cache/ttjax/jax``."""
    override = os.environ.get(CACHE_DIR_ENV) or os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if override:
        return Path(override).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "ttjax" / "jax"


def cache_enabled() -> bool:
    """Whether commands use the compilation cache (not with ``--no-cache`` / ``TTJAX_NO_CACHE=1``)."""
    return _settings["cache"]


def configure_jax(x64: bool = True, *, cache: bool = True) -> None:
    """Configure JAX at the CLI edge: float64 unless asked otherwise (the library itself follows its inputs),
    and the persistent compilation cache in ``cache_dir()`` (programs that compile in under a second are not
    cached, JAX's default threshold).

    ``cache=False`` (the benchmarks, whose compile times must be real) leaves the cache as JAX's own settings
    have it: off unless e.g. ``JAX_COMPILATION_CACHE_DIR`` is set, as ``benchmarks/gpu.sh`` does on purpose
    (the record's machine says which). ``--no-cache`` / ``TTJAX_NO_CACHE=1`` turns it off in every case.
    """
    import jax

    jax.config.update("jax_enable_x64", x64)
    if not cache_enabled():
        jax.config.update("jax_enable_compilation_cache", False)
    elif cache:
        jax.config.update("jax_enable_compilation_cache", True)
        jax.config.update("jax_compilation_cache_dir", str(cache_dir()))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@contextlib.contextmanager
def compiling(what: str) -> Iterator[None]:
    """A spinner on stderr while ``what`` runs, saying that its first run compiles (and where the compiled
    programs are kept). Prints nothing when stderr is not a terminal."""
    from rich.console import Console

    note = f"first run only; cached in {cache_dir()}" if cache_enabled() else "--no-cache: every run"
    with Console(stderr=True).status(f"{what}: compiling … ({note})"):
        yield


def register_commands() -> None:
    """Add every subcommand to ``app`` (each CLI module registers its commands when imported); idempotent."""
    from ttjax.cli import bench, fit, plan, render, sweep, tune  # noqa: F401


def _command_path(command, args: Sequence[str]) -> str:
    """``ttjax bench plan`` for ``args`` = ``bench plan --batches``: the (sub)commands named at its start."""
    words = ["ttjax"]
    for word in args:
        command = getattr(command, "commands", {}).get(word)
        if command is None:
            break
        words.append(word)
    return " ".join(words)


def run(args: Sequence[str] | None = None) -> int:
    """Run the command line on ``args`` (default: ``sys.argv[1:]``) and return its exit status.

    Typer's own parsing errors (an unknown option or command, a value of the wrong type, a missing argument)
    print one line on stderr like ``fail`` — ``error: ttjax plan: No such option: --nope (ttjax plan --help)``
    — with exit code 2, instead of Typer's framed multi-line panel.
    """
    import importlib

    # Typer raises click's exception classes: its vendored copy in newer Typer, click itself in older ones;
    # the module that defines its public BadParameter holds them all.
    click = importlib.import_module(typer.BadParameter.__module__)
    register_commands()
    args = list(sys.argv[1:] if args is None else args)
    command = typer.main.get_command(app)
    try:
        status = command.main(args=args, prog_name="ttjax", standalone_mode=False)
    except click.NoArgsIsHelpError as e:  # `ttjax` or `ttjax bench` alone: their help
        typer.echo(e.ctx.get_help())
        return e.exit_code
    except click.UsageError as e:
        where = e.ctx.command_path if e.ctx is not None else _command_path(command, args)
        message = " ".join(e.format_message().split())
        typer.echo(f"error: {where}: {message} ({where} --help)", err=True)
        return e.exit_code
    except click.ClickException as e:
        typer.echo(f"error: {' '.join(e.format_message().split())}", err=True)
        return e.exit_code
    except click.Abort:
        typer.echo("error: aborted", err=True)
        return 1
    return status if isinstance(status, int) else 0


def main() -> None:
    """Console-script entry point."""
    raise SystemExit(run())
