"""The robust separable least-squares engine on a small problem with a known answer (no table tennis)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.optim.least_squares import Options, Status, least_squares, robust_weights


@dataclasses.dataclass(frozen=True)
class Lines:
    """Block i: points y = a_i + b_i t + θ₀ t² (1-D residuals); z_i = (a_i, b_i), θ = (θ₀, θ₁) with θ₁ unused."""

    def __call__(self, z, theta, obs, t, args):
        model = z[0] + z[1] * t + theta[0] * t**2
        e = (model - obs[:, 0])[:, None]
        jac = jnp.stack([jnp.ones_like(t), t, t**2, jnp.zeros_like(t)], -1)[:, None, :]
        return e, jac


def _problem(n=5, length=20, seed=0, noise=0.01):
    rng = np.random.default_rng(seed)
    t = np.tile(np.linspace(0.0, 1.0, length), (n, 1))
    z = rng.normal(size=(n, 2))
    obs = z[:, :1] + z[:, 1:] * t + 0.7 * t**2 + rng.normal(0, noise, t.shape)
    return jnp.asarray(t), jnp.asarray(obs[..., None]), z


def test_recovers_the_shared_parameter_and_reports():
    t, obs, z = _problem()
    mask = jnp.ones(t.shape, bool)
    options = Options(loss="l2", outer=2, inner=5)
    sol = least_squares(
        Lines(), jnp.zeros((5, 2)), jnp.zeros(2), obs, mask, t, None, free=jnp.array([1.0, 0.0]), options=options
    )
    assert int(sol.result) == Status.SUCCESSFUL and int(sol.accepted) >= 1
    assert abs(float(sol.theta[0]) - 0.7) < 0.05 and float(sol.theta[1]) == 0.0
    np.testing.assert_allclose(np.asarray(sol.z), z, atol=0.05)
    assert sol.history.shape == (10,) and float(sol.grad_norm) < 1e-6
    # The reduced Hessian is the Schur complement of the dense normal matrix of the weighted problem.
    j = np.zeros((5 * 20, 5 * 2 + 2))
    for i in range(5):
        ti = np.asarray(t[i])
        j[i * 20 : (i + 1) * 20, 2 * i : 2 * i + 2] = np.stack([np.ones_like(ti), ti], -1)
        j[i * 20 : (i + 1) * 20, 10] = ti**2
    h = j.T @ j / float(sol.sigma) ** 2
    schur = h[10:, 10:] - h[10:, :10] @ np.linalg.solve(h[:10, :10], h[:10, 10:])
    assert float(sol.hessian[0, 0]) == pytest.approx(schur[0, 0], rel=1e-6)


def test_cauchy_downweights_an_outlier():
    t, obs, _ = _problem(noise=0.005)
    obs = obs.at[2, 7, 0].add(1.0)
    sol = least_squares(
        Lines(), jnp.zeros((5, 2)), jnp.zeros(2), obs, jnp.ones(t.shape, bool), t, None, free=jnp.array([1.0, 0.0])
    )
    assert float(sol.weights[2, 7]) < 0.01 and abs(float(sol.theta[0]) - 0.7) < 0.05
    w, sigma = robust_weights(jnp.array([0.0, 1.0, 100.0]), jnp.array([True, True, False]), Options())
    assert float(w[2]) == 0.0 and float(sigma) > 0
