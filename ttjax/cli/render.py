"""`ttjax render --out rollout.gif|mp4`: one closed-loop rollout drawn by MuJoCo's offscreen renderer
(``ttjax.sim.render``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ttjax.cli import app, at_least, compiling, configure_jax, fail


@app.command("render")
def render(
    out: Annotated[Path, typer.Option("--out", help="Output file: .gif (Pillow) or .mp4 (the 'render' extra).")],
    player: Annotated[str, typer.Option(help="Player of the closed loop (see ttjax.sim.players).")] = "plane",
    estimator: Annotated[str, typer.Option(help="Ball estimator: true or ekf.")] = "true",
    gun: Annotated[str, typer.Option(help="Ball gun: left, centre or right.")] = "centre",
    posture: Annotated[str, typer.Option(help="Initial posture: left, centre or right.")] = "centre",
    topspin: Annotated[float, typer.Option(help="Ball topspin, rad/s.")] = 0.0,
    obs_noise: Annotated[float, typer.Option(help="Camera noise σ, m.")] = 0.0,
    replan_rate: Annotated[float, typer.Option(help="Re-planning rate, Hz (0: plan once).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the trial's key (trial 0 of ttjax.sim.trial_keys).")] = 0,
    duration: Annotated[float, typer.Option(help="Simulated time, s.")] = 2.2,
    ticks: Annotated[int | None, typer.Option(help="Ticks to roll out (default: the whole duration).")] = None,
    every: Annotated[int, typer.Option(help="Ticks between frames (10: 20 ms at the 2 ms tick).")] = 10,
    fps: Annotated[float | None, typer.Option(help="Frames per second (default: real time).")] = None,
    width: Annotated[int, typer.Option(help="Frame width, px.")] = 320,
    height: Annotated[int, typer.Option(help="Frame height, px.")] = 240,
    camera: Annotated[
        str, typer.Option(help="Scene camera (side, behind_robot) or 'fit' (frames the ball's path).")
    ] = "side",
    kinematic: Annotated[bool, typer.Option("--kinematic/--mjx", help="Perfect tracking or the MJX arm.")] = True,
) -> None:
    """Roll out one trial (recording its ``Trace``) and write it as a GIF or MP4 seen by ``--camera``."""
    from ttjax.sim import render as rendermod

    if out.suffix.lower() not in (".gif", ".mp4"):
        fail(f"--out: expected a .gif or .mp4 file, got {out.name!r}")
    for value, option in ((every, "--every"), (width, "--width"), (height, "--height")):
        at_least(value, option, 1)
    if ticks is not None:
        at_least(ticks, "--ticks", 1)
    from ttjax import sim
    from ttjax.sim.players import is_player, player_names

    if not is_player(player):
        fail(f"--player: unknown {player!r} (expected one of {', '.join(player_names())})")
    if gun not in sim.GUN_SIDES:
        fail(f"--gun: unknown {gun!r} (expected one of {', '.join(sim.GUN_SIDES)})")
    if posture not in sim.INIT_POSTURES:
        fail(f"--posture: unknown {posture!r} (expected one of {', '.join(sim.INIT_POSTURES)})")
    cfg = sim.SimConfig(player=player, estimator=estimator, kinematic=kinematic, duration=duration)
    try:
        cfg.validate()
    except ValueError as e:
        fail(f"--{str(e).replace('_', '-')}")
    rendermod.default_gl()  # before MuJoCo is imported
    if camera not in rendermod.camera_names():
        fail(f"--camera: unknown {camera!r} (expected one of {', '.join(rendermod.camera_names())})")
    configure_jax(True)
    import jax

    try:
        cond = sim.make_conditions(
            gun=gun, posture=posture, topspin=topspin, obs_noise=obs_noise, replan_rate=replan_rate
        )
    except ValueError as e:
        fail(f"--{str(e).replace('_', '-')}")
    error = rendermod.gl_error()
    if error is not None:
        fail(error)
    env = sim.make_env(cfg)
    conds = sim.batch_conditions([cond])
    run = jax.jit(lambda k, c: sim.rollout(k, c, cfg, env, record=True, n_ticks=ticks)[1:])
    with compiling("render"):
        result, trace = run(sim.trial_keys(seed, 1), conds)
    q, ball = rendermod.trial_frames(trace, 0, every)
    frames = rendermod.render_frames(q, ball, width=width, height=height, camera=camera)
    rendermod.write_video(frames, out, 1.0 / (every * cfg.dt) if fps is None else fps)
    typer.echo(f"{out}: {len(frames)} frames, {sim.outcome_name(int(result.outcome[0]))}")
