"""What the trial formats share: the required columns, the flat table of the CSV and NPZ layouts (one row
per observation, rows of a trial contiguous), and checks of arrays and files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.trials import RawTrial, Trial

REQUIRED_COLUMNS = ("trial", "t", "x", "y", "z")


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
