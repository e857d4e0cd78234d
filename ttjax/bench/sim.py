"""`ttjax bench sim`: closed-loop trials per minute and env-steps per second, against bare ``vmap(mjx.step)``.

For each batch size B the closed loop (MJX arm under computed torque, or ``--kinematic``) runs ``steps``
ticks of B trials; one env-step is one 2 ms tick of one trial. The bare figure steps the same scene with
``vmap(mjx.step)`` in a ``lax.scan`` of the same length and batch, zero controls. Trials per minute scale
the measured tick rate to a full trial of ``SimConfig.duration``. With ``--kinematic`` the loop does not step
MJX, so the bare MJX figure is no baseline for it: the table then labels it a reference and gives no ratio.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp

from ttjax.bench.common import compile_time, median_time, report


def _bare(env, batch: int, steps: int):
    from mujoco import mjx

    d0 = mjx.make_data(env.model)
    ds = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch, *jnp.shape(x))), d0)
    vstep = jax.vmap(lambda d: mjx.step(env.model, d))

    def run(ds):
        return jax.lax.scan(lambda d, _: (vstep(d), None), ds, None, length=steps)[0].qpos

    return run, ds


def columns(bare: bool, kinematic: bool) -> list[str]:
    """Table columns: with ``bare`` the bare MJX steps/s, and their ratio to the loop's only when the loop
    steps MJX too (a kinematic loop has no MJX baseline: the bare figure is labelled a reference)."""
    cols = ["batch", "steps", "compile s", "loop s", "env-steps/s", "trials/min"]
    if not bare:
        return cols
    if kinematic:
        return [*cols, "bare mjx.step steps/s (reference; loop is kinematic)"]
    return [*cols, "bare mjx.step steps/s", "loop/bare"]


def run(
    out: Path,
    batches: list[int],
    steps: int = 50,
    player: str = "plane",
    kinematic: bool = False,
    repeats: int = 3,
    estimator: str = "true",
    replan_rate: float = 25.0,
    bare: bool = True,
) -> Path:
    """Time ``steps`` ticks (0: whole trials of ``SimConfig.duration``) per batch size; see module doc.

    The JSON record is rewritten after every batch size, so a run cut short keeps what it measured.
    """
    from ttjax import sim
    from ttjax.sim.loop import make_env, rollout

    cfg = sim.SimConfig(player=player, kinematic=kinematic, estimator=estimator)
    cfg.validate()
    steps = cfg.n_ticks if steps <= 0 else steps
    env = make_env(cfg)
    env_mjx = env if not kinematic else make_env(sim.SimConfig(kinematic=False))
    rows, records = [], []
    cols = columns(bare, kinematic)
    rec = {
        "player": player,
        "kinematic": kinematic,
        "estimator": estimator,
        "replan_rate": replan_rate,
        "bare_mjx_is_baseline": not kinematic,  # a kinematic loop does not step MJX
        "trial_ticks": cfg.n_ticks,
        "results": records,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    name = f"sim-{player}-{estimator}-{'kin' if kinematic else 'mjx'}".replace("@", "")
    path = None
    for b in batches:
        conds = sim.batch_conditions(
            [sim.make_conditions(gun=g, replan_rate=replan_rate) for g in ("left", "centre", "right")] * ((b + 2) // 3)
        )
        conds = jax.tree_util.tree_map(lambda x, b=b: x[:b], conds)
        keys = sim.trial_keys(0, b)
        loop = lambda k, c: rollout(k, c, cfg, env, n_ticks=steps)[1].outcome
        fn, t_compile = compile_time(loop, keys, conds)
        t_loop, _ = median_time(fn, keys, conds, repeats=repeats)
        t_compile_bare = t_bare = float("nan")
        if bare:
            fb_in = _bare(env_mjx, b, steps)
            fb, t_compile_bare = compile_time(fb_in[0], fb_in[1])
            t_bare, _ = median_time(fb, fb_in[1], repeats=repeats)
        sps = b * steps / t_loop
        tpm = sps / cfg.n_ticks * 60.0
        bare_sps = b * steps / t_bare
        row = [b, steps, t_compile, t_loop, sps, tpm]
        if bare:
            row += [bare_sps] if kinematic else [bare_sps, sps / bare_sps]
        rows.append(row)
        records.append(
            dict(
                batch=b,
                steps=steps,
                compile_s=t_compile,
                loop_s=t_loop,
                env_steps_per_s=sps,
                trials_per_min=tpm,
                bare_compile_s=t_compile_bare,
                bare_s=t_bare,
                bare_env_steps_per_s=bare_sps,
            )
        )
        path = report(name, cols, rows, rec, out, quiet=b != batches[-1])
    return path
