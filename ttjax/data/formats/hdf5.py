"""HDF5 trial files (``.h5``/``.hdf5``).

Layout: one group per trial at the root, named by its trial id, with datasets ``t`` (M,) and ``pos`` (M, 3)
and optional extra datasets of shape (M,). Trials come in the file's group order (creation order where
tracked, else by name). ``row`` in errors is the 1-based sample.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.formats.common import is_numeric, require_file
from ttjax.data.trials import RawTrial, Trial

__all__ = ["read", "write"]


def read(path: Path) -> list[RawTrial]:
    import h5py

    require_file(path)
    if not h5py.is_hdf5(path):
        raise DataError(path, "not an HDF5 file" + (" (empty file)" if path.stat().st_size == 0 else ""))
    raws = []
    with h5py.File(path, "r") as f:
        for name, group in f.items():
            if not isinstance(group, h5py.Group):
                raise DataError(path, f"expected one group per trial at the root, found dataset {name!r}", field=name)
            raws.append(_h5_trial(path, name, group))
    if not raws:
        raise DataError(path, "empty file (no trial groups)")
    return raws


def _h5_trial(path: Path, name: str, group: Any) -> RawTrial:
    import h5py

    data = {}
    for key, ds in group.items():
        if not isinstance(ds, h5py.Dataset):
            raise DataError(path, "expected a dataset, found a group", trial=name, field=key)
        a = ds[()]
        if not isinstance(a, np.ndarray) or not is_numeric(a):
            raise DataError(
                path,
                f"expected a numeric array, got {getattr(a, 'dtype', type(a).__name__)}",
                trial=name,
                field=key,
            )
        data[key.lower()] = a
    for key in ("t", "pos"):
        if key not in data:
            raise DataError(path, f"missing dataset {key!r} (found {', '.join(data) or 'none'})", trial=name, field=key)
    t, pos = data.pop("t"), data.pop("pos")
    if t.ndim != 1:
        raise DataError(path, f"expected shape (M,), got {t.shape}", trial=name, field="t")
    m = len(t)
    if pos.shape != (m, 3):
        raise DataError(path, f"expected shape ({m}, 3), got {pos.shape}", trial=name, field="pos")
    for key, a in data.items():
        if a.shape != (m,):
            raise DataError(path, f"expected shape ({m},) like t, got {a.shape}", trial=name, field=key)
    extra = {k: a.astype(float) for k, a in data.items()}
    return RawTrial(name, t.astype(float), pos.astype(float), extra)


def write(path: Path, trials: list[Trial]) -> None:
    """Write one group per trial (in order) that :func:`read` reads back exactly (missing extra values: NaN)."""
    import h5py

    with h5py.File(path, "w", track_order=True) as f:
        for tr in trials:
            g = f.create_group(tr.name, track_order=True)
            g["t"], g["pos"] = tr.t, tr.pos
            for k, v in tr.extra_with_gaps().items():
                g[k] = v
