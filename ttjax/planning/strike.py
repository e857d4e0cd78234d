"""What the optimising players share: the strike problem's data, its decision vector, and the initial guess.

The decision vector of both [K18] players is x = (q_f, q̇_f, T): the hitting posture, the joint velocities at
the hit and the hitting time, 2n + 1 = 15 numbers. ``StrikeProblem`` holds everything else as data (a pytree),
so one jitted function serves every ball and ``vmap`` batches them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import ik, limits, targets, trajectory
from ttjax.planning.types import StrikeRequest

__all__ = [
    "StrikeProblem",
    "split",
    "join",
    "segments",
    "limit_constraints",
    "joint_hessian",
    "racket_curvature",
    "HitState",
    "hit_state",
    "effort",
    "bounds",
    "hitting_window",
    "initial_guess",
    "SHOULDER",
    "REACH",
    "EFFORT_SCALE",
    "sanitize",
    "sanitize_request",
]

SHOULDER = np.array([0.0, 0.0, -0.346])
"""Shoulder centre of the hanging WAM in the base frame (the first joint's offset ZSFE, pointing down)."""

REACH = 1.10
"""Largest distance from the shoulder at which the racket centre can be placed with a usable normal, m
(the kinematic maximum is ≈ 1.155 m with the arm stretched)."""


class StrikeProblem(NamedTuple):
    """Data of one ball's strike problem (a pytree; batched by ``vmap``).

    Attributes:
      q0, qd0: arm state at the start of the strike (7,).
      q_rest: rest posture of the return (7,); T_rest: return duration, s.
      table: desired racket quantities on the predicted path (``targets.HitTable``; path (K, 3)).
      spin: ball spin (3,), rad/s.
      t_lo, t_hi: admissible hitting times, s (after the bounce, ball within reach).
      face: racket face used, ±1.
      weights: per-joint effort weights R (7,).
      params: the setup.
      sigma: the sigma points' predicted paths of a robust plan (``ttjax.planning.robust.SigmaPaths``), or
        None (the mean-state plan).
      margins: the Defensive Player's task margins (3,), m: from the court's side and far edges, behind the
        net line, and above the net's top (``PlannerConfig.defensive_margins``); None: the defaults.
    """

    q0: jax.Array
    qd0: jax.Array
    q_rest: jax.Array
    T_rest: jax.Array
    table: targets.HitTable
    spin: jax.Array
    t_lo: jax.Array
    t_hi: jax.Array
    face: jax.Array
    weights: jax.Array
    params: Params
    sigma: object = None
    margins: jax.Array | None = None


def split(x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """x = (q_f, q̇_f, T) ↦ its three parts."""
    return x[:7], x[7:14], x[14]


def join(q_f: jax.Array, qd_f: jax.Array, T: jax.Array) -> jax.Array:
    return jnp.concatenate([q_f, qd_f, jnp.reshape(T, (1,))])


def segments(x: jax.Array, p: StrikeProblem) -> tuple[trajectory.Cubic, trajectory.Cubic]:
    """Strike (7–8) and return (36–37) cubics of the decision vector."""
    q_f, qd_f, T = split(x)
    return trajectory.strike_and_return(p.q0, p.qd0, q_f, qd_f, T, p.q_rest, p.T_rest)


EFFORT_SCALE = 1e-3
"""Scale of the acceleration cost in the objective (rad²/s³ → O(1) numbers for the solver)."""


def effort(x: jax.Array, p: StrikeProblem) -> jax.Array:
    """[K18] (30): ∫ q̈ᵀRq̈ over the strike and the return, scaled by ``EFFORT_SCALE``."""
    strike, ret = segments(x, p)
    return EFFORT_SCALE * (trajectory.cost(strike, p.weights) + trajectory.cost(ret, p.weights))


LIMIT_MARGIN = 1e-3
"""Kept inside every joint limit (rad for positions, a fraction of the limit for speeds and accelerations),
ten times the solver's feasibility tolerance, so that accepted plans satisfy the limits exactly."""


def limit_constraints(x: jax.Array, p: StrikeProblem, include_return: bool = True) -> jax.Array:
    """Joint position, speed and acceleration limits over the whole strike (and return), ≤ 0 when met.

    [K18] (34–35, 38–40; 57–58 for the Defensive Player). Speed and acceleration terms are divided by
    their limits so every entry is a fraction of its limit (rad for positions); ``LIMIT_MARGIN`` is kept.
    """
    q_f, qd_f, T = split(x)
    terms = limits.strike_limit_terms(
        p.q0, p.qd0, q_f, qd_f, T, p.q_rest, p.T_rest, p.params.wam, include_return=include_return
    )
    return terms.reshape(-1) + LIMIT_MARGIN


def joint_hessian(x: jax.Array, p: StrikeProblem, w_limits: jax.Array, include_return: bool = True) -> jax.Array:
    """∇²ₓ[effort(x) + w_limitsᵀ limit_constraints(x)] exactly, (15, 15), from one 3 × 3 block per joint.

    The effort (30) and the limit terms (38–40) are sums over the joints of functions of that joint's
    (q_f,i, q̇_f,i) and the hitting time T only, so their Hessian is seven 3 × 3 blocks on (q_f,i, q̇_f,i, T)
    that overlap in the (T, T) entry: small forward-over-forward Hessians vmapped over the joints instead of
    a 15-direction pass over everything. The return (36–37) and its terms depend on (q_f,i, q̇_f,i) alone
    (T_rest is fixed), so its part of a block is a 2 × 2 Hessian of its own: the strike's 3 × 3 pass no
    longer carries the return, whose rows and column in T are zero.
    ``w_limits``: weights of ``limit_constraints``' rows (4·7 or 8·7).
    """
    q_f, qd_f, T = split(x)
    wam = p.params.wam
    dtype = x.dtype
    vec = lambda a: jnp.broadcast_to(jnp.asarray(a, dtype), (7,))
    rows = 8 if include_return else 4
    w = jnp.reshape(w_limits, (rows, 7))  # limit_constraints flattens (rows, joints) row-major
    one = lambda a: jnp.reshape(a, (1,))

    def segment(c, weight, lims, w_rows):
        e = EFFORT_SCALE * trajectory.cost(c, one(weight))
        if w_rows is None:
            return e
        return e + jnp.sum(w_rows * limits.segment_limit_terms(c, *map(one, lims))[:, 0])

    def strike_part(u, q0, qd0, weight, lims, w_joint):  # (q_f,i, q̇_f,i, T) ↦ the strike's share
        return segment(trajectory.cubic(one(q0), one(qd0), one(u[0]), one(u[1]), u[2]), weight, lims, w_joint[:4])

    def return_part(u, q_rest, weight, lims, w_joint):  # (q_f,i, q̇_f,i) ↦ the return's share
        c = trajectory.cubic(one(u[0]), one(u[1]), one(q_rest), jnp.zeros((1,), dtype), p.T_rest)
        return segment(c, weight, lims, w_joint[4:] if include_return else None)

    hessian = lambda f: jax.jacfwd(jax.jacfwd(f))
    lims = tuple(map(vec, (wam.q_min, wam.q_max, wam.qd_max, wam.qdd_max)))
    weights = vec(p.weights)
    u = jnp.stack([q_f, qd_f, jnp.broadcast_to(T, (7,))], axis=1)  # (7, 3)
    b = jax.vmap(hessian(strike_part), in_axes=(0, 0, 0, 0, 0, 1))(u, vec(p.q0), vec(p.qd0), weights, lims, w)
    b_ret = jax.vmap(hessian(return_part), in_axes=(0, 0, 0, 0, 1))(u[:, :2], vec(p.q_rest), weights, lims, w)
    return _assemble(b.at[:, :2, :2].add(b_ret))  # (7, 3, 3)


def _assemble(b: jax.Array) -> jax.Array:
    """The (15, 15) Hessian of x = (q_f, q̇_f, T) from the joints' 3 × 3 blocks b (7, 3, 3) on (q_f,i, q̇_f,i, T):
    the (q_f, q̇_f) part is four diagonal 7 × 7 blocks (one broadcast product with the identity, no
    per-block assembly), the T row and column the blocks' third row, (T, T) their sum."""
    eye = jnp.eye(7, dtype=b.dtype)
    qq = (jnp.transpose(b[:, :2, :2], (1, 0, 2))[..., None] * eye[None, :, None, :]).reshape(14, 14)  # δ_ij b_i[a, c]
    t_col = jnp.swapaxes(b[:, :2, 2], 0, 1).reshape(14, 1)  # (q_f, q̇_f) order: a-major
    t_row = jnp.swapaxes(b[:, 2, :2], 0, 1).reshape(1, 14)
    tt = jnp.sum(b[:, 2, 2]).reshape(1, 1)
    return jnp.concatenate([jnp.concatenate([qq, t_col], axis=1), jnp.concatenate([t_row, tt], axis=1)], axis=0)


def racket_curvature(h_qq: jax.Array, h_qqd: jax.Array, h_tt: jax.Array | float = 0.0) -> jax.Array:
    """The (15, 15) Hessian in x = (q_f, q̇_f, T) of a function of the racket state (q_f, q̇_f) and of T
    separately: its (q_f, q_f) block h_qq, its (q_f, q̇_f) block h_qqd (the racket velocity J(q_f) q̇_f is
    affine in q̇_f, so the (q̇_f, q̇_f) block is zero) and its (T, T) entry h_tt."""
    dtype = h_qq.dtype
    z7, z1 = jnp.zeros((7, 7), dtype), jnp.zeros((7, 1), dtype)
    tt = jnp.reshape(jnp.asarray(h_tt, dtype), (1, 1))
    return jnp.concatenate(
        [
            jnp.concatenate([h_qq, h_qqd, z1], axis=1),
            jnp.concatenate([h_qqd.T, z7, z1], axis=1),
            jnp.concatenate([z1.T, z1.T, tt], axis=1),
        ]
    )


def bounds(p: StrikeProblem) -> tuple[jax.Array, jax.Array]:
    """Box bounds of x: joint limits for q_f, speed limits for q̇_f, the hitting window for T."""
    wam = p.params.wam
    dtype = p.q0.dtype
    lo = jnp.concatenate([jnp.asarray(wam.q_min, dtype), -jnp.asarray(wam.qd_max, dtype), jnp.reshape(p.t_lo, (1,))])
    hi = jnp.concatenate([jnp.asarray(wam.q_max, dtype), jnp.asarray(wam.qd_max, dtype), jnp.reshape(p.t_hi, (1,))])
    return lo, hi


class HitState(NamedTuple):
    """Racket and predicted ball at the hitting time T of a decision vector (each (3,))."""

    racket_pos: jax.Array
    racket_normal: jax.Array  # of the face in use (face · normal of ttjax.physics.kinematics)
    racket_vel: jax.Array
    ball_pos: jax.Array
    ball_vel: jax.Array


def hit_state(x: jax.Array, p: StrikeProblem) -> HitState:
    """The racket (kinematics of q_f, q̇_f) and the ball (interpolated on the path) at T."""
    q_f, qd_f, T = split(x)
    tab = p.table
    pos, normal, vel = kinematics.racket_hit_state(q_f, qd_f, p.params.wam)
    normal = p.face * normal
    b = targets.interpolate(tab.ball_pos, T, tab.dt)
    bv = targets.interpolate(tab.ball_vel, T, tab.dt)
    return HitState(pos, normal, vel, b, bv)


class Window(NamedTuple):
    """Admissible hitting times on a predicted path and whether the ball can be hit at all."""

    t_lo: jax.Array
    t_hi: jax.Array
    t_guess: jax.Array
    valid: jax.Array


def _linear_root(t0, dt, f0, f1):
    """Time in [t0, t0 + dt] where the linear interpolant of f (f0 at t0, f1 at t0 + dt) vanishes."""
    den = f0 - f1
    return t0 + dt * f0 / jnp.where(den != 0, den, 1.0)


def hitting_window(pred: predictmod.Prediction, q0: jax.Array, params: Params, margin: float = 0.02) -> Window:
    """Hitting times after a legal bounce on the robot's court with the ball within reach.

    Valid when the ball may be struck (``predict.legal_incoming``: it bounces on the robot's court, or already
    did) and some later sample lies within
    ``REACH`` of the shoulder above the table-top plane. The initial guess is the time the ball crosses the
    plane y = y_racket(q0) (the current racket's y, as a virtual hitting plane), or the middle of the window.
    The window's ends and the guess lie between samples: each condition is a margin (time after the bounce,
    distance inside the reach, height above the table top) whose sign change is located by linear
    interpolation between the neighbouring samples, so they do not depend on the sampling step beyond
    O(dt²) (the planner predicts every 10 ms).
    """
    t = pred.t
    dt = t[1] - t[0]
    last = t.shape[0] - 1
    bounce_ok = predictmod.legal_incoming(pred, params.table)
    dist = jnp.linalg.norm(pred.pos - SHOULDER.astype(pred.pos.dtype), axis=-1)
    margins = jnp.stack(
        [
            t - (predictmod.strike_after(pred) + margin),
            REACH - dist,
            pred.pos[..., 2] - (params.table.z + params.ball.ball_radius),  # samples after a floor contact rest
        ],
        axis=-1,
    )  # (K, 3), all > 0 where the ball may be struck
    ok = jnp.all(margins > 0, axis=-1)
    any_ok = jnp.any(ok)
    k_lo = jnp.argmax(ok)
    k_hi = last - jnp.argmax(ok[::-1])
    # entry: the latest root among the conditions that were not yet met at the sample before
    before, at = margins[jnp.maximum(k_lo - 1, 0)], margins[k_lo]
    entry = jnp.max(jnp.where(before <= 0, _linear_root(t[k_lo] - dt, dt, before, at), -jnp.inf))
    t_lo = jnp.where(k_lo > 0, entry, t[k_lo])
    # exit: the earliest root among the conditions no longer met at the sample after
    at, after = margins[k_hi], margins[jnp.minimum(k_hi + 1, last)]
    leave = jnp.min(jnp.where(after <= 0, _linear_root(t[k_hi], dt, at, after), jnp.inf))
    t_hi = jnp.where(k_hi < last, leave, t[k_hi])
    t_lo = jnp.where(any_ok, t_lo, t[1])
    t_hi = jnp.where(any_ok, t_hi, t[-1])
    y_racket = kinematics.racket_pose(q0, params.wam)[0][1]
    y = pred.pos[..., 1]
    crossing = ok & (y >= y_racket)
    k_c = jnp.argmax(crossing)
    y_prev = y[jnp.maximum(k_c - 1, 0)]
    between = (k_c > 0) & (y_prev < y_racket)
    t_cross = jnp.where(between, _linear_root(t[k_c] - dt, dt, y_prev - y_racket, y[k_c] - y_racket), t[k_c])
    t_guess = jnp.where(jnp.any(crossing), jnp.clip(t_cross, t_lo, t_hi), 0.5 * (t_lo + t_hi))
    return Window(t_lo, t_hi, t_guess, bounce_ok & any_ok)


def initial_guess(
    p_table: targets.HitTable,
    q0: jax.Array,
    t_guess: jax.Array,
    params: Params,
    comfort: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """x₀ for the optimisers: IK to the ball at t_guess with the desired normal, q̇_f = J⁺v_des (64).

    Both racket faces are tried; the one with the smaller IK residual wins. Returns (x0, face, ik_error).
    """
    dt = p_table.dt
    b = targets.interpolate(p_table.ball_pos, t_guess, dt)
    n_des = targets.interpolate(p_table.racket_normal, t_guess, dt)
    n_des = n_des / jnp.linalg.norm(n_des)
    v_des = targets.interpolate(p_table.racket_vel, t_guess, dt)

    target = b - params.ball.ball_radius * n_des  # the racket centre when the ball touches the face (31)

    def attempt(face):
        res = ik.solve_ik(target, n_des, q0, params.wam, comfort=comfort, face=face)
        return res, res.pos_error + 0.2 * res.normal_error

    # both faces in one batched solve: one loop of 2-wide steps instead of two loops (half the ops, compile)
    res, err = jax.vmap(attempt)(jnp.array([1.0, -1.0], q0.dtype))
    use_p = err[0] <= err[1]
    q_f = jnp.where(use_p, res.q[0], res.q[1])
    face = jnp.where(use_p, 1.0, -1.0).astype(q0.dtype)
    qd_f = ik.velocity_ik(q_f, v_des, params.wam)
    qd_max = jnp.asarray(params.wam.qd_max, q0.dtype)
    qd_f = jnp.clip(qd_f, -0.9 * qd_max, 0.9 * qd_max)
    return join(q_f, qd_f, t_guess), face, jnp.min(err)


def sanitize(a: jax.Array, fallback: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(a, True) if every entry of a is finite, else (fallback, False): nothing downstream sees a NaN."""
    finite = jnp.all(jnp.isfinite(a))
    return jnp.where(finite, a, fallback), finite


def sanitize_request(
    request: StrikeRequest, params: Params, t_land_default: float
) -> tuple[StrikeRequest, jax.Array, jax.Array]:
    """A request with its non-finite inputs replaced by harmless values (and t_land ≤ 0.05 s by the default).

    Returns (request, ball_ok, inputs_ok): ball_ok False where the ball's state or spin is not finite (status
    INVALID_BALL), inputs_ok False where another input is bad (INVALID_INPUT); nothing downstream sees a NaN.
    """
    q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest = request
    dtype = q0.dtype
    ball_pos, ok_p = sanitize(ball_pos, jnp.array([0.0, -4.11, -0.76], dtype))
    ball_vel, ok_v = sanitize(ball_vel, jnp.array([0.0, 4.0, 3.84], dtype))
    spin, ok_s = sanitize(spin, jnp.zeros(3, dtype))
    q_rest, ok_r = sanitize(q_rest, jnp.zeros(7, dtype))
    q0, ok_q = sanitize(q0, q_rest)
    qd0, ok_qd = sanitize(qd0, jnp.zeros(7, dtype))
    goal, ok_g = sanitize(goal, targets.default_goal(params).astype(dtype))
    t_land_ok = jnp.isfinite(t_land) & (t_land > 0.05)
    t_land = jnp.where(t_land_ok, t_land, t_land_default)
    request = StrikeRequest(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest)
    return request, ok_p & ok_v & ok_s, ok_r & ok_q & ok_qd & ok_g & t_land_ok
