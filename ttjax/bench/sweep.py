"""`ttjax bench sweep`: closed-loop trials per minute against the number of devices a chunk is split over.

For each device count n (1 → all local devices of the default backend) the batch of ``batch_per_device × n``
whole closed-loop trials (``SimConfig.duration``, guns left/centre/right in turn) runs through the sweep's own
path, ``ttjax.experiments.devices.shard_trials`` over ``make_simulator`` (weak scaling: the batch a device holds
stays the same, as when a sweep's ``chunk`` grows with its devices). Scaling efficiency is trials per minute
per device relative to one device: ``tpm(n) / (n · tpm(1))``. The first call (compile and run) is reported
apart from the median of ``repeats`` timed calls. On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N``
makes N host devices: that checks the mechanics, not a speed-up (they share the same cores).
"""

from __future__ import annotations

import time
from pathlib import Path

from ttjax.bench.common import median_time, report

COLUMNS = ["devices", "batch", "first call s", "run s", "trials/min", "trials/min/device", "efficiency"]


def device_counts(n_local: int) -> list[int]:
    """1, 2, 4, … up to the local device count, and that count itself."""
    counts = [1 << i for i in range(n_local.bit_length()) if 1 << i <= n_local]
    return counts if counts[-1] == n_local else [*counts, n_local]


def run(
    out: Path,
    counts: list[int] | None = None,
    batch_per_device: int = 256,
    player: str = "focused",
    kinematic: bool = True,
    estimator: str = "true",
    replan_rate: float = 0.0,
    repeats: int = 2,
) -> Path:
    """Time whole closed-loop trials on 1 … all devices; see the module doc. The JSON record is rewritten
    after every device count, so a run cut short keeps what it measured."""
    import jax

    from ttjax import sim
    from ttjax.experiments.devices import describe_devices, select_devices, shard_trials
    from ttjax.sim.loop import make_env, make_simulator

    counts = device_counts(len(select_devices())) if counts is None else counts
    cfg = sim.SimConfig(player=player, kinematic=kinematic, estimator=estimator)
    cfg.validate()
    simulate = make_simulator(cfg, make_env(cfg))
    rows, records = [], []
    rec = {
        "player": player,
        "kinematic": kinematic,
        "estimator": estimator,
        "replan_rate": replan_rate,
        "trial_ticks": cfg.n_ticks,
        "batch_per_device": batch_per_device,
        "scaling": "weak: batch = batch_per_device x devices",
        "results": records,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    name = f"sweep-scale-{player}-{'kin' if kinematic else 'mjx'}".replace("@", "")
    path = None
    tpm_one = None
    for n in counts:
        devices = select_devices(n)
        b = batch_per_device * n
        conds = sim.batch_conditions(
            [sim.make_conditions(gun=g, replan_rate=replan_rate) for g in ("left", "centre", "right")] * ((b + 2) // 3)
        )
        conds = jax.tree_util.tree_map(lambda x, b=b: x[:b], conds)
        keys = sim.trial_keys(0, b)
        fn = shard_trials(simulate, devices)
        outcome = lambda k, c, fn=fn: fn(k, c)[0].outcome
        start = time.perf_counter()
        jax.block_until_ready(outcome(keys, conds))
        first = time.perf_counter() - start
        t_run, _ = median_time(outcome, keys, conds, repeats=repeats)
        tpm = b / t_run * 60.0
        tpm_one = tpm if tpm_one is None and n == counts[0] else tpm_one
        efficiency = tpm / (n / counts[0] * tpm_one)
        rows.append([n, b, first, t_run, tpm, tpm / n, efficiency])
        records.append(
            dict(
                devices=n,
                device_set=describe_devices(devices),
                batch=b,
                first_call_s=first,
                run_s=t_run,
                trials_per_min=tpm,
                trials_per_min_per_device=tpm / n,
                efficiency=efficiency,
            )
        )
        path = report(name, COLUMNS, rows, rec, out, quiet=n != counts[-1])
    return path
