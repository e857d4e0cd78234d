"""The EKF's data-derived settings in params.toml: the ``[filter]`` section (observation noise per axis, spin
prior), written by ``ttjax fit`` and read back into ``ttjax.estimation.ekf.FilterConfig``, the one place the
filter takes them from. ``ttjax.load_params`` skips the section (``ttjax.params.OTHER_SECTIONS``).

::

    [filter]
    obs_noise = [0.004, 0.006, 0.005]      # σ per axis (x, y, z), m: FilterConfig.obs_noise
    spin_prior = [-180.0, 3.0, -10.0]      # ω̄, rad/s: FilterConfig.spin_prior (the planners' ball spin)
    spin_prior_std = 40.0                  # σ_ω, rad/s: FilterConfig.spin_prior_std

See docs/estimation.md#filter-settings.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from ttjax.estimation.ekf import FilterConfig
from ttjax.params import ParamsError

__all__ = ["SECTION", "FIELDS", "filter_fields", "load_filter", "load_spin_prior", "save_filter"]

SECTION = "filter"
"""The section of params.toml."""

FIELDS = {"obs_noise": 3, "spin_prior": 3, "spin_prior_std": 1}
"""The ``FilterConfig`` fields of the section and their lengths (1: a number)."""


def filter_fields(config: FilterConfig) -> dict[str, float | list[float]]:
    """The section's values of ``config`` (``obs_noise`` always per axis)."""
    noise = config.obs_noise
    noise = [float(noise)] * 3 if isinstance(noise, int | float) else [float(v) for v in noise]
    return {
        "obs_noise": noise,
        "spin_prior": [float(v) for v in config.spin_prior],
        "spin_prior_std": float(config.spin_prior_std),
    }


def save_filter(config: FilterConfig, path: str | Path) -> Path:
    """Append (or replace) the ``[filter]`` section of the TOML file ``path`` (e.g. after ``save_params``)."""
    import tomli_w

    path = Path(path)
    data = tomllib.loads(path.read_text(encoding="utf-8-sig")) if path.exists() else {}
    data[SECTION] = filter_fields(config)
    path.write_text(tomli_w.dumps(data))
    return path


def load_filter(path: str | Path, base: FilterConfig | None = None) -> FilterConfig:
    """``base`` (default ``FilterConfig()``) with the fields of the ``[filter]`` section of ``path`` (a file
    without one gives ``base``). Raises ``ttjax.params.ParamsError`` naming the file and field of a bad value."""
    base = FilterConfig() if base is None else base
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ParamsError(f"{path}: cannot read the filter settings ({e})") from None
    section = data.get(SECTION, {})
    if not isinstance(section, dict):
        raise ParamsError(f"{path}: {SECTION}: expected a table of fields")
    fields = {}
    for key, value in section.items():
        if key not in FIELDS:
            raise ParamsError(f"{path}: {SECTION}.{key}: unknown field (known: {', '.join(FIELDS)})")
        values = value if isinstance(value, list) else [value]
        n = FIELDS[key]
        ok = len(values) in ((1, 3) if key == "obs_noise" else (n,))
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values)
        if not ok or (key != "spin_prior" and not all(v > 0 for v in values)):
            raise ParamsError(
                f"{path}: {SECTION}.{key}: expected {n} finite number(s){'' if key == 'spin_prior' else ' > 0'}"
            )
        fields[key] = float(values[0]) if n == 1 or len(values) == 1 else tuple(float(v) for v in values)
    return dataclasses.replace(base, **fields)


def load_spin_prior(path: str | Path) -> tuple[tuple[float, float, float], float]:
    """The fitted spin prior of a params.toml: (ω̄ (3,) rad/s, σ_ω rad/s); ω = 0 ± 500 rad/s without one. The
    planners' requests take ω̄ as the ball's spin (``ttjax plan --spin PATH``)."""
    cfg = load_filter(path)
    return tuple(float(v) for v in cfg.spin_prior), float(cfg.spin_prior_std)
