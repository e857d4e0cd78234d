"""Players as seen by the closed loop: one function per trial, ``PlayerFn``, returning a ``Plan``.

The simulator never depends on how a plan is made. ``get_player`` maps a name to a ``PlayerFn``:

* "vhp", "focused", "defensive": ``ttjax.planning.planner.plan`` ([M11]; [K18] §4–5), imported when first used;
  "vhp@Y" is the VHP player of ``ttjax.planning.players.vhp.plan_vhp`` with its plane at y = Y m (e.g. "vhp@-0.7",
  the planes of [K18] Table 2);
* "plane": a compact virtual-hitting-plane player ([M11] §IV, [K18] §6.1) assembled from ttjax's own
  pieces — ``ball.predict`` to the plane y = y_VHP after the bounce, the boundary value problem (21) for
  the outgoing velocity (``targets.outgoing_velocity``), the inverted racket model (16)
  (``ball.racket_inverse``), IK near the rest posture and q̇_f = J⁺v (64); the arm holds q₀ and strikes
  late enough to stay inside the limits (``Plan.t_start``, as the VHP player). No optimisation of T; useful
  as a baseline and while the full planners are not available;
* "hold": the arm stays where it is (a plan with q_f = q₀, q̇_f = 0), for tests.

A ``PlayerFn`` takes unbatched arguments (the loop vmaps it over trials):
``(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params) -> Plan``. A player that can be
warm-started also takes ``init``, a previous ``Plan`` (or None) whose (q_f, q̇_f, T, face, multipliers)
start its solver, T already measured from the new plan's start ([K18]'s online corrections; see
``ttjax.planning.planner.plan_one``); a plan of status INVALID_BALL in ``init`` means "no previous plan" (a cold
start). ``accepts_init`` tells the loop whether to pass it: the planner players take it (the VHP ignores
it), the built-ins do not.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Callable

import jax.numpy as jnp

from ttjax.params import Params
from ttjax.physics import ball as ballmod
from ttjax.physics import predict as predictmod
from ttjax.planning import ik, targets, trajectory
from ttjax.planning.types import Plan, PlanStatus

__all__ = [
    "PlayerFn",
    "get_player",
    "accepts_init",
    "is_player",
    "vhp_plane",
    "make_plan",
    "hold_player",
    "fixed_player",
    "plane_player",
    "PLANNER_PLAYERS",
]

PlayerFn = Callable[..., Plan]
PLANNER_PLAYERS = ("vhp", "focused", "defensive")
T_REST = 1.0  # return duration, s ([K18] §4)
POSTURE_MARGIN = 0.1  # the "plane" player's hitting posture stays this far inside the joint limits, rad


def make_plan(q0, qd0, q_f, qd_f, T, q_rest, status, face=1.0) -> Plan:
    """A ``Plan`` from its cubic ends, with zero cost / violation fields (for players without a solver)."""
    z = jnp.zeros_like(jnp.asarray(T))
    return Plan(
        q0=q0,
        qd0=qd0,
        q_f=q_f,
        qd_f=qd_f,
        T=jnp.asarray(T),
        q_rest=q_rest,
        T_rest=z + T_REST,
        face=z + face,
        status=jnp.asarray(status, jnp.int32),
        cost=z,
        eq_violation=z,
        ineq_violation=z,
        iterations=jnp.zeros((), jnp.int32),
    )


def hold_player(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params) -> Plan:
    """Stay at q₀ (test player): a converged plan with q_f = q₀, q̇_f = 0, T = 0.5 s."""
    return make_plan(q0, qd0, q0, jnp.zeros_like(qd0), jnp.asarray(0.5, q0.dtype), q0, PlanStatus.CONVERGED)


@functools.cache
def fixed_player(q_f: tuple[float, ...], qd_f: tuple[float, ...], T: float) -> PlayerFn:
    """A test player that always plans the cubic to the hand-chosen state (q_f, q̇_f) in T seconds.

    Cached so equal arguments give the same (hashable, static) function.
    """

    def player(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params) -> Plan:
        qf = jnp.asarray(q_f, q0.dtype)
        return make_plan(q0, qd0, qf, jnp.asarray(qd_f, q0.dtype), jnp.asarray(T, q0.dtype), q_rest, 0)

    return player


def plane_player(
    q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params: Params, *, y_plane: float = -0.5
) -> Plan:
    """Virtual hitting plane player ([M11] §IV; [K18] §6.1) from ttjax's building blocks; see module doc."""
    pred = predictmod.predict(ball_pos, ball_vel, spin, params, dt=0.004, horizon=1.2, integrator="rk4")
    y = pred.pos[:, 1]
    after_bounce = pred.t > predictmod.strike_after(pred)
    cross = after_bounce[:-1] & (y[:-1] < y_plane) & (y[1:] >= y_plane)
    k = jnp.argmax(cross)
    found = jnp.any(cross) & predictmod.legal_incoming(pred, params.table)
    w = (y_plane - y[k]) / jnp.where(found, y[k + 1] - y[k], 1.0)
    b = pred.pos[k] + w * (pred.pos[k + 1] - pred.pos[k])
    v_in = pred.vel[k] + w * (pred.vel[k + 1] - pred.vel[k])
    T = pred.t[k] + w * (pred.t[k + 1] - pred.t[k])
    out = targets.outgoing_velocity(b, spin, goal, t_land, params)
    v_r, n_r = ballmod.racket_inverse(v_in, spin, out, params.ball)
    # IK POSTURE_MARGIN inside the limits: a posture on a limit, left at speed, is reached by crossing it.
    m = POSTURE_MARGIN
    wam_ik = dataclasses.replace(
        params.wam, q_min=jnp.asarray(params.wam.q_min) + m, q_max=jnp.asarray(params.wam.q_max) - m
    )
    sols = [ik.solve_ik(b, n_r, q_rest, wam_ik, face=f) for f in (1.0, -1.0)]
    err = lambda s: s.pos_error + s.normal_error
    use_plus = err(sols[0]) <= err(sols[1])
    pick = lambda a, b_: jnp.where(use_plus, a, b_)
    q_f = pick(sols[0].q, sols[1].q)
    face = pick(1.0, -1.0)
    qd_f = ik.velocity_ik(q_f, v_r, params.wam)
    ok_ik = pick(sols[0].pos_error, sols[1].pos_error) < 0.01
    ok_ik &= pick(sols[0].normal_error, sols[1].normal_error) < 0.01
    T = jnp.where(found, T, 0.5)
    # [M11]'s awaiting stage: hold q₀, then strike late enough to stay inside the limits (``Plan.t_start``).
    durations = trajectory.STRIKE_DURATIONS
    t_start = trajectory.strike_start(q0, qd0, q_f, qd_f, T, params.wam, durations, tol=0.0).t_start
    strike, ret = trajectory.strike_and_return(q0, qd0, q_f, qd_f, T - t_start, q_rest, T_REST)
    viol = jnp.maximum(
        jnp.max(jnp.stack([jnp.max(v) for v in trajectory.limit_violations(strike, params.wam)])),
        jnp.max(jnp.stack([jnp.max(v) for v in trajectory.limit_violations(ret, params.wam)])),
    )
    status = jnp.where(
        ~found,
        PlanStatus.INVALID_BALL,
        jnp.where(ok_ik & (viol <= 0.0), PlanStatus.CONVERGED, PlanStatus.INFEASIBLE),
    )
    plan = make_plan(q0, qd0, q_f, qd_f, T, q_rest, status, face)
    pos_error = pick(sols[0].pos_error, sols[1].pos_error)
    return plan._replace(ineq_violation=viol, eq_violation=pos_error, t_start=t_start)


def _planner_player(name: str) -> PlayerFn:
    try:
        from ttjax.planning import planner
    except ImportError as e:  # the planners live in ttjax.planning.planner
        raise ValueError(f"player: {name!r} needs ttjax.planning.planner, which is not available ({e})") from None

    def player(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params, init=None) -> Plan:
        return planner.plan(
            q0, qd0, ball_pos, ball_vel, player=name, spin=spin, goal=goal, t_land=t_land, params=params, init=init
        )

    return player


def _vhp_plane_player(y_vhp: float) -> PlayerFn:
    from ttjax.planning.players import vhp

    def player(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params) -> Plan:
        return vhp.plan_vhp(
            q0, qd0, ball_pos, ball_vel, spin=spin, goal=goal, t_land=t_land, params=params, y_vhp=y_vhp
        )

    return player


def vhp_plane(name: str) -> float | None:
    """The plane height Y of a "vhp@Y" player name, or None if ``name`` is not of that form."""
    if not isinstance(name, str) or not name.startswith("vhp@"):
        return None
    try:
        y = float(name[4:])
    except ValueError:
        return None
    return y if -3.0 < y < 0.0 else None


def accepts_init(player: PlayerFn) -> bool:
    """Whether a ``PlayerFn`` takes a warm start: it has a parameter named ``init`` (see module doc)."""
    try:
        return "init" in inspect.signature(player).parameters
    except (TypeError, ValueError):  # a callable without an introspectable signature
        return False


def is_player(name) -> bool:
    """Whether ``get_player`` accepts ``name``."""
    return callable(name) or name in player_names() or vhp_plane(name) is not None


_BUILTIN = {"hold": hold_player, "plane": plane_player}


@functools.cache
def get_player(player: str | PlayerFn) -> PlayerFn:
    """The ``PlayerFn`` for a name (see module doc) or the callable itself; ValueError for unknown names."""
    if callable(player):
        return player
    if player in _BUILTIN:
        return _BUILTIN[player]
    if player in PLANNER_PLAYERS:
        return _planner_player(player)
    if vhp_plane(player) is not None:
        return _vhp_plane_player(vhp_plane(player))
    known = ", ".join([*PLANNER_PLAYERS, *_BUILTIN, "vhp@Y (plane at y = Y m, -3 < Y < 0)"])
    raise ValueError(f"player: unknown {player!r} (expected one of {known})")


def player_names() -> tuple[str, ...]:
    """All player names ``get_player`` accepts."""
    return (*PLANNER_PLAYERS, *_BUILTIN)
