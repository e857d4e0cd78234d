"""MATLAB trial files (``.mat``, v5 and v7.3).

Layout: cell arrays ``time`` (each cell M×1 seconds) and ``ball`` (each cell M×3 positions), as in the MPI
lab's logs; trial ids are the 0-based cell indices ``"0"``, ``"1"``, … (``time{1}`` is trial ``"0"``). Plain
numeric ``time``/``ball`` matrices are read as one trial. ``row`` in errors is the 1-based sample. Writing
keeps ``time`` and ``ball`` only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.formats.common import require_file
from ttjax.data.trials import RawTrial, Trial

__all__ = ["read", "write"]

_MAT_HINT = "; name the time and position variables with variables=(TIME, BALL) or ttjax fit --mat-vars TIME,BALL"


def _no_variable(path: Path, var: str, found: list[str]) -> DataError:
    """The error for a missing variable ``var``, listing the variables ``found`` in the file."""
    return DataError(path, f"no variable {var!r} (variables: {', '.join(found) or 'none'}){_MAT_HINT}", field=var)


def read(path: Path, variables: tuple[str, str] = ("time", "ball")) -> list[RawTrial]:
    """The trials of a MATLAB file (v5, or v7.3 in HDF5) with cell arrays named ``variables`` (time, ball)."""
    import h5py

    require_file(path)
    if path.stat().st_size == 0:
        raise DataError(path, "empty file")
    if h5py.is_hdf5(path):
        return _read_mat73(path, variables)
    import scipy.io

    try:
        data = scipy.io.loadmat(path)
    except (ValueError, TypeError, OSError, NotImplementedError) as e:
        raise DataError(path, f"not a readable MATLAB file ({e})") from None
    cells = []
    for var in variables:
        if var not in data:
            raise _no_variable(path, var, [k for k in data if not k.startswith("__")])
        value = data[var]
        cells.append(list(value.ravel(order="F")) if value.dtype == object else [value])
    return _mat_trials(path, variables, *cells)


def _read_mat73(path: Path, variables: tuple[str, str]) -> list[RawTrial]:
    """MATLAB v7.3 (HDF5): cells are datasets of object references; arrays are stored transposed."""
    import h5py

    cells = []
    with h5py.File(path, "r") as f:
        for var in variables:
            if var not in f:
                raise _no_variable(path, var, [k for k in f if not k.startswith("#")])
            obj = f[var]
            if not isinstance(obj, h5py.Dataset):
                raise DataError(path, "expected a cell array or a matrix, found a struct", field=var)
            if h5py.check_dtype(ref=obj.dtype) is not None:
                cells.append([np.asarray(f[ref][()]).T for ref in obj[()].ravel(order="F")])
            else:
                cells.append([np.asarray(obj[()]).T])
    return _mat_trials(path, variables, *cells)


def _mat_trials(path: Path, variables: tuple[str, str], times: list[Any], balls: list[Any]) -> list[RawTrial]:
    tname, bname = variables
    if len(times) != len(balls):
        raise DataError(path, f"{tname} has {len(times)} cells but {bname} has {len(balls)}", field=bname)
    if not times:
        raise DataError(path, f"no trials ({tname} and {bname} are empty)", field=tname)
    raws = []
    for i, (t, b) in enumerate(zip(times, balls, strict=True)):
        name, label = str(i), f"{{{i + 1}}}"  # MATLAB's 1-based cell index
        t, b = np.asarray(t), np.asarray(b)
        for var, a in ((tname, t), (bname, b)):
            if not np.issubdtype(a.dtype, np.number):
                raise DataError(path, f"{var}{label}: expected numbers, got {a.dtype}", trial=name, field=var)
        if t.ndim > 2 or (t.ndim == 2 and min(t.shape) > 1):
            raise DataError(path, f"{tname}{label}: expected an M×1 vector, got {_shape(t)}", trial=name, field=tname)
        t = t.reshape(-1).astype(float)
        if b.ndim != 2 or b.shape[1] != 3:
            hint = " (transposed? positions are one row per sample)" if b.ndim == 2 and b.shape[0] == 3 else ""
            raise DataError(
                path, f"{bname}{label}: expected an M×3 array, got {_shape(b)}{hint}", trial=name, field=bname
            )
        if len(t) != len(b):
            raise DataError(
                path,
                f"{tname}{label} has {len(t)} samples but {bname}{label} has {len(b)}",
                trial=name,
                field=bname,
            )
        raws.append(RawTrial(name, t, b.astype(float), label=f"cell {i + 1}"))
    return raws


def _shape(a: np.ndarray) -> str:
    return "×".join(map(str, a.shape)) or "a scalar"


def _cells(arrays: list[np.ndarray]) -> np.ndarray:
    """A 1-D object array (a MATLAB cell array for ``savemat``), even when all arrays share one shape."""
    out = np.empty(len(arrays), dtype=object)
    for i, a in enumerate(arrays):
        out[i] = a
    return out


def write(path: Path, trials: list[Trial]) -> None:
    """Write the times and positions of ``trials`` as the cell arrays ``time`` and ``ball``."""
    import scipy.io

    scipy.io.savemat(
        path, {"time": _cells([tr.t[:, None] for tr in trials]), "ball": _cells([tr.pos for tr in trials])}
    )
