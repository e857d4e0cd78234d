"""Bad arguments of the public planning API (``ttjax.plan``, ``plan_vhp``, ``compile_planner``): a TypeError or
ValueError naming the argument, raised from shapes and dtypes alone, before anything is traced or compiled."""

import numpy as np
import pytest

import ttjax
from ttjax.planning.planner import compile_planner
from ttjax.planning.players import vhp

Q0 = np.array([0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0])
POS, VEL = np.array([0.0, -3.3, -0.35]), np.array([0.0, 3.8, 1.8])


def _plan(**override):
    args = dict(q0=Q0, qd0=np.zeros(7), ball_pos=POS, ball_vel=VEL)
    args.update(override)
    kw = {"player": "focused"} | {k: args.pop(k) for k in list(args) if k not in ("q0", "qd0", "ball_pos", "ball_vel")}
    return ttjax.plan(args["q0"], args["qd0"], args["ball_pos"], args["ball_vel"], **kw)


CASES = [
    (dict(params={"ball": {}}), TypeError, "params: expected a ttjax.Params"),
    (dict(q0=None), TypeError, "q0: expected a numeric array, got NoneType"),
    (dict(qd0="zeros"), TypeError, "qd0: expected a numeric array, got str"),
    (dict(ball_pos=["a", "b", "c"]), TypeError, "ball_pos: expected a numeric array, got dtype <U1"),
    (dict(ball_vel=[[0, 1, 2], [1, 2]]), ValueError, "ball_vel: not an array"),
    (dict(q0=np.zeros(6)), ValueError, r"q0: expected shape \(..., 7\), got \(6,\)"),
    (dict(ball_pos=np.zeros((2, 3)), ball_vel=np.zeros((3, 3))), ValueError, r"ball_vel: batch shape \(3,\)"),
    (dict(ball_pos=np.zeros((2, 3)), t_land=np.full(5, 0.6)), ValueError, r"t_land: batch shape \(5,\)"),
    (dict(goal=np.zeros((4, 3)), ball_pos=np.zeros((2, 3))), ValueError, "goal: batch shape"),
    (dict(t_land="0.6"), TypeError, "t_land: expected a numeric array"),
    (dict(spin=None, goal="centre"), TypeError, "goal: expected a numeric array"),
    (dict(config={"t_land": 0.6}), TypeError, "config: expected a PlannerConfig"),
    (dict(init={}), TypeError, "init: expected a previous Plan"),
    (dict(player=3), TypeError, "player: expected one of"),
    (dict(player="smash"), ValueError, "player: unknown 'smash'"),
]


@pytest.mark.parametrize(("override", "error", "message"), CASES, ids=[c[2][:40] for c in CASES])
def test_plan_names_the_bad_argument(override, error, message):
    with pytest.raises(error, match=message):
        _plan(**override)


def test_plan_vhp_names_the_plane():
    with pytest.raises(ValueError, match=r"y_vhp: batch shape \(3,\)"):
        vhp.plan_vhp(Q0, np.zeros(7), np.zeros((2, 3)), np.zeros((2, 3)), y_vhp=np.array([-0.6, -0.5, -0.4]))
    with pytest.raises(TypeError, match="params: expected a ttjax.Params"):
        vhp.plan_vhp(Q0, np.zeros(7), POS, VEL, params=dict(ball=None))


@pytest.mark.parametrize(
    ("kw", "error", "message"),
    [
        (dict(batch=0), ValueError, "batch: expected a positive int, got 0"),
        (dict(batch=2.0), ValueError, "batch: expected a positive int"),
        (dict(batch=1, params={}), TypeError, "params: expected a ttjax.Params"),
        (dict(batch=1, config="fast"), TypeError, "config: expected a PlannerConfig"),
        (dict(batch=1, player="vhp"), ValueError, "player: 'vhp' is solved in closed form"),
        (dict(batch=1, dtype=np.int32), TypeError, "dtype: expected a floating dtype"),
    ],
)
def test_compile_planner_names_the_bad_argument(kw, error, message):
    batch = kw.pop("batch")
    with pytest.raises(error, match=message):
        compile_planner(batch, **kw)
