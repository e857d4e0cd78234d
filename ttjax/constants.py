"""Constants of the MPI setup shared by the simulator, the CLI and the benchmarks: the ball gun and the
robot's initial postures (docs/frame.md; [K18] §6, Fig. 9). Plain tuples: importing this module imports
nothing else.
"""

from __future__ import annotations

__all__ = ["GUN_SIDES", "GUN", "GUN_STD", "gun_mean", "INIT_POSTURES", "TOPSPIN"]

GUN_SIDES = ("left", "centre", "right")
"""Ball gun positions of the MPI simulator."""

GUN = {
    "left": ((0.4, -4.11, -0.76), (-1.08, 4.80, 3.84)),
    "centre": ((0.0, -4.11, -0.76), (0.0, 4.00, 3.84)),
    "right": ((-0.4, -4.11, -0.76), (1.08, 4.80, 3.84)),
}
"""Mean ball position (m) and velocity (m/s) of the MPI ball gun on each side, in ``GUN_SIDES`` order."""

GUN_STD = 0.05
"""Standard deviation of every component of the gun's ball position (m) and velocity (m/s)."""

INIT_POSTURES = {
    "right": (1.0, -0.2, -0.1, 1.8, -1.57, 0.1, 0.3),
    "centre": (0.0, 0.0, 0.0, 1.5, -1.75, 0.0, 0.0),
    "left": (-1.0, 0.0, 0.0, 1.5, -1.57, 0.1, 0.3),
}
"""Initial WAM postures of the MPI tests, rad (one per ball-gun side)."""

TOPSPIN = (-314.0, 0.0, 0.0)
"""3000 rpm about −x, rad/s: topspin for a ball flying towards +y."""


def gun_mean(side: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Mean ball position (m) and velocity (m/s) of the MPI ball gun on ``side``."""
    if side not in GUN:
        raise ValueError(f"gun: unknown side {side!r} (expected one of {', '.join(GUN_SIDES)})")
    return GUN[side]
