"""Strategy tuning by stochastic gradient: ``ttjax.tune`` / ``ttjax tune`` (docs/gradients.md#tuning).

A Focused Player's strategy is its landing goal b_goal (x, y on the opponent's court) and flight time
T_land ([K18] §4.1; [K18] §8 leaves "the weights and the additional parameterization" to be explored from
the robot's performance). ``tune`` minimises the mean soft-outcome loss (``ttjax.planning.soft_outcome``)
over mini-batches of balls from a ball gun (``ttjax.constants.GUN``, N(mean, GUN_STD²) per component) that
the player sees through an estimator's noise (N(0, σ²) on the position and velocity it plans for), by Adam
(optax). Each step plans the batch with ``ttjax.planning.gradients`` (implicit gradients of the solve),
executes the plans against the true balls in the surrogate and back-propagates to (b_goal, T_land).

``evaluate`` counts returned balls on held-out balls, planned by ``ttjax.plan`` and executed against the
true ball by ``ttjax.planning.verify`` (the closed loop's kinematic arm and physics, planning once at
launch), with Wilson intervals.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.constants import GUN, GUN_STD, INIT_POSTURES
from ttjax.params import Params
from ttjax.planning import gradients, soft_outcome, targets
from ttjax.planning.types import PlannerConfig, PlanStatus

__all__ = [
    "Strategy",
    "TuneConfig",
    "Balls",
    "Rate",
    "Step",
    "TuneResult",
    "sample_balls",
    "batch_loss",
    "evaluate",
    "tune",
]


class Strategy(NamedTuple):
    """The tuned strategy parameters: landing goal (x, y) on the table-top plane, m, and T_land, s."""

    goal_xy: jax.Array
    t_land: jax.Array

    def goal(self, params: Params) -> jax.Array:
        """b_goal (3,): (x, y) at the height of ball centres on the table top."""
        return jnp.concatenate([self.goal_xy, jnp.reshape(params.table.z + params.ball.ball_radius, (1,))])


def default_strategy(params: Params, t_land: float = 0.6) -> Strategy:
    """The planner's defaults: the centre of the opponent's court, T_land = 0.6 s."""
    return Strategy(jnp.asarray(targets.default_goal(params)[:2]), jnp.asarray(t_land))


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Settings of ``tune`` (all SI).

    Attributes:
      steps, batch, learning_rate: Adam steps, balls per mini-batch, step size (m and s per step, roughly).
      gun: ball-gun side ("left", "centre", "right"); gun_std: std of every position (m) and velocity (m/s)
        component of the launch (``ttjax.constants.GUN_STD``).
      noise_pos, noise_vel: std of the estimator's error on the ball position (m) and velocity (m/s) the
        player plans for.
      seed: the training balls' seed (evaluation uses its own).
      planner: the ``PlannerConfig`` of the plans.
    """

    steps: int = 30
    batch: int = 8
    learning_rate: float = 0.05
    gun: str = "centre"
    gun_std: float = GUN_STD
    noise_pos: float = 0.01
    noise_vel: float = 0.05
    seed: int = 0
    planner: PlannerConfig = dataclasses.field(default_factory=PlannerConfig)

    def __post_init__(self):
        for name in ("steps", "batch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        for name in ("learning_rate",):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("gun_std", "noise_pos", "noise_vel"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.gun not in GUN:
            raise ValueError(f"gun: unknown side {self.gun!r} (expected one of {', '.join(GUN)})")


class Balls(NamedTuple):
    """A batch of launches: the true state and the estimate the player plans for, (n, 3) each."""

    pos: jax.Array
    vel: jax.Array
    est_pos: jax.Array
    est_vel: jax.Array


def sample_balls(key: jax.Array, n: int, config: TuneConfig) -> Balls:
    """n launches from the configured gun, with the estimator's noise on what the player sees."""
    mean_pos, mean_vel = (jnp.asarray(a, jnp.float64) for a in GUN[config.gun])
    kp, kv, ke, kf = jax.random.split(key, 4)
    pos = mean_pos + config.gun_std * jax.random.normal(kp, (n, 3), mean_pos.dtype)
    vel = mean_vel + config.gun_std * jax.random.normal(kv, (n, 3), mean_pos.dtype)
    est_pos = pos + config.noise_pos * jax.random.normal(ke, (n, 3), mean_pos.dtype)
    est_vel = vel + config.noise_vel * jax.random.normal(kf, (n, 3), mean_pos.dtype)
    return Balls(pos, vel, est_pos, est_vel)


def _posture(config: TuneConfig) -> jax.Array:
    return jnp.asarray(INIT_POSTURES[config.gun], jnp.float64)


def _plan_estimates(planner, strategy: Strategy, balls: Balls, params: Params, config: TuneConfig):
    """The Focused Player's plans of the estimated balls from the gun's posture, at rest, by ``planner``
    (``ttjax.plan`` or ``ttjax.planning.gradients.plan``)."""
    n = balls.pos.shape[0]
    q0 = jnp.broadcast_to(_posture(config), (n, 7))
    return planner(
        q0,
        jnp.zeros((n, 7)),
        balls.est_pos,
        balls.est_vel,
        player="focused",
        goal=strategy.goal(params),
        t_land=strategy.t_land,
        params=params,
        config=config.planner,
    )


def batch_loss(strategy: Strategy, balls: Balls, params: Params, config: TuneConfig):
    """Mean soft-outcome loss of a batch (differentiable in ``strategy``), and (soft return rate, share of
    CONVERGED plans) as auxiliary values."""
    n = balls.pos.shape[0]
    plan = _plan_estimates(gradients.plan, strategy, balls, params, config)
    spin = jnp.zeros((n, 3))
    m = jax.vmap(lambda p, x, v, w: soft_outcome.margins(p, x, v, w, params))(
        plan._replace(multipliers=None), balls.pos, balls.vel, spin
    )
    losses = soft_outcome.loss(m)
    converged = (plan.status == PlanStatus.CONVERGED).astype(losses.dtype)
    return jnp.mean(losses), (jnp.mean(jnp.exp(-losses)), jnp.mean(converged))


@partial(jax.jit, static_argnames=("config",))
def _loss_and_grad(strategy: Strategy, balls: Balls, params: Params, config: TuneConfig):
    return jax.value_and_grad(batch_loss, has_aux=True)(strategy, balls, params, config)


class Rate(NamedTuple):
    """Returned balls k of n, the rate and its 95 % Wilson interval."""

    returned: int
    n: int
    rate: float
    low: float
    high: float


def evaluate(strategy: Strategy, n: int, seed: int, params: Params, config: TuneConfig) -> Rate:
    """Returned balls of ``n`` held-out launches (seed ``seed``): planned once at launch on the noisy
    estimate by ``ttjax.plan``, executed against the true ball by ``ttjax.planning.verify``; a plan that is
    not usable (``Plan.ok`` False) is not executed and counts as not returned."""
    from ttjax.experiments.summary import wilson
    from ttjax.planning.planner import plan as plan_batch
    from ttjax.planning.verify import Outcome, verify_plan

    balls = sample_balls(jax.random.PRNGKey(seed), n, config)
    plans = _plan_estimates(plan_batch, strategy, balls, params, config)
    check = verify_plan(plans, balls.pos, balls.vel, params=params)
    returned = np.asarray(plans.ok & (check.outcome == Outcome.RETURNED))
    k = int(returned.sum())
    low, high = wilson(k, n)
    return Rate(k, n, k / n, low, high)


class Step(NamedTuple):
    """One Adam step's record: the strategy before it, the batch's loss, soft return rate, converged share."""

    goal_xy: tuple[float, float]
    t_land: float
    loss: float
    soft_rate: float
    converged: float


class TuneResult(NamedTuple):
    strategy: Strategy
    history: list[Step]


def tune(
    strategy: Strategy | None = None,
    config: TuneConfig = TuneConfig(),  # noqa: B008 (frozen)
    params: Params | None = None,
    callback=None,
) -> TuneResult:
    """Adam (optax) on (b_goal x, y, T_land) over ``config.steps`` mini-batches of ``config.batch`` fresh
    launches (module doc). ``callback(step_index, Step)`` is called after every step (progress output).
    Deterministic given ``config.seed``."""
    import optax

    params = Params() if params is None else params
    strategy = default_strategy(params) if strategy is None else strategy
    strategy = Strategy(jnp.asarray(strategy.goal_xy, jnp.float64), jnp.asarray(strategy.t_land, jnp.float64))
    opt = optax.adam(config.learning_rate)
    state = opt.init(strategy)
    key = jax.random.PRNGKey(config.seed)
    history = []
    for i in range(config.steps):
        key, sub = jax.random.split(key)
        balls = sample_balls(sub, config.batch, config)
        (value, (soft, conv)), grad = _loss_and_grad(strategy, balls, params, config)
        record = Step(
            tuple(float(v) for v in strategy.goal_xy), float(strategy.t_land), float(value), float(soft), float(conv)
        )
        history.append(record)
        if callback is not None:
            callback(i, record)
        updates, state = opt.update(grad, state, strategy)
        strategy = optax.apply_updates(strategy, updates)
        strategy = strategy._replace(t_land=jnp.maximum(strategy.t_land, 0.1))  # T_land must stay > 0.05 s
    return TuneResult(strategy, history)
