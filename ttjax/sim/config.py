"""Configuration of a closed-loop trial: a static part (shapes, modes) and per-trial data (a pytree).

MuJoCo Playground style: the environment is data plus pure functions. ``SimConfig`` holds what changes the
compiled program (player, estimator, tick counts, kinematic or MJX arm) and is hashable, so it is a static
argument of ``jit``. ``Conditions`` holds everything numeric that a sweep varies per trial — ball gun
distribution, camera noise, true and modelled physics, goal, T_land — as pytree leaves, so one compiled
rollout serves a whole grid of conditions (vmapped along with the trials' random keys).

Defaults reproduce the MPI simulator of docs/frame.md#timing-of-a-launch: 2 ms control ticks (500 Hz), 60 Hz cameras,
planning after N = 12 observations ([K18] §6), the centre ball gun with std 0.05.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp

from ttjax.constants import GUN_SIDES, GUN_STD, INIT_POSTURES, gun_mean
from ttjax.estimation.ekf import FilterConfig
from ttjax.params import Params
from ttjax.planning.players.vhp_stages import MOVEMENTS
from ttjax.planning.types import PlannerConfig, Player

__all__ = [
    "SimConfig",
    "Conditions",
    "GUN_SIDES",
    "gun_mean",
    "INIT_POSTURES",
    "make_conditions",
    "MAX_DURATION",
    "MAX_TICKS",
    "MAX_EXECUTION_DELAY",
    "ONE_SHOT",
]

MAX_DURATION = 60.0
"""Longest simulated time per trial, s: a strike and its return take about 2 s (a return still in the air at
the end is flown on to its landing), so a longer trial only costs run time, which grows linearly with it."""

MAX_EXECUTION_DELAY = 0.5
"""Longest ``SimConfig.max_execution_delay``, s: the queue of controller references holds that many ticks per
trial, and a strike lasts about 0.2–1 s."""

MAX_TICKS = 100_000
"""Most control ticks per trial (duration / dt): a finer tick only costs run time, linear in the ticks."""

Estimator = Literal["true", "ekf"]

ONE_SHOT = ("once", "until_plan")
"""The values of ``SimConfig.one_shot``: how a trial that plans once (``replan_rate`` 0) asks its player."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static configuration of the closed loop (hashable; changing it recompiles).

    Attributes:
      player: a name of the player registry (``ttjax.planning.planner.get_player``): "focused", "defensive",
        "vhp", "vhp@Y" (the VHP player with its plane at y = Y m), "hold" (never moves), "plane" (the name
        of "vhp@-0.5"), or a ``ttjax.planning.types.Player``.
      estimator: "true" (true ball velocity, noisy observed position, propagated with the *model* physics);
        "ekf": ``ttjax.estimation.ekf``'s EKF ([K18] App. B) on the camera frames — started by the robust fit of the
        first ``n_obs_start`` frames, then predict/gate/update per frame with the *model* physics, the
        estimate flown forward to the present between frames and over the camera latency.
      ekf_obs_noise: the EKF's observation σ, m (None: each trial's camera noise, at least 1 mm).
      ekf_process_noise: the EKF's white-noise acceleration density q, m²/s³.
      ekf_gate: the EKF's rejection gate, in σ of a 1-D Gaussian (None: accept every frame).
      ekf_estimate_spin: fit the spin in the EKF's initial fit (prior: the trial's ``model_spin``, σ 500
        rad/s); off by default, so the filter and planner use ``model_spin``.
      kinematic: True replaces MJX stepping by perfect tracking (q from the plan); the torques reported are
        then the inverse dynamics of the tracked motion (``ttjax.physics.dynamics``). False steps the arm with
        ``mjx.step`` under the computed-torque controller.
      contacts: keep MuJoCo's arm–table contacts in the MJX model (off by default: the arm never reaches
        the table in these strikes, and collision detection dominates MJX's cost).
      dt: control tick, s (2 ms: 500 Hz, docs/frame.md#units).
      duration: simulated time per trial, s (must cover the incoming flight and the return's landing).
      camera_rate: observations per second (60 Hz vision).
      n_obs_start: observations before the first plan (N = 12, [K18] §6).
      one_shot: how a trial that plans once (``replan_rate`` 0) asks its player (``ONE_SHOT``): "once" —
        one call, at the first planning tick after ``n_obs_start`` observations with the ball in front
        of the racket; the ball is missed if that plan is unusable ([K18] Table 2, Fig. 9's one-shot
        players); "until_plan" — again every 1/``check_rate`` s until a plan is accepted (with the true
        state every planner then looks perfect). Trials with ``replan_rate`` > 0 (online corrections)
        are asked at their rate either way.
      movement: how an accepted plan is executed (``ttjax.planning.players.vhp_stages.MOVEMENTS``): "plan"
        (``Plan.evaluate``: hold, cubic strike, cubic return) or "four_stage" ([M11] §III-A's four quintic
        stages (7–9) through the plan's hitting state); with "four_stage" a plan whose stages leave the
        joint ranges is rejected as INFEASIBLE.
      check_rate: with ``one_shot = "until_plan"``, while no plan is accepted, how often (Hz) a player that
        plans once is asked.
      min_hit_time: an update is rejected if it would hit sooner than this, s.
      kp, kd: PD gains of the tracking controller, 1/s² and 1/s (natural frequency √kp).
      max_execution_delay: the longest ``Conditions.execution_delay`` a trial of this program may have, s: it
        sizes the queue of controller references (``ttjax.sim.control.execute``, round(max/dt) + 1 ticks); 0 (the
        default) compiles no queue, and every trial's delay must then be 0.
      planner: the ``ttjax.planning.planner.PlannerConfig`` the loop hands its planner players (static,
        hashable; not a ``[sim]`` key of a sweep config).
    """

    player: str | Player = "plane"
    estimator: Estimator = "true"
    kinematic: bool = True
    contacts: bool = False
    dt: float = 0.002
    duration: float = 2.2
    camera_rate: float = 60.0
    n_obs_start: int = 12
    one_shot: str = "until_plan"
    movement: str = "plan"
    check_rate: float = 50.0
    min_hit_time: float = 0.02
    kp: float = 900.0
    kd: float = 60.0
    max_execution_delay: float = 0.0
    ekf_obs_noise: float | None = None
    ekf_process_noise: float = 0.1
    ekf_gate: float | None = 3.0
    ekf_estimate_spin: bool = False
    planner: PlannerConfig = PlannerConfig()  # noqa: B008 (frozen, hashable)

    @property
    def n_ticks(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def delay_ticks(self) -> int:
        """The longest execution delay of this program in ticks (``max_execution_delay`` / dt, rounded)."""
        return int(round(self.max_execution_delay / self.dt))

    def check_conditions(self, conds: Conditions) -> None:
        """Raise ValueError naming the field of a per-trial condition that this static configuration cannot
        run: an ``execution_delay`` longer than ``max_execution_delay`` (its queue would be too short), or a
        ``controller_mass_factor`` other than 1 with a kinematic arm (which has no controller). Concrete
        conditions only; traced ones (inside a caller's ``jit``) are not checked."""
        if isinstance(conds.execution_delay, jax.core.Tracer):
            return
        delay = float(jnp.max(conds.execution_delay))
        if round(delay / self.dt) > self.delay_ticks:
            raise ValueError(
                f"execution_delay: {delay:g} s is longer than SimConfig.max_execution_delay ="
                f" {self.max_execution_delay:g} s (it sizes the command queue; raise it)"
            )
        if self.kinematic and bool(jnp.any(conds.controller_mass_factor != 1.0)):
            raise ValueError(
                "controller_mass_factor: acts on the MJX arm's computed-torque controller only (kinematic = False);"
                " a kinematic arm has no controller"
            )

    def filter_config(self) -> FilterConfig:
        """The EKF's static configuration (its observation σ is set per trial by the loop when unset)."""
        return FilterConfig(
            n_init=self.n_obs_start,
            obs_noise=0.01 if self.ekf_obs_noise is None else self.ekf_obs_noise,
            process_noise=self.ekf_process_noise,
            gate=self.ekf_gate,
            estimate_spin=self.ekf_estimate_spin,
        )

    def plan_period(self, replan_rate: jax.Array) -> jax.Array:
        """Ticks between planner calls of a trial re-planning at ``replan_rate`` Hz (0: the one-shot check
        period ``1/check_rate``), at least 1; traced, so trials of different rates share one program."""
        rate = jnp.where(replan_rate > 0, replan_rate, self.check_rate)
        return jnp.maximum(1, jnp.round(1.0 / (rate * self.dt))).astype(jnp.int32)

    def validate(self) -> None:
        """Raise ValueError naming the field of an impossible value."""
        if self.estimator not in ("true", "ekf"):
            raise ValueError(f"estimator: expected 'true' or 'ekf', got {self.estimator!r}")
        if self.one_shot not in ONE_SHOT:
            raise ValueError(f"one_shot: expected one of {', '.join(map(repr, ONE_SHOT))}, got {self.one_shot!r}")
        if self.movement not in MOVEMENTS:
            raise ValueError(f"movement: expected one of {', '.join(map(repr, MOVEMENTS))}, got {self.movement!r}")
        if self.ekf_obs_noise is not None and not self.ekf_obs_noise > 0:
            raise ValueError(f"ekf_obs_noise: must be positive (or unset), got {self.ekf_obs_noise}")
        if not self.ekf_process_noise >= 0:
            raise ValueError(f"ekf_process_noise: must be >= 0, got {self.ekf_process_noise}")
        if self.ekf_gate is not None and not self.ekf_gate > 0:
            raise ValueError(f"ekf_gate: must be positive (or unset), got {self.ekf_gate}")
        if self.n_obs_start < 3 and self.estimator == "ekf":
            raise ValueError(f"n_obs_start: the EKF's initial fit needs >= 3 observations, got {self.n_obs_start}")
        if not 0.0 <= self.max_execution_delay <= MAX_EXECUTION_DELAY:
            raise ValueError(
                f"max_execution_delay: must lie in [0, {MAX_EXECUTION_DELAY:g}] s, got {self.max_execution_delay}"
            )
        for name in ("dt", "duration", "camera_rate", "check_rate", "kp", "kd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        if self.duration > MAX_DURATION:
            raise ValueError(
                f"duration: at most {MAX_DURATION:g} s per trial (a strike takes ~2 s), got {self.duration:g}"
            )
        if not 1 <= self.duration / self.dt <= MAX_TICKS:
            raise ValueError(
                f"dt: duration / dt must be 1 to {MAX_TICKS} ticks, got {self.duration:g} / {self.dt:g}"
                f" = {self.duration / self.dt:.3g}"
            )
        if self.n_obs_start < 1:
            raise ValueError(f"n_obs_start: must be >= 1, got {self.n_obs_start}")
        if self.n_obs_start > self.duration * self.camera_rate:
            raise ValueError(
                f"n_obs_start: {self.n_obs_start} observations before the first plan, but a trial of"
                f" {self.duration:g} s at {self.camera_rate:g} Hz has only {int(self.duration * self.camera_rate)}"
                " camera frames (lower n_obs_start or raise duration)"
            )
        if self.camera_rate * self.dt > 1:
            raise ValueError(f"camera_rate: at most one observation per tick (<= {1 / self.dt} Hz)")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Conditions:
    """Per-trial numeric conditions (pytree leaves; a batch has a leading trial axis on every leaf).

    Attributes:
      gun_pos, gun_vel: mean initial ball position (3,) m and velocity (3,) m/s.
      gun_pos_std, gun_vel_std: Gaussian std on every component of position (m) and velocity (m/s).
      spin: true ball spin ω (3,) rad/s, constant in flight (topspin about −x for an incoming ball).
      model_spin: spin assumed by the estimator and planner (3,), rad/s (zero: spin unknown, Fig. 9b).
      obs_noise: camera position noise std, m. outlier_prob, outlier_std: probability and std (m) of a
        gross outlier added to an observation. dropout_prob: probability that a frame is lost.
      latency: delay between a camera frame and its delivery to the estimator, s (< 1 / camera_rate).
      execution_delay: delay between the controller's reference (the planned motion) and its execution, s:
        the arm follows the reference of round(execution_delay / dt) ticks ago, while the planner assumes it
        follows it at once (≤ ``SimConfig.max_execution_delay``).
      controller_mass_factor: the MJX arm's computed-torque controller computes its inverse dynamics with the
        arm's link masses and inertias scaled by this factor (the MJX arm itself keeps the scene's): a wrong
        dynamics model; 1 is the exact controller. Must be 1 with a kinematic arm.
      gate: an observation further than this from the estimate's prediction is rejected, m (true estimator).
      q_init: initial (and rest) posture (7,), rad.
      goal: landing goal b_goal (3,), m. t_land: T_land, s.
      replan_rate: re-planning rate, Hz ([K18] §6: 25, or 50 with strong spin); 0 plans once.
      sim: the true physics (ball and table) and the WAM's limits. model: the physics the estimator and
        planner assume (model mismatch: sim ≠ model).
    """

    gun_pos: jax.Array
    gun_vel: jax.Array
    gun_pos_std: jax.Array
    gun_vel_std: jax.Array
    spin: jax.Array
    model_spin: jax.Array
    obs_noise: jax.Array
    outlier_prob: jax.Array
    outlier_std: jax.Array
    dropout_prob: jax.Array
    latency: jax.Array
    execution_delay: jax.Array
    controller_mass_factor: jax.Array
    gate: jax.Array
    q_init: jax.Array
    goal: jax.Array
    t_land: jax.Array
    replan_rate: jax.Array
    sim: Params
    model: Params


def _leafify(params: Params, dtype) -> Params:
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), params)


def make_conditions(
    *,
    gun: str = "centre",
    gun_pos: tuple[float, float, float] | None = None,
    gun_vel: tuple[float, float, float] | None = None,
    gun_pos_std: float = GUN_STD,
    gun_vel_std: float = GUN_STD,
    topspin: float = 0.0,
    spin_known: bool = True,
    obs_noise: float = 0.0,
    outlier_prob: float = 0.0,
    outlier_std: float = 0.3,
    dropout_prob: float = 0.0,
    latency: float = 0.0,
    execution_delay: float = 0.0,
    controller_mass_factor: float = 1.0,
    gate: float = 0.3,
    posture: str | tuple[float, ...] = "centre",
    goal: tuple[float, float, float] | None = None,
    t_land: float = 0.6,
    replan_rate: float = 0.0,
    sim: Params | None = None,
    model: Params | None = None,
    dtype=None,
) -> Conditions:
    """One trial's ``Conditions`` from readable settings.

    ``topspin`` (rad/s; 3000 rpm ≈ 314) spins the ball about −x, which for an incoming ball (v_y > 0)
    makes the Magnus force of (9) point down. With ``spin_known`` False the estimator and planner assume
    no spin and C_L = 0 ([K18] Fig. 9b). ``goal`` defaults to the centre of the opponent's court.
    """
    if not replan_rate >= 0:
        raise ValueError(f"replan_rate: must be >= 0 (0 plans once), got {replan_rate}")
    if not execution_delay >= 0:
        raise ValueError(f"execution_delay: must be >= 0, got {execution_delay}")
    if not controller_mass_factor > 0:
        raise ValueError(f"controller_mass_factor: must be positive, got {controller_mass_factor}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    sim = Params() if sim is None else sim
    model = sim if model is None else model
    mean_pos, mean_vel = gun_mean(gun)
    gun_pos = mean_pos if gun_pos is None else gun_pos
    gun_vel = mean_vel if gun_vel is None else gun_vel
    spin = (-topspin, 0.0, 0.0)
    if not spin_known:
        model = dataclasses.replace(model, ball=dataclasses.replace(model.ball, lift=0.0))
    model_spin = spin if spin_known else (0.0, 0.0, 0.0)
    if goal is None:
        t = model.table
        goal = (t.x_center, t.y_edge - 0.75 * t.length, t.z + model.ball.ball_radius)
    q = INIT_POSTURES[posture] if isinstance(posture, str) else tuple(posture)
    a = lambda v: jnp.asarray(v, dtype)
    return Conditions(
        gun_pos=a(gun_pos),
        gun_vel=a(gun_vel),
        gun_pos_std=a(gun_pos_std),
        gun_vel_std=a(gun_vel_std),
        spin=a(spin),
        model_spin=a(model_spin),
        obs_noise=a(obs_noise),
        outlier_prob=a(outlier_prob),
        outlier_std=a(outlier_std),
        dropout_prob=a(dropout_prob),
        latency=a(latency),
        execution_delay=a(execution_delay),
        controller_mass_factor=a(controller_mass_factor),
        gate=a(gate),
        q_init=a(q),
        goal=a(goal),
        t_land=a(t_land),
        replan_rate=a(replan_rate),
        sim=_leafify(sim, dtype),
        model=_leafify(model, dtype),
    )
