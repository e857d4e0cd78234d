"""Regenerate ``ttjax/data/example_trials.csv``, the synthetic fixture of ``ttjax.data.trials.example_trials_path``.

Five balls from the MPI simulator's centre ball gun (docs/frame.md#ball-guns: position (0, −4.11, −0.76), velocity about
(0, 4.00, 3.84) m/s) fly with gravity and quadratic drag b̈ = g − C_D‖ḃ‖ḃ (no spin), bounce once on the
robot's half of the table with the MPI code's per-axis rebound factors (x 0.68, y 0.72, z −0.88), and are
sampled at 60 Hz from launch for about one second with 5 mm Gaussian noise per coordinate. Deterministic:

    python tests/data/make_example_trials.py [output.csv]
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from ttjax.params import BallParams, TableParams

SEED = 2016
N_TRIALS = 5
RATE = 60.0  # Hz
SUBSTEPS = 20  # RK4 steps per sample interval
NOISE = 0.005  # m, standard deviation per coordinate
GUN = np.array([0.0, -4.11, -0.76])  # m
GUN_VELOCITY = np.array([0.0, 4.00, 3.84])  # m/s
GUN_SPREAD = np.array([0.01, 0.01, 0.01, 0.08, 0.08, 0.05])  # std of position (m) and velocity (m/s)
REBOUND = np.array([0.68, 0.72, -0.88])  # velocity factors at table contact, MPI code (CFTX, CFTY, CRT)
OUTPUT = Path(__file__).resolve().parents[2] / "ttjax" / "data" / "example_trials.csv"


def acceleration(v: np.ndarray, ball: BallParams) -> np.ndarray:
    """(3,) velocity, m/s → (3,) acceleration under gravity and drag, m/s²."""
    return np.array([0.0, 0.0, ball.gravity]) - ball.drag * np.linalg.norm(v) * v


def rk4(p: np.ndarray, v: np.ndarray, dt: float, ball: BallParams) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of the flight ODE."""
    k1p, k1v = v, acceleration(v, ball)
    k2p, k2v = v + 0.5 * dt * k1v, acceleration(v + 0.5 * dt * k1v, ball)
    k3p, k3v = v + 0.5 * dt * k2v, acceleration(v + 0.5 * dt * k2v, ball)
    k4p, k4v = v + dt * k3v, acceleration(v + dt * k3v, ball)
    return p + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def over_table(p: np.ndarray, table: TableParams) -> bool:
    return abs(p[0] - table.x_center) <= 0.5 * table.width and table.y_far <= p[1] <= table.y_edge


def step(p, v, dt, ball: BallParams, table: TableParams):
    """Advance by dt; a table contact inside the step is located by bisection and the ball rebounds there."""
    contact = table.z + ball.ball_radius
    p1, v1 = rk4(p, v, dt, ball)
    if not (p1[2] < contact and v1[2] < 0 and over_table(p1, table)):
        return p1, v1
    lo, hi = 0.0, dt
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if rk4(p, v, mid, ball)[0][2] < contact:
            hi = mid
        else:
            lo = mid
    pc, vc = rk4(p, v, hi, ball)
    return rk4(np.array([pc[0], pc[1], contact]), REBOUND * vc, dt - hi, ball)


def trajectory(p0: np.ndarray, v0: np.ndarray, n: int, ball: BallParams, table: TableParams) -> np.ndarray:
    """(n, 3) noise-free positions at t = k / RATE."""
    out = np.empty((n, 3))
    p, v = p0, v0
    dt = 1.0 / RATE / SUBSTEPS
    for k in range(n):
        out[k] = p
        for _ in range(SUBSTEPS):
            p, v = step(p, v, dt, ball, table)
    return out


def main(output: Path = OUTPUT) -> Path:
    rng = np.random.default_rng(SEED)
    ball, table = BallParams(), TableParams()
    rows = []
    for trial in range(N_TRIALS):
        state = np.r_[GUN, GUN_VELOCITY] + GUN_SPREAD * rng.standard_normal(6)
        n = int(rng.integers(56, 64))
        pos = trajectory(state[:3], state[3:], n, ball, table) + NOISE * rng.standard_normal((n, 3))
        rows += [(trial, k / RATE, *pos[k]) for k in range(n)]
    output.parent.mkdir(parents=True, exist_ok=True)
    with open(output, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["trial", "t", "x", "y", "z"])
        writer.writerows([trial, f"{t:.6f}", *(f"{c:.4f}" for c in p)] for trial, t, *p in rows)
    return output


if __name__ == "__main__":
    print(main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUTPUT))
