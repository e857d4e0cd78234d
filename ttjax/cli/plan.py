"""`ttjax plan`: plan one strike for a ball state, verify it kinematically, print it (or JSON)."""

from __future__ import annotations

import json

import typer

from ttjax.cli import app, configure_jax

POSTURES = {
    "right": (1.0, -0.2, -0.1, 1.8, -1.57, 0.1, 0.3),
    "centre": (0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0),
    "left": (-1.0, 0.0, 0.0, 1.5, -1.57, 0.1, 0.3),
}
"""Initial postures of the MPI tests (SCIENCE.md §3), named by the ball-gun side they face."""


def _vector(text: str, size: int, name: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise typer.BadParameter(f"expected {size} comma-separated numbers, got {text!r}", param_hint=name) from None
    if len(values) != size:
        raise typer.BadParameter(f"expected {size} comma-separated numbers, got {len(values)}", param_hint=name)
    return values


@app.command("plan")
def plan_command(
    pos: str = typer.Option("0,-4.11,-0.76", "--pos", help="Ball position x,y,z (m), robot-base frame."),
    vel: str = typer.Option("0,4.0,3.84", "--vel", help="Ball velocity vx,vy,vz (m/s)."),
    spin: str = typer.Option("0,0,0", "--spin", help="Ball spin wx,wy,wz (rad/s); topspin of 3000 rpm: -314,0,0."),
    player: str = typer.Option("defensive", "--player", help="focused | defensive | vhp."),
    goal: str = typer.Option(None, "--goal", help="Focused Player's landing goal x,y,z (default: court centre)."),
    t_land: float = typer.Option(None, "--t-land", help="Focused Player's flight time to the goal, s."),
    posture: str = typer.Option("centre", "--posture", help="Initial posture: right | centre | left, or 7 angles."),
    params_file: str = typer.Option(None, "--params", help="Parameters file (TOML/JSON) to use."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON for machines."),
) -> None:
    """Plan a strike for one ball state, verify it by kinematic execution, and print the result."""
    configure_jax(True)
    import numpy as np

    import ttjax
    from ttjax.plan_types import status_name
    from ttjax.verify import outcome_name, verify_plan

    q0 = list(POSTURES[posture]) if posture in POSTURES else _vector(posture, 7, "--posture")
    if player not in ("focused", "defensive", "vhp"):
        raise typer.BadParameter(f"unknown player {player!r} (focused | defensive | vhp)", param_hint="--player")
    try:
        params = ttjax.load_params(params_file) if params_file else ttjax.Params()
    except ttjax.ParamsError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    b, v, w = _vector(pos, 3, "--pos"), _vector(vel, 3, "--vel"), _vector(spin, 3, "--spin")
    g = None if goal is None else _vector(goal, 3, "--goal")
    plan = ttjax.plan(
        np.array(q0),
        np.zeros(7),
        np.array(b),
        np.array(v),
        player=player,
        spin=np.array(w),
        goal=g,
        t_land=t_land,
        params=params,
    )
    check = verify_plan(plan, np.array(b), np.array(v), np.array(w), params)
    result = {
        "player": player,
        "status": status_name(int(plan.status)),
        "T": float(plan.T),
        "t_start": 0.0 if plan.t_start is None else float(plan.t_start),  # hold before the strike (VHP)
        "q_f": np.asarray(plan.q_f).round(6).tolist(),
        "qd_f": np.asarray(plan.qd_f).round(6).tolist(),
        "face": int(plan.face),
        "cost": float(plan.cost),
        "eq_violation": float(plan.eq_violation),
        "ineq_violation": float(plan.ineq_violation),
        "iterations": int(plan.iterations),
        "outcome": outcome_name(int(check.outcome)),
        "hit_time": float(check.hit_time),
        "racket_offset": float(check.offset),
        "landing": np.asarray(check.landing).round(4).tolist(),
        "net_height": float(check.net_height),
        "limits_ok": bool(check.limits_ok),
    }
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"ttjax plan — {player} player", show_header=False)
    for key, value in result.items():
        table.add_row(key, str(value))
    Console().print(table)
