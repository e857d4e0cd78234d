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

Chunks of 8 pay on the CPU only. On a GPU every chunk of the loop is a sequence of kernel launches: one
round of 8 Focused-Player iterations at width 25 000 took 1.65 s compacted in chunks against 90 ms with
both branches computed for every element (H200, float64, 2026-12-22, ``benchmarks/gpu_profile_plan.py``;
the Defensive Player 4.6 s against 0.14 s). So on any backend but the CPU (``jax.default_backend()`` when
the batched program is traced) the true branch runs once, vmapped over a fixed ``capacity(width)`` (a
quarter of the batch) of gathered elements when no more than that many take it, over the whole batch
otherwise (then a select, as ``lax.cond`` batches), and not at all when none does. Wide, it pays where the
branch is costly at any width: a batched ``eigh`` is 2.4 ms for 25 000 15 × 15 float64 matrices on an
H100, and the Focused Player's iterations took their second solves in 13 % of 11 700 calls (300 gun balls,
one after the other), each computed for every lane before. 100 000 gun balls on an H100, float64, same run
(``ttjax bench plan --batches 100000 --branches select,default``, 2026-12-22): Focused Player 3.51e4 →
4.70e4 strikes/s, Defensive Player 2.33e4 → 2.85e4.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax
from jax.custom_batching import custom_vmap

__all__ = ["lane_cond", "BATCHINGS", "chunk_size", "capacity"]


CHUNK = 8
"""Elements per chunk of the true branch in a batch of more than one element."""


def chunk_size(width: int) -> int:
    """Elements per chunk of the true branch in a batch of ``width``: ``CHUNK`` whatever the width (a
    narrower batch's last chunk is padded), so that an element's result does not depend on the width of
    its batch (the rounding of batched arithmetic does); 1 for a batch of one."""
    return 1 if width == 1 else CHUNK


def capacity(width: int) -> int:
    """Elements the true branch is computed for, gathered, in a batch of ``width`` off the CPU: a quarter
    of the batch, at least ``CHUNK``."""
    return max(CHUNK, width // 4)


BATCHINGS = ("chunks", "gathered")
"""How a batched ``lane_cond`` computes its true branch: in chunks of ``CHUNK`` gathered elements (the CPU),
or once over ``capacity(width)`` gathered elements (accelerators)."""


def lane_cond(pred, true_fn, false_fn, operand, batching: str | None = None):
    """``lax.cond(pred, true_fn, false_fn, operand)`` whose batched form runs ``true_fn`` only where
    ``pred`` holds (see module doc). The branches must be functions of ``operand`` alone (no closed-over
    batched values) and return pytrees of the same structure, shapes and dtypes. ``batching``: one of
    ``BATCHINGS``; None: "chunks" on the CPU, "gathered" elsewhere (``jax.default_backend()``)."""
    if batching is not None and batching not in BATCHINGS:
        raise ValueError(f"batching: expected one of {', '.join(BATCHINGS)} or None, got {batching!r}")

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
        mode = batching or ("chunks" if jax.default_backend() == "cpu" else "gathered")
        if mode == "gathered":  # one gathered batch of ``capacity`` elements (module doc)
            out = _gathered(width, pred, true_fn, false_fn, operand)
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


def _gathered(width: int, pred, true_fn, false_fn, operand):
    """The batched ``lane_cond`` "gathered": ``false_fn`` for every element; ``true_fn`` for none, for the
    first ``capacity(width)`` elements gathered (when no more take it), or for all with a select."""
    out = jax.vmap(false_fn)(operand)
    cap = capacity(width)
    if cap >= width:
        return jax.vmap(lambda p, o, f: lax.cond(p, true_fn, lambda _: f, o))(pred, operand, out)
    count = jnp.sum(pred.astype(jnp.int32))

    def gathered(out):
        order = jnp.argsort(~pred, stable=True)[:cap]  # the elements that take it first, in their order
        result = jax.vmap(true_fn)(jax.tree.map(lambda a: a[order], operand))
        target = jnp.where(jnp.arange(cap) < count, order, width)  # the rest go to a spare row
        write = lambda o, r: jnp.concatenate([o, o[:1]]).at[target].set(r)[:width]
        return jax.tree.map(write, out, result)

    def every(out):
        result = jax.vmap(true_fn)(operand)
        pick = lambda r, o: jnp.where(pred.reshape(pred.shape + (1,) * (r.ndim - 1)), r, o)
        return jax.tree.map(pick, result, out)

    branch = jnp.where(count == 0, 0, jnp.where(count <= cap, 1, 2))
    return lax.switch(branch, [lambda out: out, gathered, every], out)
