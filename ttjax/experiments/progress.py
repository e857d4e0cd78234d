"""The progress bar of a running sweep (rich): a title, the bar, done / total, a unit, elapsed time and ETA."""

from __future__ import annotations

__all__ = ["sweep_bar"]


def sweep_bar(title: str, unit: str):
    """A ``rich.progress.Progress`` (use it as a context manager) showing ``title``, the bar, done / total,
    ``unit`` (text that may name a task's fields, e.g. ``"chunks · {task.fields[trials]} trials"``), the elapsed
    time and an ETA."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn(title),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(unit),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
