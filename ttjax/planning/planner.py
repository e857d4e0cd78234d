"""``ttjax.plan``: strike planning for one ball or ten thousand, and the registry of players by name.

A player (``ttjax.planning.types.Player``) plans one ``StrikeRequest`` (``plan_one``, unbatched and
jittable); ``get_player`` maps a name to it: "focused" and "defensive" ([K18] §4.1–4.2, the pipeline of
``ttjax.planning.pipeline``), "vhp" and "vhp@Y" ([M11] §IV with its plane at y = −0.6 m or Y m,
``players.vhp``), "hold" (never moves, ``players.hold``). The closed loop (``ttjax.sim``) and this module's
batched API use the same players.

Batches: the optimising players run in jitted stages (``ttjax.planning.stages``: the preparation, then the
solve — one ball unbatched, a CPU batch of Focused-Player balls one after the other, otherwise refilled
lanes). The VHP player is one vmapped program (``players.vhp.plan_vhp``, its plane traced).

Ahead-of-time compilation for a robot loop: ``compile_planner(batch, player=...)`` returns a compiled function
for fixed shapes, so the first call in the control loop does not compile (see README).
"""

from __future__ import annotations

import functools
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.planning import inputs, pipeline, stages
from ttjax.planning import robust as robustmod
from ttjax.planning.players import hold, vhp
from ttjax.planning.stages import PROGRAMS, batch_mode
from ttjax.planning.types import Plan, PlannerConfig, PlanStatus, Player, StrikeRequest

__all__ = [
    "PlannerConfig",
    "plan",
    "plan_one",
    "compile_planner",
    "Plan",
    "PlanStatus",
    "PLAYERS",
    "get_player",
    "is_player",
    "player_names",
    "vhp_plane",
    "PROGRAMS",
    "batch_mode",
]

PlayerName = Literal["focused", "defensive", "vhp"]
PLAYERS = ("focused", "defensive", "vhp")
"""The players of ``ttjax.plan`` (the registry also has "hold" and "vhp@Y")."""

_REGISTRY = {
    "focused": Player("focused", partial(pipeline.plan_one, player="focused"), warm_start=True),
    "defensive": Player("defensive", partial(pipeline.plan_one, player="defensive"), warm_start=True),
    "vhp": Player("vhp", vhp.plan_one, warm_start=False),
    "hold": Player("hold", hold.plan_one, warm_start=False),
}

ALIASES = {"plane": "vhp@-0.5"}
"""Other names of registry players: "plane" was a second, compact VHP player of the closed loop (retired)."""


def vhp_plane(name: str) -> float | None:
    """The plane height Y of a "vhp@Y" player name (−3 < Y < 0), or None if ``name`` is not of that form."""
    if not isinstance(name, str) or not name.startswith("vhp@"):
        return None
    try:
        y = float(name[4:])
    except ValueError:
        return None
    return y if -3.0 < y < 0.0 else None


def player_names() -> tuple[str, ...]:
    """The registry's names and aliases (besides "vhp@Y")."""
    return (*_REGISTRY, *ALIASES)


def is_player(name) -> bool:
    """Whether ``get_player`` accepts ``name``: a registry name, "vhp@Y", or a ``Player``."""
    return isinstance(name, Player) or name in player_names() or vhp_plane(name) is not None


@functools.cache
def get_player(name: str | Player) -> Player:
    """The ``Player`` of a name (see module doc), or the ``Player`` itself; ValueError for unknown names.

    Cached, so equal names give the same (hashable, static) player.
    """
    if isinstance(name, Player):
        return name
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in ALIASES:
        return get_player(ALIASES[name])
    y = vhp_plane(name)
    if y is not None:
        return Player(name, partial(vhp.plan_one, y_vhp=y), warm_start=False)
    known = ", ".join([*_REGISTRY, *ALIASES, "vhp@Y (plane at y = Y m, -3 < Y < 0)"])
    raise ValueError(f"player: unknown {name!r} (expected one of {known})")


def _check_type(name: str, value, kind: type, hint: str) -> None:
    """TypeError naming the argument unless ``value`` is None or a ``kind``."""
    if value is not None and not isinstance(value, kind):
        raise TypeError(f"{name}: expected {hint} or None, got {type(value).__name__}")


def _check_player(player: str, optimising: bool = False) -> None:
    if not isinstance(player, str):
        raise TypeError(f"player: expected one of {', '.join(PLAYERS)}, got {type(player).__name__}")
    if player not in PLAYERS:
        raise ValueError(f"player: unknown {player!r} (expected one of {', '.join(PLAYERS)})")
    if optimising and player not in pipeline.PROBLEMS:
        raise ValueError(f"player: {player!r} is solved in closed form; use ttjax.planning.players.vhp for it")


def plan_one(
    request: StrikeRequest,
    params: Params,
    config: PlannerConfig | None = None,
    init: Plan | None = None,
    *,
    player: str | Player = "focused",
) -> Plan:
    """Plan one strike with a registry player (unbatched, jittable; ``vmap`` it — ``plan`` does this for you).

    ``request``: ``StrikeRequest`` of one ball (q0, qd0, q_rest (7,); ball_pos, ball_vel, spin, goal (3,);
    t_land ()), units SI. ``init``: a previous ``Plan`` whose (q_f, q̇_f, T, face, multipliers) start the
    solver (T measured from this plan's start: shift it by the time elapsed since the previous plan was
    made); ignored by players that do not warm-start.
    """
    p = get_player(player)
    return p.plan_one(request, params, PlannerConfig() if config is None else config, init if p.warm_start else None)


def plan(
    q0,
    qd0,
    ball_pos,
    ball_vel,
    *,
    player: PlayerName = "defensive",
    spin=None,
    goal=None,
    t_land=None,
    q_rest=None,
    params: Params | None = None,
    init: Plan | None = None,
    config: PlannerConfig | None = None,
    robust=None,
) -> Plan:
    """Plan table tennis strikes for a batch of balls ([K18] §4).

    Args:
      q0, qd0: arm state at the start of the strike (..., 7), rad and rad/s.
      ball_pos, ball_vel: ball state now (..., 3), m and m/s, in the frame of docs/frame.md.
      player: "focused" ([K18] §4.1), "defensive" (§4.2) or "vhp" (the virtual hitting plane of [M11] §IV
        at y = −0.6; for other planes and the four-stage movement use ``ttjax.planning.players.vhp.plan_vhp``).
      spin: ball spin (..., 3) rad/s, known to the planner; default none.
      goal: the Focused Player's landing goal b_goal (..., 3); default the centre of the opponent's court.
      t_land: the Focused Player's flight time to the goal T_land (...), s; default ``config.t_land``.
      q_rest: rest posture of the return (..., 7); default q0; "optimise" chooses it by the resting-posture
        optimisation of [K18] (59–63) (``ttjax.planning.rest``): the strike is solved returning to q0, then
        only the return is retargeted to the optimised posture and re-checked.
      params: the setup (default ``Params()``).
      init: a previous ``Plan`` of the same batch shape (warm start / online correction).
      config: ``PlannerConfig``.
      robust: the covariance of the ball state (ball_pos, ball_vel) (6, 6) or per ball (..., 6, 6), m and
        m/s (e.g. the EKF's, ``ttjax.estimation.ekf``): the Focused Player then plans against the ball's
        uncertainty — the expected squared racket–ball offset in the racket plane over the unscented
        sigma points, predicted to the hit, weighted by ``config.robust_weight``, is added to its effort
        (``ttjax.planning.robust``, docs/gradients.md#robust-plans). None (default): the mean-state plan.
        ValueError unless it is finite, symmetric and positive semi-definite of shape (..., 6, 6).
    Returns:
      A ``Plan`` with the broadcast batch shape of the inputs; check ``plan.status`` per ball.
    """
    _check_player(player)
    _check_type("params", params, Params, "a ttjax.Params (e.g. ttjax.load_params(path))")
    _check_type("config", config, PlannerConfig, "a PlannerConfig")
    _check_type("init", init, Plan, "a previous Plan")
    if robust is not None:
        _check_robust_player(player)
        if not isinstance(robust, jax.core.Tracer):
            robust = robustmod.check_covariance(robust)
    if isinstance(q_rest, str):
        return _plan_with_rest_posture(
            q0,
            qd0,
            ball_pos,
            ball_vel,
            q_rest,
            player=player,
            spin=spin,
            goal=goal,
            t_land=t_land,
            params=params,
            init=init,
            config=config,
            robust=robust,
        )
    if player == "vhp":
        return vhp.plan_vhp(
            q0,
            qd0,
            ball_pos,
            ball_vel,
            spin=spin,
            goal=goal,
            t_land=t_land,
            q_rest=q_rest,
            params=params,
            config=config,
        )
    params = Params() if params is None else params
    config = PlannerConfig() if config is None else config
    f = inputs.flatten_inputs(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest, params, config.t_land)
    init_flat = None if init is None else inputs.flatten_like(init, f.batch)
    cov = None if robust is None else _flat_covariance(robust, f.batch, f.request.ball_pos.dtype)
    return inputs.unflatten(
        stages.plan_batch(f.request, params, init_flat, player=player, config=config, cov=cov), f.batch
    )


def _check_robust_player(player: str) -> None:
    if player not in pipeline.ROBUST_PROBLEMS:
        have = ", ".join(map(repr, pipeline.ROBUST_PROBLEMS))
        raise ValueError(f"robust: only the {have} player plans against the ball's covariance, got player {player!r}")


def _flat_covariance(cov, batch: tuple, dtype) -> jax.Array:
    """The covariance (..., 6, 6) broadcast to the balls' batch shape and flattened to (n, 6, 6)."""
    shape = jnp.shape(cov)
    if len(shape) < 2 or shape[-2:] != (6, 6):
        raise ValueError(f"robust: expected a ball-state covariance of shape (..., 6, 6) (b, ḃ), got {shape}")
    try:
        full = jnp.broadcast_to(jnp.asarray(cov, dtype), batch + (6, 6))
    except ValueError:
        raise ValueError(f"robust: batch shape {shape[:-2]} does not broadcast with the balls' {batch}") from None
    return full.reshape((-1, 6, 6))


def _plan_with_rest_posture(
    q0, qd0, ball_pos, ball_vel, mode, *, player, spin, goal, t_land, params, init, config, robust=None
):
    if mode != "optimise":
        raise ValueError(f"q_rest: expected an array of shape (..., 7) or 'optimise', got {mode!r}")
    from ttjax.planning import rest

    out = plan(
        q0,
        qd0,
        ball_pos,
        ball_vel,
        player=player,
        spin=spin,
        goal=goal,
        t_land=t_land,
        params=params,
        init=init,
        config=config,
        robust=robust,
    )
    batch, dtype = out.T.shape, out.T.dtype
    vec = lambda a: jnp.broadcast_to(jnp.asarray(a, dtype), batch + (3,)).reshape(-1, 3)
    flat = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[len(batch) :]), out._replace(multipliers=None))
    new, _ = rest.with_rest_posture(
        flat, vec(ball_pos), vec(ball_vel), vec(0.0 if spin is None else spin), Params() if params is None else params
    )
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), new)._replace(multipliers=out.multipliers)


def _same_numbers(a: Params, b: Params) -> bool:
    """Whether two Params of host numbers (floats or NumPy arrays) hold the same values."""
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    return tree_a == tree_b and all(np.array_equal(x, y) for x, y in zip(leaves_a, leaves_b, strict=True))


def compile_planner(
    batch: int,
    *,
    player: PlayerName = "defensive",
    config: PlannerConfig | None = None,
    params: Params | None = None,
    dtype=jnp.float64,
    warm_start: bool = False,
):
    """Ahead-of-time compile the planner for a fixed batch size (no compilation inside a control loop).

    Returns ``f(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init=None) -> Plan``
    taking arrays of shape (batch, 7), (batch, 7), (batch, 3), (batch, 3), (batch, 3), (batch, 3),
    (batch,), a ``Params``, (batch, 7) and, if ``warm_start``, a previous Plan of the same batch (then
    ``init`` is required). Calling it with other shapes or dtypes raises instead of compiling.
    """
    _check_player(player, optimising=True)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch: expected a positive int, got {batch!r}")
    _check_type("params", params, Params, "a ttjax.Params (e.g. ttjax.load_params(path))")
    _check_type("config", config, PlannerConfig, "a PlannerConfig")
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"dtype: expected a floating dtype, got {dtype!r}")
    config = PlannerConfig() if config is None else config
    params = Params() if params is None else params
    z = lambda *s: jax.ShapeDtypeStruct((batch,) + s, dtype)
    params_spec = jax.tree.map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), dtype), params)
    request_spec = StrikeRequest(z(7), z(7), z(3), z(3), z(3), z(3), z(), z(7))
    init_spec = None
    if warm_start:
        init_spec = jax.eval_shape(
            lambda r, p: stages.solve_batch(
                stages.prepare_batch(r, p, None, config=config, player=player), p, player=player, config=config
            ),
            request_spec,
            params_spec,
        )
    prep_exe = stages.prepare_batch.lower(request_spec, params_spec, init_spec, config=config, player=player).compile()
    prep_spec = jax.eval_shape(
        lambda *a: stages.prepare_batch(*a, config=config, player=player), request_spec, params_spec, init_spec
    )
    if batch_mode(batch, config, player) == "lanes":
        # The lanes' driver is a host loop over jitted rounds: compile them now with one call on a batch of
        # invalid balls (every lane finishes at once), so that the first real call does not compile.
        dummy = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), prep_spec)  # valid False: no iterations
        jax.block_until_ready(stages.solve_lanes(dummy, params, player=player, config=config))
        solve_exe = partial(stages.solve_lanes, player=player, config=config)
    elif (parts := stages.solve_parts(batch, config, player)) > 1:  # threads, each a part (``solve_threads``)
        size = stages.part_size(batch, parts)
        part_spec = jax.tree.map(lambda s: jax.ShapeDtypeStruct((size,) + s.shape[1:], s.dtype), prep_spec)
        part_exe = stages.solve_batch.lower(part_spec, params_spec, player=player, config=config).compile()
        solve_exe = partial(stages.solve_in_parts, part_exe, parts=parts)
    else:
        solve_exe = stages.solve_batch.lower(prep_spec, params_spec, player=player, config=config).compile()

    names = StrikeRequest._fields
    expected = {name: s.shape for name, s in zip(names, request_spec, strict=True)}
    kind_expected = jnp.dtype(dtype)
    resident = []  # [(params, its device copy)]: the last Params of host numbers passed, converted once

    def on_device(params: Params) -> Params:
        """``params`` with device-array leaves, converted once per distinct Params of host numbers: each
        program otherwise transfers a Python-float Params leaf by leaf on every call (62 leaves, ≈ 0.15 ms
        of the prepare and again of the solve stage on one CPU core, 2026-12-22)."""
        if resident and resident[0][0] is params:
            return resident[0][1]
        on_host = [not isinstance(a, jax.Array) for a in jax.tree_util.tree_leaves(params)]
        if not any(on_host):
            return params
        if all(on_host) and resident and _same_numbers(resident[0][0], params):  # an equal Params of host numbers
            return resident[0][1]
        converted = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), params)
        if all(on_host):
            resident[:] = [(params, converted)]
        return converted

    def planner(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, params, q_rest, init=None):
        if warm_start and init is None:
            raise ValueError("init: this planner was compiled with warm_start=True and needs a previous Plan")
        if not isinstance(params, Params):
            raise TypeError(f"params: expected a ttjax.Params, got {type(params).__name__}")
        request = StrikeRequest(q0, qd0, ball_pos, ball_vel, spin, goal, t_land, q_rest)
        for name, value in zip(names, request, strict=True):
            shape, kind = inputs.check_numeric(name, value)
            if shape != expected[name] or kind != kind_expected:
                raise ValueError(
                    f"{name}: this planner was compiled for shape {expected[name]} {kind_expected.name}, "
                    f"got {shape} {kind.name}"
                )
        params = on_device(params)
        return solve_exe(prep_exe(request, params, init), params)

    return planner
