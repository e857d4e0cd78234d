"""HDF5 trial files (``.h5``/``.hdf5``).

Default layout: one group per trial at the root, named by its trial id, with datasets ``t`` (M,) and ``pos``
(M, 3) and optional extra datasets of shape (M,). Any other layout is told by a
:class:`~ttjax.data.layout.Layout` (docs/data.md#layouts): per-trial groups matched by a glob, or one flat
table of datasets split by a trial-id dataset; time, position (one (M, 3) dataset or three (M,) ones) and
extras at the paths it names. Trials come in the file's group order (creation order where tracked, else by
name). ``row`` in errors is the 1-based sample; ``field`` the dataset's path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ttjax.data.errors import DataError
from ttjax.data.formats.common import is_numeric, require_file, split_flat
from ttjax.data.layout import Layout
from ttjax.data.trials import RawTrial, Trial

__all__ = ["read", "write"]


def read(path: Path, layout: Layout | None = None) -> list[RawTrial]:
    """The trials of an HDF5 file in the default layout, or in ``layout``."""
    import h5py

    require_file(path)
    if not h5py.is_hdf5(path):
        raise DataError(path, "not an HDF5 file" + (" (empty file)" if path.stat().st_size == 0 else ""))
    if layout is not None:
        return _read_layout(path, layout)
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


def _read_layout(path: Path, layout: Layout) -> list[RawTrial]:
    import h5py

    with h5py.File(path, "r") as f:
        if layout.groups is None:
            return _flat_trials(path, f, layout)
        pattern = layout.groups.strip("/").split("/")
        found: list[str] = []
        f.visititems(lambda name, obj: found.append(name) if isinstance(obj, h5py.Group) else None)
        groups = [g for g in found if _matches(g, pattern)]
        if not groups:
            seen = ", ".join(found[:5]) + (", …" if len(found) > 5 else "") or "none"
            raise DataError(path, f"no group matches {layout.groups!r} (groups: {seen})", field="layout.groups")
        return [_group_trial(path, f[g], g, layout) for g in groups]


def _matches(name: str, pattern: list[str]) -> bool:
    """Whether the group path ``name`` matches the glob ``pattern`` (split at "/") part by part."""
    from fnmatch import fnmatchcase

    parts = name.split("/")
    return len(parts) == len(pattern) and all(fnmatchcase(a, b) for a, b in zip(parts, pattern, strict=True))


def _where(group: Any, key: str) -> str:
    """The path of dataset ``key`` (relative to ``group``, or absolute)."""
    return key if key.startswith("/") else f"{group.name.rstrip('/')}/{key}"


def _dataset(path: Path, group: Any, key: str, trial: str | None, hint: str = "", numeric: bool = True) -> np.ndarray:
    """The (numeric) array at ``key`` under ``group``; a ``DataError`` naming its path otherwise."""
    import h5py

    obj = group.get(key)
    if obj is None:
        found = ", ".join(k for k, v in group.items() if isinstance(v, h5py.Dataset)) or "none"
        reason = f"no such dataset (datasets in {group.name}: {found}){hint}"
        raise DataError(path, reason, trial=trial, field=_where(group, key))
    if not isinstance(obj, h5py.Dataset):
        raise DataError(path, "expected a dataset, found a group", trial=trial, field=_where(group, key))
    a = np.asarray(obj.asstr()[()] if h5py.check_string_dtype(obj.dtype) else obj[()])
    if numeric and not is_numeric(a):
        raise DataError(path, f"expected a numeric array, got {a.dtype}", trial=trial, field=_where(group, key))
    return a


def _columns(path: Path, group: Any, layout: Layout, trial: str | None) -> dict[str, np.ndarray]:
    """``t`` (times, frame numbers, or sample numbers where there is no time dataset), ``x, y, z`` and the
    extras of one table, each (M,) float."""
    position = layout.position or "pos"
    keys: dict[str, str] = {}  # column → dataset key, for errors
    if isinstance(position, str):
        pos = _dataset(path, group, position, trial)
        if pos.ndim != 2 or pos.shape[1] != 3:
            hint = " (transposed?)" if pos.ndim == 2 and pos.shape[0] == 3 else ""
            raise DataError(
                path,
                f"expected shape (N, 3), got {pos.shape}{hint}; or name three datasets: position = [x, y, z]",
                trial=trial,
                field=_where(group, position),
            )
        columns = dict(zip("xyz", pos.T, strict=True))
        keys = dict.fromkeys("xyz", position)
    else:
        keys = dict(zip("xyz", position, strict=True))
        columns = {c: _dataset(path, group, k, trial) for c, k in keys.items()}
    m = len(columns["x"])
    time = layout.time or (None if layout.rate else "t")
    if time is None:
        columns["t"] = np.arange(m, dtype=float)
    else:
        hint = " (name the time dataset with layout.time, or give layout.rate)" if layout.time is None else ""
        columns["t"], keys["t"] = _dataset(path, group, time, trial, hint), time
    for e in layout.extras:
        columns[e], keys[e] = _dataset(path, group, e, trial), e
    for c, a in columns.items():
        if a.shape not in ((m,), (m, 1)):
            raise DataError(
                path,
                f"expected shape ({m},) like {_where(group, keys['x'])}, got {a.shape}",
                trial=trial,
                field=_where(group, keys[c]),
            )
        columns[c] = a.reshape(-1).astype(float)
    return columns


def _group_trial(path: Path, group: Any, name: str, layout: Layout) -> RawTrial:
    c = _columns(path, group, layout, name)
    pos = np.stack([c.pop("x"), c.pop("y"), c.pop("z")], axis=-1)
    return RawTrial(name, c.pop("t"), pos, c)


def _flat_trials(path: Path, f: Any, layout: Layout) -> list[RawTrial]:
    """One table of datasets (at the root or at absolute paths), cut into trials by the trial-id dataset."""
    c = _columns(path, f, layout, None)
    m = len(c["t"])
    if layout.trial is not None or "trial" in f:
        ids = _dataset(path, f, layout.trial or "trial", None, numeric=False).reshape(-1)
        if len(ids) != m:
            key = _where(f, layout.trial or "trial")
            raise DataError(path, f"expected {m} trial ids (one per sample), got {len(ids)}", field=key)
        ids = ids.astype(np.int64).astype(str) if np.issubdtype(ids.dtype, np.number) else ids.astype(str)
    else:
        ids = np.full(m, path.stem)
    return split_flat(path, ids, np.arange(1, m + 1), c)


def write(path: Path, trials: list[Trial]) -> None:
    """Write one group per trial (in order) that :func:`read` reads back exactly (missing extra values: NaN)."""
    import h5py

    with h5py.File(path, "w", track_order=True) as f:
        for tr in trials:
            g = f.create_group(tr.name, track_order=True)
            g["t"], g["pos"] = tr.t, tr.pos
            for k, v in tr.extra_with_gaps().items():
                g[k] = v
