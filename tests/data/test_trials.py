"""Tests of ttjax.data.trials: loaders and round trips, validation errors, frames, padding, splitting, outliers."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io

from ttjax.data import trials as trialsmod
from ttjax.data.trials import DataError
from ttjax.params import TableParams

HEADER = "trial,t,x,y,z\n"


@pytest.fixture
def example() -> trialsmod.Trials:
    return trialsmod.load_trials(trialsmod.example_trials_path())


def _rows(n: int, trial: str = "a", t0: float = 0.0) -> list[str]:
    """n plausible CSV rows of one trial (60 Hz, metres)."""
    return [f"{trial},{t0 + k / 60:.6f},0.1,{-3.0 + 0.07 * k:.4f},-0.5\n" for k in range(n)]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _num(v: float) -> str:
    """Exact text of a float."""
    return repr(float(v))


def _assert_same(a: trialsmod.Trials, b: trialsmod.Trials, atol: float = 1e-12) -> None:
    assert a.names == b.names
    np.testing.assert_array_equal(a.lengths, b.lengths)
    for ta, tb in zip(a, b, strict=True):
        np.testing.assert_allclose(ta.t, tb.t, rtol=0, atol=atol)
        np.testing.assert_allclose(ta.pos, tb.pos, rtol=0, atol=atol)


# The fixture ------------------------------------------------------------------------------------------


def test_example_fixture_is_a_bouncing_ball_set(example):
    assert example.n_trials == 5 and example.source.endswith("example_trials.csv")
    assert 55 <= example.lengths.min() and example.lengths.max() <= 65 and len(set(example.lengths)) > 1
    for tr in example:
        np.testing.assert_allclose(np.diff(tr.t), 1 / 60, atol=1e-6)
        assert tr.pos[0, 1] < -4.0 and tr.pos[-1, 1] > -1.5  # launcher to past the bounce, flying towards +y
        j = int(np.argmin(tr.pos[:, 2]))
        assert 0 < j < len(tr.t) - 5 and abs(tr.pos[j, 2] - (-0.89)) < 0.04  # one bounce on the table top
        assert TableParams().y_net < tr.pos[j, 1] < TableParams().y_edge  # on the robot's court


def test_example_fixture_matches_its_generator(tmp_path, example_generator):
    out = example_generator.main(tmp_path / "regenerated.csv")
    assert out.read_bytes() == trialsmod.example_trials_path().read_bytes()


# Round trips ------------------------------------------------------------------------------------------


def _with_extras(example: trialsmod.Trials) -> trialsmod.Trials:
    """The example trials plus a racket column with gaps and a joint column that one trial lacks."""
    extra = []
    for i, tr in enumerate(example):
        rx = np.linspace(0.0, 1.0, len(tr.t))
        rx[3:5] = np.nan
        extra.append({"rx": rx} | ({"q1": np.full(len(tr.t), 0.5)} if i != 2 else {}))
    return trialsmod.make_trials(
        [tr.t for tr in example],
        [tr.pos for tr in example],
        names=example.names,
        extra=extra,
        source="memory",
    )


def test_csv_with_extra_columns_round_trips(tmp_path, example):
    src = _with_extras(example)
    path = tmp_path / "trials.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["TRIAL", "t", "x", "y", "z", "rx", "q1"])  # header case does not matter
        for tr in src:
            for k in range(len(tr.t)):
                rx = _num(tr.extra["rx"][k]) if tr.extra_mask["rx"][k] else ""
                q1 = _num(tr.extra["q1"][k]) if tr.extra_mask["q1"][k] else "nan"
                writer.writerow([tr.name, _num(tr.t[k]), *map(_num, tr.pos[k]), rx, q1])
    got = trialsmod.load_trials(path)
    _assert_same(got, example, atol=0)
    assert set(got.extra) == {"rx", "q1"}
    for k in ("rx", "q1"):
        np.testing.assert_array_equal(got.extra_mask[k], src.extra_mask[k])
        np.testing.assert_array_equal(got.extra[k], src.extra[k])
    assert not got.extra_mask["rx"][0, 3:5].any() and got.extra_mask["rx"][0, 5]
    assert not got.extra_mask["q1"][2].any()


def test_npz_round_trip(tmp_path, example):
    trs = list(example)
    np.savez(
        tmp_path / "trials.npz",
        trial=np.concatenate([np.full(len(tr.t), int(tr.name)) for tr in trs]),
        t=np.concatenate([tr.t for tr in trs]),
        **{c: np.concatenate([tr.pos[:, j] for tr in trs]) for j, c in enumerate("xyz")},
        rvx=np.concatenate([np.full(len(tr.t), 1.5) for tr in trs]),
    )
    got = trialsmod.load_trials(tmp_path / "trials.npz")
    _assert_same(got, example, atol=0)
    assert got.extra_mask["rvx"].sum() == example.lengths.sum()


def test_mat_round_trip_with_cell_arrays(tmp_path, example):
    def cells(arrays):
        out = np.empty((1, len(arrays)), dtype=object)
        for i, a in enumerate(arrays):
            out[0, i] = a
        return out

    path = tmp_path / "trials.mat"
    scipy.io.savemat(
        path, {"time": cells([tr.t[:, None] for tr in example]), "ball": cells([tr.pos for tr in example])}
    )
    _assert_same(trialsmod.load_trials(path), example, atol=0)
    scipy.io.savemat(path, {"tt": cells([tr.t for tr in example]), "bb": cells([tr.pos for tr in example])})
    _assert_same(trialsmod.load_trials(path, variables=("tt", "bb")), example, atol=0)


def test_mat_v73_round_trip(tmp_path, example):
    """MATLAB v7.3 files are HDF5 with a 512-byte header; cells hold references to transposed arrays."""
    path = tmp_path / "trials73.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")
        for var, arrays in (
            ("time", [tr.t[:, None] for tr in example]),
            ("ball", [tr.pos for tr in example]),
        ):
            ds = f.create_dataset(var, (example.n_trials, 1), dtype=h5py.ref_dtype)
            for i, a in enumerate(arrays):
                ds[i, 0] = refs.create_dataset(f"{var}{i}", data=a.T).ref
            ds.attrs["MATLAB_class"] = np.bytes_("cell")
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116))
    _assert_same(trialsmod.load_trials(path), example, atol=0)


def test_hdf5_round_trip(tmp_path, example):
    path = tmp_path / "trials.h5"
    with h5py.File(path, "w", track_order=True) as f:
        for tr in example:
            g = f.create_group(f"shot{tr.name}")
            g["t"], g["pos"], g["q3"] = tr.t, tr.pos, np.zeros(len(tr.t))
    got = trialsmod.load_trials(path)
    assert got.names == tuple(f"shot{n}" for n in example.names)
    np.testing.assert_array_equal(got.pos, example.pos)
    np.testing.assert_array_equal(got.t, example.t)
    assert got.extra_mask["q3"].sum() == example.lengths.sum()


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".h5"])
def test_save_trials_round_trips(tmp_path, example, suffix):
    src = example if suffix == ".mat" else _with_extras(example)
    got = trialsmod.load_trials(trialsmod.save_trials(src, tmp_path / f"out{suffix}"))
    _assert_same(got, src, atol=0)
    for k in src.extra if suffix != ".mat" else ():
        np.testing.assert_array_equal(got.extra_mask[k], src.extra_mask[k])
        np.testing.assert_array_equal(got.extra[k], src.extra[k])


# Recorded data ----------------------------------------------------------------------------------------


def test_shared_bounce_csv_and_mat_agree(shared_data):
    from_csv = trialsmod.load_trials(shared_data / "mpi2016_bounce_train.csv")
    from_mat = trialsmod.load_trials(shared_data / "mpi2016_bounce_train.mat")
    assert from_csv.n_trials == from_mat.n_trials == 25
    assert from_csv.lengths.sum() == 1577
    _assert_same(from_csv, from_mat, atol=5.1e-5)  # the CSV keeps 0.1 mm
    assert -1.0 < from_csv.pos[..., 2][from_csv.mask].min() < -0.85  # bottoms out near the table top


def test_shared_flight_csv_and_load_many(shared_data):
    flight = trialsmod.load_trials(shared_data / "mpi2016_flight_train.csv")
    assert flight.n_trials == 10 and flight.lengths.sum() == 375
    both = trialsmod.load_many([shared_data / "mpi2016_bounce_train.csv", shared_data / "mpi2016_flight_train.csv"])
    assert both.n_trials == 35 and len(set(both.names)) == 35
    assert both.names[0] == "mpi2016_bounce_train/0" and both.names[-1] == "mpi2016_flight_train/9"
    np.testing.assert_array_equal(both.trial("mpi2016_flight_train/3").pos, flight.trial(3).pos)


# Validation -------------------------------------------------------------------------------------------

_SHORT = "".join(_rows(3))
CSV_CASES = {
    # name: (file text, expected trial, row, field, words in the message)
    "missing column": ("trial,t,x,y\n" + "a,0,1,2\n", None, 1, "z", "missing column"),
    "non-numeric": (
        HEADER + "".join(_rows(2)) + "a,0.05,0.1,abc,-0.5\n" + "".join(_rows(12, t0=1)),
        "a",
        4,
        "y",
        "not a number",
    ),
    "nan": (
        HEADER + "".join(_rows(5)) + "a,0.1,nan,-2.6,-0.5\n" + "".join(_rows(12, t0=1)),
        "a",
        7,
        "x",
        "not finite",
    ),
    "inf": (
        HEADER + "".join(_rows(12, "b")) + "".join(_rows(4)) + "a,0.1,0.1,-2.6,inf\n",
        "a",
        18,
        "z",
        "not finite",
    ),
    "empty cell": (
        HEADER + "".join(_rows(3)) + "a,,0.1,-2.6,-0.5\n" + "".join(_rows(12, t0=1)),
        "a",
        5,
        "t",
        "missing value",
    ),
    "repeated time": (HEADER + "".join(_rows(12)) + "a,0.183333,0.1,-2.2,-0.5\n", "a", 14, "t", "not increasing"),
    "time not increasing": (
        HEADER + "".join(_rows(6)) + "a,0.05,0.1,-2.5,-0.5\n" + "".join(_rows(12, t0=1)),
        "a",
        8,
        "t",
        "not increasing",
    ),
    "too few points": (
        HEADER + "".join(_rows(12, "a")) + "".join(_rows(5, "b")),
        "b",
        14,
        None,
        "min_points",
    ),
    "not contiguous": (
        HEADER + "".join(_rows(12, "a")) + "".join(_rows(12, "b")) + "".join(_rows(12, "a", 5)),
        "a",
        26,
        "trial",
        "not contiguous",
    ),
    "millimetres": (
        HEADER + "".join(f"a,{k / 60:.4f},100,{-3000 + 70 * k},-500\n" for k in range(12)),
        "a",
        2,
        "x,y,z",
        "positions look like millimetres",
    ),
    "millimetres near the origin": (  # a median |coordinate| of 200 alone would suggest centimetres
        HEADER + "".join(f"a,{k / 60!r},0,{-300 + 80 * k},200\n" for k in range(12)),
        "a",
        2,
        "x,y,z",
        "positions look like millimetres (as metres, the median |coordinate| would be 200 m and the median speed"
        " 4800 m/s); set units = 'mm' in the frame config",
    ),
    "centimetres": (
        HEADER + "".join(f"a,{k / 60!r},10,{-300 + 7 * k},-50\n" for k in range(12)),
        "a",
        2,
        "x,y,z",
        "positions look like centimetres (as metres, the median |coordinate| would be 50 m and the median speed"
        " 420 m/s); set units = 'cm' in the frame config",
    ),
    "centimetres, a fast ball": (  # a median speed of 2000 alone would suggest millimetres
        HEADER + "".join(f"a,{k / 60!r},150,{-300 + 2000 * k / 60!r},-150\n" for k in range(12)),
        "a",
        2,
        "x,y,z",
        "positions look like centimetres (as metres, the median |coordinate| would be 150 m and the median speed"
        " 2000 m/s); set units = 'cm' in the frame config",
    ),
    "milliseconds": (
        HEADER + "".join(f"a,{1000 * k / 60:.3f},0.1,{-3.0 + 0.07 * k:.4f},-0.5\n" for k in range(12)),
        "a",
        2,
        "t",
        "times look like milliseconds (as seconds, the median sample interval would be 16.67 s, slower than any"
        " ball tracker); set time_units = 'ms' in the frame config",
    ),
    "microseconds at 1 kHz": (
        HEADER + "".join(f"a,{1000 * k},0.1,{-3.0 + 0.004 * k:.4f},-0.5\n" for k in range(12)),
        "a",
        2,
        "t",
        "times look like microseconds",
    ),
    "semicolons, a column missing": ("trial;t;x;y\n" + "a;0;1;2\n", None, 1, "z", "missing column 'z'"),
    "semicolons, decimal commas, a bad number": (
        HEADER.replace(",", ";") + "".join(_rows(3)).replace(",", ";") + "a;0,05;0,1;0,1,5;-0,5\n",
        "a",
        5,
        "y",
        "not a number: '0,1,5'",
    ),
    "wrong field count": (
        HEADER + "".join(_rows(3)) + "a,0.06,0.1,-2.7\n",
        "a",
        5,
        None,
        "expected 5 fields",
    ),
    "comments keep line numbers": (
        "# recorded 2016\n\n" + HEADER + "".join(_rows(4)) + "a,0.07,0.1,-2.7,x\n",
        "a",
        8,
        "z",
        "not a number",
    ),
    "empty file": ("", None, None, None, "empty file"),
    "header only": (HEADER, None, 1, None, "no data rows"),
    "no header": ("".join(_rows(12)).replace("a,", "1,"), None, 1, None, "no header"),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_malformed_csv_raises_data_error_naming_the_place(tmp_path, case):
    text, trial, row, field, words = CSV_CASES[case]
    path = _write(tmp_path / "bad.csv", text)
    with pytest.raises(DataError) as info:
        trialsmod.load_trials(path)
    e = info.value
    assert (e.file, e.trial, e.row, e.field) == (str(path), trial, row, field)
    message = str(e)
    assert str(path) in message and words in message
    assert trial is None or f"trial {trial!r}" in message
    assert row is None or f"row {row}" in message
    assert field is None or f"field {field!r}" in message


def test_short_trials_can_be_dropped(tmp_path):
    path = _write(tmp_path / "short.csv", HEADER + "".join(_rows(12, "a")) + "".join(_rows(5, "b")))
    with pytest.warns(UserWarning, match="trial 'b'"):
        trials = trialsmod.load_trials(path, drop_short=True)
    assert trials.names == ("a",)
    assert trialsmod.load_trials(path, min_points=5).names == ("a", "b")


def _example_csv(
    path: Path,
    example: trialsmod.Trials,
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


@pytest.mark.parametrize(
    ("delimiter", "decimal", "encoding"),
    [
        (",", ".", "utf-8-sig"),
        (";", ".", "utf-8"),
        (";", ",", "utf-8-sig"),
        ("\t", ",", "utf-8"),
        ("\t", ".", "utf-16"),
    ],
)
def test_spreadsheet_csv_dialects_load(tmp_path, example, delimiter, decimal, encoding):
    """Excel's "CSV UTF-8" (a byte-order mark), ';'-separated CSV with decimal commas, tab-separated text,
    UTF-16 "Unicode text"."""
    path = _example_csv(tmp_path / "sheet.csv", example, delimiter=delimiter, decimal=decimal, encoding=encoding)
    _assert_same(trialsmod.load_trials(path), example, atol=0)


def test_text_columns_are_ignored_with_a_warning(tmp_path, example):
    path = _example_csv(tmp_path / "notes.csv", example, extra={"note": "bad throw", "rx": "0.5"})
    lines = path.read_text().splitlines()
    lines[3] = lines[3].replace("bad throw", "")  # an empty cell is fine in a text column, too
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=r"notes\.csv: column 'note' is not numeric \(row 2: 'bad throw'\); ignored"):
        got = trialsmod.load_trials(path)
    _assert_same(got, example, atol=0)
    assert list(got.extra) == ["rx"] and got.extra_mask["rx"][got.mask].all()


def test_frame_config_declares_time_and_length_units(tmp_path, example):
    """A recording in ms and mm, with ball velocities in mm/ms (= m/s): the velocities keep their values."""
    path = _example_csv(tmp_path / "ms_mm.csv", example, time_scale=1e-3, scale=1e-3)
    v = {tr.name: np.gradient(tr.pos, tr.t, axis=0) for tr in example}
    text = path.read_text().splitlines()
    rows = [row.split(",") for row in text[1:]]
    counter = dict.fromkeys(v, 0)
    for row in rows:
        k, counter[row[0]] = counter[row[0]], counter[row[0]] + 1
        row += [repr(float(c)) for c in v[row[0]][k]]
    path.write_text("\n".join([text[0] + ",vx,vy,vz"] + [",".join(r) for r in rows]) + "\n")
    with pytest.raises(DataError, match="set time_units = 'ms' in the frame config"):
        trialsmod.load_trials(path)
    with pytest.raises(DataError, match="set units = 'mm' in the frame config"):
        trialsmod.load_trials(path, frame=_write(tmp_path / "ms.toml", 'time_units = "ms"\n'))
    with pytest.raises(DataError, match=r"field 't': median sample interval 1\.667e-05 s, faster than any ball"):
        trialsmod.load_trials(trialsmod.example_trials_path(), frame=tmp_path / "ms.toml")  # the example is in seconds
    got = trialsmod.load_trials(path, frame=_write(tmp_path / "frame.toml", 'units = "mm"\ntime_units = "ms"\n'))
    _assert_same(got, example, atol=1e-12)
    for tr, ref in zip(got, example, strict=True):
        np.testing.assert_allclose(np.stack([tr.extra[c] for c in ("vx", "vy", "vz")], -1), v[ref.name], rtol=1e-12)


def _bad_mat(path: Path) -> None:
    ball = np.empty((1, 2), dtype=object)
    ball[0, 0], ball[0, 1] = np.zeros((12, 3)), np.zeros((3, 12))
    time = np.empty((1, 2), dtype=object)
    time[0, 0] = time[0, 1] = np.arange(12.0)[:, None]
    scipy.io.savemat(path, {"time": time, "ball": ball})


def _bad_h5(path: Path) -> None:
    with h5py.File(path, "w") as f:
        f["good/t"], f["good/pos"] = np.arange(12.0), np.zeros((12, 3))
        f["bad/t"], f["bad/pos"] = np.arange(12.0), np.zeros((12, 2))


def _bad_h5_nan(path: Path) -> None:
    pos = np.zeros((12, 3))
    pos[6, 1] = np.nan
    with h5py.File(path, "w") as f:
        f["s1/t"], f["s1/pos"] = np.arange(12.0), pos


def _bad_npz(path: Path) -> None:
    n = 12
    np.savez(path, trial=np.zeros(n, int), t=np.arange(n) / 60, x=np.zeros((n, 2)), y=np.zeros(n), z=np.zeros(n))


def _mat_missing_variable(path: Path) -> None:
    scipy.io.savemat(path, {"times": np.arange(12.0)})


@pytest.mark.parametrize(
    ("writer", "suffix", "trial", "row", "field", "words"),
    [
        (_bad_mat, ".mat", "1", None, "ball", "transposed?"),
        (_mat_missing_variable, ".mat", None, None, "time", "no variable 'time' (variables: times); name the"),
        (_bad_h5, ".h5", "bad", None, "pos", "expected shape (12, 3)"),
        (_bad_h5_nan, ".h5", "s1", 7, "y", "not finite"),
        (_bad_npz, ".npz", None, None, "x", "got shape (12, 2)"),
    ],
)
def test_malformed_binary_files_raise_data_error(tmp_path, writer, suffix, trial, row, field, words):
    path = tmp_path / f"bad{suffix}"
    writer(path)
    with pytest.raises(DataError) as info:
        trialsmod.load_trials(path)
    e = info.value
    assert (e.file, e.trial, e.row, e.field) == (str(path), trial, row, field)
    assert str(path) in str(e) and words in str(e)


@pytest.mark.parametrize("name", ["empty.npz", "empty.mat", "empty.h5", "trials.txt", "missing.csv"])
def test_unreadable_files_raise_data_error(tmp_path, name):
    path = tmp_path / name
    if not name.startswith("missing"):
        path.write_bytes(b"")
    with pytest.raises(DataError, match=str(path)):
        trialsmod.load_trials(path)


@pytest.mark.parametrize(
    ("name", "data", "row", "words"),
    [
        (
            "latin1.csv",
            "trial,t,x,y,z,note\na,0,0.1,-3,-0.5,\na,0.02,0.1,-2.9,-0.5,\na,0.03,0.1,-2.8,-0.5,tiré\n".encode("cp1252"),
            4,
            "not UTF-8 text (byte 0xe9); save it as CSV UTF-8",
        ),
        ("book.csv", b"PK\x03\x04\x14\x00\x06\x00\x08\x00\x00\x00!\x00", None, "a binary file, not CSV text"),
        ("folder.csv", None, None, "a folder, not a trial file"),
    ],
)
def test_files_that_are_not_csv_text(tmp_path, name, data, row, words):
    """A Windows "CSV" export in cp1252, a workbook saved with a .csv name, a folder."""
    path = tmp_path / name
    if data is None:
        path.mkdir()
    else:
        path.write_bytes(data)
    with pytest.raises(DataError) as info:
        trialsmod.load_trials(path)
    assert (info.value.file, info.value.row) == (str(path), row) and words in str(info.value)


def test_isolated_jumps_are_kept_but_flagged(tmp_path, example):
    assert not trialsmod.flag_outliers(example, 0.05).any()  # a bounce is not an outlier
    pos = example.pos.copy()
    pos[1, 20, 0] += 0.3
    pos[3, 0, 2] -= 0.3  # at the start of a trial, only the one-sided fit after it applies
    jumped = trialsmod.make_trials([tr.t for tr in example], [p[:m] for p, m in zip(pos, example.lengths, strict=True)])
    loaded = trialsmod.load_trials(trialsmod.save_trials(jumped, tmp_path / "jumped.csv"))
    flags = trialsmod.flag_outliers(loaded, 0.05)
    assert sorted(map(tuple, np.argwhere(flags).tolist())) == [(1, 20), (3, 0)]


# Frames -----------------------------------------------------------------------------------------------


def _table_frame_csv(path: Path, example: trialsmod.Trials, table: TableParams) -> None:
    """The example in a table-centred frame: x along the table towards the robot, z up, millimetres; plus a
    racket point and normal written in the same frame."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["trial", "t", "x", "y", "z", "rx", "ry", "rz", "rnx", "rny", "rnz"])
        for tr in example:
            p = tr.pos
            rec = 1000 * np.stack([p[:, 1] - table.y_net, -(p[:, 0] - table.x_center), p[:, 2] - table.z], axis=-1)
            for k in range(len(tr.t)):
                rx = "" if k == 3 else 500.0  # one gap: the whole racket point is then missing
                writer.writerow([tr.name, _num(tr.t[k]), *map(_num, rec[k]), rx, 0.0, 0.0, 0.0, 1.0, 0.0])


FRAME_CONFIGS = {
    "table": 'units = "mm"\n[table]\ncenter = [0, 0, 0]\ntoward_robot = "x"\n',
    "table, measured": 'units = "mm"\n[table]\ncenter = [0.0, 0.0, 0.0]\ntoward_robot = [1.0, 0.0, 0.0]\n'
    "up = [0.0, 0.0, 2.0]\nheight = -0.91\n",
    "axes": 'units = "mm"\naxes = ["-y", "x", "z"]\ntranslation = [0.0, -2.53, -0.91]\n',
    "rotation": 'units = "mm"\nrotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]\ntranslation = [0.0, -2.53, -0.91]\n',
}


@pytest.mark.parametrize("config", list(FRAME_CONFIGS))
def test_frame_config_maps_a_table_centred_mm_recording_back(tmp_path, example, config):
    table = TableParams()
    data = tmp_path / "table_frame.csv"
    _table_frame_csv(data, example, table)
    frame = _write(tmp_path / "frame.toml", FRAME_CONFIGS[config])
    with pytest.raises(DataError, match="units = 'mm'"):
        trialsmod.load_trials(data)
    got = trialsmod.load_trials(data, frame=frame)
    _assert_same(got, example, atol=1e-9)
    m = got.mask.copy()
    for c in ("rx", "ry", "rz"):
        np.testing.assert_array_equal(got.extra_mask[c][:, 3], False)
    assert got.extra_mask["rnx"][:, 3].all()
    m[:, 3] = False
    np.testing.assert_allclose(got.extra["rx"][m], table.x_center, atol=1e-12)  # 0.5 m along the table ...
    np.testing.assert_allclose(got.extra["ry"][m], table.y_net + 0.5, atol=1e-12)  # ... towards the robot
    np.testing.assert_allclose(got.extra["rz"][m], table.z, atol=1e-12)
    np.testing.assert_allclose(got.extra["rnx"][m], -1.0, atol=1e-12)  # recording +y is ttjax −x
    np.testing.assert_allclose(got.extra["rny"][m], 0.0, atol=1e-12)


@pytest.mark.parametrize("field", ["scale", "time_scale"])
def test_frame_scales_must_be_positive(field):
    with pytest.raises(ValueError, match=f"Frame: {field} must be a positive number, got -0.001"):
        trialsmod.Frame(**{field: -0.001})


def test_partial_racket_columns_cannot_be_transformed(tmp_path):
    path = _write(tmp_path / "racket.csv", "trial,t,x,y,z,rx,ry\n" + "".join(r[:-1] + ",0,0\n" for r in _rows(12)))
    assert set(trialsmod.load_trials(path).extra) == {"rx", "ry"}  # without a frame they pass through
    with pytest.raises(DataError, match="field 'rz': columns rx, ry, rz must come together"):
        trialsmod.load_trials(path, frame=trialsmod.Frame(scale=0.001))


def test_table_frame_follows_table_params(tmp_path):
    frame = _write(tmp_path / "frame.toml", '[table]\ncenter = [1, 2, 3]\ntoward_robot = "-y"\nheight = -0.95\n')
    table = TableParams(x_center=0.2, y_edge=-1.0, length=2.0)
    f = trialsmod.load_frame(frame, table=table)
    np.testing.assert_allclose(f.points([1, 2, 3]), [0.2, -2.0, -0.95])
    np.testing.assert_allclose(f.points([1, 1, 3]), [0.2, -1.0, -0.95])  # recording −y is towards the robot
    np.testing.assert_allclose(f.points([2, 2, 3]), [-1.0 + 0.2, -2.0, -0.95])  # so recording +x is ttjax −x


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        ('unit = "mm"\n', "unit", "unknown key"),
        ('[table]\ncentre = [0, 0, 0]\ntoward_robot = "x"\n', "table.centre", "unknown key"),
        ('units = "inch"\n', "units", "unknown unit"),
        ('units = ["mm"]\n', "units", "unknown unit"),
        ('time_units = "min"\n', "time_units", "unknown unit 'min' (use one of 's', 'ms', 'us', 'ns')"),
        ('axes = ["y", "x", "z"]\n', "axes", "reflection"),
        ('axes = ["x", "x", "z"]\n', "axes", "twice"),
        ('axes = ["x", "y", "w"]\n', "axes[2]", "axis name"),
        ("rotation = [[1, 0, 0], [0, 1, 0], [0, 1, 1]]\n", "rotation", "orthonormal"),
        ("translation = [0, 1]\n", "translation", "3 finite numbers"),
        ('axes = ["x", "y", "z"]\n[table]\ncenter = [0, 0, 0]\ntoward_robot = "x"\n', "axes", "[table]"),
        ('[table]\ncenter = [0, 0, 0]\ntoward_robot = "z"\n', "table.toward_robot", "perpendicular"),
        ("[table]\ncenter = [0, 0, 0]\n", "table.toward_robot", "missing"),
    ],
)
def test_bad_frame_config_names_file_and_key(tmp_path, text, field, words):
    path = _write(tmp_path / "frame.toml", text)
    with pytest.raises(DataError) as info:
        trialsmod.load_trials(trialsmod.example_trials_path(), frame=path)
    assert info.value.field == field and str(path) in str(info.value) and words in str(info.value)


def test_left_handed_recording(example):
    """A recording with z pointing down (left-handed axes) and its origin 1 m below the WAM base."""
    recorded = [np.stack([tr.pos[:, 0], tr.pos[:, 1], -(tr.pos[:, 2] + 1.0)], axis=-1) for tr in example]
    spec = {"axes": ["x", "y", "-z"], "translation": [0, 0, -1.0]}
    got = trialsmod.make_trials(
        [tr.t for tr in example], recorded, frame=trialsmod.frame_from_dict(spec | {"left_handed": True})
    )
    np.testing.assert_allclose(got.pos[got.mask], example.pos[example.mask], atol=1e-12)
    with pytest.raises(DataError, match="left_handed = true"):
        trialsmod.frame_from_dict(spec)


# Containers -------------------------------------------------------------------------------------------


def test_padding_is_finite_and_repeats_the_last_sample(example):
    short = int(np.argmin(example.lengths))
    m = int(example.lengths[short])
    assert m < example.max_len and example.mask.sum() == example.lengths.sum()
    for a in (example.t, example.pos):
        assert np.isfinite(a).all()
    np.testing.assert_array_equal(
        example.pos[short, m:], np.broadcast_to(example.pos[short, m - 1], (example.max_len - m, 3))
    )
    assert (np.diff(example.t, axis=1) > 0).all()  # time keeps increasing through the padding
    assert not example.mask[short, m:].any() and example.mask[short, :m].all()
    src = _with_extras(example)
    for k in src.extra:
        assert np.isfinite(src.extra[k]).all() and not src.extra_mask[k][short, m:].any()
    np.testing.assert_array_equal(src.extra["rx"][0, 3:5], src.extra["rx"][0, 2])  # gaps hold the last value


def test_trial_unpads_by_index_and_name(example):
    tr = example.trial("3")
    assert tr.name == "3" and tr.t.shape == (example.lengths[3],) and tr.pos.shape == (example.lengths[3], 3)
    np.testing.assert_array_equal(tr.pos, example.trial(3).pos)
    np.testing.assert_array_equal(example.trial(-1).t, example.trial(4).t)
    with pytest.raises(KeyError, match="no trial 'nope'"):
        example.trial("nope")


def test_split_is_deterministic_and_partitions():
    many = trialsmod.make_trials([np.arange(5.0) / 60] * 20, [np.zeros((5, 3))] * 20)
    a, b = trialsmod.split(many, 0.75, seed=3)
    a2, b2 = trialsmod.split(many, 0.75, seed=3)
    assert a.names == a2.names and b.names == b2.names
    assert a.n_trials == 15 and b.n_trials == 5 and sorted(a.names + b.names, key=int) == list(many.names)
    assert trialsmod.split(many, 0.75, seed=4)[0].names != a.names
    assert trialsmod.split(many, 0.01)[0].n_trials == 1 and trialsmod.split(many, 1.0)[1].n_trials == 0


def test_concat_repads_and_rejects_duplicate_ids(example):
    a, b = example.select([0, 1]), example.select([2, 3, 4])
    both = trialsmod.concat_trials([b, a])
    assert both.names == ("2", "3", "4", "0", "1") and both.max_len == example.max_len
    np.testing.assert_array_equal(both.trial("0").pos, example.trial(0).pos)
    with pytest.raises(ValueError, match="'0' occurs more than once"):
        trialsmod.concat_trials([a, a])


def test_trials_are_a_jax_pytree(example):
    import jax
    import jax.numpy as jnp

    jt = example.as_jax()
    assert isinstance(jt.pos, jax.Array)
    leaves = jax.tree_util.tree_leaves(jt)
    assert len(leaves) == 4  # t, pos, mask, lengths; names and source are static

    @jax.jit
    def mean_height(trials):
        return jnp.sum(jnp.where(trials.mask, trials.pos[..., 2], 0.0)) / jnp.sum(trials.mask)

    np.testing.assert_allclose(mean_height(jt), example.pos[..., 2][example.mask].mean(), rtol=1e-6)
    back = jt.to_numpy()
    assert isinstance(back.pos, np.ndarray) and back.names == example.names


def test_import_does_not_load_jax():
    code = "import sys, ttjax.data.trials as trials; trials.load_trials(trials.example_trials_path()); print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
