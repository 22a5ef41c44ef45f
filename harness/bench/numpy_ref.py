"""The NumPy contender: each workload's estimator written as a user would write it
(np.random.default_rng(), float64, vectorised in chunks)."""
from __future__ import annotations

import time

import numpy as np

from ..estimators.cases import Case


def numpy_trials(case: Case, rng: np.random.Generator, n: int) -> np.ndarray:
    """n trials of the case's estimator in float64 NumPy."""
    f = case.integrand.to_numpy("x")
    e = case.estimator
    if e == "uniform":
        return f(rng.random((n, case.samples))).mean(axis=1)
    if e == "stratified":
        N = case.strata
        return f((np.arange(N) + rng.random((n, N))) / N).mean(axis=1)
    if e == "importance":
        x = case.sample.to_numpy()(rng.random((n, case.samples)))
        return (f(x) / case.pdf.to_numpy()(x)).mean(axis=1)
    if e == "mis":   # balance heuristic
        pdfs = [t.pdf.to_numpy() for t in case.techniques]
        total = np.zeros(n)
        for t in case.techniques:
            x = t.sample.to_numpy()(rng.random((n, t.samples)))
            denom = sum(s.samples * p(x) for s, p in zip(case.techniques, pdfs))
            total += (f(x) / denom).sum(axis=1)
        return total
    if e == "roulette":
        P = case.survival
        xi = rng.random((n, case.samples))
        return np.where(xi < P, f(np.minimum(xi / P, 1.0)) / P, 0.0).mean(axis=1)
    raise ValueError(f"no NumPy reference for {e}")


def numpy_walks(case: Case, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n walks of the case's method in float64 NumPy, vectorised over the walks still alive:
    (estimates, steps)."""
    g = case.walk_source.to_numpy("x")
    K = case.walk_kernel.to_numpy("x", "y")
    p = case.sampling_pdf.to_numpy("x", "y")
    s = case.sampling_sample.to_numpy("x", "u")
    P = case.walk_survival.to_numpy("x") if case.walk_survival is not None else None
    x = np.full(n, case.at)
    W = np.ones(n)
    est = np.broadcast_to(g(x), (n,)).astype(np.float64).copy()
    steps = np.zeros(n, dtype=np.int64)
    live = np.arange(n)
    while live.size:
        xl = x[live]
        u = rng.random((3, live.size))
        if case.method == "next_event":
            z = case.nee_sample.to_numpy("u")(u[2])
            est[live] += K(xl, z) * g(z) / case.nee_pdf.to_numpy("x")(z)
        if case.method == "truncated":
            Pl = np.ones_like(xl)
            go = steps[live] < case.depth
        else:
            Pl = np.broadcast_to(P(xl), xl.shape)
            go = u[0] < Pl
        live, xl, Pl, u1 = live[go], xl[go], Pl[go], u[1][go]
        y = s(xl, u1)
        if case.method in ("roulette", "truncated"):
            W[live] *= K(xl, y) / (Pl * p(xl, y))
        if case.method != "next_event":
            est[live] += W[live] * g(y)
        x[live] = y
        steps[live] += 1
    return est, steps


def time_numpy(case: Case, seconds: float, chunk: int = 1 << 18) -> float:
    rng = np.random.default_rng(1)
    done, t0 = 0, time.perf_counter()
    while True:
        x = numpy_walks(case, rng, chunk)[0] if case.estimator == "walk" else numpy_trials(case, rng, chunk)
        # the same statistics our kernels accumulate: four moments, extremes, finiteness
        ok = np.isfinite(x)
        d = x[ok] - 0.5
        _ = (d.sum(), (d * d).sum(), (d ** 3).sum(), (d ** 4).sum(), d.min(), d.max(), (~ok).sum())
        done += chunk
        el = time.perf_counter() - t0
        if el >= seconds:
            return done / el
