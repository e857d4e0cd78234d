"""Checks of sweep config values: each takes the key (named in the error) and the TOML value and returns the
value to use, or raises ``SweepError`` with a one-line message naming the key."""

from __future__ import annotations

import math

__all__ = ["SweepError", "check_number", "vector", "choice", "player_name", "boolean", "number", "integer", "goal"]


class SweepError(ValueError):
    """An invalid sweep configuration; the message names the key."""


def check_number(key, v, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    """A finite number (an integer if ``integer``) within ``[lo, hi]`` (open ends with ``lo_open`` / ``hi_open``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise SweepError(f"{key}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if not math.isfinite(v):
        raise SweepError(f"{key}: must be finite, got {v}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise SweepError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise SweepError(f"{key}: must be {'<' if hi_open else '<='} {hi}, got {v}")
    return v


def vector(n):
    """A check of a list of ``n`` numbers (returned as a tuple of floats)."""

    def check(key, v):
        if not isinstance(v, list) or len(v) != n:
            raise SweepError(f"{key}: expected a list of {n} numbers, got {v!r}")
        return tuple(float(check_number(f"{key}[{i}]", x)) for i, x in enumerate(v))

    return check


def choice(options):
    """A check of one of ``options``."""

    def check(key, v):
        if v not in options:
            raise SweepError(f"{key}: expected one of {', '.join(map(str, options))}, got {v!r}")
        return v

    return check


def player_name(key, v):
    """A player name of ``ttjax.sim.players`` (or ``vhp@Y``)."""
    from ttjax.sim.players import is_player, player_names

    if not isinstance(v, str) or not is_player(v):
        known = ", ".join([*player_names(), "vhp@Y (plane at y = Y m)"])
        raise SweepError(f"{key}: unknown player {v!r} (expected one of {known})")
    return v


def boolean(key, v):
    """``true`` or ``false``."""
    if not isinstance(v, bool):
        raise SweepError(f"{key}: expected true or false, got {v!r}")
    return v


def number(**kw):
    """A check of a float within the bounds ``kw`` of ``check_number``."""
    return lambda key, v: float(check_number(key, v, **kw))


def integer(**kw):
    """A check of an integer within the bounds ``kw`` of ``check_number``."""
    return lambda key, v: int(check_number(key, v, integer=True, **kw))


def goal(key, v):
    """A landing goal ``[x, y]`` or ``[x, y, z]``, m (a tuple of floats)."""
    if not isinstance(v, list) or len(v) not in (2, 3):
        raise SweepError(f"{key}: expected [x, y] (or [x, y, z]) in m, got {v!r}")
    return tuple(float(check_number(f"{key}[{i}]", x)) for i, x in enumerate(v))
