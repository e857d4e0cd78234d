"""Sweeps past one device: a chunk split over 4 forced host devices gives the single-device results trial by
trial, bit for bit; chunks as tasks of a local Ray cluster give the plain runner's results, a killed task is
retried, and a restarted sweep simulates nothing twice.

One subprocess (4 forced CPU devices, a private persistent compilation cache) runs the sweep on one device and
on four: the two compiles of this file. The Ray workers get the same XLA flags and cache, so they load the
one-device program instead of compiling it."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from typer.testing import CliRunner

from ttjax.experiments import SweepError, parse_sweep, plan_chunks, read_results
from ttjax.experiments.devices import pad_trials, select_devices

SWEEP = {
    "sweep": {"name": "scale", "trials": 6, "chunk": 6},
    "sim": {"duration": 0.3},
    "axes": {"player": ["hold"], "gun": ["left", "right"], "obs_noise": [0.02], "dropout_prob": [0.1]},
}
"""2 conditions x 6 balls of the cheapest loop (kinematic arm, 'hold' player, noisy cameras with dropouts): 2
chunks of 6 trials, padded to 8 (2 per device) on 4 devices."""

FORCED = "--xla_force_host_platform_device_count=4"

_RUN_BOTH = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
from ttjax.experiments import parse_sweep, run_sweep
cfg = parse_sweep(json.loads(sys.argv[1]))
assert len(jax.devices()) == 4, jax.devices()
run_sweep(cfg, sys.argv[2] + "/one", devices=1, progress=False, plots=False)
run_sweep(cfg, sys.argv[2] + "/four", progress=False, plots=False)
"""


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The sweep on one and on all four forced host devices (one subprocess), and the compilation cache it
    filled."""
    base = tmp_path_factory.mktemp("scale")
    env = os.environ | {
        "XLA_FLAGS": FORCED,
        "JAX_COMPILATION_CACHE_DIR": str(base / "jaxcache"),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [sys.executable, "-c", _RUN_BOTH, json.dumps(SWEEP), str(base)], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {"one": base / "one", "four": base / "four", "env": env}


def _same_rows(a: pa.Table, b: pa.Table) -> None:
    """Every column equal, floats bit for bit (NaN where NaN)."""
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for name in a.column_names:
        x, y = a.column(name), b.column(name)
        if pa.types.is_floating(x.type):
            assert np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True), name
        else:
            assert x.to_pylist() == y.to_pylist(), name


def _timing(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())["timing"]


@pytest.mark.slow  # a subprocess compiles the loop for 1 and for 4 devices (≈ 45–60 s on 2 cores)
def test_four_devices_give_the_one_device_results_trial_by_trial(runs):
    one, four = read_results(runs["one"]), read_results(runs["four"])
    _same_rows(one, four)
    assert one.num_rows == 12
    # not trivially equal: the balls differ from trial to trial
    assert len(set(one.column("init_pos_x").to_pylist())) == 12
    assert {v["device"] for v in _timing(runs["one"]).values()} == {"cpu:0"}
    assert {v["device"] for v in _timing(runs["four"]).values()} == {"cpu:0-3"}
    assert all(v["seconds"] > 0 for v in _timing(runs["four"]).values())


def test_padding_repeats_the_last_trial_and_device_counts_are_checked():
    import jax.numpy as jnp

    keys, x = pad_trials((jnp.arange(6).reshape(3, 2), jnp.arange(3.0)), 4)
    assert keys.tolist() == [[0, 1], [2, 3], [4, 5], [4, 5]] and x.tolist() == [0.0, 1.0, 2.0, 2.0]
    assert pad_trials(x, 2) is x
    assert len(select_devices("all")) == len(select_devices(None)) >= 1
    for bad in (0, 99, "two"):
        with pytest.raises(SweepError, match="--devices"):
            select_devices(bad)


def test_ray_flag_without_ray_is_a_one_line_error(tmp_path, monkeypatch):
    from ttjax.cli import app, register_commands

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    register_commands()
    res = CliRunner().invoke(app, ["sweep", "--ray", "auto", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "ttjax sweep: --ray: ray is not installed; pip install 'ttjax[distributed]' (ray>=2.9)"
    ]
    assert not (tmp_path / "x").exists()


@pytest.fixture(scope="module")
def ray_cluster(runs):
    """A local Ray cluster of 2 CPUs whose workers share the subprocess's XLA flags and compilation cache."""
    ray = pytest.importorskip("ray")
    saved = {k: os.environ.get(k) for k in runs["env"]}
    os.environ.update(runs["env"])  # inherited by the raylet and its workers
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    yield ray
    ray.shutdown()


def _counting_task(calls: Path, kill_chunk: int | None = None):
    """A chunk task that leaves a file per call in ``calls``; the first call for ``kill_chunk`` kills its
    worker process instead (as a preempted node would)."""
    from ttjax.experiments.distributed import chunk_task

    def task(cfg, k, chunk, settings, devices=None):
        n = len(list(calls.glob(f"chunk{k}-*")))
        (calls / f"chunk{k}-{n}").touch()
        if k == kill_chunk and n == 0:
            os.kill(os.getpid(), signal.SIGKILL)
        return chunk_task(cfg, k, chunk, settings, devices)

    return task


def _ray_sweep(cfg, out, task, stop_after=None):
    from ttjax.experiments import distributed, runner

    real = distributed.run_chunks_on_ray

    def with_task(*args, **kw):
        return real(*args, **kw, task=task)

    mp = pytest.MonkeyPatch()
    mp.setattr(distributed, "run_chunks_on_ray", with_task)
    try:
        return runner.run_sweep(
            cfg, out, ray_address="auto", devices=1, progress=False, plots=False, stop_after=stop_after
        )
    finally:
        mp.undo()


@pytest.mark.slow  # a subprocess compiles the loop for 1 and for 4 devices (≈ 45–60 s on 2 cores)
def test_ray_sweep_with_a_killed_task_gives_the_plain_results(ray_cluster, runs, tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    cfg = parse_sweep(SWEEP)
    out = _ray_sweep(cfg, tmp_path / "ray", _counting_task(calls, kill_chunk=1))
    assert sorted(p.name for p in calls.iterdir()) == ["chunk0-0", "chunk1-0", "chunk1-1"]  # killed, retried
    _same_rows(read_results(out), read_results(runs["one"]))
    assert (out / "summary.csv").exists()
    assert set(_timing(out)) == {"0", "1"} and {v["device"] for v in _timing(out).values()} == {"cpu:0"}


@pytest.mark.slow  # a subprocess compiles the loop for 1 and for 4 devices (≈ 45–60 s on 2 cores)
def test_restarted_ray_sweep_simulates_nothing_twice(ray_cluster, runs, tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    cfg = parse_sweep(SWEEP)
    n = len(plan_chunks(cfg))
    out = _ray_sweep(cfg, tmp_path / "ray", _counting_task(calls), stop_after=1)
    assert len(list(calls.iterdir())) == 1 and not (out / "summary.csv").exists()
    _ray_sweep(cfg, out, _counting_task(calls))
    _ray_sweep(cfg, out, _counting_task(calls))  # all on disk: submits nothing
    assert sorted(p.name for p in calls.iterdir()) == [f"chunk{k}-0" for k in range(n)]
    table = read_results(out)
    assert len(set(zip(table.column("condition").to_pylist(), table.column("trial").to_pylist(), strict=True))) == 12
    _same_rows(table, read_results(runs["one"]))


def test_bench_device_counts_double_up_to_all():
    from ttjax.bench.sweep import device_counts

    assert device_counts(1) == [1] and device_counts(4) == [1, 2, 4] and device_counts(6) == [1, 2, 4, 6]
