"""Strike planning: constraints met by solved plans, statuses of invalid balls, batching, warm starts."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ttjax
from ttjax.bench.plan import gun_batch
from ttjax.compilation import count_compilations
from ttjax.physics import ball, kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import targets
from ttjax.planning.planner import PROGRAMS, PlannerConfig, compile_planner, plan
from ttjax.planning.players import focused
from ttjax.planning.types import PlanStatus
from ttjax.planning.verify import Outcome, verify_plan

P = ttjax.Params()
Q_CENTRE = jnp.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])


def _after_launch(pos, vel, t=0.2):
    pred = predictmod.predict(jnp.asarray(pos), jnp.asarray(vel), None, P, horizon=t)
    return pred.pos[-1], pred.vel[-1]


BALL_A = _after_launch([0.4, -4.11, -0.76], [-1.08, 4.80, 3.84])  # the left gun's mean ball
BALL_B = _after_launch([0.0, -4.11, -0.76], [0.0, 4.5, 3.6])
NO_BOUNCE = _after_launch([0.0, -4.11, -0.76], [0.0, 7.0, 3.84])  # flies past the table
PAST_ROBOT = (jnp.array([0.0, 0.3, -0.4]), jnp.array([0.0, 3.0, 0.0]))
"""A ball beyond the robot's base, flying away: within reach at once, but no strike can catch it."""
T_LAND = jnp.array([0.6, 0.6, 0.6, 0.6, 0.6, jnp.nan])  # the last ball: a bad t_land, not a bad ball


@pytest.fixture(scope="module")
def focused_batch():
    pos = jnp.stack([BALL_A[0], jnp.array([jnp.nan, -3.0, -0.5]), NO_BOUNCE[0], BALL_B[0], PAST_ROBOT[0], BALL_A[0]])
    vel = jnp.stack([BALL_A[1], jnp.array([0.0, 4.0, 2.0]), NO_BOUNCE[1], BALL_B[1], PAST_ROBOT[1], BALL_A[1]])
    return pos, vel, plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="focused", t_land=T_LAND)


def test_invalid_balls_get_their_status_and_no_nan(focused_batch):
    _, _, pl = focused_batch
    status = np.asarray(pl.status)
    assert status[1] == PlanStatus.INVALID_BALL  # NaN input
    assert status[2] == PlanStatus.INVALID_BALL  # no bounce on the robot's court
    assert status[4] == PlanStatus.INFEASIBLE  # may be struck (legal, within reach) but not caught: as for the VHP
    assert status[5] == PlanStatus.INVALID_INPUT  # a good ball with a bad t_land
    assert bool(pl.ok[0]) and bool(pl.ok[3])
    n = status.shape[0]
    for leaf in jax.tree.leaves(pl._replace(cost=jnp.zeros(n), eq_violation=jnp.zeros(n), ineq_violation=jnp.zeros(n))):
        assert bool(jnp.all(jnp.isfinite(leaf)))


def test_solved_focused_plan_meets_the_racket_constraints(focused_batch):
    pos, vel, pl = focused_batch
    goal = targets.default_goal(P)
    for i in (0, 3):
        # the planner predicts an accurate integration of (9) (RK4), so check against one (RK4 at 2 ms)
        pred = predictmod.predict(pos[i], vel[i], None, P, horizon=1.6, integrator="rk4")
        T = pl.T[i]
        k = int(jnp.round(T / 0.002))
        b = pred.pos[k] + (T - pred.t[k]) * pred.vel[k]
        s = kinematics.racket_state(pl.q_f[i], pl.qd_f[i])
        touch = s.pos + P.ball.ball_radius * pl.face[i] * s.normal
        assert float(jnp.linalg.norm(touch - b)) < 2e-3  # (31): ball touching the face (2 ms path, interpolated)
        o = targets.outgoing_velocity(b, None, goal, 0.6, P)
        v_des, n_des = ball.racket_inverse(pred.vel[k], None, o, P.ball)
        assert float(jnp.linalg.norm(pl.face[i] * s.normal - n_des)) < 2e-2  # (32)
        assert float(jnp.linalg.norm(s.vel - v_des)) < 5e-2  # (33)
        # the equality residuals the solver saw are within its tolerance
        assert float(pl.eq_violation[i]) < 1e-4


def test_focused_plans_verify_as_returned_near_the_goal(focused_batch):
    pos, vel, pl = focused_batch
    check = verify_plan(pl, pos, vel, None, P)
    outcome = np.asarray(check.outcome)
    assert outcome[2] == Outcome.NOT_VALID
    for i in (0, 3):
        assert outcome[i] == Outcome.RETURNED
        assert bool(check.limits_ok[i])
        assert float(jnp.linalg.norm(check.landing[i, :2] - targets.default_goal(P)[:2])) < 0.1
        assert float(check.offset[i]) < 0.02


def test_batched_equals_looped_and_warm_start_needs_fewer_iterations(focused_batch):
    pos, vel, pl = focused_batch
    # "looped": each ball planned on its own (replicated to the batch shape, so the compiled planner is
    # reused); every element must equal the corresponding element of the mixed batch.
    for i in (0, 3):
        n = pos.shape[0]
        alone = plan(
            Q_CENTRE, jnp.zeros(7), jnp.broadcast_to(pos[i], (n, 3)), jnp.broadcast_to(vel[i], (n, 3)), player="focused"
        )
        np.testing.assert_allclose(alone.q_f[0], pl.q_f[i], atol=1e-8)
        np.testing.assert_allclose(alone.T[0], pl.T[i], atol=1e-10)
        assert int(alone.status[0]) == int(pl.status[i])
    with count_compilations() as seen:
        again = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="focused", init=pl)
    # a warm start re-traces the preparation (it reads the previous plan) but reuses the cold batch's solve
    assert seen.traces[PROGRAMS["prepare"]] == 1 and seen.traces[PROGRAMS["solve"]] == 0, seen.traces
    converged = [i for i in (0, 3) if int(pl.status[i]) == PlanStatus.CONVERGED]
    assert converged, "no cold solve converged: the warm-start comparison needs one"
    for i in (0, 3):
        assert bool(again.ok[i])
        assert int(again.iterations[i]) <= int(pl.iterations[i])
    for i in converged:  # a certified cold solve restarted at its own solution must finish sooner
        assert int(again.iterations[i]) < int(pl.iterations[i])
        assert float(again.cost[i]) <= float(pl.cost[i]) * (1 + 1e-3) + 1e-9  # no worse than the cold start
    assert int(again.status[1]) == PlanStatus.INVALID_BALL


def test_a_repeated_plan_call_traces_nothing(focused_batch):
    """``plan`` on shapes it has planned before runs compiled programs only: no trace at all, not even of
    the constraints' shapes (that alone cost ≈ 130 ms a call, 30 times a single ball's plan)."""
    pos, vel, pl = focused_batch
    with count_compilations() as seen:
        again = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="focused", t_land=T_LAND)
    assert sum(seen.traces.values()) == 0, seen.traces
    np.testing.assert_array_equal(np.asarray(again.status), np.asarray(pl.status))
    np.testing.assert_array_equal(np.asarray(again.q_f), np.asarray(pl.q_f))


def test_threads_change_no_plan(focused_batch):
    """The fixture's batch of 6 ran its solve stage in parts on threads (``solve_threads`` None: the
    cores); one part, the same program unsplit, gives the same plans bit for bit."""
    from ttjax.planning.stages import solve_parts

    if solve_parts(6, PlannerConfig(), "focused") < 2:
        pytest.skip("one CPU core here: the fixture's batch was not split")
    pos, vel, pl = focused_batch
    one = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="focused", t_land=T_LAND, config=PlannerConfig(solve_threads=1))
    for name in ("q_f", "qd_f", "T", "status", "iterations", "cost"):
        np.testing.assert_array_equal(np.asarray(getattr(one, name)), np.asarray(getattr(pl, name)), err_msg=name)


@pytest.fixture(scope="module")
def defensive_batch():
    """Defensive plans of four balls (the left gun's and a centre ball, twice) and their verification."""
    pos = jnp.stack([BALL_A[0], BALL_B[0], BALL_A[0], BALL_B[0]])
    vel = jnp.stack([BALL_A[1], BALL_B[1], BALL_A[1], BALL_B[1]])
    pl = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="defensive")
    return pl, verify_plan(pl, pos, vel, None, P)


@functools.cache
def _centre_gun_balls():
    """``ttjax bench plan``'s success balls of the centre gun (seed 3, 100 balls, 0.2 s after launch), whose
    robot posture is ``Q_CENTRE``."""
    pos, vel, _ = gun_batch("centre", 100, 3)
    return pos, vel


FOCUSED_SLOW_BALLS = [57, 71, 3, 14, 24, 39]
"""Centre-gun balls (``_centre_gun_balls``) whose Focused plan ended at the budget (80) before the solver's
trust region shrank when the Newton step lost to the Cauchy step and its penalty rose to the KKT residual's
inverse after Newton steps (issue 10): 57, 71 INFEASIBLE, the others MAX_ITERATIONS."""
DEFENSIVE_SLOW_BALLS = [13, 28, 47, 60]
"""The same for the Defensive Player (budget 150; 47 INFEASIBLE, the others MAX_ITERATIONS), whose penalty
grew to 1e4–1e5 at violations below the tolerance."""


def test_focused_balls_that_hit_the_budget_converge(focused_batch):
    """Issue 10: these balls now end CONVERGED, well inside the budget, and are returned when executed.
    Six balls: the shapes of ``focused_batch``, so its compiled planner is reused."""
    pos, vel = (a[np.array(FOCUSED_SLOW_BALLS)] for a in _centre_gun_balls())
    pl = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="focused", t_land=jnp.full(len(FOCUSED_SLOW_BALLS), 0.6))
    assert np.all(np.asarray(pl.status) == PlanStatus.CONVERGED), (pl.status, pl.iterations)
    assert int(jnp.max(pl.iterations)) < PlannerConfig().solver.max_iterations
    assert np.all(np.asarray(verify_plan(pl, pos, vel, None, P).outcome) == Outcome.RETURNED)


def test_defensive_balls_that_hit_the_budget_converge(defensive_batch):
    """As above for the Defensive Player (four balls: the shapes of ``defensive_batch``)."""
    pos, vel = (a[np.array(DEFENSIVE_SLOW_BALLS)] for a in _centre_gun_balls())
    pl = plan(Q_CENTRE, jnp.zeros(7), pos, vel, player="defensive")
    assert np.all(np.asarray(pl.status) == PlanStatus.CONVERGED), (pl.status, pl.iterations)
    assert int(jnp.max(pl.iterations)) < PlannerConfig().defensive_iterations
    assert np.all(np.asarray(verify_plan(pl, pos, vel, None, P).outcome) == Outcome.RETURNED)


def test_defensive_plan_lands_on_the_opponents_court(defensive_batch):
    pl, check = defensive_batch
    assert bool(jnp.all(pl.ok)), pl.status
    assert bool(jnp.all(check.outcome == Outcome.RETURNED)), check.outcome
    assert bool(jnp.all(ball.court_side(check.landing, P.table) == -1))


ROBUST_NET_LINE = 0.45
"""How far behind the net line a Defensive return must land, m: the 0.2 m kept from the court's other edges
plus the 0.26 m by which 9 of 10 hit balls of [K18] Fig. 9b (unknown topspin through the EKF, 50 Hz
corrections) came back shorter than planned (README, "Why the Defensive Player's corrections")."""
ROBUST_NET_CLEARANCE = 0.1
"""Clearance above the net's top (+ r_B) a Defensive return must keep, m: at 0.05 m, 4 of 48 hit balls of
Fig. 9b met the net."""


def test_defensive_returns_keep_a_robust_distance_from_the_net(defensive_batch):
    """[K18] (44–49) with ``PlannerConfig``'s margins: the verified return lands ``ROBUST_NET_LINE`` behind the
    net line and crosses ``ROBUST_NET_CLEARANCE`` above the net, not on the constraints' old 0.2 m / 0.05 m."""
    pl, check = defensive_batch
    returned = np.asarray(check.outcome) == Outcome.RETURNED
    assert returned.all(), check.outcome
    behind = P.table.y_net - np.asarray(check.landing)[:, 1]
    clearance = np.asarray(check.net_height) - P.table.net_height - P.ball.ball_radius
    assert behind.min() >= ROBUST_NET_LINE, behind
    assert clearance.min() >= ROBUST_NET_CLEARANCE, clearance
    # and the configured margins themselves, within the few mm by which the executed contact (2 ms ticks)
    # moves the landing from the planned one
    cfg = PlannerConfig()
    assert behind.min() >= cfg.defensive_net_line_margin - 0.02, behind
    assert clearance.min() >= cfg.defensive_net_clearance - 0.02, clearance


def test_defensive_margins_are_validated():
    with pytest.raises(ValueError, match="defensive_net_line_margin: expected a finite distance >= 0 m, got -0.1"):
        PlannerConfig(defensive_net_line_margin=-0.1)


def test_bad_arguments_raise_named_errors():
    with pytest.raises(ValueError, match="player"):
        plan(Q_CENTRE, jnp.zeros(7), BALL_A[0], BALL_A[1], player="smash")
    with pytest.raises(ValueError, match="q0"):
        plan(jnp.zeros(6), jnp.zeros(7), BALL_A[0], BALL_A[1])
    with pytest.raises(ValueError, match="ball_vel"):
        plan(Q_CENTRE, jnp.zeros(7), BALL_A[0], jnp.zeros(2))


def test_focused_problem_equalities_are_zero_at_a_constructed_solution():
    # Build x from the kinematics so that (31–33) hold exactly for a fake path: residual must vanish.
    from ttjax.planning import strike

    q_f = Q_CENTRE + 0.1
    qd_f = jnp.linspace(-1.0, 1.0, 7)
    s = kinematics.racket_state(q_f, qd_f)
    K = 20
    ball_at = s.pos + P.ball.ball_radius * s.normal  # the ball touching the face
    tab = targets.HitTable(
        jnp.asarray(0.01),
        jnp.broadcast_to(ball_at, (K, 3)),
        jnp.zeros((K, 3)),
        jnp.zeros((K, 3)),
        jnp.broadcast_to(s.vel, (K, 3)),
        jnp.broadcast_to(s.normal, (K, 3)),
    )
    prob = strike.StrikeProblem(
        Q_CENTRE,
        jnp.zeros(7),
        Q_CENTRE,
        jnp.asarray(1.0),
        tab,
        jnp.zeros(3),
        jnp.asarray(0.05),
        jnp.asarray(0.15),
        jnp.asarray(1.0),
        jnp.ones(7),
        P,
    )
    x = strike.join(q_f, qd_f, jnp.asarray(0.1))
    np.testing.assert_allclose(focused.equalities(x, prob), 0.0, atol=1e-12)
    assert float(jnp.max(jnp.abs(focused.equalities(x + 0.01, prob)))) > 1e-3


@pytest.mark.slow
def test_compile_planner_runs_without_recompiling():
    planner = compile_planner(1, player="focused", config=PlannerConfig())
    z3 = jnp.zeros((1, 3))
    out = planner(
        Q_CENTRE[None],
        jnp.zeros((1, 7)),
        BALL_A[0][None],
        BALL_A[1][None],
        z3,
        targets.default_goal(P)[None],
        jnp.array([0.6]),
        P,
        Q_CENTRE[None],
    )
    assert bool(out.ok[0])
    # a Params of host numbers is converted once and kept: an equal Params, the device copy, or the same again
    # give the same plan; another Params is not served the kept copy
    ball = (Q_CENTRE[None], jnp.zeros((1, 7)), BALL_A[0][None], BALL_A[1][None], z3, targets.default_goal(P)[None])
    other = dataclasses.replace(P, ball=dataclasses.replace(P.ball, drag=0.5 * P.ball.drag))
    given = (ttjax.Params(), jax.tree.map(jnp.asarray, P), other, P)
    plans = [planner(*ball, jnp.array([0.6]), params, Q_CENTRE[None]) for params in given]
    for same in (plans[0], plans[1], plans[3]):
        assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), same, out))
    assert not bool(jnp.all(plans[2].q_f == out.q_f)) and bool(plans[2].ok[0])
    with pytest.raises(ValueError, match=r"q0: this planner was compiled for shape \(1, 7\)"):  # other shapes
        planner(Q_CENTRE[None].repeat(2, 0), jnp.zeros((2, 7)), z3, z3, z3, z3, jnp.zeros(2), P, Q_CENTRE[None])
    with pytest.raises(ValueError, match=r"t_land: this planner was compiled for shape \(1,\)"):
        planner(Q_CENTRE[None], jnp.zeros((1, 7)), z3, z3, z3, z3, jnp.zeros(()), P, Q_CENTRE[None])
    with pytest.raises(TypeError, match="params: expected a ttjax.Params"):
        planner(Q_CENTRE[None], jnp.zeros((1, 7)), z3, z3, z3, z3, jnp.zeros(1), {}, Q_CENTRE[None])


@pytest.mark.parametrize("name", ["focused_start_fraction", "defensive_start_fraction"])
@pytest.mark.parametrize("value", [-0.1, 1.5, True, float("nan")])
def test_planner_config_checks_start_fractions(name, value):
    with pytest.raises(ValueError, match=f"^{name}: "):
        PlannerConfig(**{name: value})


def test_batch_mode_follows_the_config_and_the_backend():
    from ttjax.planning.planner import batch_mode

    auto = PlannerConfig()
    assert jax.default_backend() == "cpu"  # the suite runs on the CPU; on a GPU "auto" is "lanes" for both
    assert [batch_mode(1, auto, p) for p in ("focused", "defensive")] == ["one", "one"]
    assert batch_mode(100, auto, "focused") == "sequential"
    assert batch_mode(100, auto, "defensive") == "lanes"  # 25 lanes (a quarter of the batch)
    assert batch_mode(6, auto, "defensive") == "vmap"  # no more balls than lanes (at least 8)
    assert batch_mode(100, PlannerConfig(batch_solve="lanes"), "focused") == "lanes"
    assert batch_mode(100, PlannerConfig(batch_solve="sequential"), "defensive") == "sequential"
    with pytest.raises(ValueError, match="^batch_solve: expected one of auto, sequential, lanes, got 'map'"):
        PlannerConfig(batch_solve="map")


def test_start_fraction_is_the_players_own():
    config = PlannerConfig(focused_start_fraction=0.25, defensive_start_fraction=0.75)
    assert (config.start_fraction("focused"), config.start_fraction("defensive")) == (0.25, 0.75)


@pytest.mark.slow
def test_cold_start_time_is_moved_the_configured_fraction_towards_the_window_end():
    # T0 = t_g + f (t_hi − t_g), t_g the window's crossing guess (f = 0): the IK start is solved there.
    from ttjax.planning import pipeline, strike
    from ttjax.planning.types import StrikeRequest

    pos, vel = BALL_A
    request = StrikeRequest(
        Q_CENTRE, jnp.zeros(7), pos, vel, jnp.zeros(3), targets.default_goal(P), jnp.asarray(0.6), Q_CENTRE
    )
    # each player starts at its own fraction: the Focused Player's 0 and 0.5, the Defensive Player's 1
    configs = {0.0: ("focused", 0.0, 1.0), 0.5: ("focused", 0.5, 1.0), 1.0: ("defensive", 0.0, 1.0)}
    prepared = {
        f: jax.jit(
            lambda r, player=player, fp=fp, dp=dp: pipeline.prepare(
                r, P, PlannerConfig(focused_start_fraction=fp, defensive_start_fraction=dp), player=player
            )
        )(request)
        for f, (player, fp, dp) in configs.items()
    }
    t_g, t_hi = float(prepared[0.0].x0[14]), float(prepared[0.0].problem.t_hi)
    pred = predictmod.predict(pos, vel, None, P, dt=0.01, horizon=1.6, integrator="rk4", events="table")
    assert abs(t_g - float(strike.hitting_window(pred, Q_CENTRE, P).t_guess)) < 1e-12
    assert t_hi - t_g > 0.05  # the test means something: the guess lies well inside the window
    assert abs(float(prepared[0.5].x0[14]) - (t_g + 0.5 * (t_hi - t_g))) < 1e-12
    assert abs(float(prepared[1.0].x0[14]) - t_hi) < 1e-12
    for f in (0.5, 1.0):  # the posture is the IK at the new time: the racket meets the ball there
        x0, prob = prepared[f].x0, prepared[f].problem
        assert float(jnp.max(jnp.abs(focused.equalities(x0, prob)[:3]))) < 2e-2


def test_hitting_window_ends_do_not_depend_on_the_sampling_step():
    # The window's ends and the guess are located between samples: a 10 ms prediction gives the same
    # window as a 0.5 ms one of the same flight to a fraction of a millisecond (not to the 10 ms grid).
    from ttjax.planning import strike

    for pos, vel in (BALL_A, BALL_B):
        windows = [
            strike.hitting_window(
                predictmod.predict(pos, vel, None, P, dt=dt, horizon=1.6, integrator="rk4", events="table"), Q_CENTRE, P
            )
            for dt in (0.01, 0.0005)
        ]
        coarse, fine = windows
        assert bool(coarse.valid) and bool(fine.valid)
        for name in ("t_lo", "t_hi", "t_guess"):
            assert abs(float(getattr(coarse, name) - getattr(fine, name))) < 3e-4, name
