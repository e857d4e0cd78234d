"""NPZ trial files (``.npz``).

Layout: the CSV's columns as 1-D arrays of one common length N (``trial`` of ints or strings, ``t``, ``x``,
``y``, ``z`` and any extras), rows of a trial contiguous. ``row`` in errors is the 1-based index into the
arrays.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.formats.common import column_names, flat_defaults, flatten, is_numeric
from ttjax.data.layout import Layout
from ttjax.data.trials import RawTrial, Trial

__all__ = ["read", "write"]


def read(path: Path, layout: Layout | None = None) -> list[RawTrial]:
    """The trials of an NPZ file; ``layout`` renames the arrays (``trial``, ``t``, ``x, y, z``)."""
    names, optional = column_names(path, layout)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k.lower(): data[k] for k in data.files}
    except OSError as e:
        raise DataError(path, f"cannot read ({e.strerror or e})") from None
    except (ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DataError(path, f"not a readable .npz of plain arrays ({e or 'empty file'})") from None
    required = [v for k, v in names.items() if k not in optional]
    if not arrays:
        raise DataError(path, f"empty file (no arrays; expected {', '.join(required)})")
    for key in required:
        if key not in arrays:
            raise DataError(
                path,
                f"missing array {key!r} (found {', '.join(sorted(arrays))}; required {', '.join(required)})",
                field=key,
            )
    first = names.get("t", names["x"])
    n = arrays[first].shape[0] if arrays[first].ndim else 0
    for key, a in arrays.items():
        if a.shape != (n,):
            raise DataError(
                path, f"expected a 1-D array of the length of {first}, ({n},); got shape {a.shape}", field=key
            )
        if key != names["trial"] and not is_numeric(a):
            raise DataError(path, f"expected numbers, got dtype {a.dtype}", field=key)
    if n == 0:
        raise DataError(path, "no samples (the arrays are empty)")
    ids = _trial_ids(path, arrays.pop(names["trial"]), names["trial"]) if names["trial"] in arrays else None
    rename = {v: k for k, v in names.items()}
    values = {rename.get(k, k): a.astype(float) for k, a in arrays.items()}
    return flat_defaults(path, ids, np.arange(1, n + 1), values, names)


def _trial_ids(path: Path, a: np.ndarray, field: str = "trial") -> np.ndarray:
    if np.issubdtype(a.dtype, np.integer):
        return a.astype(str)
    if np.issubdtype(a.dtype, np.floating):
        if not np.all(np.isfinite(a) & (a == np.round(a))):
            k = int(np.flatnonzero(~(np.isfinite(a) & (a == np.round(a))))[0])
            raise DataError(path, f"trial ids must be integers or strings, got {a[k]}", row=k + 1, field=field)
        return a.astype(np.int64).astype(str)
    if a.dtype.kind in "US":
        return np.char.strip(a.astype(str))
    raise DataError(path, f"trial ids must be integers or strings, got dtype {a.dtype}", field=field)


def write(path: Path, trials: list[Trial]) -> None:
    """Write ``trials`` as flat arrays that :func:`read` reads back exactly (missing extra values: NaN)."""
    np.savez(path, **flatten(trials))
