"""Tests of ttjax.data.files and ttjax.data.formats: loaders and round trips, CSV dialects, validation errors."""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from trialfiles import HEADER, assert_same, csv_rows, example_csv, example_trials, num, with_extras, write_text

import ttjax.data as ttdata
from ttjax.data import DataError

example = pytest.fixture(example_trials, name="example")

# Round trips ------------------------------------------------------------------------------------------


def test_csv_with_extra_columns_round_trips(tmp_path, example):
    src = with_extras(example)
    path = tmp_path / "trials.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["TRIAL", "t", "x", "y", "z", "rx", "q1"])  # header case does not matter
        for tr in src:
            for k in range(len(tr.t)):
                rx = num(tr.extra["rx"][k]) if tr.extra_mask["rx"][k] else ""
                q1 = num(tr.extra["q1"][k]) if tr.extra_mask["q1"][k] else "nan"
                writer.writerow([tr.name, num(tr.t[k]), *map(num, tr.pos[k]), rx, q1])
    got = ttdata.load_trials(path)
    assert_same(got, example, atol=0)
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
    got = ttdata.load_trials(tmp_path / "trials.npz")
    assert_same(got, example, atol=0)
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
    assert_same(ttdata.load_trials(path), example, atol=0)
    scipy.io.savemat(path, {"tt": cells([tr.t for tr in example]), "bb": cells([tr.pos for tr in example])})
    assert_same(ttdata.load_trials(path, variables=("tt", "bb")), example, atol=0)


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
    assert_same(ttdata.load_trials(path), example, atol=0)


def test_hdf5_round_trip(tmp_path, example):
    path = tmp_path / "trials.h5"
    with h5py.File(path, "w", track_order=True) as f:
        for tr in example:
            g = f.create_group(f"shot{tr.name}")
            g["t"], g["pos"], g["q3"] = tr.t, tr.pos, np.zeros(len(tr.t))
    got = ttdata.load_trials(path)
    assert got.names == tuple(f"shot{n}" for n in example.names)
    np.testing.assert_array_equal(got.pos, example.pos)
    np.testing.assert_array_equal(got.t, example.t)
    assert got.extra_mask["q3"].sum() == example.lengths.sum()


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".h5"])
def test_save_trials_round_trips(tmp_path, example, suffix):
    src = example if suffix == ".mat" else with_extras(example)
    got = ttdata.load_trials(ttdata.save_trials(src, tmp_path / f"out{suffix}"))
    assert_same(got, src, atol=0)
    for k in src.extra if suffix != ".mat" else ():
        np.testing.assert_array_equal(got.extra_mask[k], src.extra_mask[k])
        np.testing.assert_array_equal(got.extra[k], src.extra[k])


# Recorded data ----------------------------------------------------------------------------------------


def test_shared_bounce_csv_and_mat_agree(shared_data):
    from_csv = ttdata.load_trials(shared_data / "mpi2016_bounce_train.csv")
    from_mat = ttdata.load_trials(shared_data / "mpi2016_bounce_train.mat")
    assert from_csv.n_trials == from_mat.n_trials == 25
    assert from_csv.lengths.sum() == 1577
    assert_same(from_csv, from_mat, atol=5.1e-5)  # the CSV keeps 0.1 mm
    assert -1.0 < from_csv.pos[..., 2][from_csv.mask].min() < -0.85  # bottoms out near the table top


def test_shared_flight_csv_and_load_many(shared_data):
    flight = ttdata.load_trials(shared_data / "mpi2016_flight_train.csv")
    assert flight.n_trials == 10 and flight.lengths.sum() == 375
    both = ttdata.load_many([shared_data / "mpi2016_bounce_train.csv", shared_data / "mpi2016_flight_train.csv"])
    assert both.n_trials == 35 and len(set(both.names)) == 35
    assert both.names[0] == "mpi2016_bounce_train/0" and both.names[-1] == "mpi2016_flight_train/9"
    np.testing.assert_array_equal(both.trial("mpi2016_flight_train/3").pos, flight.trial(3).pos)


# Validation -------------------------------------------------------------------------------------------
CSV_CASES = {
    # name: (file text, expected trial, row, field, words in the message)
    "missing column": ("trial,t,x,y\n" + "a,0,1,2\n", None, 1, "z", "missing column"),
    "non-numeric": (
        HEADER + "".join(csv_rows(2)) + "a,0.05,0.1,abc,-0.5\n" + "".join(csv_rows(12, t0=1)),
        "a",
        4,
        "y",
        "not a number",
    ),
    "nan": (
        HEADER + "".join(csv_rows(5)) + "a,0.1,nan,-2.6,-0.5\n" + "".join(csv_rows(12, t0=1)),
        "a",
        7,
        "x",
        "not finite",
    ),
    "inf": (
        HEADER + "".join(csv_rows(12, "b")) + "".join(csv_rows(4)) + "a,0.1,0.1,-2.6,inf\n",
        "a",
        18,
        "z",
        "not finite",
    ),
    "empty cell": (
        HEADER + "".join(csv_rows(3)) + "a,,0.1,-2.6,-0.5\n" + "".join(csv_rows(12, t0=1)),
        "a",
        5,
        "t",
        "missing value",
    ),
    "repeated time": (HEADER + "".join(csv_rows(12)) + "a,0.183333,0.1,-2.2,-0.5\n", "a", 14, "t", "not increasing"),
    "time not increasing": (
        HEADER + "".join(csv_rows(6)) + "a,0.05,0.1,-2.5,-0.5\n" + "".join(csv_rows(12, t0=1)),
        "a",
        8,
        "t",
        "not increasing",
    ),
    "too few points": (
        HEADER + "".join(csv_rows(12, "a")) + "".join(csv_rows(5, "b")),
        "b",
        14,
        None,
        "min_points",
    ),
    "not contiguous": (
        HEADER + "".join(csv_rows(12, "a")) + "".join(csv_rows(12, "b")) + "".join(csv_rows(12, "a", 5)),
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
        HEADER.replace(",", ";") + "".join(csv_rows(3)).replace(",", ";") + "a;0,05;0,1;0,1,5;-0,5\n",
        "a",
        5,
        "y",
        "not a number: '0,1,5'",
    ),
    "wrong field count": (
        HEADER + "".join(csv_rows(3)) + "a,0.06,0.1,-2.7\n",
        "a",
        5,
        None,
        "expected 5 fields",
    ),
    "comments keep line numbers": (
        "# recorded 2016\n\n" + HEADER + "".join(csv_rows(4)) + "a,0.07,0.1,-2.7,x\n",
        "a",
        8,
        "z",
        "not a number",
    ),
    "empty file": ("", None, None, None, "empty file"),
    "header only": (HEADER, None, 1, None, "no data rows"),
    "no header": ("".join(csv_rows(12)).replace("a,", "1,"), None, 1, None, "no header"),
}


@pytest.mark.parametrize("case", list(CSV_CASES))
def test_malformed_csv_raises_data_error_naming_the_place(tmp_path, case):
    text, trial, row, field, words = CSV_CASES[case]
    path = write_text(tmp_path / "bad.csv", text)
    with pytest.raises(DataError) as info:
        ttdata.load_trials(path)
    e = info.value
    assert (e.file, e.trial, e.row, e.field) == (str(path), trial, row, field)
    message = str(e)
    assert str(path) in message and words in message
    assert trial is None or f"trial {trial!r}" in message
    assert row is None or f"row {row}" in message
    assert field is None or f"field {field!r}" in message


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
    path = example_csv(tmp_path / "sheet.csv", example, delimiter=delimiter, decimal=decimal, encoding=encoding)
    assert_same(ttdata.load_trials(path), example, atol=0)


def test_text_columns_are_ignored_with_a_warning(tmp_path, example):
    path = example_csv(tmp_path / "notes.csv", example, extra={"note": "bad throw", "rx": "0.5"})
    lines = path.read_text().splitlines()
    lines[3] = lines[3].replace("bad throw", "")  # an empty cell is fine in a text column, too
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=r"notes\.csv: column 'note' is not numeric \(row 2: 'bad throw'\); ignored"):
        got = ttdata.load_trials(path)
    assert_same(got, example, atol=0)
    assert list(got.extra) == ["rx"] and got.extra_mask["rx"][got.mask].all()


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
        ttdata.load_trials(path)
    e = info.value
    assert (e.file, e.trial, e.row, e.field) == (str(path), trial, row, field)
    assert str(path) in str(e) and words in str(e)


@pytest.mark.parametrize("name", ["empty.npz", "empty.mat", "empty.h5", "trials.txt", "missing.csv"])
def test_unreadable_files_raise_data_error(tmp_path, name):
    path = tmp_path / name
    if not name.startswith("missing"):
        path.write_bytes(b"")
    with pytest.raises(DataError, match=str(path)):
        ttdata.load_trials(path)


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
        ttdata.load_trials(path)
    assert (info.value.file, info.value.row) == (str(path), row) and words in str(info.value)
