"""What the trial formats share: the required columns, the flat table of the CSV and NPZ layouts (one row
per observation, rows of a trial contiguous), and checks of arrays and files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.layout import Layout
from ttjax.data.trials import RawTrial, Trial

REQUIRED_COLUMNS = ("trial", "t", "x", "y", "z")


def column_names(path: Path, layout: Layout | None) -> tuple[dict[str, str], set[str]]:
    """The file's names (lower case) of the flat columns ``trial, t, x, y, z`` under ``layout``, and the
    ones the file may lack: ``trial`` where the layout names none (the file is one trial, named by its
    stem); ``t`` is left out where the layout gives a rate and no time column (sample k at k / rate)."""
    if layout is None:
        return {c: c for c in REQUIRED_COLUMNS}, set()
    names = {k: v for k, v in layout.flat_names(path).items() if v is not None}
    return names, {"trial"} if layout.trial is None else set()


def flat_defaults(
    path: Path, ids: np.ndarray | None, rows: np.ndarray, values: dict[str, np.ndarray], names: dict[str, str]
) -> list[RawTrial]:
    """:func:`split_flat` with the trial ids the file's stem where it has none and, where the layout has no
    time column, the sample numbers 0..n−1 as times (turned into times by the layout's rate)."""
    n = len(rows)
    if "t" not in names:
        values["t"] = np.arange(n, dtype=float)
    return split_flat(path, np.full(n, path.stem) if ids is None else ids, rows, values)


def is_numeric(a: np.ndarray) -> bool:
    """True for an array of numbers or booleans."""
    return np.issubdtype(a.dtype, np.number) or a.dtype == bool


def require_file(path: Path) -> None:
    """A ``DataError`` unless ``path`` is an existing file."""
    if not path.is_file():
        raise DataError(path, "cannot read (no such file)")


def split_flat(path: Path, ids: np.ndarray, rows: np.ndarray, values: dict[str, np.ndarray]) -> list[RawTrial]:
    """Cut flat columns into trials at changes of the trial id; a trial id may form one run only."""
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    stops = np.r_[starts[1:], len(ids)]
    seen: dict[str, int] = {}
    raws = []
    pos = np.stack([values["x"], values["y"], values["z"]], axis=-1)
    extras = {k: v for k, v in values.items() if k not in REQUIRED_COLUMNS}
    for a, b in zip(starts, stops, strict=True):
        name = str(ids[a])
        if name in seen:
            raise DataError(
                path,
                f"rows of this trial are not contiguous (it also appears from row {seen[name]}); "
                "sort the rows by trial",
                trial=name,
                row=int(rows[a]),
                field="trial",
            )
        seen[name] = int(rows[a])
        raws.append(RawTrial(name, values["t"][a:b], pos[a:b], {k: v[a:b] for k, v in extras.items()}, rows[a:b]))
    return raws


def flatten(trs: list[Trial]) -> dict[str, np.ndarray]:
    """Trials → the flat columns ``trial, t, x, y, z`` and every extra (NaN where missing or absent)."""
    flat = {
        "trial": np.concatenate([np.full(len(tr.t), tr.name) for tr in trs]),
        "t": np.concatenate([tr.t for tr in trs]),
        **{c: np.concatenate([tr.pos[:, j] for tr in trs]) for j, c in enumerate("xyz")},
    }
    gaps = [tr.extra_with_gaps() for tr in trs]
    for k in dict.fromkeys(k for g in gaps for k in g):
        flat[k] = np.concatenate([g.get(k, np.full(len(tr.t), np.nan)) for g, tr in zip(gaps, trs, strict=True)])
    return flat
