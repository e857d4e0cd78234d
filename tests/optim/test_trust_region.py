"""The exact trust-region subproblem (``ttjax.optim.trust_region.trust_region_step``): the Newton step
inside the region, the Moré–Sorensen optimality conditions on its boundary, held variables."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.optim.trust_region import trust_region_step

jax.config.update("jax_enable_x64", True)

N = 15


_step = jax.jit(trust_region_step)


def _problem(seed, shift):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(N, N))
    q, _ = np.linalg.qr(a)
    lam = np.sort(rng.uniform(0.1, 10.0, N)) + shift
    return q @ np.diag(lam) @ q.T, rng.normal(size=N)


def _kkt(h, g, p, radius):
    """ν of the Moré–Sorensen conditions (H + νI)p = −g, ν ≥ 0, ν(‖p‖ − Δ) = 0, H + νI ⪰ 0, fitted from p."""
    hp_g = h @ p + g
    nu = 0.0 if np.linalg.norm(p) < radius * (1 - 1e-9) else -float(hp_g @ p) / float(p @ p)
    return nu, np.linalg.norm(hp_g + nu * p) / (1.0 + np.linalg.norm(g))


@pytest.mark.parametrize("seed", range(4))
def test_newton_step_inside_the_region_is_the_cholesky_solution(seed):
    h, g = _problem(seed, 0.0)
    newton = -np.linalg.solve(h, g)
    radius = 2.0 * np.linalg.norm(newton)
    free = jnp.ones(N, bool)
    p = np.asarray(_step(h, g, radius, free))
    np.testing.assert_allclose(p, newton, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("shift", [0.0, -3.0])  # positive definite with a long Newton step; indefinite
@pytest.mark.parametrize("seed", range(3))
def test_boundary_solution_meets_the_more_sorensen_conditions(seed, shift):
    h, g = _problem(seed, shift)
    radius = 0.05
    p = np.asarray(_step(h, g, radius, jnp.ones(N, bool)))
    assert np.linalg.norm(p) == pytest.approx(radius, rel=1e-8)
    nu, residual = _kkt(h, g, p, radius)
    # √eps: a boundary step that rounding leaves a hair inside the region (‖p‖² < Δ² by ~eps Δ²) with an
    # indefinite H is completed along the lowest eigenvector by √(Δ² − ‖p‖²) ~ √eps Δ (the hard case)
    assert nu >= 0.0 and residual < 1e-6
    assert np.linalg.eigvalsh(h + nu * np.eye(N))[0] > -1e-8


def test_held_variables_stay_zero_and_the_rest_solve_the_reduced_problem():
    h, g = _problem(7, 0.0)
    free = np.ones(N, bool)
    free[[2, 5, 11]] = False
    p = np.asarray(_step(h, g, 1e3, jnp.asarray(free)))
    assert np.all(p[~free] == 0.0)
    np.testing.assert_allclose(p[free], -np.linalg.solve(h[np.ix_(free, free)], g[free]), rtol=1e-10, atol=1e-12)
