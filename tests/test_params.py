"""Parameter pytrees: defaults from SCIENCE.md, file round trips, and errors that name the field."""

import dataclasses

import jax
import pytest

from ttjax.params import Params, ParamsError, load_params, params_from_dict, params_to_dict, save_params


def test_defaults_are_the_published_values():
    p = Params()
    assert (p.ball.drag, p.ball.lift, p.ball.gravity) == (0.141, 0.001, -9.802)  # [K18] Table A.3
    assert (p.ball.table_friction, p.ball.table_restitution) == (0.102, 0.883)
    assert (p.ball.racket_friction, p.ball.racket_restitution) == (0.020, 0.788)
    assert p.table.y_net == pytest.approx(-2.53)
    assert p.table.y_far == pytest.approx(-3.91)
    assert p.wam.torque_max == (75.0, 125.0, 39.0, 30.0, 3.0, 4.0, 1.0)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_save_and_load_round_trip(tmp_path, suffix):
    p = params_from_dict({"ball": {"drag": 0.15}, "table": {"z": -0.95}, "wam": {"qd_max": [8.0] * 7}})
    path = save_params(p, tmp_path / f"params{suffix}")
    assert load_params(path) == p
    assert params_to_dict(load_params(path))["ball"]["drag"] == 0.15


def test_params_are_pytrees_of_leaves():
    leaves = jax.tree.leaves(Params())
    assert len(leaves) == 10 + 9 + 8 + 5 * 7
    doubled = jax.tree.map(lambda x: 2 * x, Params())
    assert doubled.ball.drag == pytest.approx(0.282)
    assert dataclasses.is_dataclass(doubled)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"ball": {"ball_radius": -0.02}}, "ball.ball_radius"),
        ({"ball": {"table_restitution": 1.2}}, "ball.table_restitution"),
        ({"ball": {"racket_restitution": -0.1}}, "ball.racket_restitution"),
        ({"ball": {"dragg": 0.1}}, "ball.dragg"),
        ({"balls": {}}, "balls"),
        ({"ball": {"drag": "fast"}}, "ball.drag"),
        ({"ball": {"drag": True}}, "ball.drag"),
        ({"wam": {"q_max": [1.0] * 6}}, "wam.q_max"),
        ({"wam": {"q_min": [3.0] * 7}}, "wam.q_min[0]"),
        ({"table": {"width": float("nan")}}, "table.width"),
        ({"ball": {"gravity": 9.8}}, "ball.gravity"),
    ],
)
def test_invalid_values_name_the_field(data, field):
    with pytest.raises(ParamsError, match=field.replace("[", r"\[").replace("]", r"\]")):
        params_from_dict(data)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ball]\nracket_restitution = 2.0\n")
    with pytest.raises(ParamsError, match=r"bad\.toml: ball\.racket_restitution"):
        load_params(bad)
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(ParamsError, match="broken.json"):
        load_params(broken)
    with pytest.raises(ParamsError, match="missing.toml"):
        load_params(tmp_path / "missing.toml")
