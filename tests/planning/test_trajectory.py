"""Tests of ttjax.planning.trajectory, limits and quintic: boundary conditions, cost, extrema, limits, gradients,
batching, quintic stages."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from ttjax.params import WAMParams
from ttjax.planning import limits as lim
from ttjax.planning import quintic as qu
from ttjax.planning import trajectory as tr

N = 7


def random_state(seed: int, batch: tuple[int, ...] = ()):
    rng = np.random.default_rng(seed)
    q0, qf = rng.uniform(-1.5, 1.5, (2, *batch, N))
    qd0, qdf = rng.uniform(-3.0, 3.0, (2, *batch, N))
    T = rng.uniform(0.2, 1.2, batch)
    return q0, qd0, qf, qdf, T


def assert_derivatives_match_fd(
    f, x, order: int = 2, modes=("rev",), h: float = 1e-6, rtol: float = 1e-6, atol: float = 1e-6
):
    """Jacobians of f: R^n → R^m (forward and/or reverse mode) and, if order = 2, its Hessian against
    central differences."""
    x = jnp.asarray(x)
    f_jit, jac_rev = jax.jit(f), jax.jit(jax.jacrev(f))
    steps = h * np.eye(x.size)
    fd = np.stack([(f_jit(x + e) - f_jit(x - e)) / (2 * h) for e in steps], axis=-1)
    for mode in modes:
        jac = jax.jit(jax.jacfwd(f)) if mode == "fwd" else jac_rev
        np.testing.assert_allclose(jac(x), fd, rtol=rtol, atol=atol, err_msg=mode)
    if order == 2:
        hess = jax.jit(jax.jacfwd(jax.jacrev(f)))(x)
        fd2 = np.stack([(jac_rev(x + e) - jac_rev(x - e)) / (2 * h) for e in steps], axis=-1)
        np.testing.assert_allclose(hess, fd2, rtol=10 * rtol, atol=10 * atol)
        np.testing.assert_allclose(hess, np.swapaxes(hess, -1, -2), rtol=1e-10, atol=1e-10)


def pack(qf, qdf, T):
    return jnp.concatenate([jnp.asarray(qf), jnp.asarray(qdf), jnp.atleast_1d(T)])


# Cubics ---------------------------------------------------------------------------------------------


def test_cubic_boundary_conditions():
    q0, qd0, qf, qdf, T = random_state(0, (5,))
    c = tr.cubic(q0, qd0, qf, qdf, T)
    q, qd, _ = tr.evaluate(c, 0.0)
    np.testing.assert_allclose(q, q0, atol=1e-14)
    np.testing.assert_allclose(qd, qd0, atol=1e-14)
    q, qd, _ = tr.evaluate(c, T)
    np.testing.assert_allclose(q, qf, atol=1e-12)
    np.testing.assert_allclose(qd, qdf, atol=1e-12)


def test_cubic_matches_k18_coefficients():
    q0, qd0, qf, qdf, T = random_state(1)
    c = tr.cubic(q0, qd0, qf, qdf, T)
    np.testing.assert_allclose(c.a3, 2 * (q0 - qf) / T**3 + (qd0 + qdf) / T**2, rtol=1e-13)
    np.testing.assert_allclose(c.a2, 3 * (qf - q0) / T**2 - (qdf + 2 * qd0) / T, rtol=1e-13)


def test_evaluate_derivatives_consistent():
    c = tr.cubic(*random_state(2))
    t = jnp.asarray(0.3)
    q, qd, qdd = tr.evaluate(c, t)
    np.testing.assert_allclose(jax.jacfwd(lambda s: tr.evaluate(c, s)[0])(t), qd, rtol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(lambda s: tr.evaluate(c, s)[1])(t), qdd, rtol=1e-12)


def test_evaluate_broadcasts_over_time():
    c = tr.cubic(*random_state(3, (4,)))
    ts = jnp.linspace(0.0, 0.5, 11)
    q, _, _ = tr.evaluate(c, ts[:, None])
    assert q.shape == (11, 4, N)
    for i, t in enumerate(ts):
        np.testing.assert_allclose(q[i], tr.evaluate(c, jnp.full(4, t))[0], rtol=1e-14)


def test_strike_and_return():
    q0, qd0, qf, qdf, T = random_state(4)
    q_rest = np.linspace(-0.5, 0.5, N)
    strike, ret = tr.strike_and_return(q0, qd0, qf, qdf, T, q_rest=q_rest, T_rest=0.8)
    q, qd, _ = tr.evaluate(ret, 0.0)
    np.testing.assert_allclose(q, qf, atol=1e-13)
    np.testing.assert_allclose(qd, qdf, atol=1e-13)
    q, qd, _ = tr.evaluate(ret, 0.8)
    np.testing.assert_allclose(q, q_rest, atol=1e-12)
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    # Default rest posture: back to the start.
    _, ret0 = tr.strike_and_return(q0, qd0, qf, qdf, T)
    np.testing.assert_allclose(tr.evaluate(ret0, 1.0)[0], q0, atol=1e-12)
    assert float(ret0.T) == 1.0


def test_evaluate_strike_and_return_piecewise():
    q0, qd0, qf, qdf, T = random_state(5)
    strike, ret = tr.strike_and_return(q0, qd0, qf, qdf, T, T_rest=0.6)
    for t, (seg, s) in {0.5 * T: (strike, 0.5 * T), T + 0.3: (ret, 0.3)}.items():
        for a, b in zip(tr.evaluate_strike_and_return(strike, ret, t), tr.evaluate(seg, s), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13)
    # Continuous in position and velocity across the hit.
    before = tr.evaluate_strike_and_return(strike, ret, T - 1e-9)
    after = tr.evaluate_strike_and_return(strike, ret, T + 1e-9)
    np.testing.assert_allclose(before[0], after[0], atol=1e-7)
    np.testing.assert_allclose(before[1], after[1], atol=1e-6)
    # Holds the rest posture at rest afterwards.
    q, qd, qdd = tr.evaluate_strike_and_return(strike, ret, jnp.array([T + 0.6 + 1e-6, T + 5.0]))
    np.testing.assert_allclose(q, np.broadcast_to(q0, (2, N)), atol=1e-9)
    assert np.all(qd == 0.0) and np.all(qdd == 0.0)
    # Before the start: the start state.
    np.testing.assert_allclose(tr.evaluate_strike_and_return(strike, ret, -1.0)[0], q0, atol=1e-14)


# Cost ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cost_equals_quadrature(seed):
    q0, qd0, qf, qdf, T = random_state(seed)
    R = np.random.default_rng(seed + 10).uniform(0.5, 2.0, N)
    c = tr.cubic(q0, qd0, qf, qdf, T)
    ts = np.linspace(0.0, T, 4001)
    qdd = np.asarray(tr.evaluate(c, ts)[2])
    integrand = np.einsum("ti,i,ti->t", qdd, R, qdd)
    expected = scipy.integrate.simpson(integrand, x=ts)
    np.testing.assert_allclose(tr.cost(c, R), expected, rtol=1e-12)
    # [K18] (29) prints a quarter of the integral.
    paper = np.sum(R * (3 * T**3 * c.a3**2 + 3 * T**2 * c.a3 * c.a2 + T * c.a2**2))
    np.testing.assert_allclose(tr.cost(c, R), 4 * paper, rtol=1e-13)


def test_cost_gradient_matches_finite_differences():
    q0, qd0, qf, qdf, T = random_state(6)

    def f(x):
        return tr.cost(tr.cubic(q0, qd0, x[:N], x[N : 2 * N], x[-1]))

    assert_derivatives_match_fd(f, pack(qf, qdf, T), modes=("fwd", "rev"))


def test_cost_zero_for_rest_to_rest_same_posture():
    q = np.linspace(-1, 1, N)
    c = tr.cubic(q, np.zeros(N), q, np.zeros(N), 0.5)
    assert float(tr.cost(c)) == 0.0
    g = jax.grad(lambda x: tr.cost(tr.cubic(q, jnp.zeros(N), x, jnp.zeros(N), 0.5)))(jnp.asarray(q))
    np.testing.assert_allclose(g, 0.0, atol=1e-12)


# Extrema -------------------------------------------------------------------------------------------


def dense_extremes(c: tr.Cubic):
    """Extremes of q and |q̇| of an unbatched cubic by a fine grid plus bounded local refinement."""
    T = float(c.T)
    ts = np.linspace(0.0, T, 2001)
    h = ts[1] - ts[0]
    out = {k: np.empty(N) for k in ("q_min", "q_max", "qd_max")}
    coeffs = [np.asarray(v) for v in (c.a3, c.a2, c.a1, c.a0)]
    for j in range(N):
        a3, a2, a1, a0 = (v[j] for v in coeffs)
        pos = np.polynomial.Polynomial([a0, a1, a2, a3])
        vel = pos.deriv()
        fns = {"q_min": pos, "q_max": lambda t, p=pos: -p(t), "qd_max": lambda t, v=vel: -abs(v(t))}
        for key, fn in fns.items():
            vals = fn(ts)
            i = int(np.argmin(vals))
            lo, hi = max(0.0, ts[i] - h), min(T, ts[i] + h)
            res = scipy.optimize.minimize_scalar(fn, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13})
            best = min(vals[i], res.fun, fn(0.0), fn(T))
            out[key][j] = best if key == "q_min" else -best
    return out


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-2.0, 2.0), min_size=4 * N, max_size=4 * N),
    st.floats(0.05, 1.5),
)
def test_extrema_match_dense_search(values, T):
    v = np.asarray(values).reshape(4, N) * np.array([[1.0], [4.0], [1.0], [4.0]])
    c = tr.cubic(v[0], v[1], v[2], v[3], T)
    e = lim.extrema(c)
    ref = dense_extremes(c)
    scale = 1.0 + np.abs(np.stack([ref["q_min"], ref["q_max"]])).max()
    np.testing.assert_allclose(e.q_min, ref["q_min"], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(e.q_max, ref["q_max"], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(e.qd_max, ref["qd_max"], rtol=1e-9, atol=1e-9)
    _, _, qdd = tr.evaluate(c, np.array([0.0, T]))
    np.testing.assert_allclose(e.qdd_max, np.abs(qdd).max(0), rtol=1e-12)
    # Every extreme is attained: never outside what the trajectory reaches.
    assert np.all(np.asarray(e.q_min) <= np.asarray(e.q_max))


def test_extrema_of_monotone_and_linear_cases():
    # a3 = 0: q̇ is linear, its root −a1/(2a2) is the only candidate.
    T = 0.8
    q0, qd0, qdf = np.zeros(N), np.full(N, 2.0), np.full(N, -2.0)
    qf = q0 + T * (qd0 + qdf) / 2
    c = tr.cubic(q0, qd0, qf, qdf, T)
    np.testing.assert_allclose(c.a3, 0.0, atol=1e-14)
    e = lim.extrema(c)
    t_star = -c.a1 / (2 * c.a2)
    np.testing.assert_allclose(e.q_max, tr.evaluate(c, 0.4)[0], rtol=1e-12)
    np.testing.assert_allclose(t_star, 0.4, rtol=1e-12)
    # Straight line (constant velocity): extremes at the endpoints.
    c = tr.cubic(np.zeros(N), np.ones(N), np.full(N, 0.5), np.ones(N), 0.5)
    e = lim.extrema(c)
    np.testing.assert_allclose(e.q_max, 0.5, rtol=1e-12)
    np.testing.assert_allclose(e.qd_max, 1.0, rtol=1e-12)


def _sum_extrema(x, fixed):
    q0, qd0, T = fixed
    qf, qdf = x[:N], x[N:]
    e = lim.extrema(tr.cubic(q0, qd0, qf, qdf, T))
    return sum(jnp.sum(v) for v in e)


@pytest.mark.parametrize(
    "case",
    [
        "a3_zero",  # cubic term vanishes
        "same_posture",  # qf = q0, zero velocities: all coefficients zero
        "no_real_root",  # q̇ never zero: discriminant < 0
        "double_root",  # discriminant exactly zero
    ],
)
def test_no_nan_gradients_in_degenerate_cases(case):
    T = 0.5
    q0 = np.linspace(-1.0, 1.0, N)
    if case == "a3_zero":
        qd0, qdf = np.full(N, 1.0), np.full(N, -3.0)
        qf = q0 + T * (qd0 + qdf) / 2
    elif case == "same_posture":
        qd0 = qdf = np.zeros(N)
        qf = q0
    elif case == "no_real_root":
        qd0, qdf = np.full(N, 2.0), np.full(N, 2.0)
        qf = q0 + 2.0 * T
    else:  # q̇(t) = 3 (t − T/2)²: a3 = 1, qd0 = qdf = 3T²/4, qf − q0 = T³/4
        qd0 = qdf = np.full(N, 3 * T**2 / 4)
        qf = q0 + T**3 / 4
    x = jnp.concatenate([jnp.asarray(qf), jnp.asarray(qdf)])
    fixed = (jnp.asarray(q0), jnp.asarray(qd0), jnp.asarray(T))
    for out in _degenerate_derivatives(x, fixed):
        assert np.all(np.isfinite(out))


@jax.jit
def _degenerate_derivatives(x, fixed):
    def viol(x):
        c = tr.cubic(fixed[0], fixed[1], x[:N], x[N:], fixed[2])
        return sum(jnp.sum(v) for v in lim.limit_violations(c, WAMParams()))

    return (
        jax.grad(_sum_extrema)(x, fixed),
        jax.hessian(_sum_extrema)(x, fixed),
        jax.grad(viol)(x),
        jax.hessian(viol)(x),
    )


def test_extrema_gradients_match_finite_differences():
    # A generic strike whose maxima lie strictly inside the segment (no ties between candidates).
    q0, qd0, qf, qdf, T = random_state(7)
    c = tr.cubic(q0, qd0, qf, qdf, T)
    t1, ok1, t2, ok2 = lim.interior_roots(3 * c.a3, 2 * c.a2, c.a1, c.T)
    assert np.any(ok1 | ok2), "fixture should have interior extrema"

    def f(x):
        e = lim.extrema(tr.cubic(q0, qd0, x[:N], x[N : 2 * N], x[-1]))
        return jnp.concatenate(tuple(e))

    # Reverse mode here; the Hessian (forward over reverse) exercises the forward rule as well.
    assert_derivatives_match_fd(f, pack(qf, qdf, T), modes=("rev",), rtol=1e-5, atol=1e-5)


def test_limit_violations():
    wam = WAMParams()
    q_max = np.asarray(wam.q_max)
    # Rest to rest inside the limits: no violation.
    c = tr.cubic(np.zeros(N), np.zeros(N), 0.5 * q_max, np.zeros(N), 1.0)
    assert all(np.all(np.asarray(v) == 0.0) for v in lim.limit_violations(c, wam))
    margins = lim.limit_margins(c, wam)
    assert all(np.all(np.asarray(m) < 0.0) for m in margins)
    # Overshoot: arrive at 0.9 q_max moving down, so the peak exceeds q_max before T; and a fast version.
    qf = 0.9 * q_max
    for T, kinds in ((0.8, ("q_upper",)), (0.25, ("qd", "qdd"))):
        c = tr.cubic(np.zeros(N), np.zeros(N), qf, np.full(N, -5.0), T)
        ts = np.linspace(0.0, T, 20001)
        q, qd, qdd = (np.asarray(v) for v in tr.evaluate(c, ts))
        v = lim.limit_violations(c, wam)
        np.testing.assert_allclose(v.q_upper, np.maximum(q.max(0) - q_max, 0.0), atol=1e-8)
        np.testing.assert_allclose(v.q_lower, np.maximum(np.asarray(wam.q_min) - q.min(0), 0.0), atol=1e-8)
        np.testing.assert_allclose(v.qd, np.maximum(np.abs(qd).max(0) - np.asarray(wam.qd_max), 0.0), atol=1e-6)
        np.testing.assert_allclose(v.qdd, np.maximum(np.abs(qdd).max(0) - np.asarray(wam.qdd_max), 0.0), atol=1e-9)
        for kind in kinds:
            assert np.any(np.asarray(getattr(v, kind)) > 0.0), kind


def test_closed_form_limit_check_is_the_sampled_check_at_every_instant():
    # Cubics from rest-like starts to hitting states near and beyond the limits: the closed-form check
    # (extrema 38–40) fails wherever 100 samples fail, and agrees with 4001 samples (a dense check) except
    # within the dense grid's resolution of the threshold; non-finite coefficients fail.
    wam = WAMParams()
    rng = np.random.default_rng(3)
    n = 200
    lo, hi = np.asarray(wam.q_min), np.asarray(wam.q_max)
    q0, qf = (rng.uniform(0.8 * lo, 0.8 * hi, (n, N)) for _ in range(2))
    qd0, qdf = rng.uniform(-1.0, 1.0, (2, n, N)) * np.asarray(wam.qd_max) * rng.uniform(0.2, 1.2, (2, n, 1))
    T = rng.uniform(0.15, 1.2, n)
    c = tr.cubic(q0, qd0, qf, qdf, T)
    closed = np.asarray(jax.jit(lambda c: lim.extrema_within_limits(c, wam, 1e-3))(c))
    sampled = np.asarray(jax.jit(jax.vmap(lambda c: lim.cubic_within_limits(c, wam, 100, 1e-3)))(c))
    assert 0.1 < closed.mean() < 0.9  # both outcomes are exercised
    assert not np.any(closed & ~sampled)  # whatever the samples catch, the extrema catch
    u = np.linspace(0.0, 1.0, 4001)
    q, qd, qdd = (np.asarray(v) for v in tr.evaluate(c, u[:, None] * T))
    tol, qd_max, qdd_max = 1e-3, np.asarray(wam.qd_max), np.asarray(wam.qdd_max)
    margin = np.stack(  # ≤ 0 inside: rad for positions, fractions of the limits for speeds and accelerations
        [lo - tol - q, q - hi - tol, np.abs(qd) / qd_max - (1 + tol), np.abs(qdd) / qdd_max - (1 + tol)]
    ).max(axis=(0, 1, 3))  # (n,): the worst over kinds, time and joints
    clear = np.abs(margin) > 1e-4  # not at the threshold to within the dense grid's resolution
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(closed[clear], (margin <= 0)[clear])
    bad = tr.Cubic(*(jnp.asarray(a) for a in (c.a3[0], c.a2[0], c.a1[0] * np.nan, c.a0[0])), jnp.asarray(T[0]))
    assert not bool(lim.extrema_within_limits(bad, wam))


def test_limit_violation_gradients_match_finite_differences():
    wam = WAMParams()
    q0, qd0 = np.zeros(N), np.zeros(N)
    qf, qdf = 0.8 * np.asarray(wam.q_max), np.linspace(-6.0, 6.0, N) + 0.1

    def f(x):
        return jnp.concatenate(tuple(lim.limit_violations(tr.cubic(q0, qd0, x[:N], x[N : 2 * N], x[-1]), wam)))

    x = pack(qf, qdf, 0.3)
    assert float(jnp.sum(f(x))) > 0.0
    assert_derivatives_match_fd(f, x, order=1, modes=("rev",), rtol=1e-5, atol=1e-5)


def test_vmap_equals_loop():
    q0, qd0, qf, qdf, T = random_state(8, (6,))
    wam = WAMParams()

    def one(q0, qd0, qf, qdf, T):
        strike, ret = tr.strike_and_return(q0, qd0, qf, qdf, T)
        return tr.cost(strike), lim.extrema(strike), lim.limit_margins(ret, wam)

    batched = jax.jit(jax.vmap(one))(q0, qd0, qf, qdf, T)
    one_jit = jax.jit(one)
    for i in range(6):
        looped = one_jit(q0[i], qd0[i], qf[i], qdf[i], T[i])
        for a, b in zip(jax.tree.leaves(looped), jax.tree.leaves(batched), strict=True):
            np.testing.assert_allclose(b[i], a, rtol=1e-13, atol=1e-13)
    # The functions also batch natively, without vmap.
    native = one_jit(q0, qd0, qf, qdf, T)
    for a, b in zip(jax.tree.leaves(native), jax.tree.leaves(batched), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


# Quintics ------------------------------------------------------------------------------------------


def test_quintic_boundary_conditions():
    rng = np.random.default_rng(9)
    s0, s1 = rng.normal(size=(2, 3, 4, N))
    T = rng.uniform(0.1, 1.0, 4)
    p = qu.quintic(*s0, *s1, T)
    for tau, s in ((0.0, s0), (T, s1)):
        for got, want in zip(qu.evaluate_quintic(p, tau), s, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_quintic_solves_m11_linear_system():
    """Same polynomial as M(t_i, t_f) α = b in absolute time ([M11] eqs. 7–9)."""
    rng = np.random.default_rng(10)
    (q0, qd0, qdd0), (q1, qd1, qdd1) = rng.normal(size=(2, 3))
    ti, tf = 0.3, 0.9

    def rows(t):
        return [
            [1, t, t**2, t**3, t**4, t**5],
            [0, 1, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4],
            [0, 0, 2, 6 * t, 12 * t**2, 20 * t**3],
        ]

    M = np.array(rows(ti) + rows(tf))
    alpha = np.linalg.solve(M, [q0, qd0, qdd0, q1, qd1, qdd1])
    p = qu.quintic(*(np.array([v]) for v in (q0, qd0, qdd0, q1, qd1, qdd1)), tf - ti)
    t = np.linspace(ti, tf, 7)
    absolute = np.polynomial.polynomial.polyval(t, alpha)
    np.testing.assert_allclose(qu.evaluate_quintic(p, t - ti)[0][:, 0], absolute, rtol=1e-10)


def test_quintic_chain_is_continuous_and_clamped():
    rng = np.random.default_rng(11)
    q, qd, qdd = rng.normal(size=(3, 4, N))
    times = np.array([0.0, 0.4, 0.9, 1.2])
    chain = qu.quintic_chain(q, qd, qdd, times)
    evaluate_chain = jax.jit(qu.evaluate_chain)
    for k, t in enumerate(times):
        for got, want in zip(evaluate_chain(chain, t), (q[k], qd[k], qdd[k]), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        left = evaluate_chain(chain, t - 1e-10)
        right = evaluate_chain(chain, t + 1e-10)
        for a, b in zip(left, right, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-5)
    for got, want in zip(evaluate_chain(chain, 2.0), (q[-1], qd[-1], qdd[-1]), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    # Vectorised over time.
    ts = np.linspace(-0.1, 1.3, 9)
    q_all = qu.evaluate_chain(chain, ts)[0]
    assert q_all.shape == (9, N)
    np.testing.assert_allclose(q_all[4], evaluate_chain(chain, ts[4])[0], rtol=1e-14)


def test_quintic_chain_single_stage():
    rng = np.random.default_rng(12)
    q, qd, qdd = rng.normal(size=(3, 2, N))
    chain = qu.quintic_chain(q, qd, qdd, np.array([0.0, 0.4]))
    np.testing.assert_allclose(qu.evaluate_chain(chain, 0.4)[0], q[1], rtol=1e-10, atol=1e-12)
