"""A conditional whose batched form computes the true branch only for the batch elements that take it.

Under ``jax.vmap`` a ``lax.cond`` with a per-element predicate becomes a ``select``: both branches run for
every element. That is harmless for cheap branches but not for the rare, expensive ones of
``ttjax.optim.iteration`` (a second trust-region solve on a face of the box or on another piece of the
model: one more n × n symmetric eigendecomposition each). On the CPU a batched ``eigh`` is a LAPACK call per
matrix, so its cost grows with the batch however few elements need it: in a batch of Focused-Player
problems every iteration paid ≈ 4 eigendecompositions per ball where a ball alone pays ≈ 1.

``lane_cond(pred, true_fn, false_fn, operand)`` is ``lax.cond`` for one element. Batched (a custom vmap
rule) it evaluates ``false_fn`` for the whole batch, then ``true_fn`` only on the elements whose predicate
holds, gathered into chunks of ``chunk_size(width)`` elements (8) in a loop that runs as many chunks as are
needed, and scatters their results back. Each element's result is its own branch's, computed by the same
vmapped arithmetic on a narrower batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax
from jax.custom_batching import custom_vmap

__all__ = ["lane_cond", "chunk_size"]


CHUNK = 8
"""Elements per chunk of the true branch in a batch of more than one element."""


def chunk_size(width: int) -> int:
    """Elements per chunk of the true branch in a batch of ``width``: ``CHUNK`` whatever the width (a
    narrower batch's last chunk is padded), so that an element's result does not depend on the width of
    its batch (the rounding of batched arithmetic does); 1 for a batch of one."""
    return 1 if width == 1 else CHUNK


def lane_cond(pred, true_fn, false_fn, operand):
    """``lax.cond(pred, true_fn, false_fn, operand)`` whose batched form runs ``true_fn`` only where
    ``pred`` holds (see module doc). The branches must be functions of ``operand`` alone (no closed-over
    batched values) and return pytrees of the same structure, shapes and dtypes."""

    @custom_vmap
    def cond(pred, operand):
        return lax.cond(pred, true_fn, false_fn, operand)

    @cond.def_vmap
    def _cond_batched(width, in_batched, pred, operand):
        pred_batched, operand_batched = in_batched
        operand = jax.tree.map(
            lambda b, a: a if b else jnp.broadcast_to(a, (width,) + jnp.shape(a)), operand_batched, operand
        )
        if not pred_batched:  # one predicate for the whole batch: a real conditional
            out = lax.cond(pred, jax.vmap(true_fn), jax.vmap(false_fn), operand)
            return out, jax.tree.map(lambda _: True, out)
        out = jax.vmap(false_fn)(operand)
        size = chunk_size(width)
        chunks = -(-width // size)
        count = jnp.sum(pred.astype(jnp.int32))
        # The elements that take the true branch first (stable, so in their order), padded to whole chunks
        # with repeats (computed, not written back).
        order = jnp.argsort(~pred, stable=True)
        order = order[jnp.arange(chunks * size) % width]

        def body(carry):
            k, out = carry
            index = lax.dynamic_slice(order, (k * size,), (size,))
            taken = k * size + jnp.arange(size) < count
            result = jax.vmap(true_fn)(jax.tree.map(lambda a: a[index], operand))
            # Each element is written once, from its own slot; the padding goes to a spare row.
            target = jnp.where(taken, index, width)
            return k + 1, jax.tree.map(lambda o, r: o.at[target].set(r), out, result)

        spare = jax.tree.map(lambda a: jnp.concatenate([a, a[:1]]), out)
        _, spare = lax.while_loop(lambda c: c[0] * size < count, body, (jnp.asarray(0, jnp.int32), spare))
        out = jax.tree.map(lambda a: a[:width], spare)
        return out, jax.tree.map(lambda _: True, out)

    return cond(pred, operand)
