"""The EKF's configuration (``FilterConfig``) as data: a pytree whose noise levels, gate, start window and
spin prior are traced under ``jit`` (one compiled filter for all of them), and the traced helpers that read
it (the gate, the observation σ per axis). Used by ``ttjax.estimation.ekf`` and ``ttjax.estimation.init_fit``;
see docs/estimation.md#ekf."""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp

__all__ = ["FilterConfig", "config_data", "gate_accepts", "obs_sigma"]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "init_window",
        "init_min",
        "obs_noise",
        "process_noise",
        "gate",
        "reset_gap",
        "spin_prior",
        "spin_prior_std",
        "estimate_spin",
        "reset_vel_std",
        "robust_scale",
    ],
    meta_fields=["n_init", "init_iterations", "substeps", "integrator"],
)
@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """Configuration of the EKF; defaults follow [K18] App. B except the start (a time window, not N = 12).

    A pytree: the noise levels, gate, window, spin prior etc. are *data* (traced under ``jit``, so every
    setting of them runs through one compiled filter); only the shape-changing fields (``n_init``,
    ``init_iterations``, ``substeps``, ``integrator``) are static. ``gate=None`` is a second program.

    Attributes:
      init_window: the initial fit uses the observations of the first ``init_window`` s of a trial
        (0.2 s: the 12 samples of [K18] at 60 Hz), ...
      init_min: ... and at least its first ``init_min`` observations (6: twice the 3 a ballistic fit of
        position and velocity needs per axis, so that the spin and the robust weights have redundancy).
        At any camera rate the start then sees the same stretch of flight (docs/estimation.md#initial-fit).
      n_init: a fixed count instead (the first ``n_init`` samples, as the closed loop's buffer); None: the window.
      init_iterations: Gauss–Newton iterations of that fit.
      obs_noise: σ of each observed coordinate, m: a scalar or per axis (x, y, z) (R = diag σ²).
      process_noise: spectral density q of a white-noise acceleration, m²/s³ (Q of a constant-velocity
        model over each interval); covers model error (spin, bounce).
      gate: rejection gate in σ of a 1-D Gaussian (None: accept all); see the module docstring.
      reset_gap: restart on an observation more than this long after the last accepted one, s.
      spin_prior, spin_prior_std: Gaussian prior on the spin ω in the initial fit, rad/s; it removes the
        component of ω along ḃ that the flight cannot see. A fit's prior: ``FitResult.filter_config``.
      estimate_spin: fit ω at initialisation (else ω = ``spin_prior``).
      reset_vel_std: velocity standard deviation after a reset, m/s.
      substeps: integration steps per sample interval; integrator: "rk4" or "symplectic".
      robust_scale: Huber threshold of the initial fit, in σ of the 3-D residual norm.
    """

    init_window: float = 0.2
    init_min: int = 6
    n_init: int | None = None
    init_iterations: int = 6
    obs_noise: float | tuple[float, float, float] = 0.01
    process_noise: float = 1.0
    gate: float | None = 2.0
    reset_gap: float = 0.5
    spin_prior: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spin_prior_std: float = 500.0
    estimate_spin: bool = True
    reset_vel_std: float = 10.0
    substeps: int = 1
    integrator: str = "rk4"
    robust_scale: float = 3.0

    @property
    def gate_d2(self) -> float:
        """Squared Mahalanobis gate: the χ²₃ quantile with the two-sided tail of ``gate`` σ (for reports)."""
        if self.gate is None:
            return math.inf
        from scipy.stats import chi2

        return float(chi2.ppf(math.erf(self.gate / math.sqrt(2.0)), 3))


def config_data(config: FilterConfig, dtype) -> FilterConfig:
    """``config`` with its data fields as arrays of fixed shapes and dtypes (floats ``dtype``, ``obs_noise``
    (3,), ``spin_prior`` (3,), ``init_min`` int32, ``estimate_spin`` bool), so that every setting of them hits
    the same compiled program."""
    kinds = {"init_min": jnp.int32, "estimate_spin": bool}
    fields = {
        f: jax.tree.map(lambda a, f=f: jnp.asarray(a, kinds.get(f, dtype)), getattr(config, f))
        for f in ("init_window", "init_min", "process_noise", "gate", "reset_gap", "spin_prior_std")
        + ("estimate_spin", "reset_vel_std", "robust_scale")
    }
    fields["obs_noise"] = obs_sigma(config, dtype)  # always per axis: a scalar and a triple share a program
    fields["spin_prior"] = jnp.asarray(config.spin_prior, dtype)
    return dataclasses.replace(config, **fields)


def gate_accepts(nis: jax.Array, gate) -> jax.Array:
    """Whether a squared Mahalanobis distance ``nis`` passes a gate of ``gate`` σ (None: always): the χ²₃ tail
    of ``nis`` is at least the two-sided 1-D Gaussian tail of ``gate`` (traced in ``gate``; d² ≤ 8.03 at 2σ)."""
    if gate is None:
        return jnp.ones(jnp.shape(nis), bool)
    if isinstance(gate, int | float):  # a constant (the closed loop's static config): the quantile, once
        return nis <= dataclasses.replace(FilterConfig(), gate=float(gate)).gate_d2
    tail = jax.scipy.special.gammaincc(1.5, 0.5 * jnp.maximum(nis, 0.0))
    return tail >= jax.scipy.special.erfc(jnp.asarray(gate, tail.dtype) / math.sqrt(2.0))


def obs_sigma(config: FilterConfig, dtype) -> jax.Array:
    """(3,) σ of the observed coordinates, m (``config.obs_noise``, a scalar or per axis)."""
    return jnp.broadcast_to(jnp.asarray(config.obs_noise, dtype), (3,))
