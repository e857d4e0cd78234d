"""Sweep configs are validated before anything runs; an interrupted sweep resumes to the same results."""

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from ttjax.sim.sweep import SweepError, load_sweep, parse_sweep, plan_chunks, read_results, run_sweep, wilson

TINY = {
    "sweep": {"name": "tiny", "trials": 3, "chunk": 2},
    "sim": {"duration": 0.3},
    "axes": {"player": ["hold"], "gun": ["left", "right"], "obs_noise": [0.0, 0.02]},
}


@pytest.mark.parametrize(
    ("patch", "key"),
    [
        ({"axes": {"colour": ["red"]}}, "axes.colour"),
        ({"sweep": {"trails": 3}}, "sweep.trails"),
        ({"sim": {"kinematc": True}}, "sim.kinematc"),
        ({"axes": {"obs_noise": [0.01, -0.02]}}, "axes.obs_noise[1]"),
        ({"axes": {"gun": ["left", "middle"]}}, "axes.gun[1]"),
        ({"axes": {"player": ["nobody"]}}, "axes.player[0]"),
        ({"axes": {"dropout_prob": [1.5]}}, "axes.dropout_prob[0]"),
        ({"axes": {"latency": [0.05]}}, "axes.latency"),
        ({"sweep": {"trials": 0}}, "sweep.trials"),
        ({"sim": {"duration": -1.0}}, "sim.duration"),
        ({"params": {"sim": {"ball": {"table_restitution": 1.5}}}}, "ball.table_restitution"),
    ],
)
def test_invalid_config_names_key(patch, key):
    data = {k: dict(v) for k, v in TINY.items()}
    for section, values in patch.items():
        data.setdefault(section, {}).update(values)
    with pytest.raises(SweepError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_sweep(data)


def test_cli_rejects_bad_config_before_running(tmp_path):
    from ttjax.cli import _register, app

    _register()
    bad = tmp_path / "bad.toml"
    bad.write_text('[axes]\nplayer = ["hold"]\nspeed = [1.0]\n')
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["sweep", str(bad), "--out", str(out)])
    assert r.exit_code == 2
    assert "axes.speed" in r.output
    assert not out.exists()


def test_default_and_published_configs_validate():
    from pathlib import Path

    cfg = load_sweep(None)
    assert cfg.conditions
    for path in sorted((Path(__file__).parents[1] / "sweeps").glob("*.toml")):
        assert load_sweep(path).conditions, path


def test_wilson_interval_contains_rate():
    lo, hi = wilson(37, 50)
    assert lo < 37 / 50 < hi and 0 < lo and hi < 1
    assert wilson(0, 10)[0] == 0.0
    for n in (27, 30, 50):  # all returned: the upper bound is exactly 1, not 1 - 1e-16
        assert wilson(n, n)[1] == 1.0


def test_resume_after_kill_matches_uninterrupted(tmp_path):
    cfg = parse_sweep(TINY)
    n_chunks = len(plan_chunks(cfg))
    assert n_chunks == 6  # 4 conditions x 3 trials in chunks of 2
    cache: dict = {}  # one compiled simulator for the three runs
    full = run_sweep(cfg, tmp_path / "full", progress=False, plots=False, cache=cache)
    part = tmp_path / "part"
    run_sweep(cfg, part, progress=False, plots=False, stop_after=2, cache=cache)
    assert len(json.loads((part / "manifest.json").read_text())["done"]) == 2
    assert not (part / "summary.csv").exists()
    # A half-written chunk left behind by the kill must not count.
    (part / ".chunk-00002.parquet.tmp-1").write_bytes(b"garbage")
    run_sweep(cfg, part, progress=False, plots=False, cache=cache)
    a, b = read_results(full).to_pydict(), read_results(part).to_pydict()
    assert len(a["trial"]) == 12 == len(set(zip(a["condition"], a["trial"], strict=True)))
    assert a.keys() == b.keys()
    for k in a:
        assert [str(x) for x in a[k]] == [str(x) for x in b[k]], k
    assert (part / "summary.csv").read_text() == (full / "summary.csv").read_text()
    assert len(list(part.glob("chunk-*.parquet"))) == n_chunks
    assert pq.read_table(part / "chunk-00000.parquet").num_rows == 2


def test_other_config_in_same_folder_is_refused(tmp_path):
    cfg = parse_sweep(TINY)
    run_sweep(cfg, tmp_path, progress=False, plots=False, stop_after=0)
    other = parse_sweep({**TINY, "sweep": {"name": "tiny", "trials": 4, "chunk": 2}})
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(other, tmp_path, progress=False, plots=False)


def test_opposite_posture_and_vhp_planes_and_rates():
    """posture = "opposite" follows the gun ([K18] Fig. 9a); "vhp@Y" players are accepted; the re-planning
    rate is a per-trial condition, not a separate compiled program."""
    import numpy as np

    from ttjax.sim import INIT_POSTURES
    from ttjax.sim.sweep import _conditions_for

    data = {
        "sweep": {"name": "opp", "trials": 2, "chunk": 8},
        "axes": {"player": ["vhp@-0.6"], "gun": ["left", "right"], "posture": ["opposite"], "replan_rate": [0.0, 50.0]},
    }
    cfg = parse_sweep(data)
    assert len(plan_chunks(cfg)) == 1  # 4 conditions x 2 trials in one chunk: rates do not split chunks
    for cond in cfg.conditions:
        c = _conditions_for(cfg, cond, np.float64)
        expected = INIT_POSTURES["right" if cond["gun"] == "left" else "left"]
        np.testing.assert_allclose(np.asarray(c.q_init), expected)
        assert float(c.replan_rate) == cond["replan_rate"]
    with pytest.raises(SweepError, match=r"axes.player\[0\]"):
        parse_sweep({**data, "axes": {**data["axes"], "player": ["vhp@0.5"]}})
