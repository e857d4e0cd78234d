"""Tests of ttjax.data.layout: a lab's HDF5 (and CSV, NPZ, MAT) layouts told in the frame TOML load as the
known trajectories, with their times as recorded; bad layouts are one-line errors naming the dataset."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.io
from docblocks import ROOT, code_blocks

import ttjax.data as ttdata

RATE = 180.0


def _truth(n_trials: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Known trials in the ttjax frame (m, s): ~178 Hz with irregular steps and two dropped frames each."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(n_trials):
        frames = np.delete(np.arange(40 + i), [10, 25])  # dropped frames
        t = frames / RATE + rng.uniform(-5e-4, 5e-4, len(frames))  # irregular steps
        pos = np.stack([0.1 * i - 0.3 * t, -3.5 + 4.5 * t, -0.6 + 0.5 * t - 4.9 * t**2], axis=-1)
        out.append((t, pos))
    return out


def _write_toml(tmp_path, text: str):
    path = tmp_path / "lab.toml"
    path.write_text(text)
    return path


def _check(trials, truth, *, atol=1e-9, times=None):
    assert trials.n_trials == len(truth)
    for tr, (t, pos) in zip(trials, truth, strict=True):
        np.testing.assert_allclose(tr.t, t if times is None else times(t), rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.pos, pos, rtol=0, atol=atol)


def test_hdf5_groups_with_time_stamps_and_positions(tmp_path):
    truth = _truth()
    path = tmp_path / "lab.h5"
    with h5py.File(path, "w", track_order=True) as f:
        f.create_group("calibration")["matrix"] = np.eye(4)  # not a trial: the pattern skips it
        for i, (t, pos) in enumerate(truth):
            g = f.create_group(f"session1/trial_{i:03d}")
            g["time_stamps"], g["positions"], g["camera"] = t, pos, np.ones(len(t))
    cfg = _write_toml(tmp_path, '[layout]\ngroups = "session1/trial_*"\ntime = "time_stamps"\nposition = "positions"\n')
    trials = ttdata.load_trials(path, frame=cfg)
    _check(trials, truth)  # irregular steps and dropped frames kept as recorded
    assert trials.names == ("session1/trial_000", "session1/trial_001", "session1/trial_002")
    assert trials.extra == {}  # extras only where the layout names them


def test_hdf5_xyz_columns_in_mm_and_ms_with_a_frame(tmp_path):
    truth = _truth()
    path = tmp_path / "lab.hdf5"
    with h5py.File(path, "w") as f:
        for i, (t, pos) in enumerate(truth):
            g = f.create_group(f"ball{i}")
            g["ts"] = 1000 * t
            for j, c in enumerate("XYZ"):  # the recording's X is ttjax y, its Y is ttjax −x
                g[c] = 1000 * (pos[:, [1, 0, 2]] * [1, -1, 1])[:, j]
    cfg = _write_toml(
        tmp_path,
        'units = "mm"\ntime_units = "ms"\naxes = ["-y", "x", "z"]\n'
        '[layout]\ngroups = "ball*"\ntime = "ts"\nposition = ["X", "Y", "Z"]\n',
    )
    trials = ttdata.load_trials(path, frame=cfg)
    for tr, (t, pos) in zip(trials, truth, strict=True):
        np.testing.assert_allclose(tr.t, t, rtol=1e-12)
        np.testing.assert_allclose(tr.pos, pos, atol=1e-12)


def test_hdf5_sample_rate_only_and_frame_numbers(tmp_path):
    truth = _truth(2)
    path = tmp_path / "rate.h5"
    with h5py.File(path, "w") as f:
        for i, (_, pos) in enumerate(truth):
            f[f"t{i}/p"] = pos
            f[f"t{i}/frame"] = np.delete(np.arange(40 + i), [10, 25]) + 1000  # frame counter of the camera
    rate_only = ttdata.load_trials(
        path, frame=_write_toml(tmp_path, '[layout]\ngroups = "t*"\nposition = "p"\nrate = 180\n')
    )
    for tr, (_, pos) in zip(rate_only, truth, strict=True):
        np.testing.assert_allclose(tr.t, np.arange(len(pos)) / RATE, atol=1e-12)
        np.testing.assert_allclose(tr.pos, pos, atol=0)
    cfg = '[layout]\ngroups = "t*"\nposition = "p"\ntime = "frame"\nrate = 180\ntime_base = "per-trial"\n'
    framed = ttdata.load_trials(path, frame=_write_toml(tmp_path, cfg))
    for tr in framed:  # dropped frames stay gaps of two steps
        frames = np.delete(np.arange(len(tr.t) + 2), [10, 25])
        np.testing.assert_allclose(tr.t, frames / RATE, atol=1e-12)


def test_hdf5_flat_table_with_trial_ids_and_absolute_nanoseconds(tmp_path):
    truth = _truth()
    t0 = 1_700_000_000.0  # s since the epoch
    path = tmp_path / "flat.h5"
    with h5py.File(path, "w") as f:
        f["tracking/ball_xyz"] = np.concatenate([p for _, p in truth])
        f["tracking/stamp_ns"] = np.concatenate([np.round((t0 + t) * 1e9).astype(np.int64) for t, _ in truth])
        f["tracking/ball_id"] = np.concatenate([np.full(len(t), f"b{i}") for i, (t, _) in enumerate(truth)]).astype("S")
    cfg = (
        'time_units = "ns"\n[layout]\ntrial = "/tracking/ball_id"\ntime = "/tracking/stamp_ns"\n'
        'position = "/tracking/ball_xyz"\ntime_base = "per-trial"\ntime_offset = 0.5\n'
    )
    trials = ttdata.load_trials(path, frame=_write_toml(tmp_path, cfg))
    assert trials.names == ("b0", "b1", "b2")
    for tr, (t, pos) in zip(trials, truth, strict=True):
        np.testing.assert_allclose(tr.t, t - t[0] + 0.5, atol=1e-6)  # float64 of ns since 1970: 0.25 µs
        np.testing.assert_allclose(tr.pos, pos, atol=0)


def test_csv_npz_and_mat_columns_from_the_layout(tmp_path):
    truth = _truth(1)
    ((t, pos),) = truth
    csv = tmp_path / "one.csv"
    rows = [";".join(repr(float(1000 * v)) for v in (a, *b)).replace(".", ",") for a, b in zip(t, pos, strict=True)]
    csv.write_text("Zeit;PX;PY;PZ\n" + "\n".join(rows) + "\n")
    cfg = _write_toml(
        tmp_path, 'units = "mm"\ntime_units = "ms"\n[layout]\ntime = "Zeit"\nposition = ["PX", "PY", "PZ"]\n'
    )
    loaded = ttdata.load_trials(csv, frame=cfg)
    assert loaded.names == ("one",)  # no trial column: the file is one trial
    _check(loaded, truth, atol=1e-12)
    npz = tmp_path / "two.npz"
    np.savez(
        npz, stamp=1000 * t, px=1000 * pos[:, 0], py=1000 * pos[:, 1], pz=1000 * pos[:, 2], ball=np.zeros(len(t), int)
    )
    cfg = 'units = "mm"\ntime_units = "ms"\n[layout]\ntrial = "ball"\ntime = "stamp"\nposition = ["px", "py", "pz"]\n'
    _check(ttdata.load_trials(npz, frame=_write_toml(tmp_path, cfg)), truth, atol=1e-12)
    mat = tmp_path / "three.mat"
    cells = np.empty(1, dtype=object), np.empty(1, dtype=object)
    cells[0][0], cells[1][0] = t[:, None], pos
    scipy.io.savemat(mat, {"tt": cells[0], "bb": cells[1]})
    _check(ttdata.load_trials(mat, layout=_write_toml(tmp_path, '[layout]\ntime = "tt"\nposition = "bb"\n')), truth)


def _group_file(tmp_path):
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        f["trial_1/time_stamps"] = np.arange(20) / RATE
        f["trial_1/positions"] = np.zeros((20, 2))
        f["trial_1/xs"] = np.zeros(19)
        f["trial_1/good"] = np.zeros((20, 3))
    return path


@pytest.mark.parametrize(
    ("layout", "words"),
    [
        (
            'groups = "trial_*"\ntime = "stamps"\nposition = "good"',
            ["field '/trial_1/stamps'", "no such dataset", "time_stamps"],
        ),
        (
            'groups = "trial_*"\ntime = "time_stamps"\nposition = "positions"',
            ["field '/trial_1/positions'", "expected shape (N, 3), got (20, 2)"],
        ),
        (
            'groups = "trial_*"\ntime = "time_stamps"\nposition = ["xs", "xs", "xs"]',
            ["field '/trial_1/time_stamps'", "expected shape (19,) like /trial_1/xs, got (20,)"],
        ),
        ('groups = "run_*"', ["field 'layout.groups'", "no group matches 'run_*' (groups: trial_1)"]),
        ('groups = "trial_*"\ntime_stamps = "t"', ["field 'layout.time_stamps'", "unknown key"]),
        ('groups = "trial_*"\nrate = -1', ["field 'layout.rate'", "positive number"]),
        ('position = ["a", "b"]', ["field 'layout.position'", "three column names"]),
    ],
)
def test_bad_layouts_are_one_line_errors_naming_the_dataset(tmp_path, layout, words):
    path = _group_file(tmp_path)
    with pytest.raises(ttdata.DataError) as err:
        ttdata.load_trials(path, frame=_write_toml(tmp_path, f"[layout]\n{layout}\n"))
    message = str(err.value)
    assert "\n" not in message and (str(path) in message or "lab.toml" in message)
    for w in words:
        assert w in message, message


def test_rate_with_time_units_and_one_dataset_in_csv_are_errors(tmp_path):
    csv = tmp_path / "a.csv"
    csv.write_text("trial,t,x,y,z\n" + "".join(f"a,{k / 60},0,{-3 + 0.07 * k},-0.5\n" for k in range(20)))
    with pytest.raises(ttdata.DataError, match="field 'layout.rate': give layout.rate"):
        ttdata.load_trials(csv, frame=_write_toml(tmp_path, 'time_units = "ms"\n[layout]\nrate = 100\n'))
    with pytest.raises(ttdata.DataError, match=r"a\.csv, field 'layout.position': a flat table has no \(N, 3\) column"):
        ttdata.load_trials(csv, frame=_write_toml(tmp_path, '[layout]\nposition = "pos"\n'))


def test_the_readme_layout_example_loads_a_lab_file(tmp_path):
    """The README's frame-and-layout TOML (the block with a [layout] table) reads the file it describes."""
    block = next(b for b in code_blocks((ROOT / "README.md").read_text(), "toml") if "[layout]" in b.code)
    truth = _truth()
    path = tmp_path / "lab.h5"
    with h5py.File(path, "w") as f:  # as the example's comments describe: mm, one group per trial
        for i, (t, pos) in enumerate(truth):
            f[f"trial_{i}/time_stamps"] = t
            f[f"trial_{i}/positions"] = 1000 * (pos - [0.0, -2.53, -0.91])  # origin at the table centre
    trials = ttdata.load_trials(path, frame=_write_toml(tmp_path, block.code))
    for tr, (t, pos) in zip(trials, truth, strict=True):
        np.testing.assert_allclose(tr.t, t - t[0], atol=1e-12)
        np.testing.assert_allclose(tr.pos, pos, atol=1e-9)
