"""Tests of ttjax.physics.dynamics against MuJoCo's C inverse dynamics (mj_inverse, mj_fullM) on random states."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ttjax.params import WAMParams
from ttjax.physics import dynamics as D
from ttjax.physics import scene

WAM = WAMParams()
N_STATES = 50
RTOL = 1e-9  # relative to the largest joint torque of the state

# Compiled once each (the constants are pytree data, so a changed model reuses the compiled code).
_tau = jax.jit(D.inverse_dynamics)
_tau_batch = jax.jit(jax.vmap(D.inverse_dynamics, in_axes=(0, 0, 0, None)))


@jax.jit
def _mass_three_ways(q: jax.Array, dyn: D.ArmDynamics) -> tuple[jax.Array, jax.Array, jax.Array]:
    """M(q) + diag(armature) column by column (column j = τ(q, 0, e_j) − τ(q, 0, 0)), by ``mass_matrix``,
    and as the Jacobian ∂τ/∂q̈ (differentiability)."""
    zero = jnp.zeros(7, dtype=q.dtype)
    bias = D.inverse_dynamics(q, zero, zero, dyn)
    rows = jax.vmap(lambda e: D.inverse_dynamics(q, zero, e, dyn) - bias)(jnp.eye(7, dtype=q.dtype))
    columns = rows.T
    jac = jax.jacfwd(D.inverse_dynamics, argnums=2)(q, zero, zero, dyn)
    return columns, D.mass_matrix(q, dyn), jac


def _contact_free(model: mujoco.MjModel) -> mujoco.MjModel:
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return _contact_free(scene.load_model())


@pytest.fixture(scope="module")
def dyn(model: mujoco.MjModel) -> D.ArmDynamics:
    return D.arm_dynamics(model)


def _random_states(model: mujoco.MjModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n states (q within the joint ranges, |q̇| ≤ qd_max, |q̈| ≤ qdd_max), each (n, 7)."""
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range[_joint_ids(model)].T
    q = rng.uniform(lo, hi, size=(n, 7))
    qd = rng.uniform(-1, 1, size=(n, 7)) * np.asarray(WAM.qd_max)
    qdd = rng.uniform(-1, 1, size=(n, 7)) * np.asarray(WAM.qdd_max)
    return q, qd, qdd


def _joint_ids(model: mujoco.MjModel) -> np.ndarray:
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in scene.JOINT_NAMES])


def _mj_inverse(model: mujoco.MjModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """MuJoCo's qfrc_inverse on the arm's dofs for each state, everything else (the ball) at rest."""
    data = mujoco.MjData(model)
    qpos, qvel = scene.joint_qpos_addresses(model), scene.joint_qvel_addresses(model)
    out = []
    for qi, qdi, qddi in zip(np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(qdd), strict=True):
        data.qpos[:] = model.qpos0
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0  # the ball's free dofs do not accelerate
        data.qpos[qpos], data.qvel[qvel], data.qacc[qvel] = qi, qdi, qddi
        mujoco.mj_inverse(model, data)
        assert data.ncon == 0 and data.nefc == 0  # no contacts, no active limits
        out.append(data.qfrc_inverse[qvel].copy())
    return np.array(out)


def _relative_error(tau: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per-state max |τ − τ_ref| over the largest |τ_ref| of that state."""
    return np.max(np.abs(tau - ref), axis=-1) / np.max(np.abs(ref), axis=-1)


def test_matches_mj_inverse(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    q, qd, qdd = _random_states(model, N_STATES, seed=7)
    ref = _mj_inverse(model, q, qd, qdd)
    tau = np.array([_tau(*state, dyn) for state in zip(q, qd, qdd, strict=True)])
    assert tau.dtype == np.float64 and tau.shape == (N_STATES, 7)
    err = _relative_error(tau, ref)
    print(f"max relative error vs mj_inverse: {err.max():.2e} (torque scale up to {np.abs(ref).max():.1f} N m)")
    assert err.max() < RTOL
    # The comparison is not vacuous: velocity and acceleration terms are large against the tolerance.
    assert np.all(np.abs(ref).max(axis=-1) > 1.0)


def test_jit_vmap_batch(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    q, qd, qdd = _random_states(model, 16, seed=11)
    ref = _mj_inverse(model, q, qd, qdd)
    batched = _tau_batch(q, qd, qdd, dyn)
    assert batched.shape == (16, 7)
    assert _relative_error(np.asarray(batched), ref).max() < RTOL
    # Leading dimensions broadcast without vmap, too: (4, 4, 7) states and a shared zero velocity.
    grid = _tau(q.reshape(4, 4, 7), np.zeros(7), qdd.reshape(4, 4, 7), dyn)
    ref0 = _mj_inverse(model, q, np.zeros_like(qd), qdd)
    assert grid.shape == (4, 4, 7)
    assert _relative_error(np.asarray(grid).reshape(16, 7), ref0).max() < RTOL


def test_mass_matrix_matches_full_m(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    q, _, _ = _random_states(model, 8, seed=3)
    data = mujoco.MjData(model)
    qpos, qvel = scene.joint_qpos_addresses(model), scene.joint_qvel_addresses(model)
    for qi in q:
        data.qpos[:] = model.qpos0
        data.qpos[qpos] = qi
        mujoco.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, full)
        ref = full[np.ix_(qvel, qvel)]
        m, m_fn, jac = (np.asarray(x) for x in _mass_three_ways(qi, dyn))
        scale = np.abs(ref).max()
        np.testing.assert_allclose(m, ref, rtol=0, atol=RTOL * scale)
        np.testing.assert_allclose(m, m.T, rtol=0, atol=RTOL * scale)
        assert np.linalg.eigvalsh(0.5 * (m + m.T)).min() > 0
        np.testing.assert_allclose(m_fn, m, rtol=0, atol=RTOL * scale)
        np.testing.assert_allclose(jac, m, rtol=0, atol=RTOL * scale)


def test_gravity_at_zero(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    zero = np.zeros(7)
    ref = _mj_inverse(model, zero, zero, zero)[0]
    tau = np.asarray(jax.jit(D.gravity_torques)(zero, dyn))
    assert np.abs(ref).max() > 1.0  # the hanging arm's links are off their joint axes: gravity loads joints
    np.testing.assert_allclose(tau, ref, rtol=0, atol=RTOL * np.abs(ref).max())
    np.testing.assert_allclose(_tau(zero, zero, zero, dyn), tau, rtol=0, atol=1e-15 * np.abs(ref).max())


def test_gradient_matches_finite_differences(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    q, qd, qdd = (x[0] for x in _random_states(model, 1, seed=5))
    jac_q, jac_qd = jax.jit(jax.jacfwd(D.inverse_dynamics, argnums=(0, 1)))(q, qd, qdd, dyn)
    h = 1e-6
    for jac, arg in ((jac_q, 0), (jac_qd, 1)):
        fd = []
        for e in np.eye(7):
            plus, minus = [q, qd, qdd], [q, qd, qdd]
            plus[arg], minus[arg] = plus[arg] + h * e, minus[arg] - h * e
            fd.append((_mj_inverse(model, *plus)[0] - _mj_inverse(model, *minus)[0]) / (2 * h))
        fd = np.stack(fd, axis=1)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-6 * np.abs(fd).max())


def test_float32(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    q, qd, qdd = _random_states(model, 8, seed=13)
    ref = _mj_inverse(model, q, qd, qdd)
    tau = jax.jit(D.inverse_dynamics)(*(x.astype(np.float32) for x in (q, qd, qdd)), dyn)
    assert tau.dtype == jnp.float32
    assert _relative_error(np.asarray(tau, dtype=float), ref).max() < 1e-4


def test_moved_base_and_offset_joints() -> None:
    """A model with a rotated and shifted base, off-centre joint anchors, reference angles, joint springs and
    tilted gravity: every transform of the recursion differs from the plain WAM's."""
    model = _contact_free(scene.load_model())
    rng = np.random.default_rng(17)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "wam_base")
    quat = rng.normal(size=4)
    model.body_quat[base] = quat / np.linalg.norm(quat)
    model.body_pos[base] = rng.normal(size=3)
    joints, qpos = _joint_ids(model), scene.joint_qpos_addresses(model)
    model.jnt_pos[joints] = rng.uniform(-0.05, 0.05, size=(7, 3))
    model.qpos0[qpos] = rng.uniform(-0.3, 0.3, size=7)
    model.jnt_stiffness[joints] = rng.uniform(0.0, 5.0, size=7)
    model.qpos_spring[qpos] = rng.uniform(-0.5, 0.5, size=7)
    model.opt.gravity[:] = rng.normal(size=3) * 5.0
    dyn = D.arm_dynamics(model)
    q, qd, qdd = _random_states(model, 10, seed=19)
    ref = _mj_inverse(model, q, qd, qdd)
    tau = _tau_batch(q, qd, qdd, dyn)
    assert _relative_error(np.asarray(tau), ref).max() < RTOL
    # The plain WAM's constants give different torques here: the perturbation is seen.
    plain = _tau_batch(q, qd, qdd, D.arm_dynamics())
    assert _relative_error(np.asarray(plain), ref).max() > 1e-3


def test_lumps_racket_and_ignores_ball(model: mujoco.MjModel, dyn: D.ArmDynamics) -> None:
    link7 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "wam_link7")
    racket = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "racket")
    arm = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in scene.BODY_NAMES[1:8]]
    np.testing.assert_allclose(dyn.mass[-1], model.body_mass[link7] + model.body_mass[racket], rtol=1e-15)
    np.testing.assert_allclose(dyn.mass.sum(), model.body_mass[arm].sum() + model.body_mass[racket], rtol=1e-15)


def test_rejects_bad_input(dyn: D.ArmDynamics) -> None:
    with pytest.raises(ValueError, match="qd: expected shape"):
        D.inverse_dynamics(np.zeros(7), np.zeros(6), np.zeros(7), dyn)
    fluid = scene.load_model()
    fluid.opt.density = 1.2
    with pytest.raises(ValueError, match="fluid"):
        D.arm_dynamics(fluid)
