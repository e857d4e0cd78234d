"""Tests of ttjax.optim.implicit: implicit-function-theorem gradients of a constrained solve against closed
forms (an equality, an active inequality and an active bound at once; a curved equality) and finite
differences, and the zero gradient of a solve that did not converge."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.optim import implicit
from ttjax.optim.constrained import SolverConfig, Status

CONFIG = SolverConfig(max_iterations=100, grad_tol=1e-10, feasibility_tol=1e-10)


def _objective(x, th):
    return 0.5 * jnp.sum((x - th[:3]) ** 2)


def _eq(x, th):
    return jnp.stack([jnp.sum(x) - th[3]])


def _ineq(x, th):
    return jnp.stack([x[1] - th[4], -x[0] - 10.0])  # the first active, the second not


def _box(th):
    return jnp.array([-jnp.inf, -jnp.inf, th[5]]), jnp.full(3, jnp.inf)


def _projection(th, valid=True):
    """x* of min ½‖x − a‖² s.t. Σx = s, x₁ ≤ u, x₂ ≥ l: (s − u − l, u, l) near θ = (1, 2, −1, 1, 0.5, 0)."""
    sol = implicit.solve(_objective, jnp.zeros(3), th, eq=_eq, ineq=_ineq, bounds=_box(th), config=CONFIG, valid=valid)
    return sol.x, sol.cost, sol.status


@jax.jit
def _projection_derivatives(th, valid):
    """One compiled program for every test of the projection: x*, F*, the status and their derivatives."""

    def values(t):
        x, cost, status = _projection(t, valid)
        out = jnp.concatenate([x, cost[None]])
        return out, (out, status)

    jac, (out, status) = jax.jacrev(values, has_aux=True)(th)  # one solve in the program
    return out[:3], out[3], status, jac[:3], jac[3]


THETA = np.array([1.0, 2.0, -1.0, 1.0, 0.5, 0.0])


def test_solution_derivative_matches_the_closed_form():
    x, _, status, jac, _ = _projection_derivatives(THETA, True)
    assert int(status) == Status.CONVERGED
    np.testing.assert_allclose(x, [0.5, 0.5, 0.0], atol=1e-9)
    expected = np.zeros((3, 6))
    expected[0, 3:] = [1.0, -1.0, -1.0]  # x₀ = s − u − l
    expected[1, 4] = 1.0  # x₁ = u (the active inequality)
    expected[2, 5] = 1.0  # x₂ = l (the active bound)
    np.testing.assert_allclose(jac, expected, atol=1e-9)


def test_cost_derivative_is_the_multipliers():
    """∂F*/∂θ = ∂L/∂θ (envelope theorem): −(x* − a) for a, −λ for s, −μ for u, the bound's multiplier for l."""
    grad_cost = _projection_derivatives(THETA, True)[4]
    np.testing.assert_allclose(grad_cost, [0.5, 1.5, -1.0, -0.5, -1.0, 1.5], atol=1e-9)


def test_solve_that_did_not_converge_has_zero_gradient():
    """A solve of status other than CONVERGED (here INVALID: marked so by the caller) has zero gradients."""
    _, _, status, jac, grad_cost = _projection_derivatives(THETA, False)
    assert int(status) == Status.INVALID
    np.testing.assert_array_equal(jac, np.zeros((3, 6)))
    np.testing.assert_array_equal(grad_cost, np.zeros(6))


def _circle(th):
    """min θ₁x₀ + x₁ s.t. x₀² + x₁² = r²: a curved equality whose multiplier enters H."""
    obj = lambda x, t: t[1] * x[0] + x[1]
    eq = lambda x, t: jnp.stack([x[0] ** 2 + x[1] ** 2 - t[0] ** 2])
    return implicit.solve(obj, jnp.array([-1.0, -0.5]), th, eq=eq, config=CONFIG).x


@jax.jit
def _circle_and_jacobian(ths):
    def both(t):
        x = _circle(t)
        return x, x

    jac, x = jax.vmap(jax.jacrev(both, has_aux=True))(ths)  # one solve in the program
    return x, jac


def test_curved_equality_matches_central_differences():
    th, h = np.array([2.0, 0.7]), 1e-5
    ths = np.concatenate([th[None], th + h * np.eye(2), th - h * np.eye(2)])
    x, jac = map(np.asarray, _circle_and_jacobian(ths))
    fd = (x[1:3] - x[3:5]).T / (2 * h)
    closed = -th[0] * np.array([th[1], 1.0]) / np.hypot(th[1], 1.0)
    np.testing.assert_allclose(x[0], closed, atol=1e-9)
    np.testing.assert_allclose(jac[0], fd, rtol=1e-6, atol=1e-9)
