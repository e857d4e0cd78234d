"""`ttjax fit` on the shipped example CSV and on bad data (in-process, so compiled programs are shared)."""

import json

import numpy as np
import pytest
import scipy.io
from typer.testing import CliRunner

from ttjax.cli import app, register_commands
from ttjax.data import example_trials_path, load_trials, make_trials, save_trials
from ttjax.params import load_params

register_commands()

# Base values away from the example's truth, so a fit that leaves them in place fails the test.
_BASE = {"ball.drag": 0.25, "ball.table_friction": 0.2, "ball.table_restitution": 0.75, "table.z": -0.88}


def test_fit_example_recovers_the_generators_parameters(tmp_path, example_generator):
    base = tmp_path / "base.toml"
    base.write_text("[ball]\ndrag = 0.25\ntable_friction = 0.2\ntable_restitution = 0.75\n[table]\nz = -0.88\n")
    out = tmp_path / "fit"
    r = CliRunner().invoke(
        app, ["fit", str(example_trials_path()), "--model", "all", "--params", str(base), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    params = load_params(out / "params.toml")
    record = json.loads((out / "fit.json").read_text())
    fitted = record["parameters"]
    assert fitted["ball.drag"]["estimate"] == params.ball.drag
    truth = {  # how tests/data/make_example_trials.py made the data
        "ball.drag": example_generator.BallParams().drag,
        "ball.table_restitution": -example_generator.REBOUND[2],
        "table.z": example_generator.TableParams().z,
    }
    for name, base_value in _BASE.items():
        p = fitted[name]
        assert p["free"] and p["base"] == base_value and not p["flags"], p
        assert p["withheld"] is None and p["written"] == p["estimate"] and p["stderr_cluster"] > 0, p
        assert abs(p["estimate"] - base_value) > 10 * p["stderr"], f"{name} stayed at its base value"
        if name in truth:
            assert abs(p["estimate"] - truth[name]) < 4 * p["stderr"], (name, p, truth[name])
    assert record["sigma_m"] == pytest.approx(example_generator.NOISE, rel=0.1)  # residuals are the noise
    assert fitted["ball.racket_friction"]["free"] is False  # no racket data
    for png in ("trajectories.png", "residuals.png", "prediction_error.png"):
        assert (out / png).stat().st_size > 1000
    errors = record["prediction_error"]
    assert len(errors["k"]) >= 3 and np.all(np.array(errors["fitted_m"]) < np.array(errors["base_m"]))
    assert fitted["ball.gravity"]["free"] is False  # known physics unless --estimate names it
    assert len(record["spin_prior"]["mean_rad_s"]) == 3
    from ttjax.estimation.filter_file import load_filter  # the [filter] section: the EKF's noise and spin prior

    cfg = load_filter(out / "params.toml")
    assert cfg.obs_noise == pytest.approx(tuple(record["noise_m"]))
    assert cfg.spin_prior == pytest.approx(tuple(record["spin_prior"]["mean_rad_s"]))
    # Outliers are recorded samples (the example's shorter trials have up to 6 padding samples; no outliers).
    assert len(record["trials"]["outliers"]) == 5 and max(record["trials"]["outliers"]) <= 1
    assert record["geometry"][0]["warnings"] == [] and record["geometry"][0]["n_bounces"] == 5
    assert "data: " in r.output and "5 bounces at z = -0.890 m" in r.output


def test_se_column_never_says_fixed_for_a_free_parameter():
    from ttjax.cli.fit import se_text

    assert se_text(False, float("nan")) == "fixed"
    assert se_text(True, float("nan")) == "n/a"  # free, no finite SE: the note says why (withheld)
    assert se_text(True, 0.00123) == "0.0012"


def _clean_error(r, *words: str) -> str:
    """Exit code 2, and the error is one line holding ``words``, without a traceback; returns that line."""
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    line = next(line for line in r.output.splitlines() if line.startswith("error: "))
    for w in words:
        assert w in line, r.output
    return line


def test_bad_data_is_a_clean_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("trial,t,x,y,z\n0,0.0,0,-4,-0.7\n0,0.1,0,-3.9,oops\n")
    r = CliRunner().invoke(app, ["fit", str(bad), "--out", str(tmp_path / "o")])
    assert _clean_error(r, "bad.csv", "row 3", "field 'z'", "not a number: 'oops'")


def test_bad_estimate_name_is_a_clean_error(tmp_path):
    r = CliRunner().invoke(
        app, ["fit", str(example_trials_path()), "--estimate", "+ball.gravty", "--out", str(tmp_path / "o")]
    )
    assert _clean_error(r, "ball.gravty")


def _milliseconds(path, note: bool = False):
    """The example with times in milliseconds (and a text column)."""
    lines = example_trials_path().read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    text = [lines[0] + (",note" if note else "")]
    text += [",".join([r[0], repr(1000 * float(r[1])), *r[2:]] + (["a note"] if note else [])) for r in rows]
    path.write_text("\n".join(text) + "\n")
    return path


def test_milliseconds_are_a_clean_error_with_the_fix(tmp_path):
    """Before, this fit exited 0 with every parameter at its base value."""
    data = _milliseconds(tmp_path / "ms.csv", note=True)
    r = CliRunner().invoke(app, ["fit", str(data), "--out", str(tmp_path / "o")])
    assert _clean_error(r, "ms.csv", "field 't'", "times look like milliseconds", "set time_units = 'ms'")
    assert "warning: " + f"{data}: column 'note' is not numeric (row 2: 'a note'); ignored" in r.output.splitlines()


def test_mat_variable_names_are_an_option(tmp_path):
    example = load_trials(example_trials_path())
    tt, bb = np.empty(example.n_trials, dtype=object), np.empty(example.n_trials, dtype=object)  # cell arrays
    for i, tr in enumerate(example):
        tt[i], bb[i] = 1000 * tr.t[:, None], tr.pos
    mat = tmp_path / "run.mat"
    scipy.io.savemat(mat, {"tt": tt, "bb": bb})
    run = lambda *extra: CliRunner().invoke(app, ["fit", str(mat), *extra, "--out", str(tmp_path / "o")])
    assert _clean_error(run(), "run.mat", "no variable 'time' (variables: tt, bb)", "--mat-vars TIME,BALL")
    assert _clean_error(run("--mat-vars", "tt,bb"), "run.mat", "times look like milliseconds")  # tt and bb were read
    assert _clean_error(run("--mat-vars", "tt"), "--mat-vars: expected two names TIME,BALL, got 'tt'")


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[ball]\ndrag = 1e308\n", "ball.drag: must lie in [0, 10] 1/m, got 1e+308"),
        ("[wam]\nqd_max = [0, 0, 0, 0, 0, 0, 0]\n", "wam.qd_max[0]: must lie in (0, 100] rad/s, got 0"),
        ("[wam]\nqd_max = 0\n", "wam.qd_max: expected a list of 7 numbers"),
        ("[ball]\ngravity = 9.81\n", "ball.gravity: must lie in [-100, 0) m/s², got 9.81"),
    ],
)
def test_impossible_parameters_are_a_clean_error(tmp_path, text, words):
    base = tmp_path / "base.toml"
    base.write_text(text)
    r = CliRunner().invoke(app, ["fit", str(example_trials_path()), "--params", str(base), "--out", str(tmp_path)])
    assert _clean_error(r, "base.toml", words)


def test_frame_config_errors_keep_their_brackets(tmp_path):
    frame = tmp_path / "frame.toml"
    frame.write_text('axes = ["x", "y", "z"]\n[table]\ncenter = [0, 0, 0]\ntoward_robot = "x"\n')
    r = CliRunner().invoke(app, ["fit", str(example_trials_path()), "--config", str(frame), "--out", str(tmp_path)])
    assert _clean_error(r, "frame.toml", "field 'axes': cannot be combined with [table]")


def test_a_wrong_frame_is_a_warning_before_the_fit(tmp_path):
    """A frame config that puts the table 0.3 m too high once fitted silently; the warnings come before the
    fit (here stopped by a bad --model, so nothing compiles)."""
    frame = tmp_path / "frame.toml"
    frame.write_text("translation = [0.0, 0.0, 0.3]\n")
    r = CliRunner().invoke(app, ["fit", str(example_trials_path()), "--frame", str(frame), "--model", "no"])
    lines = r.output.splitlines()
    assert r.exit_code == 2 and lines[-1].startswith("error: --model")
    warning = next(line for line in lines if line.startswith("warning: "))
    assert "example_trials.csv: bounces (median of 5) at z = -0.590 m, 0.300 m above the table-top plane" in warning


def test_a_table_frame_places_the_table_of_the_base_params(tmp_path):
    """A frame given by its [table] (a table-centred lab frame, no height) maps the recorded table onto the
    table of --params (here 0.15 m higher than the default): the loader is given that table, so the bounces
    land on it and the geometry check is quiet. Stopped before the fit by a bad --model (nothing compiles)."""
    example = load_trials(example_trials_path())
    centre = np.array([0.0, -1.15 - 0.5 * 2.76, -0.91])  # the default table's top centre, where the example bounces
    to_lab = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # lab x: towards the robot
    lab = make_trials([tr.t for tr in example], [(tr.pos - centre) @ to_lab.T for tr in example], names=example.names)
    data = save_trials(lab, tmp_path / "lab.csv")
    frame = tmp_path / "frame.toml"
    frame.write_text('[table]\ncenter = [0.0, 0.0, 0.0]\ntoward_robot = "x"\nup = "z"\n')
    base = tmp_path / "base.toml"
    base.write_text("[table]\nz = -0.76\n")
    r = CliRunner().invoke(app, ["fit", str(data), "--frame", str(frame), "--params", str(base), "--model", "no"])
    lines = r.output.splitlines()
    assert r.exit_code == 2 and lines[-1].startswith("error: --model"), r.output
    assert not [line for line in lines if line.startswith("warning: ")], r.output
    assert "5 bounces at z = -0.740 m (table plane -0.740 m)" in r.output, r.output
