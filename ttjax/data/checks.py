"""Geometry checks of a loaded session (docs/data.md#geometry-checks): do the trials look like table tennis
in the ttjax frame (docs/frame.md#axes)? A wrong or missing frame config otherwise fits without complaint.

:func:`check_geometry` finds the bounces (local minima of z with a reversal of the vertical velocity) and
checks that they happen at the table-top plane of ball centres z_T + r_B and inside the table's outline,
that the ball flies toward the robot (v_y > |v_x|, within 45° of +y), that speeds are plausible, that the flight's vertical acceleration is about g, and how few samples over the table
lie below its top; it also summarises the sample rate and the dropped frames. What looks wrong becomes a
warning with its numbers in a :class:`GeometryReport`. The table and ball come from ``ttjax.params``.
NumPy only; ``ttjax.params`` (and with it JAX) is imported when a check runs without a table given.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from ttjax.data.trials import Trials

if TYPE_CHECKING:
    from ttjax.params import BallParams, TableParams

__all__ = ["GeometryReport", "check_geometry", "find_bounces", "HEIGHT_TOLERANCE", "SPEED_RANGE"]

HEIGHT_TOLERANCE = 0.05  # m: bounces this far from z_T + r_B, or samples this far below it, look wrong
OUTLINE_MARGIN = 0.05  # m: a bounce this far outside the table's outline is off the table
SPEED_RANGE = (1.0, 20.0)  # m/s: a trial's median speed outside this is no table tennis ball in metres
MIN_VZ = 0.5  # m/s: the vertical speed into and out of a bounce, over a branch
BRANCH_TIME = 0.06  # s on each side of a bounce for its contact fit (4 samples at 60 Hz, 11 at 180 Hz)
MIN_BRANCH = 3  # samples on each side, at least
BAD_FRACTION = 0.2  # more than this fraction of bounces or trials failing a check is a warning
BELOW_FRACTION = 0.05  # of the samples over the table
DROPPED = 1.5  # a step longer than this many median steps has dropped frames
GRAVITY_RANGE = (0.5, 1.5)  # × g: the vertical acceleration of free flight (drag and Magnus shift it)
MIN_FLIGHT = 6  # samples of flight before the first bounce for a trial's vertical acceleration


@dataclasses.dataclass(frozen=True)
class GeometryReport:
    """What :func:`check_geometry` found in one session (all lengths m, times s, speeds m/s).

    Attributes:
      source: the session's file(s); n_trials: trials checked; frame_given: whether a frame config was used.
      rate_hz: 1 / median sample interval; step_s: (min, median, max) sample interval.
      dropped_frames: frames missing in steps longer than 1.5 median steps (each counted by the step's length).
      irregular: fraction of steps more than 10 % off the median step.
      n_bounces: bounces found; bounce_z: their median contact height (NaN without bounces).
      table_plane_z: z_T + r_B, where a bounce's ball centre should be.
      off_table: bounces outside the outline (by more than ``OUTLINE_MARGIN``).
      away: trials that do not fly toward the robot; median_speed: median of the trials' median speeds;
      implausible_speed: trials with a median speed outside ``SPEED_RANGE``.
      vertical_accel: median over the trials of z's acceleration in flight before the first bounce (a
        quadratic fit), m/s²; about g (−9.8; drag and spin shift it), NaN where no trial has enough flight.
      below_table: fraction of the samples over the table that lie below z_T + r_B − ``HEIGHT_TOLERANCE``.
      warnings: one line each, with numbers, of what looks wrong (empty: nothing).
    """

    source: str
    n_trials: int
    frame_given: bool
    rate_hz: float
    step_s: tuple[float, float, float]
    dropped_frames: int
    irregular: float
    n_bounces: int
    bounce_z: float
    table_plane_z: float
    off_table: int
    away: int
    median_speed: float
    implausible_speed: int
    vertical_accel: float
    below_table: float
    warnings: tuple[str, ...]

    def summary(self) -> str:
        """One line: rate, steps, dropped frames, bounces and speed."""
        lo, med, hi = (1e3 * s for s in self.step_s)
        bounce = (
            f"{self.n_bounces} bounces at z = {self.bounce_z:.3f} m (table plane {self.table_plane_z:.3f} m)"
            if self.n_bounces
            else "no bounces (table height not checked)"
        )
        return (
            f"{self.source}: {self.n_trials} trials at {self.rate_hz:.1f} Hz (steps {lo:.1f}–{hi:.1f} ms,"
            f" median {med:.1f} ms; {self.dropped_frames} dropped frames), {bounce},"
            f" median speed {self.median_speed:.1f} m/s"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON (NaN as None), for fit.json."""
        fin = lambda v: None if isinstance(v, float) and not np.isfinite(v) else v
        return {k: fin(v) if not isinstance(v, tuple) else list(v) for k, v in dataclasses.asdict(self).items()}


def find_bounces(t: np.ndarray, pos: np.ndarray, gravity: float) -> list[tuple[float, np.ndarray]]:
    """Bounces of one trial (recorded samples ``t`` (M,), ``pos`` (M, 3)): samples k that are the lowest of
    k ± n (n samples span ``BRANCH_TIME`` at the median step, at least ``MIN_BRANCH``: the same time at any
    rate, so noise does not make bounces at high rates) with the vertical velocity over them below −``MIN_VZ``
    before and above ``MIN_VZ`` after. Each is (time, contact point): ballistic branches z = a + b s + g s²/2
    fitted to the n samples on each side (sample k left out, its side unknown) meet at the contact; its
    (x, y) is sample k's."""
    out = []
    z = pos[:, 2]
    n = max(MIN_BRANCH, round(BRANCH_TIME / float(np.median(np.diff(t))))) if len(t) > 1 else MIN_BRANCH
    for k in range(n, len(t) - n):
        left, right = slice(k - n, k), slice(k + 1, k + n + 1)
        if z[k] > np.min(z[k - n : k + n + 1]):
            continue
        vz_in = (z[k] - z[k - n]) / (t[k] - t[k - n])
        vz_out = (z[k + n] - z[k]) / (t[k + n] - t[k])
        if not (vz_in < -MIN_VZ and vz_out > MIN_VZ):
            continue
        a1, b1 = _branch(t[left] - t[k], z[left], gravity)
        a2, b2 = _branch(t[right] - t[k], z[right], gravity)
        s = (a2 - a1) / (b1 - b2) if b1 != b2 else np.nan
        inside = t[k - 1] - t[k] <= s <= t[k + 1] - t[k]
        zc = a1 + b1 * s + 0.5 * gravity * s * s if inside else z[k]
        out.append((float(t[k] + (s if inside else 0.0)), np.array([pos[k, 0], pos[k, 1], zc])))
    return out


def _branch(s: np.ndarray, z: np.ndarray, gravity: float) -> tuple[float, float]:
    """Least-squares (a, b) of z = a + b s + g s²/2."""
    design = np.stack([np.ones_like(s), s], axis=-1)
    (a, b), *_ = np.linalg.lstsq(design, z - 0.5 * gravity * s * s, rcond=None)
    return float(a), float(b)


def check_geometry(
    trials: Trials,
    *,
    table: TableParams | None = None,
    ball: BallParams | None = None,
    frame_given: bool = True,
) -> GeometryReport:
    """Check one session (``trials`` in the ttjax frame, as loaded) against the table and ball of
    ``ttjax.params`` (defaults ``TableParams()``, ``BallParams()``); see the module docstring.
    ``frame_given``: whether the trials were loaded with a frame config (the warnings then say so)."""
    if table is None or ball is None:
        from ttjax.params import BallParams, TableParams

        table = TableParams() if table is None else table
        ball = BallParams() if ball is None else ball
    plane = float(table.z) + float(ball.ball_radius)
    g = float(ball.gravity)
    steps, bounces, speeds, accels, away, below, over = [], [], [], [], 0, 0, 0
    for tr in trials:
        t, pos = np.asarray(tr.t, float), np.asarray(tr.pos, float)
        dt = np.diff(t)
        steps.append(dt)
        found = find_bounces(t, pos, g)
        bounces += [p for _, p in found]
        end = int(np.searchsorted(t, found[0][0])) if found else len(t)
        if end >= MIN_FLIGHT:
            accels.append(2.0 * np.polyfit(t[:end] - t[0], pos[:end, 2], 2)[0])
        v = np.diff(pos, axis=0) / dt[:, None] if len(t) > 1 else np.zeros((0, 3))
        speed = np.linalg.norm(v, axis=-1)
        speeds.append(float(np.median(speed)) if len(speed) else np.nan)
        half = slice(0, max(len(v) // 2, 1))
        if len(v) and not np.median(v[half, 1]) > np.median(np.abs(v[half, 0])):  # within 45° of +y
            away += 1
        on = _over_table(pos, table, 0.0)
        over += int(on.sum())
        below += int(np.sum(on & (pos[:, 2] < plane - HEIGHT_TOLERANCE)))
    dt = np.concatenate(steps) if steps else np.zeros(0)
    med = float(np.median(dt)) if dt.size else np.nan
    long = dt > DROPPED * med
    dropped = int(np.sum(np.round(dt[long] / med) - 1)) if dt.size else 0
    bounce_pts = np.array(bounces).reshape(-1, 3)
    off = int(np.sum(~_over_table(bounce_pts, table, OUTLINE_MARGIN)))
    speeds_a = np.asarray(speeds)
    report = dict(
        source=trials.source,
        n_trials=trials.n_trials,
        frame_given=frame_given,
        rate_hz=1.0 / med if med > 0 else np.nan,
        step_s=(float(dt.min()), med, float(dt.max())) if dt.size else (np.nan,) * 3,
        dropped_frames=dropped,
        irregular=float(np.mean(np.abs(dt - med) > 0.1 * med)) if dt.size else 0.0,
        n_bounces=len(bounce_pts),
        bounce_z=float(np.median(bounce_pts[:, 2])) if len(bounce_pts) else np.nan,
        table_plane_z=plane,
        off_table=off,
        away=away,
        median_speed=float(np.nanmedian(speeds_a)) if speeds_a.size else np.nan,
        implausible_speed=int(np.sum(~((speeds_a >= SPEED_RANGE[0]) & (speeds_a <= SPEED_RANGE[1])))),
        vertical_accel=float(np.median(accels)) if accels else np.nan,
        below_table=below / over if over else 0.0,
    )
    return GeometryReport(**report, warnings=tuple(_warnings(report, bounce_pts, table, g)))


def _over_table(pos: np.ndarray, table: TableParams, margin: float) -> np.ndarray:
    """Whether the (x, y) of ``pos`` (..., 3) lies over the table's outline grown by ``margin`` (numpy:
    ``ttjax.physics.ball.on_table`` is the JAX test without a margin)."""
    half = 0.5 * float(table.width) + margin
    x, y = pos[..., 0], pos[..., 1]
    return (
        (np.abs(x - float(table.x_center)) <= half)
        & (y <= float(table.y_edge) + margin)
        & (y >= float(table.y_far) - margin)
    )


def _warnings(r: dict[str, Any], bounce_pts: np.ndarray, table: TableParams, g: float) -> list[str]:
    """The report's one-line warnings (see :class:`GeometryReport`)."""
    out, n, nb = [], r["n_trials"], r["n_bounces"]
    if nb and abs(r["bounce_z"] - r["table_plane_z"]) > HEIGHT_TOLERANCE:
        d = r["bounce_z"] - r["table_plane_z"]
        out.append(
            f"bounces (median of {nb}) at z = {r['bounce_z']:.3f} m, {abs(d):.3f} m {'above' if d > 0 else 'below'}"
            f" the table-top plane of ball centres z_T + r_B = {r['table_plane_z']:.3f} m (tolerance"
            f" {HEIGHT_TOLERANCE} m): is the frame's height (translation, table.height) right?"
        )
    if nb and r["off_table"] > BAD_FRACTION * nb:
        x, y = np.median(bounce_pts[:, :2], axis=0)
        out.append(
            f"{r['off_table']} of {nb} bounces lie outside the table outline (x {float(table.x_center):+.3f}"
            f" ± {0.5 * float(table.width):.4g} m, y in [{float(table.y_far):.3f}, {float(table.y_edge):.3f}] m,"
            f" margin {OUTLINE_MARGIN} m); their median (x, y) = ({x:.3f}, {y:.3f}) m: are the frame's axes and"
            " origin right?"
        )
    if r["away"] > BAD_FRACTION * n:
        out.append(
            f"{r['away']} of {n} trials do not fly toward the robot (median v_y over their first half not above"
            " their median |v_x|; +y points to the robot, docs/frame.md#axes): are the frame's axes right?"
        )
    if r["implausible_speed"] > BAD_FRACTION * n:
        lo, hi = SPEED_RANGE
        out.append(
            f"{r['implausible_speed']} of {n} trials have a median speed outside [{lo:g}, {hi:g}] m/s (median"
            f" {r['median_speed']:.3g} m/s): are units and time_units right?"
        )
    lo, hi = GRAVITY_RANGE
    if np.isfinite(r["vertical_accel"]) and not hi * g <= r["vertical_accel"] <= lo * g:
        out.append(
            f"the ball's vertical acceleration in flight is {r['vertical_accel']:+.3g} m/s² (median over the trials),"
            f" not within [{lo:g}, {hi:g}] × g = {g:.3g} m/s²: is the frame's up axis (and time_units) right?"
        )
    if r["below_table"] > BELOW_FRACTION:
        out.append(
            f"{100 * r['below_table']:.0f} % of the samples over the table lie more than {HEIGHT_TOLERANCE} m below"
            f" the table-top plane of ball centres z = {r['table_plane_z']:.3f} m: is the frame's height right?"
        )
    if out and not r["frame_given"]:
        out.append(
            "no frame config was given, so the data were taken to be in the ttjax frame in metres and seconds;"
            " describe the recording's frame in a TOML file (ttjax fit --frame lab.toml, docs/estimation.md#frames)"
        )
    return out
