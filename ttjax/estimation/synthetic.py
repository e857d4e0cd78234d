"""Synthetic launcher trials with known parameters, flown by ``ttjax.physics.predict.predict`` (for tests, benchmarks
and the identifiability studies of docs/estimation.md). Trials recorded from the closed-loop simulator are
``ttjax.estimation.record``."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.estimation.problem import RACKET_COLUMNS
from ttjax.params import Params

__all__ = ["simulate_trials"]


@functools.partial(jax.jit, static_argnames="dt")
def _fine_flight(pos, vel, spin, params, dt):
    from ttjax.physics.predict import predict

    return predict(pos, vel, spin, params, dt=dt, horizon=1.2, integrator="rk4")


def simulate_trials(
    n: int,
    params: Params | None = None,
    *,
    seed: int = 0,
    rate: float = 60.0,
    noise: float = 0.005,
    outliers: float = 0.03,
    duration: tuple[float, float] = (0.8, 1.0),
    racket: bool = False,
    spin_x: tuple[float, float] = (-30.0, 30.0),
):
    """Synthetic launcher trials flown by ``ttjax.physics.predict.predict`` (RK4 at rate/10 steps) with known parameters.

    Balls start near (0, −4.1, −0.7) with v ≈ (·, 4–5, 3–3.8) m/s and spin ω_x ∈ ``spin_x`` (mild, so that the bounce slides and μ_t is identifiable); each bounces
    on the robot's court. Samples at ``rate`` Hz for a duration drawn from ``duration``; Gaussian ``noise``
    (m) per coordinate and a fraction ``outliers`` of samples displaced by 0.1–0.5 m. With ``racket``, a
    racket (normal tilted at random, moving at 1.5–3 m/s) strikes each ball when it reaches y = −1.0 m after
    the bounce (durations grow by 0.2 s, at most 1.2 s; trials without 0.15 s of flight after it are redrawn); columns rx..rz (the racket centre), rvx..rvz, rnx..rnz are added per sample.

    Returns: (``ttjax.data.trials.Trials``, a dict of truths: "pos0", "vel0", "spin", "outlier" masks and noise-free "clean" positions per trial).
    """
    from ttjax.data.trials import make_trials
    from ttjax.physics.ball import racket_contact

    params = Params() if params is None else params
    rng = np.random.default_rng(seed)
    sub = 10
    dt = 1.0 / (rate * sub)
    times, positions, extras, truth = [], [], [], {"pos0": [], "vel0": [], "spin": [], "outlier": [], "clean": []}
    for _attempt in range(20):
        if len(times) >= n:
            break
        m = 8 * n
        x = rng.uniform(-0.3, 0.3, m)
        p0 = np.stack([x, np.full(m, -4.1), np.full(m, -0.7)], 1) + rng.normal(0, 0.02, (m, 3))
        v0 = np.stack([-0.8 * x + rng.normal(0, 0.2, m), rng.uniform(4.0, 5.0, m), rng.uniform(3.0, 3.8, m)], 1)
        w = np.stack([rng.uniform(*spin_x, m), rng.normal(0, 20, m), rng.normal(0, 20, m)], 1)
        pred = _fine_flight(jnp.asarray(p0), jnp.asarray(v0), jnp.asarray(w), params, dt)
        good = np.asarray(pred.bounced) & (np.asarray(pred.table.pos)[:, 1] > params.table.y_net)
        good &= np.asarray(pred.bounces) == 1
        path = np.asarray(pred.pos)
        vel = np.asarray(pred.vel)
        extend = 0.2 if racket else 0.0  # a strike needs flight after it
        steps_all = np.round(np.minimum(rng.uniform(*duration, m) + extend, 1.2) * rate).astype(int) * sub
        if racket:
            fine_t = np.arange(path.shape[1]) * dt
            after = (fine_t[None] > np.asarray(pred.table.time)[:, None]) & (path[:, :, 1] > -1.0)
            kc_all = np.where(after.any(1), np.argmax(after, 1), path.shape[1] - 1)
            good &= after.any(1) & (kc_all * dt < steps_all * dt - 0.15)
            nrm_all = np.stack([rng.uniform(-0.6, 0.6, m), -np.ones(m), rng.uniform(0.3, 1.0, m)], 1)
            nrm_all /= np.linalg.norm(nrm_all, axis=1, keepdims=True)
            rv_all = np.stack([rng.uniform(-1, 1, m), -rng.uniform(1.5, 3.0, m), rng.uniform(0.0, 1.5, m)], 1)
            rows = np.arange(m)
            bc, vc = path[rows, kc_all], vel[rows, kc_all]
            out = racket_contact(
                jnp.asarray(vc), jnp.asarray(w), jnp.asarray(rv_all), jnp.asarray(nrm_all), params.ball
            )
            rest = np.asarray(_fine_flight(jnp.asarray(bc), out, jnp.asarray(w), params, dt).pos)
            u_all = rng.normal(0, 0.02, (m, 3))
        for i in np.flatnonzero(good):
            if len(times) == n:
                break
            steps = int(steps_all[i])
            xs, ex = path[i, : steps + 1 : sub].copy(), {}
            if racket:
                kc, nrm, rv, u = int(kc_all[i]), nrm_all[i], rv_all[i], u_all[i]
                tc = kc * dt
                full = np.concatenate([path[i, :kc], rest[i]])[: steps + 1]
                xs = full[::sub].copy()
                rc = path[i, kc] - params.ball.ball_radius * nrm + (u - (u @ nrm) * nrm)
                tk = np.arange(len(xs)) / rate
                rp = rc + np.outer(tk - tc, rv)
                ex = {c: rp[:, j] for j, c in enumerate(RACKET_COLUMNS[:3])}
                ex |= {c: np.full(len(tk), rv[j]) for j, c in enumerate(RACKET_COLUMNS[3:6])}
                ex |= {c: np.full(len(tk), nrm[j]) for j, c in enumerate(RACKET_COLUMNS[6:])}
            k = len(xs)
            obs = xs + rng.normal(0, noise, xs.shape)
            bad = rng.random(k) < outliers
            bad[0] = False
            d = rng.normal(size=(k, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            obs[bad] += d[bad] * rng.uniform(0.1, 0.5, (int(bad.sum()), 1))
            times.append(np.arange(k) / rate)
            positions.append(obs)
            extras.append(ex)
            truth["pos0"].append(p0[i])
            truth["vel0"].append(v0[i])
            truth["spin"].append(w[i])
            truth["outlier"].append(bad)
            truth["clean"].append(xs)
    if len(times) < n:
        raise RuntimeError("simulate_trials: could not draw enough trials for these settings (longer duration?)")
    trials = make_trials(times, positions, extra=extras if racket else None, source="<synthetic>")
    return trials, truth
