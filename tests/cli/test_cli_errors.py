"""Bad options of `ttjax plan` and `ttjax bench`: one line naming the option, exit code 2, no traceback.

In-process (typer's CliRunner). Every case fails before anything compiles: the options are checked before
JAX is configured or a planner is built.
"""

import json

import pytest
from typer.testing import CliRunner

from ttjax import cli
from ttjax.cli import app, register_commands
from ttjax.cli.plan import agreement_note, exit_code, plan_summary

register_commands()

BAD = [
    # (argv, text the one error line must contain)
    (["bench", "ball", "--batches", "1,,2"], "--batches"),
    (["bench", "ball", "--batches", "0"], "--batches"),
    (["bench", "ball", "--batches", "-5"], "--batches"),
    (["bench", "ball", "--batches", ""], "--batches"),
    (["bench", "ball", "--batches", "ten"], "--batches"),
    (["bench", "ball", "--repeats", "0"], "--repeats"),
    (["bench", "ball", "--dt", "0"], "--dt"),
    (["bench", "ball", "--horizon", "-1"], "--horizon"),
    (["bench", "ball", "--dt", "2", "--horizon", "1"], "--dt"),
    (["bench", "robust", "--balls", "0"], "--balls"),
    (["bench", "robust", "--sides", "middle"], "--sides"),
    (["bench", "robust", "--noise", "0"], "--noise"),
    (["bench", "robust", "--weight", "-1"], "--weight"),
    (["bench", "plan", "--players", "smash"], "--players"),
    (["bench", "plan", "--players", ""], "--players"),
    (["bench", "plan", "--batches", "1,,2"], "--batches"),
    (["bench", "plan", "--batches", "0"], "--batches"),
    (["bench", "plan", "--latency-balls", "-1"], "--latency-balls"),
    (["bench", "plan", "--success-balls", "-3"], "--success-balls"),
    (["bench", "plan", "--phase-balls", "-1"], "--phase-balls"),
    (["bench", "plan", "--repeats", "0"], "--repeats"),
    (["bench", "plan", "--hessian", "newton"], "--hessian"),
    (["bench", "sim", "--batches", "1,,2"], "--batches"),
    (["bench", "sim", "--batches", "0"], "--batches"),
    (["bench", "sim", "--steps", "-1"], "--steps"),
    (["bench", "sim", "--estimator", "kalman"], "--estimator"),
    (["bench", "sim", "--replan-rate", "-1"], "--replan-rate"),
    (["bench", "sim", "--player", "smash"], "--player"),
    (["bench", "fit", "--trials", "0"], "--trials"),
    (["bench", "fit", "--trials", "-2"], "--trials"),
    (["bench", "fit", "--data", "/no/such/folder"], "--data"),
    (["bench", "table2", "--balls", "0"], "--balls"),
    (["bench", "table2", "--players", "smash"], "--players"),
    (["bench", "table2", "--library-balls", "-1"], "--library-balls"),
    (["bench", "table2", "--shifts", "0.2,x"], "--shifts"),
    (["bench", "table2", "--k", "0"], "--k"),
    (["bench", "calibrate", "--trials", "0"], "--trials"),
    (["bench", "calibrate", "--noise", "-0.1"], "--noise"),
    (["bench", "calibrate", "--outliers", "1.5"], "--outliers"),
    (["--no-cache", "bench", "ball", "--batches", "0"], "--batches"),
    (["plan", "--player", "smash"], "--player"),
    (["plan", "--pos", "1,2"], "--pos"),
    (["plan", "--pos", "a,b,c"], "--pos"),
    (["plan", "--vel", "nan,0,0"], "--vel"),
    (["plan", "--spin", "1,2,3,4"], "--spin"),
    (["plan", "--posture", "sideways"], "--posture"),
    (["plan", "--posture", "1,2,3"], "--posture"),
    (["plan", "--goal", "0,-2,-0.76"], "--goal is not used by the defensive player"),
    (["plan", "--t-land", "0.6"], "--t-land is not used by the defensive player"),
    (["plan", "--player", "focused", "--t-land", "0"], "--t-land"),
    (["plan", "--player", "focused", "--t-land", "nan"], "--t-land"),
    (["plan", "--player", "vhp", "--goal", "0,inf,0"], "--goal"),
]


@pytest.mark.parametrize(("argv", "named"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_option_is_one_named_line_and_exit_2(argv, named, monkeypatch):
    def no_jax(*a, **k):
        raise AssertionError("JAX was configured before the options were checked")

    for module in ("ttjax.cli.plan", "ttjax.cli.bench"):
        monkeypatch.setattr(f"{module}.configure_jax", no_jax)
    r = CliRunner().invoke(app, argv)
    assert r.exit_code == 2, r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and named in lines[0], lines[0]
    assert "Traceback" not in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


PARSE_ERRORS = [
    # (argv, the command path and the text the one line must contain): Typer's own parsing, before any command
    (["plan", "--t-land", "abc"], "ttjax plan: Invalid value for '--t-land'"),
    (["plan", "--nope"], "ttjax plan: No such option: --nope"),
    (["sweep", "--trials", "x"], "ttjax sweep: Invalid value for '--trials'"),
    (["bench", "plan", "--batches"], "ttjax bench plan: Option '--batches' requires an argument"),
    (["bench", "nope"], "ttjax bench: No such command 'nope'"),
    (["fit"], "ttjax fit: Missing argument"),
]


@pytest.mark.parametrize("argv, named", PARSE_ERRORS)
def test_parse_error_is_one_line_naming_command_and_option(argv, named, capsys):
    assert cli.run(argv) == 2
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines == [lines[0]] and lines[0].startswith(f"error: {named}"), err
    assert lines[0].endswith(f"({named.split(':')[0]} --help)") and out == ""


def test_run_returns_the_command_status(capsys):
    assert cli.run(["--help"]) == 0 and "Usage" in capsys.readouterr().out
    assert cli.run(["plan", "--player", "smash"]) == 2  # the command's own check (fail), not Typer's
    assert capsys.readouterr().err.strip() == "error: --player: unknown 'smash' (expected focused, defensive or vhp)"


def test_cache_folder_and_switch(monkeypatch, tmp_path):
    monkeypatch.setenv(cli.CACHE_DIR_ENV, str(tmp_path / "c"))
    assert cli.cache_dir() == tmp_path / "c"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax-own"))
    assert cli.cache_dir() == tmp_path / "c"  # ttjax's setting first
    monkeypatch.delenv(cli.CACHE_DIR_ENV)
    assert cli.cache_dir() == tmp_path / "jax-own"  # then JAX's own (benchmarks/gpu.sh sets it)
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cli.cache_dir() == tmp_path / "ttjax" / "jax"
    seen = []
    monkeypatch.setattr("ttjax.cli.bench.configure_jax", lambda *a, **k: seen.append(cli.cache_enabled()))
    monkeypatch.setattr("ttjax.bench.ball.run", lambda **k: None)
    for argv, env, on in ((["bench", "ball"], {}, True), (["--no-cache", "bench", "ball"], {}, False)):
        assert CliRunner().invoke(app, argv, env=env).exit_code == 0
        assert seen[-1] is on
    assert CliRunner().invoke(app, ["bench", "ball"], env={cli.NO_CACHE_ENV: "1"}).exit_code == 0
    assert seen[-1] is False


def test_configure_jax_sets_the_cache_unless_told_not_to(monkeypatch, tmp_path):
    import jax

    names = ("jax_enable_compilation_cache", "jax_compilation_cache_dir", "jax_enable_x64")
    saved = {k: getattr(jax.config, k) for k in names}
    monkeypatch.setenv(cli.CACHE_DIR_ENV, str(tmp_path))
    monkeypatch.setattr(cli, "cache_enabled", lambda: True)  # no --no-cache
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        cli.configure_jax(True, cache=False)  # a benchmark: JAX's own settings stay
        assert jax.config.jax_compilation_cache_dir is None
        cli.configure_jax(True)
        assert jax.config.jax_compilation_cache_dir == str(tmp_path)
        assert jax.config.jax_enable_compilation_cache is True
        monkeypatch.setattr(cli, "cache_enabled", lambda: False)  # --no-cache
        cli.configure_jax(True)
        assert jax.config.jax_enable_compilation_cache is False
    finally:
        for k, v in saved.items():
            jax.config.update(k, v)


class _Fake:
    """A stand-in for a Plan / Verification of one ball with the fields ``plan_summary`` reads."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _plan(status, ok, **kw):
    base = dict(T=1.3, t_start=None, q_f=[0.0] * 7, qd_f=[0.0] * 7, face=1, cost=0.1, iterations=150)
    base.update(eq_violation=3e-3, ineq_violation=0.0)
    return _Fake(status=status, ok=ok, **{**base, **kw})


def test_failed_plan_prints_status_and_reason_only_as_valid_json():
    from ttjax.planning.types import PlanStatus

    out = plan_summary(_plan(PlanStatus.INFEASIBLE, False, cost=float("inf")), None, "defensive", 1e-4)
    text = json.dumps(out, allow_nan=False)  # raises on NaN / Infinity
    assert out["solver_status"] == "infeasible" and not out["usable"]
    assert "0.003 > 0.0001 after 150 iterations" in out["reason"]
    assert "q_f" not in out and "cost" not in out and "executed_outcome" not in out
    assert "no strike is executed" in out["note"] and "Infinity" not in text
    assert exit_code(out) == 1


def test_usable_plan_reports_execution_and_explains_a_disagreement():
    from ttjax.physics.contact import Outcome
    from ttjax.planning.types import PlanStatus

    check = _Fake(outcome=Outcome.MISSED, hit_time=2.0, offset=float("inf"), landing=[0.0] * 3)
    check.__dict__.update(net_height=0.0, limits_ok=True)
    out = plan_summary(_plan(PlanStatus.CONVERGED, True, eq_violation=1e-9), check, "focused", 1e-4)
    json.dumps(out, allow_nan=False)
    assert out["solver_status"] == "converged" and out["executed_outcome"] == "missed"
    assert out["racket_offset"] is None and len(out["q_f"]) == 7
    assert "kinematic execution is missed" in out["note"]
    assert exit_code(out) == 0  # a usable plan: the disagreement is reported, not an error
    assert agreement_note(True, "converged", "returned") is None
    assert "not certified" in agreement_note(True, "max_iterations", "returned")
