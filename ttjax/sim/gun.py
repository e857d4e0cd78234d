"""Ball gun and cameras of the simulated setup (docs/frame.md#ball-guns, docs/estimation.md#cameras; [K18] §6, Fig. 9).

* The ball gun draws the initial ball state from N(mean, diag(std²)) per component (the MPI simulator's
  left / centre / right guns, docs/frame.md#ball-guns) with a configured spin.
* The cameras see the ball centre at ``camera_rate`` (60 Hz) with Gaussian noise, occasional gross
  outliers and dropped frames; frames reach the estimator after a latency.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.sim.config import Conditions

__all__ = ["sample_ball", "frame_due", "observe"]


def sample_ball(key: jax.Array, cond: Conditions) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Initial ball position (3,) m, velocity (3,) m/s and spin (3,) rad/s of one launch."""
    kp, kv = jax.random.split(key)
    dtype = cond.gun_pos.dtype
    pos = cond.gun_pos + cond.gun_pos_std * jax.random.normal(kp, (3,), dtype)
    vel = cond.gun_vel + cond.gun_vel_std * jax.random.normal(kv, (3,), dtype)
    return pos, vel, cond.spin


def frame_due(tick: jax.Array, dt: float, rate: float) -> jax.Array:
    """Whether a camera frame is taken at the end of tick ``tick`` (time (tick+1)·dt): frame k at k/rate."""
    f = lambda k: jnp.floor(k * dt * rate + 1e-9)
    return f(tick + 1) > f(tick)


def observe(key: jax.Array, pos: jax.Array, cond: Conditions) -> tuple[jax.Array, jax.Array]:
    """A camera measurement of the ball centre ``pos`` (3,): (measured position, seen flag).

    Gaussian noise of std ``obs_noise``; with probability ``outlier_prob`` an extra N(0, outlier_std²)
    error; with probability ``dropout_prob`` the frame is lost (seen False).
    """
    kn, ko, kw, kd = jax.random.split(key, 4)
    dtype = pos.dtype
    noise = cond.obs_noise * jax.random.normal(kn, (3,), dtype)
    outlier = jax.random.uniform(ko, (), dtype) < cond.outlier_prob
    noise = noise + jnp.where(outlier, cond.outlier_std, 0.0) * jax.random.normal(kw, (3,), dtype)
    seen = jax.random.uniform(kd, (), dtype) >= cond.dropout_prob
    return pos + noise, seen
