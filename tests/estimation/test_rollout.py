"""Calibrating the simulator through rollouts, on trials recorded from the closed loop with hidden parameters."""

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ttjax import sim
from ttjax.data import example_trials_path, load_trials
from ttjax.estimation import record
from ttjax.estimation import rollout as cal
from ttjax.estimation.parameters import NAMES, SYMBOLS
from ttjax.estimation.problem import JOINT_PIECE
from ttjax.estimation.track import racket_track, tick_grid
from ttjax.params import Params, load_params

HIDDEN = {"C_D": 1.2 * 0.141, "eps_t": 0.93, "mu_t": 0.15, "eps_r": 0.75, "kappa": 0.03}
TRUTH = dataclasses.replace(
    Params(), ball=dataclasses.replace(Params().ball, **{SYMBOLS[k].split(".")[1]: v for k, v in HIDDEN.items()})
)
N_TRIALS = 6
CFG = sim.SimConfig(player="plane", duration=1.5)


@pytest.fixture(scope="module")
def simulator():
    return sim.make_simulator(CFG, record=True)


@pytest.fixture(scope="module")
def launches():
    return sim.trial_keys(0, N_TRIALS), record.calibration_conditions(N_TRIALS, TRUTH, seed=0)


def test_forward_model_is_the_simulators_ball(simulator, launches):
    """Noise-free frames at every tick (500 Hz, so the racket is known at every tick): the rollout from the
    true state reproduces the simulator's ball to round-off, strikes included; without the racket it does not."""
    trials, truth = record.record_trials(*launches, CFG, rate=500.0, start=0.4, after_hit=0.2, simulator=simulator)
    assert truth["hit"].sum() >= N_TRIALS - 1
    args = (trials, truth["pos0"], truth["vel0"], truth["spin"], TRUTH)
    mask = np.asarray(trials.mask, bool)
    err = np.linalg.norm(cal.predict_trials(*args) - np.asarray(trials.pos), axis=-1)[mask]
    assert err.max() < 1e-9
    no_racket = np.linalg.norm(cal.predict_trials(*args, racket="none") - np.asarray(trials.pos), axis=-1)[mask]
    assert no_racket.max() > 0.1
    # The default parameters fly another ball: the test sees the parameters.
    wrong = cal.predict_trials(*args[:4], Params())
    assert np.linalg.norm(wrong - np.asarray(trials.pos), axis=-1)[mask].max() > 0.01


@pytest.fixture(scope="module")
def recorded(simulator, launches):
    return record.record_trials(
        *launches, CFG, rate=60.0, start=0.4, after_hit=0.2, noise=0.001, outliers=0.02, seed=1, simulator=simulator
    )


# Relative standard errors the six trials must reach for the recovery test to mean something.
MAX_REL_SE = {"C_D": 0.01, "eps_t": 0.002, "mu_t": 0.01, "eps_r": 0.002, "kappa": 0.2}


def test_racket_track_is_the_simulators_racket_at_60hz(recorded):
    """At 60 Hz the racket model between frames is the executed movement at every tick, also across the
    strike's end at the hit (the join the recorded ``t_piece`` locates); plain Hermite there is not."""
    from ttjax.physics.kinematics import racket_state

    trials, truth = recorded
    trace = truth["trace"]
    _, _, n_ticks = tick_grid(trials.t, 0.002, np.asarray(trials.lengths))
    true_vel = np.asarray(racket_state(trace.q, trace.qd, TRUTH.wam).vel)

    def worst(tr):
        track = racket_track(tr, TRUTH, 0.002, n_ticks)
        errs = []
        for i in range(N_TRIALS):
            m = np.flatnonzero(track.valid[i])
            errs.append(np.abs(track.vel[i, m] - true_vel[truth["tick0"][i] + m, i]).max())
        return max(errs)

    assert worst(trials) < 1e-9
    plain = dataclasses.replace(trials, extra={k: v for k, v in trials.extra.items() if k != JOINT_PIECE})
    assert worst(plain) > 1e-3


@pytest.mark.slow  # ≈ 70 s of the default suite's 2-core budget (the rollout fit's compile); `-m slow` and `ttjax bench calibrate` run it
def test_recovers_hidden_parameters_within_3_se(recorded):
    trials, truth = recorded
    res = cal.calibrate(trials)
    assert res.model == "rollout" and np.all(res.trial_status == 0)
    assert np.all(res.strike[truth["hit"]] >= 0)
    assert abs(res.sigma - 0.001) < 0.0003  # the robust residual σ is the camera noise
    for sym, true in HIDDEN.items():
        j = NAMES.index(SYMBOLS[sym])
        est, se = res.estimate[j], res.stderr[j]
        assert res.free[j] and np.isfinite(se) and 0 < se < MAX_REL_SE[sym] * true, (sym, se)
        assert abs(est - true) < 3 * se, (sym, est, true, se)
    assert not any(res.free[NAMES.index(n)] for n in ("ball.gravity", "ball.lift", "table.z"))
    # The estimate plugs into the simulator.
    cond = sim.make_conditions(sim=res.params)
    assert float(cond.sim.ball.drag) == pytest.approx(res.estimate[0])


def test_unknown_parameter_and_options_are_named():
    trials = load_trials(example_trials_path())
    with pytest.raises(ValueError, match="'eps_x'"):
        cal.calibrate(trials, estimate=("C_D", "eps_x"))
    with pytest.raises(ValueError, match="'ball.dragg'"):
        cal.calibrate(trials, estimate=("ball.dragg",))
    with pytest.raises(ValueError, match="racket.*'joint'"):
        cal.calibrate(trials, racket="joint")
    with pytest.raises(ValueError, match="dt"):
        cal.calibrate(trials, dt=0.0)
    assert cal.resolve_names(("C_D", "ball.table_restitution", "C_D")) == ("ball.drag", "ball.table_restitution")


def test_cli_bad_engine_is_a_clean_error(tmp_path):
    from ttjax.cli import app, register_commands

    register_commands()
    r = CliRunner().invoke(app, ["fit", str(example_trials_path()), "--engine", "rollouts", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "rollouts" in r.output and "Traceback" not in r.output


@pytest.mark.slow
def test_cli_rollout_writes_simulator_params(tmp_path):
    from ttjax.cli import app, register_commands

    register_commands()
    out = tmp_path / "fit"
    args = ["fit", str(example_trials_path()), "--engine", "rollout", "--no-plots", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    record = json.loads((out / "fit.json").read_text())
    assert record["engine"] == "rollout" and record["model"] == "rollout" and record["dt_s"] == 0.002
    params = load_params(out / "params.toml")
    assert record["parameters"]["ball.drag"]["estimate"] == params.ball.drag
    assert record["parameters"]["table.z"]["free"] and not record["parameters"]["ball.racket_friction"]["free"]
    sim.make_conditions(sim=params)
