"""`ttjax fit` on the shipped example CSV and on bad data (in-process, so compiled programs are shared)."""

import json

from typer.testing import CliRunner

from ttjax.cli import _register, app
from ttjax.io import example_trials_path
from ttjax.params import load_params

_register()


def test_fit_example_writes_loadable_params(tmp_path):
    out = tmp_path / "fit"
    r = CliRunner().invoke(app, ["fit", str(example_trials_path()), "--model", "all", "--out", str(out)])
    assert r.exit_code == 0, r.output
    params = load_params(out / "params.toml")
    record = json.loads((out / "fit.json").read_text())
    assert record["parameters"]["ball.drag"]["estimate"] == params.ball.drag
    assert record["parameters"]["ball.racket_friction"]["free"] is False  # no racket data
    for png in ("trajectories.png", "residuals.png", "prediction_error.png"):
        assert (out / png).stat().st_size > 1000
    assert len(record["prediction_error"]["k"]) >= 3
    assert record["parameters"]["ball.gravity"]["free"] is False  # known physics unless --estimate names it
    assert len(record["spin_prior"]["mean_rad_s"]) == 3


def test_bad_data_is_a_clean_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("trial,t,x,y,z\n0,0.0,0,-4,-0.7\n0,0.1,0,-3.9,oops\n")
    r = CliRunner().invoke(app, ["fit", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert "bad.csv" in r.output and "row 3" in r.output and "Traceback" not in r.output


def test_bad_estimate_name_is_a_clean_error(tmp_path):
    r = CliRunner().invoke(
        app, ["fit", str(example_trials_path()), "--estimate", "+ball.gravty", "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 2
    assert "ball.gravty" in r.output and "Traceback" not in r.output
