"""Tests of ttjax.data.frames: frame configs (TOML), units, transforms into the ttjax frame."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from trialfiles import assert_same, csv_rows, example_csv, example_trials, num, write_text

import ttjax.data as ttdata
from ttjax.data import DataError
from ttjax.params import TableParams

example = pytest.fixture(example_trials, name="example")


def test_frame_config_declares_time_and_length_units(tmp_path, example):
    """A recording in ms and mm, with ball velocities in mm/ms (= m/s): the velocities keep their values."""
    path = example_csv(tmp_path / "ms_mm.csv", example, time_scale=1e-3, scale=1e-3)
    v = {tr.name: np.gradient(tr.pos, tr.t, axis=0) for tr in example}
    text = path.read_text().splitlines()
    rows = [row.split(",") for row in text[1:]]
    counter = dict.fromkeys(v, 0)
    for row in rows:
        k, counter[row[0]] = counter[row[0]], counter[row[0]] + 1
        row += [repr(float(c)) for c in v[row[0]][k]]
    path.write_text("\n".join([text[0] + ",vx,vy,vz"] + [",".join(r) for r in rows]) + "\n")
    with pytest.raises(DataError, match="set time_units = 'ms' in the frame config"):
        ttdata.load_trials(path)
    with pytest.raises(DataError, match="set units = 'mm' in the frame config"):
        ttdata.load_trials(path, frame=write_text(tmp_path / "ms.toml", 'time_units = "ms"\n'))
    with pytest.raises(DataError, match=r"field 't': median sample interval 1\.667e-05 s, faster than any ball"):
        ttdata.load_trials(ttdata.example_trials_path(), frame=tmp_path / "ms.toml")  # the example is in seconds
    got = ttdata.load_trials(path, frame=write_text(tmp_path / "frame.toml", 'units = "mm"\ntime_units = "ms"\n'))
    assert_same(got, example, atol=1e-12)
    for tr, ref in zip(got, example, strict=True):
        np.testing.assert_allclose(np.stack([tr.extra[c] for c in ("vx", "vy", "vz")], -1), v[ref.name], rtol=1e-12)


def _table_frame_csv(path: Path, example: ttdata.Trials, table: TableParams) -> None:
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
                writer.writerow([tr.name, num(tr.t[k]), *map(num, rec[k]), rx, 0.0, 0.0, 0.0, 1.0, 0.0])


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
    frame = write_text(tmp_path / "frame.toml", FRAME_CONFIGS[config])
    with pytest.raises(DataError, match="units = 'mm'"):
        ttdata.load_trials(data)
    got = ttdata.load_trials(data, frame=frame)
    assert_same(got, example, atol=1e-9)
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
        ttdata.Frame(**{field: -0.001})


def test_partial_racket_columns_cannot_be_transformed(tmp_path):
    path = write_text(
        tmp_path / "racket.csv", "trial,t,x,y,z,rx,ry\n" + "".join(r[:-1] + ",0,0\n" for r in csv_rows(12))
    )
    assert set(ttdata.load_trials(path).extra) == {"rx", "ry"}  # without a frame they pass through
    with pytest.raises(DataError, match="field 'rz': columns rx, ry, rz must come together"):
        ttdata.load_trials(path, frame=ttdata.Frame(scale=0.001))


def test_table_frame_follows_table_params(tmp_path):
    frame = write_text(tmp_path / "frame.toml", '[table]\ncenter = [1, 2, 3]\ntoward_robot = "-y"\nheight = -0.95\n')
    table = TableParams(x_center=0.2, y_edge=-1.0, length=2.0)
    f = ttdata.load_frame(frame, table=table)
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
    path = write_text(tmp_path / "frame.toml", text)
    with pytest.raises(DataError) as info:
        ttdata.load_trials(ttdata.example_trials_path(), frame=path)
    assert info.value.field == field and str(path) in str(info.value) and words in str(info.value)


def test_left_handed_recording(example):
    """A recording with z pointing down (left-handed axes) and its origin 1 m below the WAM base."""
    recorded = [np.stack([tr.pos[:, 0], tr.pos[:, 1], -(tr.pos[:, 2] + 1.0)], axis=-1) for tr in example]
    spec = {"axes": ["x", "y", "-z"], "translation": [0, 0, -1.0]}
    got = ttdata.make_trials(
        [tr.t for tr in example], recorded, frame=ttdata.frame_from_dict(spec | {"left_handed": True})
    )
    np.testing.assert_allclose(got.pos[got.mask], example.pos[example.mask], atol=1e-12)
    with pytest.raises(DataError, match="left_handed = true"):
        ttdata.frame_from_dict(spec)
