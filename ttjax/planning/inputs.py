"""The inputs of the batched planning API: argument checks that name the bad argument, defaults, broadcasting
to one batch shape, and the flattening of a batch of ``StrikeRequest``s to one vmapped axis and back.

Only shapes and dtypes are checked (no values are read), so this is cheap and works on tracers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.params import Params
from ttjax.planning import targets
from ttjax.planning.types import StrikeRequest

__all__ = ["FlatInputs", "flatten_inputs", "check_numeric", "check_batch_shapes", "unflatten", "flatten_like"]


def check_numeric(name: str, value) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of an array-like argument, without reading its values (tracers pass); TypeError naming
    the argument for None, strings and other non-numeric values, ValueError for ragged nested lists."""
    if value is None or isinstance(value, str | bytes):
        raise TypeError(f"{name}: expected a numeric array, got {type(value).__name__}")
    if hasattr(value, "shape") and hasattr(value, "dtype"):
        shape, dtype = tuple(value.shape), np.dtype(value.dtype)
    else:
        try:
            a = np.asarray(value)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{name}: not an array ({e})") from None
        shape, dtype = a.shape, a.dtype
    if not (np.issubdtype(dtype, np.number) or np.issubdtype(dtype, np.bool_)):
        raise TypeError(f"{name}: expected a numeric array, got dtype {dtype}")
    return shape, dtype


def check_batch_shapes(shapes: dict[str, tuple[int, ...]]) -> tuple[int, ...]:
    """Broadcast the batch shapes of named arguments; ValueError naming the first that does not broadcast."""
    batch: tuple[int, ...] = ()
    seen = []
    for name, shape in shapes.items():
        try:
            batch = tuple(np.broadcast_shapes(batch, shape))
        except ValueError:
            raise ValueError(
                f"{name}: batch shape {shape} does not broadcast with {batch}, the batch shape of {', '.join(seen)}"
            ) from None
        seen.append(name)
    return batch


def _as_vector(name: str, value, size: int, dtype) -> jax.Array:
    shape, _ = check_numeric(name, value)
    if len(shape) == 0 or shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {shape}")
    return jnp.asarray(value, dtype)


class FlatInputs(NamedTuple):
    """Planner inputs broadcast to one batch shape and flattened to (n, ...) for a vmapped planner.

    Attributes:
      request: the ``StrikeRequest`` of n balls; extra: further per-ball scalars (n,); batch: the shape the
        n balls came in (``unflatten``).
    """

    request: StrikeRequest
    extra: tuple
    batch: tuple


def flatten_inputs(
    q0,
    qd0,
    ball_pos,
    ball_vel,
    spin,
    goal,
    t_land,
    q_rest,
    params: Params,
    t_land_default: float,
    extra: tuple = (),
    extra_names: tuple[str, ...] = (),
) -> FlatInputs:
    """Check shapes (errors name the argument), fill defaults, broadcast to the common batch shape, flatten.

    Defaults: no spin, the centre of the opponent's court as goal, ``t_land_default``, q_rest = q0.
    ``extra`` holds further per-ball scalars (e.g. the VHP plane), named in errors by ``extra_names``.
    Only shapes and dtypes are checked (no values are read), so this is cheap and works on tracers.
    """
    if not isinstance(params, Params):
        raise TypeError(f"params: expected a ttjax.Params (e.g. ttjax.load_params(path)), got {type(params).__name__}")
    dtype = jnp.result_type(check_numeric("ball_pos", ball_pos)[1], float)
    q0 = _as_vector("q0", q0, 7, dtype)
    qd0 = _as_vector("qd0", qd0, 7, dtype)
    ball_pos = _as_vector("ball_pos", ball_pos, 3, dtype)
    ball_vel = _as_vector("ball_vel", ball_vel, 3, dtype)
    spin = jnp.zeros(3, dtype) if spin is None else _as_vector("spin", spin, 3, dtype)
    goal = targets.default_goal(params).astype(dtype) if goal is None else _as_vector("goal", goal, 3, dtype)
    q_rest = q0 if q_rest is None else _as_vector("q_rest", q_rest, 7, dtype)
    if t_land is not None:
        check_numeric("t_land", t_land)
    t_land = jnp.asarray(t_land_default if t_land is None else t_land, dtype)
    names = tuple(extra_names) + tuple(f"extra[{i}]" for i in range(len(extra_names), len(extra)))
    for name, e in zip(names, extra, strict=True):
        check_numeric(name, e)
    extra = tuple(jnp.asarray(e, dtype) for e in extra)
    vectors = {"q0": q0, "qd0": qd0, "ball_pos": ball_pos, "ball_vel": ball_vel, "spin": spin, "goal": goal}
    vectors["q_rest"] = q_rest
    shapes = {name: v.shape[:-1] for name, v in vectors.items()}
    batch = check_batch_shapes(
        {**shapes, "t_land": t_land.shape, **{n: e.shape for n, e in zip(names, extra, strict=True)}}
    )
    n = 1
    for d in batch:
        n *= d
    vec = lambda a: jnp.broadcast_to(a, batch + a.shape[-1:]).reshape((n,) + a.shape[-1:])
    sca = lambda a: jnp.broadcast_to(a, batch).reshape(n)
    request = StrikeRequest(
        vec(q0), vec(qd0), vec(ball_pos), vec(ball_vel), vec(spin), vec(goal), sca(t_land), vec(q_rest)
    )
    return FlatInputs(request, tuple(sca(e) for e in extra), tuple(batch))


def unflatten(tree, batch: tuple):
    """Reshape the leading axis (n,) of every leaf of a flat planner output back to ``batch``."""
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), tree)


def flatten_like(tree, batch: tuple):
    """Flatten the leading ``batch`` dimensions of every leaf (e.g. an ``init`` Plan) to one axis."""
    n = 1
    for d in batch:
        n *= d
    return jax.tree.map(lambda a: jnp.reshape(a, (n,) + jnp.shape(a)[len(batch) :]), tree)
