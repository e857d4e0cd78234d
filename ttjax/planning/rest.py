"""Resting-posture optimisation of the Defensive Player, [K18] §4.2 eqs. (59–63).

After a strike the arm returns to a rest posture q₀ from which the next strike starts. [K18] chooses it to
be close to the hitting posture (a short return), well conditioned (a small Jacobian: small racket motion per
joint motion, i.e. far from a stretched arm), and with the racket already on the ball path:

    minimise   ‖q₀ − q_f‖² + ‖J(q₀)‖²_F                                     (59–60)
    subject to K_p(q₀) = b_path                                             (61)  racket centre on the path
               q_min ≤ q₀ ≤ q_max                                           (62–63)

solved with ``ttjax.optim.constrained`` (augmented Lagrangian, 7 variables, 3 equalities, box bounds).

Which path point: ``path_point`` takes the *current* ball's predicted path where it crosses the virtual
hitting plane y = y_VHP (default −0.6 m, as the VHP player): the next ball from the same gun is expected to
follow nearly the same path, so waiting with the racket there puts it close to the next hitting point. A
whole path (K, 3) may be passed instead; then the point nearest to the racket at q_f is used.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ttjax.optim import constrained
from ttjax.params import Params
from ttjax.physics import kinematics
from ttjax.physics import predict as predictmod
from ttjax.planning import limits, trajectory
from ttjax.planning.players import vhp
from ttjax.planning.types import Plan, PlanStatus

__all__ = [
    "rest_objective",
    "rest_constraint",
    "path_point",
    "rest_posture",
    "rest_postures",
    "with_rest_posture",
    "REST_SOLVER",
]

REST_SOLVER = constrained.SolverConfig(max_iterations=60, grad_tol=1e-6, feasibility_tol=1e-6)
"""Solver settings of the rest-posture problem."""

POSITION_TOL = 1e-3
"""Largest accepted distance of the racket centre from the path point, m."""


def rest_objective(q: jax.Array, args: tuple[jax.Array, jax.Array, Params]) -> jax.Array:
    """[K18] (59–60): ‖q₀ − q_f‖² + ‖J(q₀)‖²_F (J the 3×7 racket position Jacobian, m/rad)."""
    q_f, _, params = args
    jac = kinematics.racket_jacobian(q, params.wam)
    return jnp.sum((q - q_f) ** 2) + jnp.sum(jac**2)


def rest_constraint(q: jax.Array, args: tuple[jax.Array, jax.Array, Params]) -> jax.Array:
    """[K18] (61): racket centre minus the path point, (3,) m."""
    _, point, params = args
    return kinematics.racket_pose(q, params.wam)[0] - point


def path_point(pred: predictmod.Prediction, params: Params, y_plane: jax.Array | float = vhp.Y_VHP):
    """The point of a predicted path (one ball) where it crosses y = ``y_plane`` after its legal bounce.

    Returns (point (3,), valid) — see ``vhp.plane_crossing``.
    """
    cross = vhp.plane_crossing(pred, y_plane, params)
    return cross.pos, cross.valid


def _select(q_f: jax.Array, path_points: jax.Array, params: Params) -> jax.Array:
    if path_points.ndim == 1:
        return path_points
    racket = kinematics.racket_pose(q_f, params.wam)[0]
    finite = jnp.all(jnp.isfinite(path_points), axis=-1)
    d = jnp.where(finite, jnp.linalg.norm(path_points - racket, axis=-1), jnp.inf)
    return path_points[jnp.argmin(d)]


def rest_posture(
    q_f: jax.Array,
    path_points: jax.Array,
    params: Params,
    *,
    config: constrained.SolverConfig = REST_SOLVER,
) -> tuple[jax.Array, jax.Array]:
    """The rest posture of [K18] (59–63) after a strike ending at ``q_f`` (unbatched, jittable).

    Args:
      q_f: hitting posture (7,), rad (also the initial guess).
      path_points: the path point (3,) the racket must wait on, or a path (K, 3) (the point nearest to the
        racket at q_f is used), m.
      params: the setup (joint limits, link lengths).
    Returns:
      (q_rest (7,), status): a ``PlanStatus`` code — CONVERGED when the solver converged (or spent its
      budget) with the racket within 1 mm of the point; INFEASIBLE otherwise (keep the previous rest
      posture then); INVALID_BALL for a non-finite point or q_f. q_rest is always finite and within limits.
    """
    wam = params.wam
    lo, hi = jnp.asarray(wam.q_min, q_f.dtype), jnp.asarray(wam.q_max, q_f.dtype)
    point = _select(q_f, jnp.asarray(path_points, q_f.dtype), params)
    ok = jnp.all(jnp.isfinite(point)) & jnp.all(jnp.isfinite(q_f))
    q_f = jnp.where(jnp.isfinite(q_f), q_f, 0.5 * (lo + hi))
    point = jnp.where(jnp.isfinite(point), point, kinematics.racket_pose(q_f, wam)[0])
    args = (q_f, point, params)
    sol = constrained.solve(
        rest_objective, jnp.clip(q_f, lo, hi), args, eq=rest_constraint, bounds=(lo, hi), config=config, valid=ok
    )
    q = jnp.clip(sol.x, lo, hi)
    reached = jnp.linalg.norm(rest_constraint(q, args)) <= POSITION_TOL
    usable = (sol.status == constrained.Status.CONVERGED) | (sol.status == constrained.Status.MAX_ITERATIONS)
    status = jnp.where(
        ~ok, PlanStatus.INVALID_BALL, jnp.where(usable & reached, PlanStatus.CONVERGED, PlanStatus.INFEASIBLE)
    )
    return q, status.astype(jnp.int32)


@partial(jax.jit, static_argnames=("config",))
def rest_postures(
    q_f: jax.Array, path_points: jax.Array, params: Params, *, config: constrained.SolverConfig = REST_SOLVER
) -> tuple[jax.Array, jax.Array]:
    """``rest_posture`` for a batch: q_f (B, 7), path_points (B, 3) or (B, K, 3) → ((B, 7), (B,))."""
    return jax.vmap(lambda q, p: rest_posture(q, p, params, config=config))(q_f, path_points)


@partial(jax.jit, static_argnames=("config", "horizon", "samples"))
def with_rest_posture(
    plan: Plan,
    ball_pos: jax.Array,
    ball_vel: jax.Array,
    spin: jax.Array,
    params: Params,
    y_plane: jax.Array | float = vhp.Y_VHP,
    *,
    config: constrained.SolverConfig = REST_SOLVER,
    horizon: float = 1.6,
    samples: int = 100,
) -> tuple[Plan, jax.Array]:
    """Replace a batch of plans' rest postures (B,) by the optimised ones of [K18] (59–63).

    The path point is the crossing of y = ``y_plane`` by the current ball's predicted path (ball_pos,
    ball_vel, spin (B, 3): the state the plans were made for). A plan keeps its old rest posture where the
    optimisation fails or the new return cubic crosses a joint limit (checked at ``samples`` points).
    Returns (plans, rest status (B,) as ``PlanStatus`` codes; CONVERGED where the posture was replaced).
    """

    def one(pl: Plan, x, v, w):
        pred = predictmod.predict(x, v, w, params, horizon=horizon, integrator="rk4")
        point, valid = path_point(pred, params, y_plane)
        q_rest, status = rest_posture(pl.q_f, jnp.where(valid, point, jnp.nan), params, config=config)
        ret = trajectory.cubic(pl.q_f, pl.qd_f, q_rest, jnp.zeros_like(q_rest), pl.T_rest)
        ok = (status == PlanStatus.CONVERGED) & limits.cubic_within_limits(ret, params.wam, samples)
        status = jnp.where((status == PlanStatus.CONVERGED) & ~ok, PlanStatus.INFEASIBLE, status)
        return pl._replace(q_rest=jnp.where(ok, q_rest, pl.q_rest)), status.astype(jnp.int32)

    mult = plan.multipliers
    out, status = jax.vmap(one)(plan._replace(multipliers=None), ball_pos, ball_vel, spin)
    return out._replace(multipliers=mult), status
