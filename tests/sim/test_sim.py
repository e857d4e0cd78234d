"""Closed-loop simulator: ball flight and bounce, racket impact, tracking controller, outcome classification."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import sim
from ttjax.params import Params
from ttjax.physics import events, kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning.players import hold
from ttjax.planning.types import PlanStatus, Player, StrikeRequest
from ttjax.sim.outcome import Outcome
from ttjax.sim.players import get_player, plan_trial

DURATION = 1.0
POSTURE = sim.INIT_POSTURES["centre"]


def _aimed_at_racket(restitution: float):
    """A ball launched 0.3 m in front of the resting racket's face, reaching its centre 0.1 s later."""
    params = Params()
    q = jnp.asarray(POSTURE)
    pos, rot = kinematics.racket_pose(q)
    n = kinematics.racket_normal(rot)
    start = pos + 0.3 * n + jnp.array([0.0, 0.0, 0.01])
    t = 0.1
    vel = (pos - start) / t - 0.5 * jnp.array([0.0, 0.0, params.ball.gravity]) * t
    sim_params = dataclasses.replace(params, ball=dataclasses.replace(params.ball, racket_restitution=restitution))
    return sim.make_conditions(
        gun_pos=tuple(map(float, start)),
        gun_vel=tuple(map(float, vel)),
        gun_pos_std=0.0,
        gun_vel_std=0.0,
        posture="centre",
        sim=sim_params,
    )


HOLD_T = hold.HOLD_T  # the "hold" player's T, s


def _hold_warm_plan(request, params, config, init):
    """The "hold" player, warm-started: a re-plan keeps the T of ``init`` (the current plan, which the loop
    has shifted to the new plan's start), so correctly shifted warm starts never move the planned hit. A
    trial with T_land ≠ 0.6 s swings instead: every joint's q_f is q₀ + (T_land − 0.6) rad (q₀ itself, bit
    for bit, at the default 0.6), so each re-plan bends the path (the execution-delay trials)."""
    plan = hold.plan_one(request, params, config)
    plan = plan._replace(q_f=plan.q_f + (request.t_land - 0.6))
    if init is None:
        return plan
    return plan._replace(T=jnp.where(init.status == PlanStatus.INVALID_BALL, plan.T, init.T))


HOLD_WARM = Player("hold-warm", _hold_warm_plan, warm_start=True)

DELAY_TICKS = 5
"""The execution delay of the frozen run's last trial, ticks (its program's queue holds exactly that many)."""


@pytest.fixture(scope="module")
def frozen_run():
    """One compiled batch of five trials: three with an arm that never moves (the "hold" player,
    warm-started; the first trial re-plans at 25 Hz), and two that swing and re-plan at 25 Hz on the same
    ball (same key), executing their reference at once and ``DELAY_TICKS`` ticks late."""
    dt = sim.SimConfig().dt
    swing = dict(gun="left", posture="centre", replan_rate=25.0, t_land=0.7)
    conds = [
        sim.make_conditions(gun="left", posture="centre", topspin=100.0, replan_rate=25.0),  # a normal ball, spinning
        _aimed_at_racket(0.6),  # straight at the racket
        sim.make_conditions(gun="centre", gun_vel=(0.0, 7.5, 3.84), gun_vel_std=0.0),  # lands beyond the table
        sim.make_conditions(**swing),
        sim.make_conditions(**swing, execution_delay=DELAY_TICKS * dt),
    ]
    cfg = sim.SimConfig(player=HOLD_WARM, duration=DURATION, max_execution_delay=DELAY_TICKS * dt)
    keys = jnp.concatenate([sim.trial_keys(3, 4), sim.trial_keys(3, 1, start=3)])  # trials 3 and 4: one ball
    result, trace = sim.make_simulator(cfg, record=True)(keys, sim.batch_conditions(conds))
    return conds, result, trace


def test_execution_delay_shifts_the_executed_path_by_its_ticks(frozen_run):
    """A delay of k ticks executes the reference of k ticks ago, across re-plans: the delayed trial's joint
    path, torques and piece starts are the undelayed one's k ticks later, bit for bit (the rest posture
    before), while the planner, which plans from the reference, calls and re-plans as often."""
    _, result, trace = frozen_run
    k, dt = DELAY_TICKS, sim.SimConfig().dt
    now, late = 3, 4
    for field in ("n_plan_calls", "n_replans", "first_plan_time"):
        assert np.asarray(getattr(result, field))[now] == np.asarray(getattr(result, field))[late], field
    assert int(result.n_replans[now]) >= 5
    q, qd, tau = (np.asarray(x) for x in (trace.q, trace.qd, trace.tau))
    assert np.max(np.abs(q[:, now] - POSTURE)) > 0.05  # the arm moved
    for x in (q, qd, tau):
        np.testing.assert_array_equal(x[k:, late], x[:-k, now])
    np.testing.assert_array_equal(q[:k, late], np.broadcast_to(POSTURE, (k, 7)))
    assert not np.array_equal(q[:, late], q[:, now])
    start = np.asarray(trace.piece_start)
    np.testing.assert_allclose(start[k:, late], start[:-k, now] + k * dt, rtol=0, atol=1e-15)


def test_execution_delay_needs_a_long_enough_queue():
    cfg = sim.SimConfig(player="hold", max_execution_delay=0.004)
    run = sim.make_simulator(cfg)
    conds = sim.batch_conditions([sim.make_conditions(execution_delay=0.006)])
    with pytest.raises(ValueError, match=r"^execution_delay: 0.006 s is longer than SimConfig.max_execution_delay"):
        run(sim.trial_keys(0, 1), conds)
    mass = sim.batch_conditions([sim.make_conditions(controller_mass_factor=0.8)])
    with pytest.raises(ValueError, match=r"^controller_mass_factor: acts on the MJX arm"):
        run(sim.trial_keys(0, 1), mass)
    with pytest.raises(ValueError, match=r"^max_execution_delay: must lie in"):
        sim.SimConfig(max_execution_delay=-0.01).validate()


def test_replans_are_warm_started_from_the_current_plan(frozen_run):
    _, result, _ = frozen_run
    assert int(result.n_replans[0]) >= 5 and int(result.plan_iterations[0]) == 0
    # every re-plan started from the current plan with T measured from its own start: the hit stays put
    np.testing.assert_allclose(float(result.plan_T[0]), float(result.first_plan_time[0]) + HOLD_T, rtol=0, atol=1e-12)


def test_only_planners_take_warm_starts():
    assert all(get_player(p).warm_start for p in ("focused", "defensive"))
    assert not any(get_player(p).warm_start for p in ("vhp", "hold", "plane", "vhp@-0.6"))  # VHP: closed form
    assert get_player(HOLD_WARM).warm_start


def test_frozen_arm_flight_equals_predict(frozen_run):
    conds, result, trace = frozen_run
    assert not bool(result.hit[0]) and float(result.min_distance[0]) > 0.2
    pred = predictmod.predict(
        result.init_pos[0], result.init_vel[0], conds[0].spin, Params(), dt=0.002, horizon=DURATION, integrator="rk4"
    )
    assert bool(pred.bounced)
    np.testing.assert_allclose(trace.ball_pos[:, 0], pred.pos[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(trace.ball_vel[:, 0], pred.vel[1:], rtol=0, atol=1e-12)
    # The arm stayed put.
    np.testing.assert_allclose(trace.q[:, 0], np.broadcast_to(POSTURE, trace.q[:, 0].shape), atol=1e-12)


def test_racket_impact_restitution(frozen_run):
    conds, result, trace = frozen_run
    assert bool(result.hit[1])
    # Re-derive the impact from the recorded ball and racket samples: velocities before and after.
    k = int(np.argmax(np.linalg.norm(np.diff(trace.ball_vel[:, 1], axis=0), axis=-1)))
    v_in, v_out = np.asarray(trace.ball_vel[k, 1]), np.asarray(trace.ball_vel[k + 1, 1])
    g = np.array([0.0, 0.0, Params().ball.gravity])
    # Undo the flight of the rest of the tick (drag-free part is exact to O(dt·C_D‖v‖)).
    _, rot = kinematics.racket_pose(jnp.asarray(POSTURE))
    n = np.asarray(kinematics.racket_normal(rot))
    vn_in, vn_out = n @ v_in, n @ v_out
    ratio = -vn_out / vn_in
    assert abs(ratio - 0.6) < 2e-3 * (1 + np.linalg.norm(g) * 0.002)
    assert abs(ratio - Params().ball.racket_restitution) > 0.1  # the per-trial restitution is the one used
    # Kinetic energy bookkeeping along the normal: E_out / E_in = ε_r² (racket at rest).
    assert abs(vn_out**2 / vn_in**2 - 0.36) < 5e-3


def test_outcome_of_frozen_runs(frozen_run):
    _, result, _ = frozen_run
    assert [int(o) for o in result.outcome[:3]] == [Outcome.MISSED, Outcome.INVALID, Outcome.INVALID]
    assert bool(result.valid[0]) and not bool(result.valid[2])


def _event(occurred, time, pos):
    pos = jnp.asarray(pos, float)
    return events.Event(jnp.asarray(occurred), jnp.asarray(time, float), pos, jnp.zeros_like(pos))


@pytest.mark.parametrize(
    ("valid", "hit", "net", "landing", "expected"),
    [
        (False, True, (True, 0.3, (0.0, -2.53, -0.5)), (True, 0.6, (0.0, -3.2, -0.89)), Outcome.INVALID),
        (True, False, (False, 0.0, (0.0, 0.0, 0.0)), (False, 0.0, (0.0, 0.0, 0.0)), Outcome.MISSED),
        (True, True, (True, 0.3, (0.0, -2.53, -0.85)), (True, 0.6, (0.0, -3.2, -0.89)), Outcome.NET),
        (True, True, (True, 0.3, (0.0, -2.53, -0.5)), (True, 0.6, (0.0, -3.2, -0.89)), Outcome.RETURNED),
        (True, True, (True, 0.3, (0.0, -2.53, -0.5)), (True, 0.6, (0.0, -4.2, -0.89)), Outcome.OUT),
        (True, True, (True, 0.3, (0.0, -2.53, -0.5)), (True, 0.6, (0.9, -3.2, -0.89)), Outcome.OUT),
        (True, True, (False, 0.0, (0.0, -2.0, -0.5)), (True, 0.3, (0.0, -2.0, -0.89)), Outcome.OUT),
        (True, True, (True, 0.3, (1.2, -2.53, -0.85)), (True, 0.6, (1.2, -3.2, -0.89)), Outcome.OUT),
    ],
)
def test_classify_hand_made(valid, hit, net, landing, expected):
    code = sim.classify(jnp.asarray(valid), jnp.asarray(hit), _event(*net), _event(*landing), Params())
    assert int(code) == expected


def _mjx_tracking_program(with_exact: bool):
    """A jitted ``factor -> (error, τ[, exact τ])`` over 40 ticks (80 ms of a 0.2 s, 0.15 rad cubic): computed
    torque + PD under mjx.step following the cubic, the controller's link masses and inertias scaled by the
    traced ``factor`` (one program for every factor); ``with_exact``: also the exact controller's torque (on
    the MJX arm's own model) at every tick's state."""
    from mujoco import mjx

    from ttjax.planning import trajectory

    cfg = sim.SimConfig(kinematic=False)
    env = sim.make_env(cfg)
    q0 = jnp.asarray(POSTURE)
    qf = q0 + jnp.array([0.1, -0.08, 0.1, 0.12, 0.1, -0.1, 0.15])
    cub = trajectory.cubic(q0, jnp.zeros(7), qf, jnp.zeros(7), 0.2)
    tau_max = Params().wam.torque_max

    def run(factor):
        def body(d, k):
            q_d, qd_d, qdd_d = trajectory.evaluate(cub, jnp.minimum(k * cfg.dt, cub.T))
            qdd_d = jnp.where(k * cfg.dt < cub.T, qdd_d, 0.0)
            tau = sim.control_torque(env, d, q_d, qd_d, qdd_d, cfg.kp, cfg.kd, tau_max, mass_factor=factor)
            out = (tau,)
            if with_exact:
                out += (sim.control_torque(env, d, q_d, qd_d, qdd_d, cfg.kp, cfg.kd, tau_max),)
            d = mjx.step(env.model, d.replace(ctrl=d.ctrl.at[env.actuators].set(tau)))
            q_next, _, _ = trajectory.evaluate(cub, jnp.minimum((k + 1) * cfg.dt, cub.T))
            return d, (d.qpos[env.arm_qpos] - q_next, *out)

        d0 = mjx.make_data(env.model)
        d0 = d0.replace(qpos=d0.qpos.at[env.arm_qpos].set(q0))
        return jax.lax.scan(body, d0, jnp.arange(40))[1]

    return jax.jit(run)


@pytest.fixture(scope="module")
def mjx_tracking():
    """The tracking program run with the controller's masses and inertias exact (factor 1) and 30 % low."""
    run = _mjx_tracking_program(with_exact=False)
    return {f: tuple(np.asarray(x) for x in run(f)) for f in (1.0, 0.7)}


def test_tracking_controller_mjx(mjx_tracking):
    """Computed torque + PD under mjx.step follows a planned cubic: max joint error < 2 mrad."""
    err, tau = mjx_tracking[1.0]
    tau_max = Params().wam.torque_max
    assert float(np.max(np.abs(err))) < 2e-3
    assert float(np.max(np.abs(tau))) > 0.1  # the controller did work (the arm moved against gravity)
    assert np.all(np.abs(tau) <= np.asarray(tau_max) + 1e-12)


def test_controller_mass_factor_tracks_worse(mjx_tracking):
    """A controller whose link masses and inertias are 30 % low (a wrong dynamics model) tracks the same cubic
    with a larger error and other torques."""
    (err1, tau1), (err7, tau7) = mjx_tracking[1.0], mjx_tracking[0.7]
    assert np.max(np.abs(err7)) > 3 * np.max(np.abs(err1))
    assert np.max(np.abs(tau7 - tau1)) > 0.5  # N·m


@pytest.mark.slow
def test_controller_mass_factor_one_is_the_exact_controller():
    """Factor 1 gives the exact controller's torques bit for bit along the whole tracked cubic. Slow: a second
    MJX program with two inverse dynamics per tick (≈ 40 s of compiling on the 2-core CPU)."""
    run = _mjx_tracking_program(with_exact=True)
    _, tau1, exact1 = (np.asarray(x) for x in run(1.0))
    np.testing.assert_array_equal(tau1, exact1)
    _, tau7, exact7 = (np.asarray(x) for x in run(0.7))
    assert np.max(np.abs(tau7 - exact7)) > 0.5  # N·m: the check can fail


def test_kinematic_torques_hold_gravity(frozen_run):
    """Kinematic tracking reports the inverse dynamics of the motion: at rest, the gravity torques."""
    from ttjax.physics import dynamics

    _, result, trace = frozen_run
    g = np.asarray(dynamics.gravity_torques(jnp.asarray(POSTURE), dynamics.arm_dynamics()))
    assert np.max(np.abs(g)) > 1.0
    np.testing.assert_allclose(trace.tau[:, 0], np.broadcast_to(g, trace.tau[:, 0].shape), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(result.peak_tau[0], np.abs(g), rtol=1e-9)
    assert not bool(result.torque_violation[0])


@pytest.fixture(scope="module")
def ekf_run():
    """The EKF in the loop: four balls seen at 60 Hz with 1 cm noise and 10 % outliers, arm at rest."""
    n, ticks = 4, 250
    cfg = sim.SimConfig(player="hold", estimator="ekf")
    conds = sim.batch_conditions([sim.make_conditions(gun="centre", obs_noise=0.01, outlier_prob=0.1)] * n)
    env = sim.make_env(cfg)
    run = jax.jit(lambda k, c: sim.rollout(k, c, cfg, env, n_ticks=ticks)[0])
    return cfg, run(sim.trial_keys(5, n), conds), ticks


def test_ekf_in_loop_tracks_the_ball(ekf_run):
    cfg, state, ticks = ekf_run
    frames = int(np.floor(ticks * cfg.dt * cfg.camera_rate + 1e-9))
    est, world = state.agent.estimate, state.world
    assert bool(np.all(np.asarray(est.ekf.ready)))
    # Every delivered frame was buffered, accepted or rejected by the gate.
    np.testing.assert_array_equal(np.asarray(est.n_obs + est.n_rejected), frames)
    assert int(np.sum(est.n_rejected)) > 0  # 10 % outliers of 0.3 m are gated out
    pos_err = np.linalg.norm(np.asarray(est.pos - world.flight.pos), axis=-1)
    vel_err = np.linalg.norm(np.asarray(est.vel - world.flight.vel), axis=-1)
    # Better than one raw frame (3-D error ≈ 1.6 σ = 1.6 cm) and a velocity within 0.3 m/s after 30 frames.
    assert np.all(pos_err < 0.012), pos_err
    assert np.all(vel_err < 0.3), vel_err
    np.testing.assert_allclose(np.asarray(est.ekf.state.t), world.tick * cfg.dt, atol=cfg.dt + 1e-12)


def test_ekf_config_rejected_when_impossible():
    with pytest.raises(ValueError, match="ekf_process_noise"):
        sim.SimConfig(estimator="ekf", ekf_process_noise=-1.0).validate()
    with pytest.raises(ValueError, match="n_obs_start"):
        sim.SimConfig(estimator="ekf", n_obs_start=2).validate()


# The closed loop executes what the planner plans (#17) ---------------------------------------------------

AGREE_PLAYERS = ("focused", "defensive", "vhp@-0.6")


def _loop_against_planner(player: str, n: int, seed: int = 7, check_rate: float = 50.0):
    """Closed loop (kinematic arm, "true" estimator, plan once) on n centre-gun balls from the centre
    posture, then the planner alone with ``ttjax.planning.verify`` from the loop's planning instants.

    Returns (loop result, first-ask plan, its verification, accepted-instant verification, first-ask time,
    per trial whether the arm never left q_init and whether the ball came within r_R + r_B of the racket).
    """
    from ttjax.planning.verify import verify_plan

    cfg = sim.SimConfig(player=player, check_rate=check_rate)
    assert cfg.kinematic and cfg.estimator == "true"
    conds = sim.batch_conditions([sim.make_conditions(gun="centre", posture="centre", replan_rate=0.0)] * n)
    res, trace = sim.make_simulator(cfg, record=True)(sim.trial_keys(seed, n), conds)
    period = int(round(1.0 / (cfg.check_rate * cfg.dt)))
    k_ask = -(-int(np.ceil(cfg.n_obs_start / cfg.camera_rate / cfg.dt - 1e-9)) // period) * period
    player_fn = jax.jit(jax.vmap(lambda request, params: plan_trial(get_player(player), request, params)))
    rows = np.arange(n)

    def plan_and_verify(ticks):
        # trace[i] holds the ball after tick i, i.e. at time (i + 1) dt
        pos, vel = trace.ball_pos[ticks - 1, rows], trace.ball_vel[ticks - 1, rows]
        q0 = conds.q_init
        request = StrikeRequest(q0, jnp.zeros_like(q0), pos, vel, conds.model_spin, conds.goal, conds.t_land, q0)
        pl = player_fn(request, conds.model)
        return pl, verify_plan(pl, pos, vel, conds.spin, jax.tree.map(lambda a: a[0], conds.sim))

    plan0, ver0 = plan_and_verify(np.full(n, k_ask))
    accepted = np.isfinite(np.asarray(res.first_plan_time))
    k_acc = np.where(accepted, np.round(np.nan_to_num(np.asarray(res.first_plan_time)) / cfg.dt), k_ask)
    _, ver_acc = plan_and_verify(k_acc.astype(int))
    still = np.all(np.asarray(trace.q) == np.asarray(conds.q_init)[None], axis=(0, 2))
    ball = conds.sim.ball
    reach = np.asarray(ball.racket_radius + ball.ball_radius)
    near = np.min(np.linalg.norm(np.asarray(trace.racket_pos) - np.asarray(trace.ball_pos), axis=-1), axis=0) <= reach
    return res, plan0, ver0, ver_acc, k_ask * cfg.dt, (still, near)


# The optimising players' compiled loops (≈ 100 s for the Focused, ≈ 200 s for the Defensive Player on a
# 2-core CPU) run with the slow tests (`-m slow`), which keeps the default suite within its 10 minutes; the
# VHP, whose plans hold before the strike (``Plan.t_start``) and which disagreed before the fix, runs here.
@pytest.fixture(
    scope="module",
    params=[
        pytest.param("focused", marks=pytest.mark.slow),
        pytest.param("defensive", marks=pytest.mark.slow),
        "vhp@-0.6",
    ],
)
def loop_vs_planner(request):
    """One compiled closed loop per player on three balls of seed 7 (for the defensive player a
    MAX_ITERATIONS, an INFEASIBLE and a CONVERGED first plan; for the VHP three feasible ones, one of them
    holding before the strike, ``Plan.t_start``). The
    player is re-asked at 10 Hz after an unusable plan (50 Hz by default) to keep the suite fast."""
    return request.param, _loop_against_planner(request.param, 3, check_rate=10.0)


def _assert_loop_agrees_with_planner(res, plan0, ver0, ver_acc, t_ask, arm):
    outcome = np.asarray(res.outcome)
    accepted = np.isfinite(np.asarray(res.first_plan_time))
    ok0 = np.asarray(plan0.ok)
    # a usable first plan is executed at once (a plan once player is re-asked only after an unusable one)
    np.testing.assert_allclose(np.asarray(res.first_plan_time)[ok0], t_ask, atol=1e-12)
    assert not np.any(np.asarray(res.first_plan_time)[~ok0] <= t_ask + 1e-12)
    # the planner alone, executed from the loop's planning instant, has the loop's outcome, ball by ball
    np.testing.assert_array_equal(outcome[accepted], np.asarray(ver_acc.outcome)[accepted])
    hit = accepted & np.asarray(res.hit)
    loop_hit = np.asarray(res.hit_time)[hit] - np.asarray(res.first_plan_time)[hit]
    np.testing.assert_allclose(loop_hit, np.asarray(ver_acc.hit_time)[hit], atol=1e-6)
    np.testing.assert_array_equal(outcome[ok0], np.asarray(ver0.outcome)[ok0])
    # a ball for which the player never gave a usable plan is never struck by a stale plan: the arm stays at
    # q_init, and the ball is missed unless it flies into the resting racket (seed 7, 300 balls: one does)
    still, near = arm
    assert np.all(still[~accepted])
    assert np.all((outcome[~accepted] == Outcome.MISSED) | near[~accepted])


def test_closed_loop_outcomes_agree_with_plan_and_verify(loop_vs_planner):
    player, (res, *rest) = loop_vs_planner
    assert np.all(np.asarray(res.valid))
    _assert_loop_agrees_with_planner(res, *rest)


@pytest.mark.slow
@pytest.mark.parametrize("player", AGREE_PLAYERS)
def test_closed_loop_outcomes_agree_with_plan_and_verify_300(player):
    _assert_loop_agrees_with_planner(*_loop_against_planner(player, 300))


# The one-shot protocol (SimConfig.one_shot) ------------------------------------------------------------

LATE_Y = -3.0
"""y (m) the ball must have passed before the "late hold" player gives a usable plan."""


def _late_hold_plan(request, params, config, init=None):
    """The "hold" player, INFEASIBLE while the ball is still before y = ``LATE_Y``: its first plan fails."""
    plan = hold.plan_one(request, params, config)
    early = request.ball_pos[1] < LATE_Y
    return plan._replace(status=jnp.where(early, PlanStatus.INFEASIBLE, plan.status).astype(plan.status.dtype))


LATE_HOLD = Player("late-hold", _late_hold_plan)


@pytest.fixture(scope="module")
def late_hold_start():
    """Two trials at launch for the "late hold" player (the state does not depend on ``one_shot``), with 12
    observations in: the next planning tick asks the player, which sees the ball before LATE_Y."""
    from ttjax.sim import loop as loopmod

    cfg = sim.SimConfig(player=LATE_HOLD)
    env = sim.make_env(cfg)
    conds = sim.batch_conditions([sim.make_conditions(gun="centre", gun_pos_std=0.0, gun_vel_std=0.0)] * 2)
    state = jax.jit(jax.vmap(lambda k, c: loopmod.reset(k, c, cfg, env)))(sim.trial_keys(0, 2), conds)
    assert np.all(np.asarray(state.world.flight.pos[:, 1]) < LATE_Y)
    agent = state.agent._replace(estimate=state.agent.estimate._replace(n_obs=jnp.full((2,), cfg.n_obs_start)))
    return agent, state.world, conds


def _plan_steps(start, one_shot: str, n_steps: int) -> np.ndarray:
    """Player calls per trial after ``n_steps`` planning ticks of ``agent.plan_step`` from ``start``."""
    from ttjax.sim import agent as agentmod

    agent, world, conds = start
    cfg = sim.SimConfig(player=LATE_HOLD, one_shot=one_shot)
    period = int(cfg.plan_period(jnp.asarray(0.0)))
    step = jax.jit(lambda a, w: agentmod.plan_step(a, w, conds, cfg))
    for k in range(n_steps):
        agent = step(agent, world._replace(tick=jnp.full((2,), k * period)))
    assert not np.any(np.asarray(agent.planning.has_plan))  # every plan so far was unusable
    return np.asarray(agent.planning.n_calls)


def test_plan_once_never_asks_again_after_an_unusable_first_plan(late_hold_start):
    """With one_shot = "once" ([K18] Table 2) a ball whose first plan fails is never planned again (so it is
    missed); with "until_plan" the player is asked at every check tick until a plan passes."""
    np.testing.assert_array_equal(_plan_steps(late_hold_start, "once", 3), 1)
    np.testing.assert_array_equal(_plan_steps(late_hold_start, "until_plan", 3), 3)


@pytest.mark.slow
def test_plan_once_misses_a_ball_whose_first_plan_fails():
    """The whole loop: planning once, the "late hold" player's unusable first plan leaves the ball unplanned."""
    cfg = sim.SimConfig(player=LATE_HOLD, duration=0.5, one_shot="once")
    conds = sim.batch_conditions([sim.make_conditions(gun="centre", gun_pos_std=0.0, gun_vel_std=0.0)] * 2)
    res, _ = sim.make_simulator(cfg)(sim.trial_keys(0, 2), conds)
    np.testing.assert_array_equal(np.asarray(res.n_plan_calls), 1)
    assert np.all(np.isnan(np.asarray(res.first_plan_time)))
    assert np.all(np.asarray(res.outcome) != Outcome.RETURNED)


def test_one_shot_is_validated():
    with pytest.raises(ValueError, match=r"^one_shot: expected one of 'once', 'until_plan', got 'twice'$"):
        sim.SimConfig(one_shot="twice").validate()
