"""Helpers shared by the tests of ttjax.data: CSV rows and files of plausible trials, exact number text, and
comparison of trial sets."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import ttjax.data as ttdata

HEADER = "trial,t,x,y,z\n"


def example_trials() -> ttdata.Trials:
    """The package's example recording; the test modules make it their ``example`` fixture."""
    return ttdata.load_trials(ttdata.example_trials_path())


def csv_rows(n: int, trial: str = "a", t0: float = 0.0) -> list[str]:
    """n plausible CSV rows of one trial (60 Hz, metres)."""
    return [f"{trial},{t0 + k / 60:.6f},0.1,{-3.0 + 0.07 * k:.4f},-0.5\n" for k in range(n)]


def write_text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def num(v: float) -> str:
    """Exact text of a float."""
    return repr(float(v))


def assert_same(a: ttdata.Trials, b: ttdata.Trials, atol: float = 1e-12) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.lengths, b.lengths)
    for ta, tb in zip(a, b, strict=True):
        np.testing.assert_allclose(ta.t, tb.t, rtol=0, atol=atol)
        np.testing.assert_allclose(ta.pos, tb.pos, rtol=0, atol=atol)


def with_extras(example: ttdata.Trials) -> ttdata.Trials:
    """The example trials plus a racket column with gaps and a joint column that one trial lacks."""
    extra = []
    for i, tr in enumerate(example):
        rx = np.linspace(0.0, 1.0, len(tr.t))
        rx[3:5] = np.nan
        extra.append({"rx": rx} | ({"q1": np.full(len(tr.t), 0.5)} if i != 2 else {}))
    return ttdata.make_trials(
        [tr.t for tr in example],
        [tr.pos for tr in example],
        names=example.names,
        extra=extra,
        source="memory",
    )


def example_csv(
    path: Path,
    example: ttdata.Trials,
    *,
    delimiter: str = ",",
    decimal: str = ".",
    encoding: str = "utf-8",
    time_scale: float = 1.0,
    scale: float = 1.0,
    extra: dict[str, str] | None = None,
) -> Path:
    """The example trials as a CSV with times in 1/``time_scale`` s and positions in 1/``scale`` m; ``extra``
    adds columns holding one text per column (each cell its name)."""
    extra = extra or {}
    number = lambda v: repr(float(v)).replace(".", decimal)
    with open(path, "w", newline="", encoding=encoding) as f:
        writer = csv.writer(f, delimiter=delimiter)
        writer.writerow(["trial", "t", "x", "y", "z", *extra])
        for tr in example:
            for k in range(len(tr.t)):
                p = tr.pos[k] / scale
                writer.writerow([tr.name, number(tr.t[k] / time_scale), *map(number, p), *extra.values()])
    return path
