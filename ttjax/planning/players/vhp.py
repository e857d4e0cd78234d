"""The Virtual Hitting Plane (VHP) player of [M11] §IV, the baseline of [K18] §6.1.

No optimisation: the hitting point is where the predicted ball path, after its legal bounce on the robot's
court, crosses the plane y = y_VHP; the rest follows in closed form.

1. crossing time T and hitting point b(T): first downstream crossing of y = y_VHP after the bounce, linearly
   interpolated inside the 2 ms prediction step (RK4, as the simulator flies the ball; the ball's y
   velocity is nearly constant over a step);
2. desired outgoing velocity o from the landing goal: the boundary value problem of [M11] (2–3), solved by
   Newton's method (``targets.outgoing_velocity``, the same BVP as [K18] (21));
3. racket normal and velocity from the inverse racket model: the spin-aware inverse of [K18] (16)
   (``ball.racket_inverse``, default) or the closed form of [M11] (4), (6) (``model="m11"``), which is the
   former's special case without spin and with κ = 0;
4. racket posture by IK near the comfort posture ([M11] §IV; only the normal matters to the contact model,
   the rotation about it is left to the IK's null space), both racket faces tried;
5. joint velocities q̇_f = J⁺ v_des ([K18] (64));
6. the movement that is executed: [M11]'s awaiting stage — the arm holds q₀ for ``Plan.t_start`` — then
   the cubic strike of [K18] (7–8) over the rest of the time to the hit, then the cubic return (36–37).
   One cubic from rest over the whole time to the crossing (≈ 1.1 s for a centre-gun ball) to a fast
   hitting state needs a backswing that crosses the joint limits; [M11] instead waits and then swings in
   a short preparation and hitting stage. The strike's duration is chosen from ``VHPConfig.durations``
   (``limits.strike_start``): the least-cost candidate within the limits, i.e. the earliest start that
   fits; only an arm at rest may hold. ``VHPConfig(hold=False)`` gives the single cubic over T.
   [M11]'s four stages as quintics (7–9) through the same hitting state remain available as
   ``vhp_stages.four_stage`` / ``evaluate_four_stage`` (not executed by ``Plan.evaluate``).

Statuses, as for the optimising players (``ttjax.planning.types.PlanStatus``): INVALID_INPUT when an input other
than the ball is not finite (or t_land <= 0.05 s); INVALID_BALL when the ball's state is not finite or the ball
may not be struck at all (``strike.hitting_window``: no legal bounce, never within reach), the same
test as the Focused and Defensive Players'; INFEASIBLE when the ball may be struck but not by this player: the
plane is not crossed within reach after the bounce, the IK residual exceeds ``VHPConfig.position_tol`` /
``normal_tol``, or a joint limit is crossed along the executed strike (after its hold) or the return (dense
check); else CONVERGED.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from ttjax.params import Params, WAMParams
from ttjax.physics import ball as ballmod
from ttjax.physics import predict as predictmod
from ttjax.planning import ik, inputs, limits, targets, trajectory
from ttjax.planning import strike as strikemod
from ttjax.planning.strike import EFFORT_SCALE, REACH, SHOULDER
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus, StrikeRequest

__all__ = [
    "VHPConfig",
    "Crossing",
    "plane_crossing",
    "racket_m11",
    "racket_targets",
    "hitting_posture",
    "plan_one",
    "plan_vhp",
    "Y_VHP",
]

Y_VHP = -0.6
"""Default virtual hitting plane y, m ([M11] and [K18] use −0.7 … −0.3 m)."""

RacketModel = Literal["inverse", "m11"]


@dataclasses.dataclass(frozen=True)
class VHPConfig:
    """Static settings of the VHP player (hashable: a ``jit`` static argument).

    Attributes:
      model: "inverse" for the spin-aware inverse racket model (``ball.racket_inverse``), "m11" for [M11]
        (4), (6) (no spin, no racket friction).
      ik_iterations: Levenberg–Marquardt iterations of the IK near the comfort posture.
      refine_iterations: further iterations with a vanishing comfort weight, which remove the small bias the
        comfort prior leaves in the task residual.
      position_tol: largest accepted IK position residual, m (1 mm).
      normal_tol: largest accepted 1 − nᵀn_des (1e-3).
      hitting_time: duration of [M11]'s hitting stage, s (≈ 80 ms for experts).
      preparation_time: longest preparation stage of the four-stage movement, s.
      posture_margin: how far inside the joint limits the IK keeps the hitting posture, rad.
      hold: whether the strike may start after a hold (``Plan.t_start``); False: one cubic over the whole T.
      durations: candidate strike durations after a hold, s (besides T itself; see
        ``limits.strike_start``; default ``limits.STRIKE_DURATIONS``).
    """

    model: RacketModel = "inverse"
    ik_iterations: int = 60
    refine_iterations: int = 30
    position_tol: float = 1e-3
    normal_tol: float = 1e-3
    hitting_time: float = 0.08
    preparation_time: float = 0.3
    posture_margin: float = 0.1
    hold: bool = True
    durations: tuple[float, ...] = limits.STRIKE_DURATIONS


class Crossing(NamedTuple):
    """Where the predicted path crosses the virtual hitting plane.

    Attributes:
      time: crossing time from the start of the prediction, s.
      pos, vel: interpolated ball state there (3,).
      valid: legal bounce on the robot's court, crossing after it, within reach of the shoulder, above the
        table-top plane.
    """

    time: jax.Array
    pos: jax.Array
    vel: jax.Array
    valid: jax.Array


def plane_crossing(pred: predictmod.Prediction, y_vhp: jax.Array | float, params: Params) -> Crossing:
    """First crossing of y = y_VHP by the incoming ball after its bounce on the robot's court ([M11] §IV).

    Args:
      pred: ``predict.predict`` of one ball (path (K, 3)).
      y_vhp: the plane, m.
    Returns:
      ``Crossing``; time, pos and vel are finite also when ``valid`` is False.
    """
    t, pos, vel = pred.t, pred.pos, pred.vel
    y = pos[:, 1]
    bounce_ok = predictmod.legal_incoming(pred, params.table)
    after = t[:-1] >= predictmod.strike_after(pred)
    resting = pred.floor.occurred & (t[1:] > pred.floor.time)
    crosses = (y[:-1] < y_vhp) & (y[1:] >= y_vhp) & after & ~resting
    k = jnp.argmax(crosses)
    any_cross = jnp.any(crosses)
    den = y[k + 1] - y[k]
    tau = jnp.clip((y_vhp - y[k]) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
    time = t[k] + tau * (t[k + 1] - t[k])
    b = pos[k] + tau * (pos[k + 1] - pos[k])
    bv = vel[k] + tau * (vel[k + 1] - vel[k])
    reach_ok = jnp.linalg.norm(b - SHOULDER.astype(b.dtype)) < REACH
    # Above the table top, or already past the table's edge (where a ball may drop below its level).
    above = (b[2] > params.table.z + params.ball.ball_radius) | (b[1] > params.table.y_edge)
    return Crossing(time, b, bv, bounce_ok & any_cross & reach_ok & above)


def racket_m11(ball_vel: jax.Array, out_vel: jax.Array, ball: ballmod.BallParams) -> tuple[jax.Array, jax.Array]:
    """Racket velocity and normal of [M11] (4), (6): n = (o − i)/‖o − i‖, and along n
    o∥ − v = ε_R(−i∥ + v), i.e. v = (o∥ + ε_R i∥)/(1 + ε_R) n (the racket moves along its normal).

    Exact for the contact model (16) without spin and with κ = 0. Shapes (..., 3) → ((..., 3), (..., 3)).
    """
    eps = ball.racket_restitution
    d = out_vel - ball_vel
    n = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    o_n = jnp.sum(out_vel * n, axis=-1, keepdims=True)
    i_n = jnp.sum(ball_vel * n, axis=-1, keepdims=True)
    return (o_n + eps * i_n) / (1.0 + eps) * n, n


def racket_targets(
    hit_pos: jax.Array,
    hit_vel: jax.Array,
    spin: jax.Array,
    goal: jax.Array,
    t_land: jax.Array,
    params: Params,
    model: RacketModel = "inverse",
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Outgoing velocity o ([M11] 2–3), racket velocity v_des and normal n_des ((4), (6) or inverse (16))."""
    o = targets.outgoing_velocity(hit_pos, spin, goal, t_land, params)
    if model == "m11":
        v_des, n_des = racket_m11(hit_vel, o, params.ball)
    elif model == "inverse":
        v_des, n_des = ballmod.racket_inverse(hit_vel, spin, o, params.ball)
    else:
        raise ValueError(f"model: unknown racket model {model!r} (expected 'inverse' or 'm11')")
    return o, v_des, n_des


def hitting_posture(
    target_pos: jax.Array,
    target_normal: jax.Array,
    q_init: jax.Array,
    comfort: jax.Array,
    wam: WAMParams,
    config: VHPConfig = VHPConfig(),  # noqa: B008 (frozen, hashable)
) -> tuple[ik.IKResult, jax.Array]:
    """IK for the racket at ``target_pos`` with normal ``target_normal``, closest to ``comfort`` ([M11] §IV).

    Both faces are tried; each solve near the comfort posture is refined with a vanishing comfort weight so
    the task residual is not biased by the prior. The posture is kept ``config.posture_margin`` inside the
    joint limits: the IK projects onto the limits, and a hitting posture on a limit whose hitting velocity
    points away from it can only be reached by crossing the limit first. Returns (the better ``IKResult``,
    face ±1).
    """
    margin = jnp.asarray(config.posture_margin, target_pos.dtype)
    wam = dataclasses.replace(wam, q_min=jnp.asarray(wam.q_min) + margin, q_max=jnp.asarray(wam.q_max) - margin)

    def attempt(face):
        first = ik.solve_ik(
            target_pos, target_normal, q_init, wam, comfort=comfort, face=face, iterations=config.ik_iterations
        )
        return ik.solve_ik(
            target_pos,
            target_normal,
            first.q,
            wam,
            comfort=first.q,
            comfort_weight=1e-5,
            face=face,
            iterations=config.refine_iterations,
        )

    faces = jnp.array([1.0, -1.0], target_pos.dtype)
    both = jax.vmap(attempt)(faces)  # one compiled IK loop for both faces
    score = both.pos_error + 0.2 * both.normal_error + 1e-4 * jnp.sum((both.q - comfort) ** 2, axis=-1)
    best = jnp.argmin(score)
    return jax.tree.map(lambda a: a[best], both), faces[best]


def plan_one(
    request: StrikeRequest,
    params: Params,
    config: PlannerConfig = PlannerConfig(),  # noqa: B008 (frozen, hashable)
    init: Plan | None = None,
    *,
    y_vhp: jax.Array | float = Y_VHP,
    vhp: VHPConfig = VHPConfig(),  # noqa: B008
) -> Plan:
    """Plan one VHP strike (unbatched, jittable): the ``PlanFn`` of the registry's "vhp" and "vhp@Y" players.

    Shapes: ``request`` of one ball (``StrikeRequest``); y_vhp (). ``request.q_rest`` is also the comfort
    posture of the IK. ``init`` is ignored (the VHP player has nothing to warm-start). Returns a ``Plan``
    with iterations 0 and multipliers None; ``eq_violation`` is the IK position residual (m),
    ``ineq_violation`` the largest joint-limit excess, both of the executed movement (``t_start`` set, see
    the module doc, step 6).
    """
    del init
    request, ball_ok, inputs_ok = strikemod.sanitize_request(request, params, config.t_land)
    q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest = request
    dtype = q0.dtype
    y_vhp = jnp.asarray(y_vhp, dtype)
    y_ok = jnp.isfinite(y_vhp)
    y_vhp = jnp.where(y_ok, y_vhp, Y_VHP)
    inputs_ok = inputs_ok & y_ok

    pred = predictmod.predict(ball_pos, ball_vel, spin, params, dt=config.dt, horizon=config.horizon, integrator="rk4")
    cross = plane_crossing(pred, y_vhp, params)
    strikable = strikemod.hitting_window(pred, q0, params).valid  # the optimising players' test of the ball
    _, v_des, n_des = racket_targets(cross.pos, cross.vel, spin, goal, t_land, params, vhp.model)
    v_des, ok_vd = strikemod.sanitize(v_des, jnp.zeros(3, dtype))
    n_des, ok_nd = strikemod.sanitize(n_des, jnp.array([0.0, -1.0, 0.0], dtype))
    res, face = hitting_posture(cross.pos, n_des, q_rest, q_rest, params.wam, vhp)
    q_f = res.q
    qd_f = ik.velocity_ik(q_f, v_des, params.wam)
    qd_f, ok_qdf = strikemod.sanitize(qd_f, jnp.zeros(7, dtype))
    T = jnp.maximum(cross.time, config.dt)
    T_rest = jnp.asarray(config.t_rest, dtype)

    tol = config.limit_tolerance
    if vhp.hold:
        # Strictly inside the limits where a candidate is (tol 0); the status below allows ``tol``.
        t_start = limits.strike_start(q0, qd0, q_f, qd_f, T, params.wam, vhp.durations, tol=0.0).t_start
    else:
        t_start = jnp.zeros_like(T)
    # The movement that is executed (``Plan.segments`` / ``evaluate``): hold, strike over T − t_start, return.
    strike, ret = trajectory.strike_and_return(q0, qd0, q_f, qd_f, T - t_start, q_rest, T_rest)
    ok_along = lambda c: limits.cubic_within_limits(c, params.wam, config.limit_samples, tol)
    limits_ok = ok_along(strike) & ok_along(ret)
    excess = lambda c: jnp.max(jnp.stack([jnp.max(m) for m in limits.limit_violations(c, params.wam)]))
    ik_ok = (res.pos_error <= vhp.position_tol) & (res.normal_error <= vhp.normal_tol)
    solved = cross.valid & ok_vd & ok_nd & ik_ok & limits_ok & ok_qdf
    status = jnp.where(
        ~inputs_ok,
        PlanStatus.INVALID_INPUT,
        jnp.where(
            ~(ball_ok & strikable),
            PlanStatus.INVALID_BALL,
            jnp.where(solved, PlanStatus.CONVERGED, PlanStatus.INFEASIBLE),
        ),
    ).astype(jnp.int32)
    weights = jnp.ones(7, dtype)
    cost = EFFORT_SCALE * (trajectory.cost(strike, weights) + trajectory.cost(ret, weights))
    return Plan(
        q0=q0,
        qd0=qd0,
        q_f=q_f,
        qd_f=qd_f,
        T=T,
        q_rest=q_rest,
        T_rest=T_rest,
        face=face,
        status=status,
        cost=jnp.where(jnp.isfinite(cost), cost, jnp.inf),
        eq_violation=res.pos_error,
        ineq_violation=jnp.maximum(jnp.maximum(excess(strike), excess(ret)), 0.0),
        iterations=jnp.asarray(0, jnp.int32),
        multipliers=None,
        t_start=t_start,
    )


@partial(jax.jit, static_argnames=("config", "vhp"))
def _plan_vhp_flat(request: StrikeRequest, params: Params, y_vhp: jax.Array, *, config, vhp) -> Plan:
    one = lambda r, y: plan_one(r, params, config, y_vhp=y, vhp=vhp)
    return jax.vmap(one)(request, y_vhp)


def plan_vhp(
    q0,
    qd0,
    ball_pos,
    ball_vel,
    *,
    spin=None,
    goal=None,
    t_land=None,
    q_rest=None,
    params: Params | None = None,
    y_vhp=Y_VHP,
    config: PlannerConfig | None = None,
    vhp: VHPConfig | None = None,
) -> Plan:
    """Plan VHP strikes for a batch of balls ([M11] §IV); arguments broadcast as in ``ttjax.plan``.

    Args:
      q0, qd0: arm state (..., 7); ball_pos, ball_vel: ball state now (..., 3).
      spin (..., 3), goal (..., 3) (default the centre of the opponent's court), t_land (...) (default
        ``config.t_land``), q_rest (..., 7) (rest and comfort posture, default q0), params.
      y_vhp: the virtual hitting plane (...), m; traced, so several planes share one compilation.
      config: ``PlannerConfig`` (prediction, T_rest, dense limit check); vhp: ``VHPConfig``.
    Returns:
      A ``Plan`` of the broadcast batch shape, ``multipliers`` None.
    """
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    vhp = VHPConfig() if vhp is None else vhp
    f = inputs.flatten_inputs(
        q0,
        qd0,
        ball_pos,
        ball_vel,
        spin,
        goal,
        t_land,
        q_rest,
        params,
        config.t_land,
        extra=(y_vhp,),
        extra_names=("y_vhp",),
    )
    out = _plan_vhp_flat(f.request, params, f.extra[0], config=config, vhp=vhp)
    return inputs.unflatten(out, f.batch)
