"""Parameter pytrees: defaults from docs/models.md#parameters, file round trips, and errors that name the field."""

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


def test_defaults_pass_validation():
    """Every field has a physical range and its default lies in it (a field without one is a KeyError)."""
    assert params_from_dict(params_to_dict(Params())) == Params()


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"ball": {"drag": 1e308}}, "ball.drag: must lie in [0, 10] 1/m, got 1e+308"),
        ({"ball": {"drag": 10**400}}, "ball.drag: must be finite"),
        ({"ball": {"lift": float("inf")}}, "ball.lift: must be finite, got inf"),
        ({"ball": {"ball_mass": 0}}, "ball.ball_mass: must lie in (0, 10] kg, got 0"),
        ({"ball": {"table_friction": 50.0}}, "ball.table_friction: must lie in [0, 5], got 50"),
        ({"ball": {"gravity": 9.81}}, "ball.gravity: must lie in [-100, 0) m/s², got 9.81 (signed: negative"),
        ({"ball": {"gravity": -981.0}}, "ball.gravity: must lie in [-100, 0) m/s², got -981"),
        ({"table": {"length": 276.0}}, "table.length: must lie in (0, 10] m, got 276"),
        ({"table": {"z": -910.0}}, "table.z: must lie in [-10, 10] m, got -910"),
        ({"wam": {"zhr": 505.0}}, "wam.zhr: must lie in [-2, 2] m, got 505"),
        ({"wam": {"qd_max": [0.0] * 7}}, "wam.qd_max[0]: must lie in (0, 100] rad/s, got 0"),
        ({"wam": {"qd_max": [10.0] * 6 + [-1.0]}}, "wam.qd_max[6]: must lie in (0, 100] rad/s, got -1"),
        ({"wam": {"qdd_max": [200.0] * 3 + [1e12] * 4}}, "wam.qdd_max[3]: must lie in (0, 10000] rad/s², got 1e+12"),
        ({"wam": {"torque_max": [0.0] * 7}}, "wam.torque_max[0]: must lie in (0, 1000] N·m, got 0"),
        ({"wam": {"q_max": [180.0] * 7}}, "wam.q_max[0]: must lie in [-10, 10] rad, got 180"),
    ],
)
def test_physically_impossible_values_are_errors(data, message):
    """Non-finite, non-positive where positivity is physical, and absurdly large values name the field and
    the range; joint tuples are checked entry by entry."""
    with pytest.raises(ParamsError) as info:
        params_from_dict(data)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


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
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00drag")
    with pytest.raises(ParamsError, match=r"binary\.toml: not a text file"):
        load_params(binary)
    wrong = tmp_path / "params.yaml"
    wrong.write_text("ball: {}\n")
    with pytest.raises(ParamsError, match=r"params\.yaml: unknown parameters format '\.yaml'"):
        load_params(wrong)
    huge = tmp_path / "huge.json"
    huge.write_text('{"ball": {"drag": 1' + "0" * 5000 + "}}")
    with pytest.raises(ParamsError, match=r"huge\.json: not valid JSON"):
        load_params(huge)


def test_files_with_a_byte_order_mark_load(tmp_path):
    """Windows editors write a UTF-8 byte-order mark; it is not part of the TOML/JSON."""
    for name, text in (("bom.toml", "[ball]\ndrag = 0.15\n"), ("bom.json", '{"ball": {"drag": 0.15}}')):
        path = tmp_path / name
        path.write_text(text, encoding="utf-8-sig")
        assert load_params(path).ball.drag == 0.15
