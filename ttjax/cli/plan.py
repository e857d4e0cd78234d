"""`ttjax plan`: plan one strike for a ball state, verify it kinematically, print it (or JSON).

Two results are printed, each under its own label: the planner's ``solver status`` (``PlanStatus``: was a
plan found within the constraints and joint limits?) and, for a usable plan, the ``executed outcome`` of
running it kinematically against the ball (``ttjax.planning.verify``: returned, missed, net, out). A ``note`` says in
one line why they disagree when they do. A failed plan prints only its status and reason: its arrays are a
solver's last iterate, not a strike.

Exit status (``exit_code``): 0 for a usable plan, 1 when the planner found none (the result is still printed),
2 for bad arguments (``ttjax.cli.fail``), so a script can tell the three apart without parsing the output.
"""

from __future__ import annotations

import json
import math

import typer

from ttjax.cli import app, compiling, configure_jax, fail

PLAYER_OPTIONS = {"focused": ("--goal", "--t-land"), "defensive": (), "vhp": ("--goal", "--t-land")}
"""The player-specific options each player uses (the Defensive Player chooses its own landing point)."""

DEFAULT_GUN = "centre"
"""The ball gun whose mean ball ``ttjax plan`` plans for when --pos / --vel are not given."""


def vector(text: str, size: int, option: str) -> list[float]:
    """Parse ``size`` comma-separated finite numbers; a one-line error naming ``option`` otherwise."""
    items = [v for v in text.replace(" ", "").split(",") if v]
    try:
        values = [float(v) for v in items]
    except ValueError:
        fail(f"{option}: expected {size} comma-separated numbers, got {text!r}")
    if len(values) != size:
        fail(f"{option}: expected {size} comma-separated numbers, got {len(values)} in {text!r}")
    if not all(math.isfinite(v) for v in values):
        fail(f"{option}: expected finite numbers, got {text!r}")
    return values


def check_player_options(player: str, given: dict[str, object]) -> None:
    """Fail naming the first option in ``given`` (option -> value, None when not given) that ``player``
    does not use, e.g. ``--goal is not used by the defensive player``."""
    for option, value in given.items():
        if value is not None and option not in PLAYER_OPTIONS[player]:
            fail(f"{option} is not used by the {player} player (it chooses its own landing point)")


def agreement_note(ok: bool, status: str, outcome: str | None) -> str | None:
    """One line explaining a disagreement between the solver status and the executed outcome (None if none)."""
    if not ok:
        return f"no strike is executed: the planner reports {status}"
    if outcome != "returned":
        return (
            f"the plan meets the planner's constraints ({status}) but its kinematic execution is {outcome}: "
            "the planner's ball and racket models disagree with the simulator's here"
        )
    if status == "max_iterations":
        return "usable plan: constraints and limits met, optimality not certified within the iteration budget"
    return None


def plan_summary(plan, check, player: str, tolerance: float) -> dict:
    """The printed result: solver status and reason always; the plan and its execution only for a usable
    plan (``check`` is None for a failed one). Non-finite numbers become None (valid JSON)."""
    import numpy as np

    from ttjax.planning.types import PlanStatus, status_name, status_reason
    from ttjax.planning.verify import outcome_name

    number = lambda a: float(a) if np.isfinite(a) else None
    array = lambda a, d: [v if math.isfinite(v) else None for v in np.asarray(a, float).round(d).tolist()]
    code = int(plan.status)
    ok = bool(plan.ok)
    reason = status_reason(code)
    if code == PlanStatus.INFEASIBLE and player != "vhp":
        eq, ineq = float(plan.eq_violation), float(plan.ineq_violation)
        if max(eq, ineq) > tolerance:
            reason += (
                f" (constraint violation {max(eq, ineq):.2g} > {tolerance:g} after {int(plan.iterations)} iterations)"
            )
        else:
            reason += " (a joint limit is crossed along the strike or the return)"
    result: dict = {"player": player, "solver_status": status_name(code), "usable": ok, "reason": reason}
    if ok:
        result.update(
            {
                "T": number(plan.T),
                "t_start": 0.0 if plan.t_start is None else number(plan.t_start),  # hold before the strike (VHP)
                "q_f": array(plan.q_f, 6),
                "qd_f": array(plan.qd_f, 6),
                "face": int(plan.face),
                "cost": number(plan.cost),
                "eq_violation": number(plan.eq_violation),
                "ineq_violation": number(plan.ineq_violation),
                "iterations": int(plan.iterations),
            }
        )
    else:
        result["iterations"] = int(plan.iterations)
    outcome = None
    if check is not None:
        outcome = outcome_name(int(check.outcome))
        result.update(
            {
                "executed_outcome": outcome,
                "hit_time": number(check.hit_time),
                "racket_offset": number(check.offset),
                "landing": array(check.landing, 4),
                "net_height": number(check.net_height),
                "limits_ok": bool(check.limits_ok),
            }
        )
    result["note"] = agreement_note(ok, result["solver_status"], outcome)
    return result


def exit_code(result: dict) -> int:
    """The command's exit status for a printed ``plan_summary``: 0 for a usable plan, 1 when none was found."""
    return 0 if result["usable"] else 1


def spin_option(spin: str) -> list[float]:
    """``--spin``: three numbers, or a parameters file whose ``[filter] spin_prior`` (``ttjax fit``) is the spin."""
    if spin.lower().endswith(".toml"):
        from ttjax.estimation.filter_file import load_spin_prior
        from ttjax.params import ParamsError

        try:
            return list(load_spin_prior(spin)[0])
        except ParamsError as e:
            fail(f"--spin: {e}")
    return vector(spin, 3, "--spin")


@app.command("plan")
def plan_command(
    pos: str = typer.Option(None, "--pos", help="Ball position x,y,z (m), robot-base frame (default: centre gun)."),
    vel: str = typer.Option(None, "--vel", help="Ball velocity vx,vy,vz (m/s) (default: the centre gun's mean)."),
    spin: str = typer.Option(
        "0,0,0",
        "--spin",
        help="Ball spin wx,wy,wz (rad/s; topspin of 3000 rpm: -314,0,0), or a params.toml of `ttjax fit`: its"
        " fitted spin prior ([filter] spin_prior).",
    ),
    player: str = typer.Option("defensive", "--player", help="focused | defensive | vhp."),
    goal: str = typer.Option(
        None, "--goal", help="Landing goal x,y,z of the focused and vhp players (default: court centre)."
    ),
    t_land: float = typer.Option(
        None, "--t-land", help="Flight time to the goal of the focused and vhp players, s (> 0.05)."
    ),
    posture: str = typer.Option("centre", "--posture", help="Initial posture: right | centre | left, or 7 angles."),
    params_file: str = typer.Option(None, "--params", help="Parameters file (TOML/JSON) to use."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON for machines (RFC 8259: no NaN or Infinity)."),
) -> None:
    """Plan a strike for one ball state, verify it by kinematic execution, and print the result.

    Without --pos / --vel it plans for the centre ball gun's mean ball at launch (docs/frame.md). Exit
    status: 0 for a usable plan, 1 when the planner found none, 2 for bad arguments.
    """
    if player not in PLAYER_OPTIONS:
        fail(f"--player: unknown {player!r} (expected focused, defensive or vhp)")
    check_player_options(player, {"--goal": goal, "--t-land": t_land})
    from ttjax.sim.config import INIT_POSTURES, gun_mean

    q0 = list(INIT_POSTURES[posture]) if posture in INIT_POSTURES else None
    if q0 is None:
        if not any(c.isdigit() for c in posture):
            fail(f"--posture: expected right, centre, left or 7 comma-separated angles, got {posture!r}")
        q0 = vector(posture, 7, "--posture")
    mean_pos, mean_vel = gun_mean(DEFAULT_GUN)
    b = list(mean_pos) if pos is None else vector(pos, 3, "--pos")
    v = list(mean_vel) if vel is None else vector(vel, 3, "--vel")
    w = spin_option(spin)
    g = None if goal is None else vector(goal, 3, "--goal")
    if t_land is not None and not (math.isfinite(t_land) and t_land > 0.05):
        fail(f"--t-land: must be a flight time above 0.05 s, got {t_land:g}")
    import ttjax

    try:
        params = ttjax.load_params(params_file) if params_file else ttjax.Params()
    except ttjax.ParamsError as e:
        fail(str(e))
    configure_jax(True)
    import numpy as np

    from ttjax.planning.types import PlannerConfig
    from ttjax.planning.verify import verify_plan

    config = PlannerConfig()
    with compiling(f"planning for the {player} player"):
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
            config=config,
        )
        check = verify_plan(plan, np.array(b), np.array(v), np.array(w), params) if bool(plan.ok) else None
    result = plan_summary(plan, check, player, config.solver.feasibility_tol)
    if as_json:
        typer.echo(json.dumps(result, indent=2, allow_nan=False))
        raise typer.Exit(exit_code(result))
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"ttjax plan — {player} player", show_header=False)
    for key, value in result.items():
        if value is not None:
            table.add_row(key.replace("_", " "), str(value))
    Console().print(table)
    raise typer.Exit(exit_code(result))
