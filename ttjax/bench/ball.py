"""`ttjax bench ball`: ball predictions per second over a horizon, by batch size, and compile time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp

from ttjax.bench.common import compile_time, median_time, report
from ttjax.params import Params
from ttjax.physics import predict as predictmod


def gun_balls(n: int, seed: int = 0) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``n`` balls from the centre ball gun of docs/frame.md#ball-guns with 0.05 std on position and velocity."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    pos = jnp.array([0.0, -4.11, -0.76], dtype) + 0.05 * jax.random.normal(k1, (n, 3), dtype)
    vel = jnp.array([0.0, 4.0, 3.84], dtype) + 0.05 * jax.random.normal(k2, (n, 3), dtype)
    spin = jnp.zeros((n, 3), dtype).at[:, 0].set(-314.0)
    return pos, vel, spin


def run(*, out: Path, batches: Sequence[int], horizon: float, dt: float, repeats: int) -> dict:
    params = Params()

    def full(pos, vel, spin):
        return predictmod.predict(pos, vel, spin, params, dt=dt, horizon=horizon)

    def events_only(pos, vel, spin):
        pred = predictmod.predict(pos, vel, spin, params, dt=dt, horizon=horizon)
        return pred.table, pred.net, pred.bounced

    rows, results = [], []
    for n in batches:
        args = gun_balls(n)
        entry = {"batch": n}
        for label, fn in (("path", full), ("events", events_only)):
            compiled, t_compile = compile_time(fn, *args)
            t, times = median_time(compiled, *args, repeats=repeats)
            entry[label] = {"compile_s": t_compile, "median_s": t, "times_s": times, "predictions_per_s": n / t}
        rows.append(
            [
                n,
                entry["path"]["predictions_per_s"],
                entry["path"]["median_s"] * 1e3,
                entry["path"]["compile_s"],
                entry["events"]["predictions_per_s"],
            ]
        )
        results.append(entry)
    record = {
        "horizon_s": horizon,
        "dt_s": dt,
        "steps": int(round(horizon / dt)),
        "integrator": "symplectic",
        "results": results,
    }
    report("ball", ["batch", "pred/s (path)", "ms/batch", "compile s", "pred/s (events only)"], rows, record, out)
    return record
