"""Tests of ttjax.physics.kinematics: MPI reference vectors (docs/robot.md#chain), Jacobians, batching, transforms."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHARED, TEST_DATA

from ttjax.params import WAMParams
from ttjax.physics import kinematics as K

N = 6  # configurations per test; one batch size keeps JAX's per-shape compilation caches warm
REFERENCE_FILES = [TEST_DATA / "kinematics_vectors.json", SHARED / "kinematics_vectors.json"]


def _random_q(rng: np.random.Generator, n: int, wam: WAMParams | None = None) -> np.ndarray:
    """``n`` joint configurations drawn uniformly within the joint limits, (n, 7)."""
    wam = WAMParams() if wam is None else wam
    return rng.uniform(np.asarray(wam.q_min), np.asarray(wam.q_max), size=(n, K.NUM_JOINTS))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20110501)


@pytest.mark.parametrize("path", REFERENCE_FILES, ids=["tests-data", "shared"])
def test_reference_vectors(path: Path) -> None:
    if not path.is_file():
        pytest.skip(f"reference vectors not present at {path}")
    entries = json.loads(path.read_text())
    assert len(entries) > 0
    q = np.array([e["q"] for e in entries])
    qd = np.array([e["qdot"] for e in entries])
    state = K.racket_state(q, qd)
    np.testing.assert_allclose(state.pos, [e["racket_pos"] for e in entries], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.normal, [e["racket_normal"] for e in entries], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state.vel, [e["racket_vel"] for e in entries], rtol=0, atol=1e-9)


def test_pose_agrees_with_state_and_frames(rng: np.random.Generator) -> None:
    q = _random_q(rng, N)
    pos, rot = K.racket_pose(q)
    positions, rotations = K.link_frames(q)
    state = K.racket_state(q, np.zeros_like(q))
    assert positions.shape == (N, 9, 3) and rotations.shape == (N, 9, 3, 3)
    np.testing.assert_array_equal(pos, positions[:, -1])
    np.testing.assert_array_equal(rot, rotations[:, -1])
    np.testing.assert_array_equal(state.pos, pos)
    np.testing.assert_array_equal(state.normal, K.racket_normal(rot))
    np.testing.assert_array_equal(state.vel, 0.0)


def _central_differences(q: np.ndarray, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians (n, 3, 7) of the racket centre and normal at each of ``q`` (n, 7)."""
    steps = h * np.eye(K.NUM_JOINTS)
    ahead_pos, ahead_rot = K.racket_pose(q[:, None, :] + steps)
    behind_pos, behind_rot = K.racket_pose(q[:, None, :] - steps)
    d_pos = (np.asarray(ahead_pos) - np.asarray(behind_pos)) / (2 * h)
    d_normal = (np.asarray(K.racket_normal(ahead_rot)) - np.asarray(K.racket_normal(behind_rot))) / (2 * h)
    return np.swapaxes(d_pos, -1, -2), np.swapaxes(d_normal, -1, -2)


def test_jacobians_match_finite_differences(rng: np.random.Generator) -> None:
    q = _random_q(rng, N)
    fd_pos, fd_normal = _central_differences(q)
    np.testing.assert_allclose(K.racket_jacobian(q), fd_pos, rtol=0, atol=1e-8)
    np.testing.assert_allclose(K.normal_jacobian(q), fd_normal, rtol=0, atol=1e-8)


def test_jacobians_match_autodiff(rng: np.random.Generator) -> None:
    q = jnp.asarray(_random_q(rng, N))
    pose_and_normal = lambda x: (K.racket_pose(x)[0], K.racket_normal(K.racket_pose(x)[1]))
    auto_pos, auto_normal = jax.jit(jax.vmap(jax.jacfwd(pose_and_normal)))(q)
    np.testing.assert_allclose(K.racket_jacobian(q), auto_pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(K.normal_jacobian(q), auto_normal, rtol=0, atol=1e-12)


def test_velocities_are_time_derivatives(rng: np.random.Generator) -> None:
    """vel and normal_rate equal d/dt of pos and normal along q(t) = q + t q̇ (central differences in t)."""
    q, qd = _random_q(rng, N), rng.normal(size=(N, K.NUM_JOINTS))
    state = K.racket_state(q, qd)
    h = 1e-6
    ahead, behind = K.racket_state(q + h * qd, qd), K.racket_state(q - h * qd, qd)
    np.testing.assert_allclose(state.vel, (ahead.pos - behind.pos) / (2 * h), rtol=0, atol=1e-7)
    np.testing.assert_allclose(state.normal_rate, (ahead.normal - behind.normal) / (2 * h), rtol=0, atol=1e-7)


def test_normal_is_unit_and_rotations_are_proper(rng: np.random.Generator) -> None:
    q = _random_q(rng, N)
    _, rotations = K.link_frames(q)
    eye = np.broadcast_to(np.eye(3), rotations.shape)
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, -1, -2), eye, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, rtol=0, atol=1e-12)
    normal = K.racket_state(q, q).normal
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0, rtol=0, atol=1e-12)


def test_link_lengths_follow_params(rng: np.random.Generator) -> None:
    """Consecutive frame origins lie |t_i| apart for any q, with default and altered link constants."""
    altered = dataclasses.replace(WAMParams(), zhr=0.6, ywr=-0.05, zwfe=0.2, racket_offset=0.35)
    for wam in (WAMParams(), altered):
        w = wam
        offsets = [
            (0, 0, w.zsfe), (0, 0, 0), (w.zhr, 0, 0), (0, w.yeb, w.zeb), (w.zwr, w.ywr, 0), (0, 0, w.zwfe),
            (0, 0, 0), (0, 0, w.racket_offset),
        ]  # fmt: skip
        positions, _ = K.link_frames(_random_q(rng, N), wam)
        gaps = np.linalg.norm(np.diff(positions, axis=-2), axis=-1)
        expected = np.broadcast_to(np.linalg.norm(offsets, axis=-1), gaps.shape)
        np.testing.assert_allclose(gaps, expected, rtol=0, atol=1e-12)


def test_batching_matches_loop(rng: np.random.Generator) -> None:
    q = _random_q(rng, N).reshape(2, N // 2, K.NUM_JOINTS)
    qd = rng.normal(size=q.shape)
    batched = K.racket_state(q, qd)
    vmapped = jax.jit(jax.vmap(jax.vmap(K.racket_state)))(q, qd)
    jac = K.racket_jacobian(q)
    assert batched.pos.shape == (2, N // 2, 3) and batched.rot.shape == (2, N // 2, 3, 3)
    assert jac.shape == (2, N // 2, 3, 7)
    for i in range(2):
        for j in range(N // 2):
            single = K.racket_state(q[i, j], qd[i, j])
            for got, via_vmap, want in zip(batched, vmapped, single, strict=True):
                np.testing.assert_allclose(got[i, j], want, rtol=0, atol=1e-14)
                np.testing.assert_allclose(via_vmap[i, j], want, rtol=0, atol=1e-14)
            np.testing.assert_allclose(jac[i, j], K.racket_jacobian(q[i, j]), rtol=0, atol=1e-14)


def test_state_broadcasts_q_against_qd(rng: np.random.Generator) -> None:
    q = _random_q(rng, 1)[0]
    qd = rng.normal(size=(N, K.NUM_JOINTS))
    state = K.racket_state(q, qd)
    assert state.pos.shape == (N, 3) and state.rot.shape == (N, 3, 3)
    np.testing.assert_allclose(state.vel, qd @ np.asarray(K.racket_jacobian(q)).T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(state.vel[2], K.racket_state(q, qd[2]).vel, rtol=0, atol=1e-14)


def test_jit_matches_eager_with_traced_params(rng: np.random.Generator) -> None:
    q, qd = _random_q(rng, N), rng.normal(size=(N, K.NUM_JOINTS))
    eager = K.racket_state(q, qd)
    jitted = jax.jit(K.racket_state)(q, qd, WAMParams())
    for a, b in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)


def test_grad_through_pose(rng: np.random.Generator) -> None:
    """grad of a scalar of the racket pose equals the Jacobian-transpose product."""
    q = jnp.asarray(_random_q(rng, 1)[0])
    target = jnp.array([0.1, -0.6, -0.9])
    loss = lambda x: 0.5 * jnp.sum((K.racket_pose(x)[0] - target) ** 2)
    expected = K.racket_jacobian(q).T @ (K.racket_pose(q)[0] - target)
    np.testing.assert_allclose(jax.jit(jax.grad(loss))(q), expected, rtol=0, atol=1e-12)


def test_float32_stays_float32(rng: np.random.Generator) -> None:
    q = jnp.asarray(_random_q(rng, N), jnp.float32)
    pos, rot = jax.jit(K.racket_pose)(q)
    assert pos.dtype == jnp.float32 and rot.dtype == jnp.float32
    np.testing.assert_allclose(pos, K.racket_pose(np.asarray(q, np.float64))[0], rtol=0, atol=1e-5)


def test_wrong_joint_count_is_an_error() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 7\)"):
        K.racket_pose(jnp.zeros(6))
    with pytest.raises(ValueError, match="qd"):
        K.racket_state(jnp.zeros(7), jnp.zeros((2, 3)))
