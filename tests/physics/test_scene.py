"""Tests of ttjax/scenes/*.xml and ttjax.physics.scene: loading (MuJoCo, MJX), agreement with ttjax.physics.kinematics, limits,
masses, and free flight of the ball with MuJoCo contacts off (docs/robot.md#mujoco-scene)."""

from __future__ import annotations

import shutil
import subprocess
import sys

import jax
import mujoco
import numpy as np
import pytest

from ttjax.params import BallParams, TableParams, WAMParams
from ttjax.physics import kinematics as K
from ttjax.physics import scene

WAM = WAMParams()
# The MPI test postures of docs/frame.md#initial-postures: right, centre, left.
POSTURES = np.array(
    [
        [1.0, -0.2, -0.1, 1.8, -1.57, 0.1, 0.3],
        [0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0],
        [-1.0, 0.0, 0.0, 1.5, -1.57, 0.1, 0.3],
    ]
)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return scene.load_model()


@pytest.fixture
def random_q() -> np.ndarray:
    """20 joint configurations uniformly within the joint limits, (20, 7)."""
    rng = np.random.default_rng(2018)
    return rng.uniform(np.asarray(WAM.q_min), np.asarray(WAM.q_max), size=(20, K.NUM_JOINTS))


def _set_arm(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray) -> None:
    data.qpos[scene.joint_qpos_addresses(model)] = q


def test_scene_contents(model: mujoco.MjModel) -> None:
    idx = scene.scene_indices(model)
    assert model.nu == 7 and model.nq == 7 + 7 and model.nv == 7 + 6
    assert len(set(idx.arm_qpos)) == 7 and idx.ball_qpos not in idx.arm_qpos
    for name in scene.BODY_NAMES:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0, name
    for name in ("table_top", "net", "floor", "ball"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) >= 0, name
    assert model.opt.timestep == pytest.approx(0.002)
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, BallParams().gravity])
    with pytest.raises(KeyError, match="no actuator named 'no_such_motor'"):
        scene.actuator_ids(model, ("no_such_motor",))


def test_wam_loads_alone() -> None:
    wam = scene.load_model("wam.xml")
    assert wam.nq == 7 and wam.nu == 7
    assert scene.racket_site_id(wam) >= 0
    with pytest.raises(KeyError, match="ball_free"):
        scene.ball_qpos_address(wam)


def test_geometry_matches_table_params(model: mujoco.MjModel) -> None:
    table, ball = TableParams(), BallParams()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    top, net, floor, ball_geom = geom("table_top"), geom("net"), geom("floor"), geom("ball")
    centre, half = data.geom_xpos[top], model.geom_size[top]
    np.testing.assert_allclose(centre[2] + half[2], table.z, atol=1e-12)
    np.testing.assert_allclose([centre[0] - half[0], centre[0] + half[0]], [-table.width / 2, table.width / 2])
    np.testing.assert_allclose([centre[1] - half[1], centre[1] + half[1]], [table.y_far, table.y_edge])
    np.testing.assert_allclose(data.geom_xpos[net][1], table.y_net, atol=1e-12)
    np.testing.assert_allclose(data.geom_xpos[net][2] + model.geom_size[net][2], table.z + table.net_height)
    np.testing.assert_allclose(model.geom_size[net][0], table.width / 2 + table.net_overhang)
    np.testing.assert_allclose(data.geom_xpos[floor][2], table.floor_z, atol=1e-12)
    np.testing.assert_allclose(model.geom_size[ball_geom][0], ball.ball_radius)
    np.testing.assert_allclose(model.body_mass[model.geom_bodyid[ball_geom]], ball.ball_mass)


def test_site_and_frames_match_kinematics(model: mujoco.MjModel, random_q: np.ndarray) -> None:
    data = mujoco.MjData(model)
    site = scene.racket_site_id(model)
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in scene.BODY_NAMES]
    qs = np.concatenate([random_q, POSTURES])
    pos, rot = K.racket_pose(qs)
    positions, rotations = K.link_frames(qs)
    normal = K.racket_normal(rot)
    for i, q in enumerate(qs):
        _set_arm(model, data, q)
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site_xpos[site], pos[i], rtol=0, atol=1e-6)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3)[:, 2], normal[i], rtol=0, atol=1e-6)
        np.testing.assert_allclose(data.xpos[bodies], positions[i], rtol=0, atol=1e-6)
        np.testing.assert_allclose(data.xmat[bodies].reshape(-1, 3, 3), rotations[i], rtol=0, atol=1e-6)


def test_site_velocity_matches_kinematics(model: mujoco.MjModel, random_q: np.ndarray) -> None:
    data = mujoco.MjData(model)
    site = scene.racket_site_id(model)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    qvel_adr = scene.joint_qvel_addresses(model)
    expected = K.racket_jacobian(random_q)
    for q, jac in zip(random_q, expected, strict=True):
        _set_arm(model, data, q)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        np.testing.assert_allclose(jacp[:, qvel_adr], jac, rtol=0, atol=1e-9)


def test_limits_match_params(model: mujoco.MjModel) -> None:
    qpos_adr = scene.joint_qpos_addresses(model)
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in scene.JOINT_NAMES]
    np.testing.assert_array_equal(model.jnt_qposadr[joints], qpos_adr)
    assert model.jnt_limited[joints].all()
    np.testing.assert_allclose(model.jnt_range[joints], np.stack([WAM.q_min, WAM.q_max], axis=-1), atol=0)
    actuators = scene.actuator_ids(model)
    assert model.actuator_ctrllimited[actuators].all()
    torque = np.asarray(WAM.torque_max)
    np.testing.assert_allclose(model.actuator_ctrlrange[actuators], np.stack([-torque, torque], axis=-1))
    np.testing.assert_array_equal(model.actuator_trnid[actuators, 0], joints)
    np.testing.assert_allclose(model.actuator_gear[actuators, 0], 1.0)
    assert (model.dof_damping[scene.joint_qvel_addresses(model)] > 0).all()
    assert (model.dof_armature[scene.joint_qvel_addresses(model)] > 0).all()


def test_masses_and_gravity_torques(model: mujoco.MjModel, random_q: np.ndarray) -> None:
    """Every body has mass; the arm can hold itself up within its torque limits anywhere in its range."""
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in scene.BODY_NAMES]
    assert (model.body_mass[bodies] > 0).all()
    assert model.body_subtreemass[bodies[1]] > 0
    assert (model.body_inertia[bodies] > 0).all()
    data = mujoco.MjData(model)
    qvel_adr = scene.joint_qvel_addresses(model)
    torques = []
    for q in np.concatenate([random_q, POSTURES]):
        _set_arm(model, data, q)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        torques.append(data.qfrc_bias[qvel_adr].copy())  # at rest the bias force is gravity alone
    torques = np.array(torques)
    assert (np.abs(torques) < np.asarray(WAM.torque_max)).all(), np.abs(torques).max(axis=0)
    # Hanging mount: joint 1's axis is vertical, so gravity never loads it; the shoulder always is.
    np.testing.assert_allclose(torques[:, 0], 0.0, atol=1e-9)
    assert np.abs(torques[:, 1]).max() > 1.0


def _fly_ball(model: mujoco.MjModel, start: np.ndarray, velocity: np.ndarray, steps: int) -> np.ndarray:
    """Ball positions (steps + 1, 3) stepping MuJoCo from ``start`` with ``velocity``; the arm is fixed."""
    idx = scene.scene_indices(model)
    data = mujoco.MjData(model)
    data.qpos[idx.arm_qpos] = POSTURES[1]
    data.qpos[idx.ball_qpos : idx.ball_qpos + 7] = [*start, 1.0, 0.0, 0.0, 0.0]
    data.qvel[idx.ball_qvel : idx.ball_qvel + 3] = velocity
    path = [data.qpos[idx.ball_qpos : idx.ball_qpos + 3].copy()]
    for _ in range(steps):
        mujoco.mj_step(model, data)
        path.append(data.qpos[idx.ball_qpos : idx.ball_qpos + 3].copy())
    return np.array(path)


def test_ball_flies_a_parabola_through_the_table(model: mujoco.MjModel) -> None:
    """With contacts off the ball follows MuJoCo's semi-implicit Euler parabola, straight through the table:
    v_n = v_0 + n g dt, p_n = p_0 + n dt v_0 + n (n + 1) / 2 g dt² (no drag, no contact)."""
    table, g, dt, steps = TableParams(), model.opt.gravity, model.opt.timestep, 100
    start, velocity = np.array([0.1, -2.0, table.z + 0.05]), np.array([0.5, 1.0, 0.0])
    path = _fly_ball(model, start, velocity, steps)
    n = np.arange(steps + 1)[:, None]
    expected = start + n * dt * velocity + 0.5 * n * (n + 1) * dt**2 * g
    np.testing.assert_allclose(path, expected, rtol=0, atol=1e-12)
    assert path[-1, 2] < table.z - 0.1  # passed through the table top


def test_ball_contacts_can_be_switched_on(model: mujoco.MjModel) -> None:
    table, radius = TableParams(), BallParams().ball_radius
    start, velocity = np.array([0.1, -2.0, table.z + 0.05]), np.array([0.5, 1.0, 0.0])
    try:
        scene.set_ball_contacts(model, True)
        path = _fly_ball(model, start, velocity, 100)
    finally:
        scene.set_ball_contacts(model, False)
    assert path[:, 2].min() > table.z + radius - 0.005  # resting on the table, at most a few mm deep
    assert model.geom_contype[scene.scene_indices(model).ball_geom] == 0


def test_mjx_step_matches_mujoco(model: mujoco.MjModel) -> None:
    """put_model accepts the scene (all contact pairs supported) and one jitted MJX step equals MuJoCo's."""
    from mujoco import mjx

    idx = scene.scene_indices(model)
    data = mujoco.MjData(model)
    data.qpos[idx.arm_qpos] = POSTURES[0]
    data.qvel[idx.arm_qvel] = np.linspace(-1.0, 1.0, 7)
    data.ctrl[idx.actuators] = 0.1 * np.asarray(WAM.torque_max)
    mjx_model = mjx.put_model(model)
    mjx_data = jax.jit(mjx.step)(mjx_model, mjx.put_data(model, data))
    mujoco.mj_step(model, data)
    site = idx.racket_site
    np.testing.assert_allclose(mjx_data.site_xpos[site], data.site_xpos[site], rtol=0, atol=1e-6)
    np.testing.assert_allclose(mjx_data.qpos, data.qpos, rtol=0, atol=1e-6)
    np.testing.assert_allclose(mjx_data.qvel, data.qvel, rtol=0, atol=1e-5)


def test_scene_path_override(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    default = scene.scene_path()
    assert default.name == "scene.xml" and default.parent.name == "scenes"
    shutil.copy(default.parent / "wam.xml", tmp_path / "wam.xml")
    monkeypatch.setenv(scene.SCENES_ENV, str(tmp_path))
    assert scene.scene_path("wam.xml") == tmp_path / "wam.xml"
    with pytest.raises(FileNotFoundError, match=scene.SCENES_ENV):
        scene.scene_path("scene.xml")


def test_scenes_are_package_data() -> None:
    """The scenes live inside the package and pyproject ships them: a plain (non-editable) install finds them."""
    import fnmatch
    import tomllib
    from importlib import resources
    from pathlib import Path

    shipped = resources.files("ttjax") / "scenes"
    names = sorted(p.name for p in Path(str(shipped)).iterdir() if p.suffix == ".xml")
    assert names == ["scene.xml", "wam.xml"]
    assert scene.scene_path() == Path(str(shipped / "scene.xml"))
    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    patterns = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["ttjax"]
    for name in names:
        assert any(fnmatch.fnmatch(f"scenes/{name}", pat) for pat in patterns), (name, patterns)


def test_mjx_imports_without_the_warp_notice() -> None:
    code = "import ttjax.physics.scene as s; m = s.import_mjx(); print('mjx' if hasattr(m, 'step') else 'none')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "mjx", out.stdout  # nothing else on stdout (no "Failed to import warp")


def test_import_stays_light() -> None:
    code = "import sys, ttjax.physics.scene; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
