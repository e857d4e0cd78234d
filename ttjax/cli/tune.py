"""`ttjax tune`: tune the Focused Player's landing goal and T_land by gradient (``ttjax.strategy.tune``), and
report the return rate before and after on held-out balls with Wilson intervals (docs/gradients.md)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from ttjax.cli import app, at_least, compiling, configure_jax, fail


def _pair(text: str, option: str) -> tuple[float, float]:
    from ttjax.cli.plan import vector

    values = vector(text, 2, option)
    return values[0], values[1]


@app.command("tune")
def tune(
    goal: Annotated[
        str | None, typer.Option("--goal", help="Start goal x,y on the opponent's court, m (default: its centre).")
    ] = None,
    t_land: Annotated[float, typer.Option("--t-land", help="Start T_land, s.")] = 0.6,
    steps: Annotated[int, typer.Option("--steps", help="Adam steps.")] = 30,
    batch: Annotated[int, typer.Option("--batch", help="Balls per mini-batch.")] = 8,
    lr: Annotated[float, typer.Option("--lr", help="Adam step size (m and s per step, roughly).")] = 0.05,
    gun: Annotated[str, typer.Option("--gun", help="Ball gun: left, centre or right.")] = "centre",
    noise_pos: Annotated[float, typer.Option("--noise-pos", help="Estimator noise on the ball position, m.")] = 0.01,
    noise_vel: Annotated[float, typer.Option("--noise-vel", help="Estimator noise on the ball velocity, m/s.")] = 0.05,
    eval_balls: Annotated[
        int, typer.Option("--eval", help="Held-out balls for the before/after return rates (0: skip).")
    ] = 50,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the training balls (held-out: seed + 1).")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Tune b_goal (x, y) and T_land of the Focused Player by Adam through the planner's implicit gradients."""
    from ttjax.constants import GUN

    if gun not in GUN:
        fail(f"--gun: unknown side {gun!r} (expected one of {', '.join(GUN)})")
    at_least(steps, "--steps", 1)
    at_least(batch, "--batch", 1)
    at_least(eval_balls, "--eval", 0)
    at_least(lr, "--lr", 0.0, strict=True)
    at_least(t_land, "--t-land", 0.05, strict=True)
    at_least(noise_pos, "--noise-pos", 0.0)
    at_least(noise_vel, "--noise-vel", 0.0)
    start_xy = _pair(goal, "--goal") if goal is not None else None

    configure_jax()
    import jax.numpy as jnp

    from ttjax.params import Params
    from ttjax.strategy import tune as tunemod

    params = Params()
    config = tunemod.TuneConfig(
        steps=steps, batch=batch, learning_rate=lr, gun=gun, noise_pos=noise_pos, noise_vel=noise_vel, seed=seed
    )
    start = tunemod.default_strategy(params, t_land)
    if start_xy is not None:
        start = start._replace(goal_xy=jnp.asarray(start_xy))

    def progress(i, s):
        if not as_json:
            typer.echo(
                f"step {i + 1:3d}  goal {s.goal_xy[0]:+.3f},{s.goal_xy[1]:+.3f} m  T_land {s.t_land:.3f} s  "
                f"loss {s.loss:.3f}  soft return {s.soft_rate:.2f}  converged {s.converged:.2f}"
            )

    with compiling("ttjax tune"):
        result = tunemod.tune(start, config, params, callback=progress)
    out = {
        "start": {"goal_xy": [float(v) for v in start.goal_xy], "t_land": float(start.t_land)},
        "tuned": {"goal_xy": [float(v) for v in result.strategy.goal_xy], "t_land": float(result.strategy.t_land)},
        "config": {
            "steps": steps,
            "batch": batch,
            "lr": lr,
            "gun": gun,
            "noise_pos": noise_pos,
            "noise_vel": noise_vel,
            "seed": seed,
        },
        "history": [s._asdict() for s in result.history],
    }
    if eval_balls > 0:
        with compiling("ttjax tune: evaluation"):
            for label, strategy in (("before", start), ("after", result.strategy)):
                out[label] = tunemod.evaluate(strategy, eval_balls, seed + 1, params, config)._asdict()
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        return
    t = out["tuned"]
    typer.echo(f"tuned: goal {t['goal_xy'][0]:+.3f},{t['goal_xy'][1]:+.3f} m, T_land {t['t_land']:.3f} s")
    for label in ("before", "after"):
        if label in out:
            r = out[label]
            typer.echo(
                f"{label:6s}: returned {r['returned']}/{r['n']} = {r['rate']:.2f} (95% Wilson {r['low']:.2f}–{r['high']:.2f})"
            )
