"""Tests of ttjax.optim.constrained on problems with closed-form or published solutions.

Compiling a solve takes seconds on a small CPU, so the problems form one "zoo": every problem lives in
R⁴ with two equality and two inequality slots (unused slots are 0 = 0 and −1 ≤ 0, unused variables get
½x²), and ``lax.switch`` on a per-row index picks the problem. One jitted, vmapped solve then answers all
the tests; a problem that is not solved still fails its own test.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.optim.batch import solve_many
from ttjax.optim.constrained import Multipliers, Part, Solution, SolverConfig, Status, solve
from ttjax.optim.evaluation import problem_functions

CONFIG = SolverConfig(max_iterations=100, grad_tol=1e-10, feasibility_tol=1e-10)
INF = np.inf
SQRT3 = np.sqrt(3.0)

# A fixed equality-constrained QP in R⁴ (closed form from its KKT system).
_rng = np.random.default_rng(42)
_M = _rng.normal(size=(4, 4))
QP_Q = _M @ _M.T + np.eye(4)
QP_C = _rng.normal(size=4)
QP_A = _rng.normal(size=(2, 4))
QP_B = _rng.normal(size=2)


def _pad(x):
    return 0.5 * jnp.sum(x**2)


def _none(x):
    return jnp.zeros(2, x.dtype)


def _inactive(x):
    return -jnp.ones(2, x.dtype)


# Each problem: (objective, equalities (2,), inequalities (2,)) of (x, p), p a per-row parameter (4,).
PROBLEMS = {
    # Hock–Schittkowski 6: min (1 − x₁)², 10 (x₂ − x₁²) = 0. x* = (1, 1).
    "hs6": (
        lambda x, p: (1.0 - x[0]) ** 2 + _pad(x[2:]),
        lambda x, p: jnp.stack([10.0 * (x[1] - x[0] ** 2), 0.0 * x[0]]),
        lambda x, p: _inactive(x),
    ),
    # HS 7: min log(1 + x₁²) − x₂, (1 + x₁²)² + x₂² = 4. x* = (0, √3), f* = −√3.
    "hs7": (
        lambda x, p: jnp.log1p(x[0] ** 2) - x[1] + _pad(x[2:]),
        lambda x, p: jnp.stack([(1.0 + x[0] ** 2) ** 2 + x[1] ** 2 - 4.0, 0.0 * x[0]]),
        lambda x, p: _inactive(x),
    ),
    # HS 71: min x₁x₄(x₁ + x₂ + x₃) + x₃, x₁x₂x₃x₄ ≥ 25, Σx² = 40, 1 ≤ x ≤ 5.
    "hs71": (
        lambda x, p: x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
        lambda x, p: jnp.stack([jnp.sum(x**2) - 40.0, 0.0 * x[0]]),
        lambda x, p: jnp.stack([25.0 - jnp.prod(x), -1.0 + 0.0 * x[0]]),
    ),
    # HS 21: min 0.01 x₁² + x₂² − 100, 10 x₁ − x₂ ≥ 10, 2 ≤ x₁ ≤ 50, −50 ≤ x₂ ≤ 50. x* = (2, 0).
    "hs21": (
        lambda x, p: 0.01 * x[0] ** 2 + x[1] ** 2 - 100.0 + _pad(x[2:]),
        lambda x, p: _none(x),
        lambda x, p: jnp.stack([10.0 - 10.0 * x[0] + x[1], -1.0 + 0.0 * x[0]]),
    ),
    # Linear objective on the unit sphere: min aᵀy, ‖y‖² = 1. y* = −a/‖a‖.
    "sphere": (
        lambda x, p: p[:3] @ x[:3] + _pad(x[3:]),
        lambda x, p: jnp.stack([x[:3] @ x[:3] - 1.0, 0.0 * x[0]]),
        lambda x, p: _inactive(x),
    ),
    # Projection onto the unit ball: min ‖y − c‖², ‖y‖² ≤ 1. y* = c/‖c‖ (active) or c (inactive).
    "ball": (
        lambda x, p: jnp.sum((x[:3] - p[:3]) ** 2) + _pad(x[3:]),
        lambda x, p: _none(x),
        lambda x, p: jnp.stack([x[:3] @ x[:3] - 1.0, -1.0 + 0.0 * x[0]]),
    ),
    # Equality-constrained QP: min ½xᵀQx + cᵀx, Ax = b.
    "qp": (
        lambda x, p: 0.5 * x @ jnp.asarray(QP_Q) @ x + jnp.asarray(QP_C) @ x,
        lambda x, p: jnp.asarray(QP_A) @ x - jnp.asarray(QP_B),
        lambda x, p: _inactive(x),
    ),
    # Infeasible: ‖y‖² ≤ 1 and y₁ ≥ 2.
    "infeasible": (
        lambda x, p: jnp.sum(x**2),
        lambda x, p: _none(x),
        lambda x, p: jnp.stack([x[:2] @ x[:2] - 1.0, 2.0 - x[0]]),
    ),
    # Rosenbrock in a box that cuts off its minimum: x* = (0.5, 0.25) on the bound x₁ ≤ 0.5.
    "rosenbrock": (
        lambda x, p: 100.0 * (x[1] - x[0] ** 2) ** 2 + (1.0 - x[0]) ** 2 + _pad(x[2:]),
        lambda x, p: _none(x),
        lambda x, p: _inactive(x),
    ),
    # (x₁ − 2)², undefined (NaN) on 0.5 < x₁ < 1.5, started at 0: the solver must stay on the finite side.
    "nan_hole": (
        lambda x, p: (x[0] - 2.0) ** 2 + _pad(x[1:]) + jnp.where((x[0] > 0.5) & (x[0] < 1.5), jnp.nan, 0.0),
        lambda x, p: _none(x),
        lambda x, p: _inactive(x),
    ),
}
NAMES = list(PROBLEMS)


def objective(x, args):
    index, p = args
    return jax.lax.switch(index, [f for f, _, _ in PROBLEMS.values()], x, p)


def equalities(x, args):
    index, p = args
    return jax.lax.switch(index, [h for _, h, _ in PROBLEMS.values()], x, p)


def inequalities(x, args):
    index, p = args
    return jax.lax.switch(index, [g for _, _, g in PROBLEMS.values()], x, p)


def qp_solution():
    kkt = np.block([[QP_Q, QP_A.T], [QP_A, np.zeros((2, 2))]])
    return np.linalg.solve(kkt, np.concatenate([-QP_C, QP_B]))[:4]


A1, A2 = np.array([1.0, 2.0, -2.0]), np.array([0.5, -1.0, 0.2])
C_OUT, C_IN = np.array([2.0, 1.0, -1.0]), np.array([0.3, -0.2, 0.1])
HS71_X = np.array([1.0, 4.74299963, 3.82114998, 1.37940829])  # Hock & Schittkowski (1981)
FREE = (np.full(4, -INF), np.full(4, INF))

# (label, problem, x0, p, bounds, expected x or None)
ROWS = [
    ("hs6", "hs6", [-1.2, 1.0, 0.0, 0.0], None, FREE, [1.0, 1.0, 0.0, 0.0]),
    ("hs7", "hs7", [2.0, 2.0, 0.0, 0.0], None, FREE, [0.0, SQRT3, 0.0, 0.0]),
    ("hs71", "hs71", [1.0, 5.0, 5.0, 1.0], None, (np.ones(4), np.full(4, 5.0)), HS71_X),
    ("hs21", "hs21", [-1.0, -1.0, 0.0, 0.0], None, ([2.0, -50, -INF, -INF], [50.0, 50, INF, INF]), [2, 0, 0, 0]),
    ("sphere_a1", "sphere", [1.0, 0.0, 0.0, 0.0], A1, FREE, [*(-A1 / np.linalg.norm(A1)), 0.0]),
    ("sphere_a2", "sphere", [0.0, 0.0, 1.0, 0.0], A2, FREE, [*(-A2 / np.linalg.norm(A2)), 0.0]),
    ("ball_active", "ball", [0.0, 0.0, 0.0, 0.0], C_OUT, FREE, [*(C_OUT / np.linalg.norm(C_OUT)), 0.0]),
    ("ball_inactive", "ball", [0.9, 0.0, 0.0, 0.0], C_IN, FREE, [*C_IN, 0.0]),
    ("qp", "qp", [0.0, 0.0, 0.0, 0.0], None, FREE, qp_solution()),
    ("rosenbrock_box", "rosenbrock", [-1.2, 1.0, 0.0, 0.0], None, ([-2.0] * 4, [0.5, 2, 2, 2]), [0.5, 0.25, 0, 0]),
    ("infeasible", "infeasible", [0.0, 0.0, 0.0, 0.0], None, FREE, None),
    ("nan_hole", "nan_hole", [0.0, 0.0, 0.0, 0.0], None, FREE, None),
    ("nan_args", "sphere", [1.0, 0.0, 0.0, 0.0], [np.nan, 1.0, 1.0], FREE, None),
    ("nan_x0", "sphere", [np.nan, 0.0, 0.0, 0.0], A1, FREE, None),
    ("marked_invalid", "sphere", [1.0, 0.0, 0.0, 0.0], A1, FREE, None),
]
LABELS = [r[0] for r in ROWS]


def row(label):
    return LABELS.index(label)


def batch(rows=ROWS):
    x0 = np.array([r[2] for r in rows], float)
    index = np.array([NAMES.index(r[1]) for r in rows], np.int32)
    p = np.array([np.resize(np.zeros(4) if r[3] is None else np.r_[r[3], 0.0][:4], 4) for r in rows])
    lower = np.array([np.broadcast_to(r[4][0], 4) for r in rows], float)
    upper = np.array([np.broadcast_to(r[4][1], 4) for r in rows], float)
    valid = np.array([r[0] != "marked_invalid" for r in rows])
    return x0, (index, p), (lower, upper), valid


def cold_multipliers(size: int) -> Multipliers:
    """Equivalent to multipliers=None, in a form that shares the compiled solve with warm starts."""
    return Multipliers(np.zeros((size, 2)), np.zeros((size, 2)), np.full(size, CONFIG.penalty))


def one(x0, args, bounds, multipliers, valid):
    return solve(
        objective, x0, args, eq=equalities, ineq=inequalities, bounds=bounds, config=CONFIG,
        multipliers=multipliers, valid=valid,
    )  # fmt: skip


solve_batch = jax.jit(jax.vmap(one))


@functools.cache
def zoo() -> Solution:
    x0, args, bounds, valid = batch()
    return solve_batch(x0, args, bounds, cold_multipliers(len(ROWS)), valid)


# Closed-form and published solutions ------------------------------------------------------------------


@pytest.mark.parametrize(
    "label",
    ["hs6", "hs7", "hs71", "hs21", "sphere_a1", "sphere_a2", "ball_active", "ball_inactive", "qp", "rosenbrock_box"],
)
def test_solves_known_problems(label):
    sol = jax.tree.map(lambda leaf: leaf[row(label)], zoo())
    expected = np.asarray(ROWS[row(label)][5], float)
    assert int(sol.status) == Status.CONVERGED, f"status {Status(int(sol.status)).name}"
    atol = 1e-7 if label == "hs71" else 1e-6  # HS71's published solution has 8 decimals
    np.testing.assert_allclose(sol.x, expected, atol=atol)
    assert float(sol.eq_violation) <= CONFIG.feasibility_tol
    assert float(sol.ineq_violation) <= CONFIG.feasibility_tol
    assert 0 < int(sol.iterations) <= CONFIG.max_iterations


def test_published_optimal_values():
    sol = zoo()
    np.testing.assert_allclose(sol.cost[row("hs7")], -SQRT3, atol=1e-9)
    np.testing.assert_allclose(sol.cost[row("hs71")], 17.0140173, atol=1e-6)
    np.testing.assert_allclose(sol.cost[row("hs21")], -99.96, atol=1e-9)


def test_multipliers_satisfy_kkt():
    """The returned multipliers make the Lagrangian stationary (what a warm start relies on)."""
    sol = zoo()
    _, args, _, _ = batch()

    def lagrangian(x, args, m):
        return objective(x, args) + m.eq @ equalities(x, args) + m.ineq @ inequalities(x, args)

    grads = np.asarray(jax.jit(jax.vmap(jax.grad(lagrangian)))(sol.x, args, sol.multipliers))
    for label in ("hs6", "hs7", "sphere_a1", "sphere_a2", "ball_active", "ball_inactive", "qp"):
        np.testing.assert_allclose(grads[row(label)], 0.0, atol=1e-8, err_msg=label)
    assert np.all(np.asarray(sol.multipliers.ineq) >= 0.0)
    # The sphere's multiplier is ‖a‖/2 (from a + 2λy = 0); the inactive ball constraint has none.
    np.testing.assert_allclose(sol.multipliers.eq[row("sphere_a1"), 0], np.linalg.norm(A1) / 2, rtol=1e-8)
    assert float(sol.multipliers.ineq[row("ball_inactive"), 0]) == 0.0
    assert float(sol.multipliers.ineq[row("ball_active"), 0]) > 0.0


# Statuses ----------------------------------------------------------------------------------------------


def test_status_values_are_stable():
    assert [(s.name, int(s)) for s in Status] == [
        ("CONVERGED", 0),
        ("MAX_ITERATIONS", 1),
        ("INFEASIBLE", 2),
        ("INVALID", 3),
    ]


def test_infeasible_problem():
    sol = jax.tree.map(lambda leaf: leaf[row("infeasible")], zoo())
    assert int(sol.status) == Status.INFEASIBLE
    assert float(sol.ineq_violation) > 0.1
    assert 0 < int(sol.iterations) <= CONFIG.max_iterations  # budget spent, or stalled at rounding level
    assert np.all(np.isfinite(sol.x))
    np.testing.assert_allclose(sol.x[:2], [1.0, 0.0], atol=0.2)  # near the best compromise between the two


def test_non_finite_trial_points_are_rejected():
    sol = jax.tree.map(lambda leaf: leaf[row("nan_hole")], zoo())
    assert int(sol.status) == Status.MAX_ITERATIONS
    assert 0.0 <= float(sol.x[0]) <= 0.5  # stayed on the side where the objective is defined
    assert np.isfinite(float(sol.cost))


def test_invalid_inputs():
    sol = zoo()
    for label in ("nan_args", "nan_x0", "marked_invalid"):
        i = row(label)
        assert int(sol.status[i]) == Status.INVALID, label
        assert int(sol.iterations[i]) == 0
        assert np.all(np.isfinite(sol.x[i]))
        assert np.all(np.asarray(sol.multipliers.eq[i]) == 0.0)
        assert float(sol.cost[i]) == INF


def test_no_nan_leaves():
    for leaf in jax.tree.leaves(zoo()):
        assert not np.any(np.isnan(np.asarray(leaf)))


def test_invalid_elements_do_not_affect_the_batch():
    """Replacing the invalid rows by valid ones changes nothing for the other rows."""
    clean = [r if r[0] not in ("nan_args", "nan_x0", "marked_invalid") else ROWS[row("sphere_a1")] for r in ROWS]
    x0, args, bounds, valid = batch(clean)
    other = solve_batch(x0, args, bounds, cold_multipliers(len(ROWS)), valid)
    keep = [i for i, r in enumerate(ROWS) if r[0] not in ("nan_args", "nan_x0", "marked_invalid")]
    for a, b in zip(jax.tree.leaves(zoo()), jax.tree.leaves(other), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[keep], np.asarray(b)[keep])


# Batching and warm starts ------------------------------------------------------------------------------


def test_vmap_equals_loop():
    x0, (index, p), (lower, upper), valid = batch()
    mult = cold_multipliers(len(ROWS))
    single = jax.jit(one)
    batched = zoo()
    for label in ("hs7", "hs71", "ball_active", "qp", "infeasible", "nan_args"):
        i = row(label)
        m = jax.tree.map(lambda leaf, i=i: leaf[i], mult)
        looped = single(x0[i], (index[i], p[i]), (lower[i], upper[i]), m, valid[i])
        other = jax.tree.map(lambda a, i=i: a[i], batched)
        if label == "infeasible":
            # It ends when the trust region collapses at rounding level, which batched and unbatched
            # linear algebra reach after slightly different numbers of steps, with multipliers diverging.
            looped, other = looped[:5], other[:5]  # x, status, cost and violations
        for a, b in zip(jax.tree.leaves(looped), jax.tree.leaves(other), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12, err_msg=label)


def test_refilled_lanes_equal_the_batch(lanes=3, steps=2):
    """``solve_many`` (lanes refilled between rounds of a few iterations) gives every problem the solution
    the plain batched solve gives it: same statuses and iteration counts, x and multipliers to rounding."""
    x0, args, bounds, valid = batch()
    mult = cold_multipliers(len(ROWS))
    got = jax.tree.map(np.asarray, solve_many(
        objective, x0, args, eq=equalities, ineq=inequalities, bounds=bounds, config=CONFIG, multipliers=mult,
        valid=valid, lanes=lanes, steps=steps,
    ))  # fmt: skip
    ref = jax.tree.map(np.asarray, zoo())
    np.testing.assert_array_equal(got.status, ref.status)
    keep = [i for i, label in enumerate(LABELS) if label != "infeasible"]  # see test_vmap_equals_loop
    np.testing.assert_array_equal(got.iterations[keep], ref.iterations[keep])
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a[keep], b[keep], rtol=1e-10, atol=1e-12)


def test_refilled_lanes_reject_bad_arguments():
    x0, args, bounds, valid = batch()
    with pytest.raises(ValueError, match="x0: expected a batch"):
        solve_many(objective, x0[0], args, eq=equalities, config=CONFIG)
    with pytest.raises(ValueError, match="steps"):
        solve_many(objective, x0, args, eq=equalities, config=CONFIG, steps=0)
    with pytest.raises(ValueError, match="lanes"):
        solve_many(objective, x0, args, eq=equalities, config=CONFIG, lanes=0)


def test_warm_start():
    sol = zoo()
    x0, (index, p), bounds, valid = batch()
    # Same problems, started from their solutions: converged at once.
    again = solve_batch(sol.x, (index, p), bounds, sol.multipliers, valid)
    sol = jax.tree.map(np.asarray, sol)
    solved = [row(label) for label in ("hs6", "hs7", "hs71", "sphere_a1", "ball_active", "qp")]
    assert np.all(np.asarray(again.status)[solved] == Status.CONVERGED)
    assert np.all(np.asarray(again.iterations)[solved] <= 1)
    # Perturbed problems (the sphere's a and the ball's centre move): fewer iterations than a cold start.
    moved = [row(label) for label in ("sphere_a1", "sphere_a2", "ball_active")]
    p2 = p.copy()
    p2[moved, :3] += np.array([0.05, -0.03, 0.04])
    cold = jax.tree.map(np.asarray, solve_batch(x0, (index, p2), bounds, cold_multipliers(len(ROWS)), valid))
    warm = jax.tree.map(np.asarray, solve_batch(sol.x, (index, p2), bounds, sol.multipliers, valid))
    assert np.all(np.asarray(warm.status)[moved] == Status.CONVERGED)
    np.testing.assert_allclose(warm.x[moved], cold.x[moved], atol=1e-7)
    assert np.all(np.asarray(warm.iterations)[moved] < np.asarray(cold.iterations)[moved])


def _quarter_disc(x, a):
    return jnp.array([x[0] + x[1] - 1.0, x[0] ** 2 + x[1] ** 2 - 4.0])


def _far_point(x, a):
    return jnp.sum((x - 2.0) ** 2)


@pytest.mark.parametrize("correction", [True, False])
def test_step_onto_an_inactive_constraint_is_predicted(correction):
    """From a point where x + y ≤ 1 is inactive, the Newton step to the unconstrained minimum (2, 2) crosses
    it. The model is piecewise quadratic in the step; solved on the piece the step lands on, the constrained
    minimum is reached in a few steps even at a large penalty. With the quadratic of the starting piece
    only, the step is mispredicted by ρ/2 (g + ∇g s)², rejected, and the region shrinks (25 steps at ρ = 1e5)."""
    config = SolverConfig(penalty=1e5, max_iterations=100, second_order_correction=correction)
    sol = solve(_far_point, jnp.zeros(2), None, ineq=_quarter_disc, config=config)
    assert int(sol.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(sol.x), [0.5, 0.5], atol=1e-6)
    assert int(sol.iterations) <= 8


def _east(x, a):
    return -x[0]


def _circle(x, a):
    return jnp.array([x[0] ** 2 + x[1] ** 2 - 1.0])


def test_second_order_correction_follows_a_curved_constraint():
    """Maximise x on the unit circle from (0, −1) at ρ = 1e4: every step along the circle leaves it by
    ≈ s²/2 and costs ρ s⁴/8 in L_A. The second-order correction pulls each trial point back onto the circle;
    without it the budget is spent crawling (the status says so)."""
    make = lambda soc: SolverConfig(penalty=1e4, max_iterations=100, second_order_correction=soc)
    with_soc = solve(_east, jnp.array([0.0, -1.0]), None, eq=_circle, config=make(True))
    without = solve(_east, jnp.array([0.0, -1.0]), None, eq=_circle, config=make(False))
    assert int(with_soc.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(with_soc.x), [1.0, 0.0], atol=1e-5)
    assert int(with_soc.iterations) <= 40
    assert int(without.status) != Status.CONVERGED or int(without.iterations) > 2 * int(with_soc.iterations)


# API ---------------------------------------------------------------------------------------------------


def test_config_is_static_and_hashable():
    config = SolverConfig(max_iterations=10)
    assert hash(config) == hash(SolverConfig(max_iterations=10))
    assert jax.tree.leaves(config) == []
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.max_iterations = 3  # type: ignore[misc]


def test_problems_without_constraints():
    # A quadratic: one Newton step when the trust region does not cut it.
    target = jnp.array([1.0, -2.0, 3.0])
    sol = solve(lambda x, a: jnp.sum((x - a) ** 2), jnp.zeros(3), target, config=SolverConfig(trust_radius=10.0))
    assert int(sol.status) == Status.CONVERGED and int(sol.iterations) == 1
    np.testing.assert_allclose(sol.x, [1.0, -2.0, 3.0], atol=1e-12)
    assert sol.multipliers.eq.shape == (0,) and sol.multipliers.ineq.shape == (0,)
    assert float(sol.eq_violation) == 0.0 and float(sol.ineq_violation) == 0.0


def test_rejects_batched_x0():
    with pytest.raises(ValueError, match="vmap"):
        solve(lambda x, a: jnp.sum(x**2), jnp.zeros((3, 2)))


SMALL_KW = dict(
    eq=lambda x, a: jnp.array([x[0] + x[1] - 1.0]),
    ineq=lambda x, a: jnp.array([0.2 - x[0], x[1] ** 2 - 4.0]),
    config=SolverConfig(max_iterations=30),
)
SMALL_X0, SMALL_TARGET = jnp.array([0.5, 0.5]), jnp.array([1.0, 2.0])


def small_objective(x, a):
    return jnp.sum((x - a) ** 2)


@functools.cache
def small_cold() -> Solution:
    """A small problem solved from scratch (shared by the tests below: one compile)."""
    return solve(small_objective, SMALL_X0, SMALL_TARGET, **SMALL_KW)


def test_zero_multipliers_with_zero_penalty_are_a_cold_start():
    """Zero λ, μ and ρ = 0 start exactly where no multipliers do (ρ is raised to ``penalty``): the planners
    pass them for a cold batch so that cold and warm starts share one compiled solve."""
    cold = small_cold()
    zero = solve(
        small_objective,
        SMALL_X0,
        SMALL_TARGET,
        multipliers=Multipliers(jnp.zeros(1), jnp.zeros(2), jnp.zeros(())),
        **SMALL_KW,
    )
    assert int(cold.status) == Status.CONVERGED and int(cold.iterations) > 3
    np.testing.assert_allclose(cold.x, [0.2, 0.8], atol=1e-7)  # on the line, x₀ ≥ 0.2 active
    for a, b in zip(jax.tree.leaves(cold), jax.tree.leaves(zero), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_supplied_lagrangian_hessian_gives_the_dense_solve():
    """``lagrangian_hessian`` (the problem's own ∇²(f + wᵀc)) replaces the dense autodiff Hessian: with the
    exact one the solve takes the same steps to rounding; a matrix of the wrong shape is a named error."""
    exact = lambda x, a, w_eq, w_in: jnp.diag(jnp.array([2.0, 2.0 + 2.0 * w_in[1]]))
    dense = small_cold()
    supplied = solve(small_objective, SMALL_X0, SMALL_TARGET, lagrangian_hessian=exact, **SMALL_KW)
    assert int(supplied.status) == Status.CONVERGED and int(supplied.iterations) == int(dense.iterations)
    for a, b in zip(jax.tree.leaves(dense), jax.tree.leaves(supplied), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    # it is called (a wrong shape is caught when the solve is traced)
    with pytest.raises(ValueError, match="lagrangian_hessian: must return an"):
        wrong = lambda x, a, w_eq, w_in: jnp.eye(3)
        solve(small_objective, SMALL_X0, SMALL_TARGET, lagrangian_hessian=wrong, **SMALL_KW)


def test_parts_of_one_function_give_the_separate_solve_from_one_call():
    """``Part``s of one function that computes the residuals, equalities and inequalities together solve the
    problem of the separate callables exactly, and the solver's evaluation calls that function once (not
    once per part), so work shared by the parts is done once; alone, a part is its vector."""
    calls = []

    def vectors(x, a):
        calls.append(x)  # counted while the solver's functions are traced
        return jnp.array([0.1 * (x[0] - x[1])]), SMALL_KW["eq"](x, a), SMALL_KW["ineq"](x, a)

    parts = dict(residuals=Part(vectors, 0), eq=Part(vectors, 1), ineq=Part(vectors, 2))
    separate = dict(residuals=lambda x, a: vectors(x, a)[0], eq=SMALL_KW["eq"], ineq=SMALL_KW["ineq"])
    config = SMALL_KW["config"]
    want = solve(small_objective, SMALL_X0, SMALL_TARGET, **separate, config=config)
    got = solve(small_objective, SMALL_X0, SMALL_TARGET, **parts, config=config)
    assert int(got.status) == Status.CONVERGED and int(got.iterations) == int(want.iterations)
    for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    calls.clear()
    _, fres, _, _ = problem_functions(small_objective, parts["eq"], parts["ineq"], parts["residuals"], None, float)
    r, h, g = jax.eval_shape(fres, SMALL_X0)
    assert len(calls) == 1 and (r.shape, h.shape, g.shape) == ((1,), (1,), (2,))
    np.testing.assert_array_equal(parts["ineq"](SMALL_X0, None), SMALL_KW["ineq"](SMALL_X0, None))
