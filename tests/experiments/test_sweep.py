"""Sweep configs are validated before anything runs; an interrupted sweep resumes to the same results; the
output folder is checked, locked and written atomically; balls follow the trial index."""

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from ttjax.experiments import (
    SweepError,
    chunk_inputs,
    condition_labels,
    folder_lock,
    landing_figure,
    load_sweep,
    parse_sweep,
    plan_chunks,
    read_results,
    run_sweep,
    summarize,
    wilson,
)

TINY = {
    "sweep": {"name": "tiny", "trials": 3, "chunk": 2},
    "sim": {"duration": 0.3},
    "axes": {"player": ["hold"], "gun": ["left", "right"], "obs_noise": [0.0, 0.02]},
    # not part of the fingerprint: TINY_TOML resumes the same folder
    "published": {"source": "a paper", "figures": [{"where": {"obs_noise": 0.0}, "hit": 2, "returned": 1, "of": 4}]},
}
TINY_TOML = """[sweep]
name = "tiny"
trials = 3
chunk = 2

[sim]
duration = 0.3

[axes]
player = ["hold"]
gun = ["left", "right"]
obs_noise = [0.0, 0.02]
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The TINY sweep run once (with its progress output captured) and the cache of its compiled simulator,
    shared by the end-to-end tests of this file (one compile of the kinematic 'hold' loop)."""
    cache: dict = {}
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        full = run_sweep(parse_sweep(TINY), tmp_path_factory.mktemp("full"), progress=True, plots=True, cache=cache)
    return {"out": full, "cache": cache, "log": buf.getvalue()}


def _cli():
    from ttjax.cli import app, register_commands

    register_commands()
    return app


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
        # sizes that would run out of memory or for ever
        ({"sim": {"duration": 1e9}}, "sim.duration"),
        ({"sim": {"dt": 1e-9}}, "sim.dt"),
        ({"sim": {"n_obs_start": 10**9}}, "sim.n_obs_start"),
        ({"sweep": {"chunk": 10**9}}, "sweep.chunk"),
        ({"sweep": {"trials": 10**9}}, "sweep.trials"),
        ({"sweep": {"mode": "random", "samples": 10**9}}, "sweep.samples"),
        (
            {"axes": {"obs_noise": [0.001 * i for i in range(400)], "topspin": [float(i) for i in range(400)]}},
            "axes: the grid",
        ),
    ],
)
def test_invalid_config_names_key(patch, key):
    data = {k: dict(v) for k, v in TINY.items()}
    for section, values in patch.items():
        data.setdefault(section, {}).update(values)
    with pytest.raises(SweepError, match=key.replace("[", r"\[").replace("]", r"\]")) as e:
        parse_sweep(data)
    assert "\n" not in str(e.value)


def test_cli_rejects_bad_config_before_running(tmp_path):
    from ttjax.cli import app, register_commands

    register_commands()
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
    for path in sorted((Path(__file__).parents[2] / "sweeps").glob("*.toml")):
        assert load_sweep(path).conditions, path


@pytest.mark.parametrize(("k", "n"), [(37, 50), (1, 3), (156, 200), (0, 10), (10, 10)])
def test_wilson_is_the_95_percent_score_interval(k, n):
    from scipy.stats import binomtest

    ref = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert wilson(k, n) == pytest.approx((ref.low, ref.high), rel=1e-12, abs=1e-15)


def test_wilson_interval_contains_rate():
    lo, hi = wilson(37, 50)
    assert lo < 37 / 50 < hi and 0 < lo and hi < 1
    assert wilson(0, 10)[0] == 0.0
    for n in (27, 30, 50):  # all returned: the upper bound is exactly 1, not 1 - 1e-16
        assert wilson(n, n)[1] == 1.0


def test_resume_after_kill_matches_uninterrupted(tmp_path, tiny):
    cfg = parse_sweep(TINY)
    n_chunks = len(plan_chunks(cfg))
    assert n_chunks == 6  # 4 conditions x 3 trials in chunks of 2
    cache = tiny["cache"]  # one compiled simulator for all runs
    full = tiny["out"]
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

    from ttjax.experiments.chunks import conditions_for
    from ttjax.sim import INIT_POSTURES

    data = {
        "sweep": {"name": "opp", "trials": 2, "chunk": 8},
        "axes": {"player": ["vhp@-0.6"], "gun": ["left", "right"], "posture": ["opposite"], "replan_rate": [0.0, 50.0]},
    }
    cfg = parse_sweep(data)
    assert len(plan_chunks(cfg)) == 1  # 4 conditions x 2 trials in one chunk: rates do not split chunks
    for cond in cfg.conditions:
        c = conditions_for(cfg, cond, np.float64)
        expected = INIT_POSTURES["right" if cond["gun"] == "left" else "left"]
        np.testing.assert_allclose(np.asarray(c.q_init), expected)
        assert float(c.replan_rate) == cond["replan_rate"]
    with pytest.raises(SweepError, match=r"axes.player\[0\]"):
        parse_sweep({**data, "axes": {**data["axes"], "player": ["vhp@0.5"]}})


def test_chunks_hold_only_the_trials_asked():
    """A chunk simulates at most the trials left in its group (``--trials 2`` with a huge chunk runs 2 per
    condition, not a padded chunk), a group compiles once (one batch size), and every trial runs once."""
    import numpy as np

    small = parse_sweep({**TINY, "sweep": {"name": "t", "trials": 2, "chunk": 200}})
    (ch,) = plan_chunks(small)  # one static group: 4 conditions x 2 trials
    assert ch["batch"] == len(ch["items"]) == 8
    keys, conds = chunk_inputs(small, ch, np.float64)
    assert keys.shape[0] == 8 and conds.obs_noise.shape == (8,)
    for trials, chunk in ((13, 5), (3, 2), (10, 4), (7, 7)):
        cfg = parse_sweep(
            {**TINY, "sweep": {"name": "t", "trials": trials, "chunk": chunk}, "axes": {"player": ["hold"]}}
        )
        chunks = plan_chunks(cfg)
        batches = {c["batch"] for c in chunks}
        assert len(batches) == 1 and max(batches) <= chunk
        items = [it for c in chunks for it in c["items"]]
        assert sorted(items) == [(0, i) for i in range(trials)]
        assert len(chunks) * batches.pop() - trials < len(chunks)  # padding: fewer trials than chunks


def test_trial_index_sets_the_ball():
    """Trials of different indices get different balls; a trial index gets the same key whatever its chunk,
    its place in the chunk or the chunk size."""
    import numpy as np

    def keys_by_trial(chunk):
        cfg = parse_sweep({**TINY, "sweep": {"name": "t", "trials": 5, "chunk": chunk}})
        out = {}
        for ch in plan_chunks(cfg):
            keys, _ = chunk_inputs(cfg, ch, np.float64)
            for (c, i), key in zip(ch["items"], np.asarray(keys), strict=False):
                out[c, i] = tuple(key)
        return out

    from ttjax.sim import trial_keys

    a, b = keys_by_trial(2), keys_by_trial(7)
    assert a == b
    assert [a[3, i] for i in range(5)] == [tuple(k) for k in np.asarray(trial_keys(0, 5))]
    assert len({a[0, i] for i in range(5)}) == 5
    assert all(a[c, i] == a[0, i] for c in range(4) for i in range(5))  # same seed: common random numbers


def test_sweep_balls_follow_trial_index_across_runs(tmp_path, tiny):
    """End to end: each trial index is its own ball, the same in every condition of a seed (common random
    numbers) wherever it sits in the chunks, and the same in a run chunked differently (fewer trials)."""
    full = read_results(tiny["out"]).to_pydict()
    other = run_sweep(
        parse_sweep({**TINY, "sweep": {"name": "tiny", "trials": 2, "chunk": 2}}),
        tmp_path,
        progress=False,
        plots=False,
        cache=tiny["cache"],
    )
    two = read_results(other).to_pydict()
    ball = lambda t, j: tuple(t[f"init_{q}_{ax}"][j] for q in ("pos", "vel") for ax in "xyz")
    by = lambda t: {(t["condition"][j], t["trial"][j]): ball(t, j) for j in range(len(t["trial"]))}
    b_full, b_two = by(full), by(two)
    assert len(set(b_full.values())) == 6  # 3 trials x 2 gun sides: all different balls
    for c in range(4):
        assert len({b_full[c, i] for i in range(3)}) == 3
    # obs_noise is the inner axis: conditions 0/1 (left) and 2/3 (right) share their balls
    assert all(b_full[0, i] == b_full[1, i] and b_full[2, i] == b_full[3, i] for i in range(3))
    assert b_two == {k: v for k, v in b_full.items() if k[1] < 2}


def test_progress_counts_trials_and_announces_compile(tiny):
    log = tiny["log"]
    assert log.count("compiling the simulator") == 1 and "'hold'" in log
    assert "12/12 trials" in log and "ETA" in log


def test_labels_name_varying_axes_with_defaults():
    cfg = parse_sweep({**TINY, "axes": {**TINY["axes"], "topspin": [100.0]}})
    labels = condition_labels(cfg.conditions)
    assert labels == [
        "gun=left, obs_noise=0",
        "gun=left, obs_noise=0.02",
        "gun=right, obs_noise=0",
        "gun=right, obs_noise=0.02",
    ]
    assert condition_labels(parse_sweep({"axes": {"player": ["hold"]}}).conditions) == ["all"]


def test_landing_plot_has_a_panel_per_condition(tiny):
    fig = landing_figure(read_results(tiny["out"]))
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == condition_labels(parse_sweep(TINY).conditions)
    assert (tiny["out"] / "landing_points.png").stat().st_size > 0


def test_cli_prints_a_table(tmp_path, tiny):
    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    (tmp_path / "tiny.toml").write_text(TINY_TOML)
    r = CliRunner().invoke(
        _cli(), ["sweep", str(tmp_path / "tiny.toml"), "--out", str(out), "--no-plots"], env={"COLUMNS": "200"}
    )
    assert r.exit_code == 0, r.output
    assert "return rate (95 % CI)" in r.output and "gun=right, obs_noise=0.02" in r.output
    assert "condition,player,label" not in r.output  # no raw CSV
    import re

    assert not re.search(r"\d\.\d{6,}", r.output)  # no 16-digit floats


def test_summary_is_written_atomically(tmp_path, tiny, monkeypatch):
    import csv

    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    before = (out / "summary.csv").read_text()

    def crash(self, rows):
        raise RuntimeError("disk full")

    monkeypatch.setattr(csv.DictWriter, "writerows", crash)
    with pytest.raises(RuntimeError):
        summarize(out, plots=False)
    assert (out / "summary.csv").read_text() == before


def _one_line_cli_error(args, *fragments):
    r = CliRunner().invoke(_cli(), ["sweep", *args])
    assert r.exit_code == 2, r.output
    assert r.output.count("\n") == 1 and "Traceback" not in r.output, r.output
    for f in fragments:
        assert f in r.output, r.output


def test_out_that_is_a_file_or_holds_a_corrupt_manifest_is_refused(tmp_path):
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY_TOML)
    cfg = parse_sweep(TINY)
    afile = tmp_path / "results.txt"
    afile.write_text("not a folder")
    with pytest.raises(SweepError, match="not a folder"):
        run_sweep(cfg, afile, progress=False)
    _one_line_cli_error([str(cfg_path), "--out", str(afile)], str(afile), "not a folder")
    _one_line_cli_error([str(cfg_path), "--out", str(afile / "sub")], "is a file")
    for text in ("{not json", "[1, 2]", '{"done": {"0": {"file": "../../etc/passwd"}}}'):
        bad = tmp_path / f"bad{len(text)}"
        bad.mkdir()
        (bad / "manifest.json").write_text(text)
        with pytest.raises(SweepError, match="manifest"):
            run_sweep(cfg, bad, progress=False)
        _one_line_cli_error([str(cfg_path), "--out", str(bad)], "manifest.json")
    with pytest.raises(SweepError, match="no manifest"):
        read_results(tmp_path)


def test_corrupt_chunk_file_gives_a_named_error(tmp_path, tiny):
    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    (out / "chunk-00003.parquet").write_bytes(b"garbage")
    with pytest.raises(SweepError, match="chunk-00003.parquet: unreadable chunk"):
        read_results(out)


_HOLD = """import fcntl, os, sys
f = open(sys.argv[1], "a+")
fcntl.flock(f, fcntl.LOCK_EX)
f.write(f"{os.getpid()}\\n"); f.flush()
print("locked", flush=True)
sys.stdin.read()
"""


def test_second_run_into_a_folder_in_use_is_refused(tmp_path):
    cfg = parse_sweep(TINY)
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(tmp_path / ".lock")], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(SweepError, match=f"in use by pid {holder.pid}"):
            run_sweep(cfg, tmp_path, progress=False, stop_after=0)
        cfg_path = tmp_path.parent / f"{tmp_path.name}.toml"
        cfg_path.write_text(TINY_TOML)
        _one_line_cli_error([str(cfg_path), "--out", str(tmp_path)], f"in use by pid {holder.pid}")
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    assert not (tmp_path / "manifest.json").exists()  # nothing was done while it was held
    run_sweep(cfg, tmp_path, progress=False, stop_after=0)  # the holder exited: its lock is gone


def test_stale_lock_of_a_dead_run_is_taken_over(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    (tmp_path / ".lock").write_text(f"{pid}\n")
    cfg = parse_sweep(TINY)
    run_sweep(cfg, tmp_path, progress=False, stop_after=0)
    assert (tmp_path / "manifest.json").exists()
    with folder_lock(tmp_path):
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())


def test_static_groups_run_concurrently_as_one_at_a_time(tmp_path, tiny, monkeypatch):
    """On the CPU each static group (player x estimator) runs on its own worker; the results and the manifest
    are those of a run one group at a time. (Both groups run the TINY sweep's compiled simulator: this tests
    the runner, not the estimators.)"""
    import threading

    from ttjax.experiments import runner
    from ttjax.sim import loop

    compiled = next(iter(tiny["cache"]["simulators"].values()))[0]
    threads: set = set()

    def make_simulator(scfg, env=None, record=False):
        def simulate(keys, conds):
            threads.add(threading.get_ident())
            return compiled(keys, conds)

        return simulate

    monkeypatch.setattr(loop, "make_simulator", make_simulator)
    monkeypatch.setattr(runner, "parallel_groups", lambda: 2)
    cfg = parse_sweep({**TINY, "axes": {**TINY["axes"], "estimator": ["true", "ekf"]}})
    assert len({tuple(ch["static"].values()) for ch in plan_chunks(cfg)}) == 2
    par = run_sweep(cfg, tmp_path / "par", progress=False, plots=False)
    assert len(threads) == 2 and threading.get_ident() not in threads
    threads.clear()
    seq = run_sweep(cfg, tmp_path / "seq", progress=False, plots=False, stop_after=len(plan_chunks(cfg)))
    assert threads == {threading.get_ident()}
    cols = ["chunk", "condition", "trial", "estimator", "outcome", "init_pos_x", "init_vel_y"]
    assert read_results(par).select(cols).equals(read_results(seq).select(cols))
    manifest = lambda out: json.loads((out / "manifest.json").read_text())["done"]
    assert manifest(par) == manifest(seq) and len(manifest(par)) == len(plan_chunks(cfg))


def test_results_have_an_explicit_schema_with_units_and_fingerprint(tiny):
    """Chunks are written under ``RESULT_FIELDS``: vectors as lists of three float64 (variable-size lists, whose
    nulls every pyarrow reads back from Parquet: apache/arrow#35692), SI units in the field metadata, the
    sweep's fingerprint and the ttjax version in the file's metadata."""
    import pyarrow as pa

    import ttjax
    from ttjax.experiments.results import RESULT_FIELDS, unit

    schema = pq.read_schema(tiny["out"] / "chunk-00000.parquet")
    assert [(f.name, f.type) for f in schema] == [(f.name, f.type) for f in RESULT_FIELDS]
    assert schema.field("gun_pos").type == pa.list_(pa.float64()) == schema.field("goal").type
    units = {"hit_offset": "m", "hit_time": "s", "init_vel_x": "m/s", "peak_qd_1": "rad/s", "topspin": "rad/s"}
    assert {k: unit(schema, k) for k in units} == units and unit(schema, "outcome") == ""
    meta = schema.metadata
    assert meta[b"ttjax.fingerprint"].decode() == parse_sweep(TINY).fingerprint
    assert meta[b"ttjax.version"].decode() == ttjax.__version__
    t = read_results(tiny["out"])
    assert t.column("gun_pos").null_count == t.num_rows  # unset: the gun side's
    assert set(t.column("outcome_name").to_pylist()) <= {"invalid", "missed", "net", "out", "returned"}


def test_goal_column_holds_the_resolved_goal(tmp_path, tiny):
    """An [x, y] goal is stored as [x, y, z] (z: a ball radius above the model's table top)."""
    # TINY's shapes with a goal axis: the simulator compiled for TINY (in tiny["cache"]) runs it
    cfg = parse_sweep(
        {**TINY, "sweep": {**TINY["sweep"], "name": "goal"}, "axes": {**TINY["axes"], "goal": [[0.1, -3.0]]}}
    )
    out = run_sweep(cfg, tmp_path, progress=False, plots=False, cache=tiny["cache"])
    goals = read_results(out).column("goal").to_pylist()
    assert len(goals) == 12
    assert goals == [pytest.approx([0.1, -3.0, -0.91 + 0.02])] * 12


def test_chunk_of_an_older_ttjax_gives_a_one_line_error(tmp_path, tiny):
    """A chunk written with JSON-string vectors (ttjax before the typed schema) is refused, naming the file,
    saying why and how to rerun; the CLI prints it on one line."""
    import pyarrow as pa

    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    path = out / "chunk-00001.parquet"
    t = pq.read_table(path)
    old = {k: t.column(k).to_pylist() for k in t.column_names}
    for k in ("gun_pos", "gun_vel", "goal"):
        old[k] = [json.dumps(v) for v in old[k]]
    pq.write_table(pa.table(old), path)  # inferred schema, no ttjax metadata: as written by ttjax <= 0.1.0
    with pytest.raises(SweepError, match="chunk-00001.parquet: written by an older ttjax") as e:
        read_results(out)
    assert "\n" not in str(e.value) and "rerun" in str(e.value)
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY_TOML)
    r = CliRunner().invoke(_cli(), ["sweep", str(cfg_path), "--out", str(out), "--no-plots"])
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    last = r.output.strip().splitlines()[-1]  # after the plan's line
    assert last.startswith("ttjax sweep: ") and "written by an older ttjax" in last and "--out" in last, r.output


_NO_BACKEND = """import sys, matplotlib
raw = lambda: dict.__getitem__(matplotlib.rcParams, "backend")  # unresolved (get_backend() imports pyplot)
before = raw()
from ttjax.experiments import summarize
summarize(sys.argv[1], plots=True)
assert "matplotlib.pyplot" not in sys.modules, "pyplot imported"
assert raw() == before, (before, raw())
print("ok")
"""


def test_plots_set_no_global_backend(tmp_path, tiny):
    out = tmp_path / "out"
    shutil.copytree(tiny["out"], out)
    for png in out.glob("*.png"):
        png.unlink()
    r = subprocess.run([sys.executable, "-c", _NO_BACKEND, str(out)], capture_output=True, text=True, timeout=300)
    assert r.stdout.strip() == "ok", r.stderr
    assert {p.name for p in out.glob("*.png")} == {"return_rates.png", "landing_points.png", "plan_calls.png"}


def test_summary_matches_the_results(tiny):
    """The pyarrow summary agrees with counts taken row by row from the results."""
    import math

    from ttjax.experiments.summary import SUMMARY_COLUMNS

    rows = json.loads((tiny["out"] / "summary.json").read_text())
    t = read_results(tiny["out"]).to_pylist()
    assert [list(r) for r in rows] == [list(SUMMARY_COLUMNS)] * len(rows)
    for r in rows:
        mine = [x for x in t if x["condition"] == r["condition"]]
        returned = sum(x["outcome_name"] == "returned" for x in mine)
        assert (r["trials"], r["returned"], r["hit"]) == (len(mine), returned, sum(x["hit"] for x in mine))
        assert r["return_rate"] == returned / len(mine)
        assert (r["return_rate_lo"], r["return_rate_hi"]) == wilson(returned, len(mine))
        offsets = [x["hit_offset"] for x in mine if x["hit"]]
        assert (
            math.isnan(r["mean_hit_offset"])
            if not offsets
            else r["mean_hit_offset"] == pytest.approx(sum(offsets) / len(offsets), rel=1e-12)
        )


def test_published_figures_stand_beside_the_results(tiny):
    """A config's [published] figures: published.csv / .md / .png beside the pooled results (Wilson 95 %)."""
    import csv

    rows = list(csv.DictReader((tiny["out"] / "published.csv").open()))
    t = [x for x in read_results(tiny["out"]).to_pylist() if x["obs_noise"] == 0.0]
    hit = sum(x["hit"] for x in t)
    returned = sum(x["outcome_name"] == "returned" for x in t)
    assert [(r["metric"], int(r["ttjax"]), int(r["ttjax_n"])) for r in rows] == [
        ("returned", returned, len(t)),
        ("hit", hit, len(t)),
    ]
    assert (float(rows[1]["published_lo"]), float(rows[1]["published_hi"])) == pytest.approx(wilson(2, 4), rel=1e-12)
    text = (tiny["out"] / "published.md").read_text()
    assert (
        f"| a paper | obs_noise=0.0 | hit | {hit} / {len(t)} = " in text and "| 2 / 4 = 50.0 % [15.0, 85.0] |" in text
    )
    assert (tiny["out"] / "published.png").stat().st_size > 0
