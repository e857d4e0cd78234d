"""A chunk's trials over every local device: ``jax.shard_map`` over a 1-D ``"trials"`` mesh.

(docs/sweep.md#devices-and-clusters.) A batch function ``fn(keys, conds) -> (TrialResult, _)``
(``ttjax.sim.loop.make_simulator``) is wrapped by ``shard_trials`` so that its trial axis is split over the
devices: the batch is padded to a multiple of the device count by repeating its last trial, each device runs
``fn`` on its own slice, and the padding rows are dropped after. ``shard_map`` (not GSPMD propagation through ``jit``) because trials never talk to each other:
each device runs the whole closed loop on its slice with no collective, and its batch-level ``lax.cond`` s
(``ttjax.sim.loop``: "does any trial want a plan now?") ask only its own trials.

The results are the single-device ones, trial by trial and bit for bit: a trial's key is
``fold_in(PRNGKey(seed), i)`` with ``i`` its own index (``ttjax.sim.trial_keys``), never its place in a batch,
and a trial's arithmetic does not depend on the other trials of its batch (``tests/experiments/test_devices.py``
checks it over 4 forced host devices).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ttjax.experiments.checks import SweepError

__all__ = ["TRIALS_AXIS", "select_devices", "describe_devices", "pad_trials", "shard_trials"]

TRIALS_AXIS = "trials"
"""The name of the mesh axis the trials are split over."""


def select_devices(spec: int | str | Sequence[Any] | None = None) -> list:
    """The devices a sweep runs on: ``None`` or ``"all"``: every local device of the default backend; an
    integer N (or its string): the first N of them; a list of ``jax.Device``: those. ``SweepError`` naming
    ``--devices`` for a count out of range."""
    import jax

    local = jax.local_devices()
    if spec is None or spec == "all":
        return list(local)
    if isinstance(spec, str):
        if not spec.strip().isdigit():
            raise SweepError(f"--devices: expected 'all' or a device count, got {spec!r}")
        spec = int(spec)
    if isinstance(spec, int):
        if not 1 <= spec <= len(local):
            raise SweepError(f"--devices: {spec} asked, this host has {len(local)} {jax.default_backend()} device(s)")
        return list(local[:spec])
    return list(spec)


def describe_devices(devices: Sequence[Any]) -> str:
    """A short label of a device set for the manifest and the progress bar, e.g. ``"cpu:0-3"`` or ``"cuda:1"``."""
    ids = [d.id for d in devices]
    platform = devices[0].platform
    if ids == list(range(ids[0], ids[0] + len(ids))) and len(ids) > 1:
        return f"{platform}:{ids[0]}-{ids[-1]}"
    return f"{platform}:" + ",".join(map(str, ids))


def pad_trials(tree: Any, multiple: int) -> Any:
    """Pad every leaf of a batch pytree along its leading (trial) axis to a multiple of ``multiple`` by
    repeating the last trial."""
    import jax
    import jax.numpy as jnp

    n = jax.tree_util.tree_leaves(tree)[0].shape[0]
    extra = -n % multiple
    if extra == 0:
        return tree
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]), tree)


def shard_trials(fn: Callable, devices: Sequence[Any]) -> Callable:
    """``fn(keys, conds) -> (result, _)`` run with its trial axis split over ``devices`` (see the module doc):
    returns ``(result, None)`` with ``result`` of the input batch's length. One device: ``fn`` itself, placed on
    that device."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = list(devices)
    if len(devices) == 1:
        (device,) = devices

        def on_one(keys, conds):
            return fn(*jax.device_put((keys, conds), device))

        return on_one
    mesh = Mesh(devices, (TRIALS_AXIS,))
    spec = PartitionSpec(TRIALS_AXIS)
    # check_vma=False: the loop's batch-level conds and scans are per device by design (no collectives).
    body = jax.shard_map(lambda k, c: fn(k, c)[0], mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    run = jax.jit(body)
    sharding = NamedSharding(mesh, spec)

    def sharded(keys, conds):
        n = keys.shape[0]
        keys, conds = jax.device_put(pad_trials((keys, conds), len(devices)), sharding)
        result = run(keys, conds)
        return jax.tree_util.tree_map(lambda x: x[:n], result), None

    return sharded
