"""Throughput of our kernels against NumPy written as a user would write it
(np.random.default_rng(), float64, vectorised in chunks), measured in the same run.

Absolute numbers on a shared machine are noise; the ratio is the result."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .cases import Case
from .kernels import Device, spec_for
from .results import write_atomic
from .run import run_case
from .session import prepare

# workload name -> case of the integrals suite
WORKLOADS = {
    "secondary estimate (N=16)": "secondary-smooth-16",
    "primary estimate": "uniform-smooth",
    "stratified (16 strata)": "stratified-smooth-16",
    "importance sampling": "importance-linear-smooth",
    "MIS balance, 2 techniques": "mis-balance",
    "roulette, P = 0.5": "roulette-half",
    "roulette walk, constant kernel 0.9": "walk-const-0.9-roulette",
    "next-event walk, separable kernel": "walk-separable-next-event",
}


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


def time_kernel(device: Device, p, trials: int) -> float:
    run_case(device, p.case, p.truth, 1 << 18, 1)          # build and warm up outside the timing
    best = 0.0
    for rep in range(2):
        best = max(best, run_case(device, p.case, p.truth, trials, 2 + rep).trials_per_second)
    return best


def main(quick: bool = False, json_path: Path | None = None) -> int:
    from . import cref
    device = Device()
    prepared = {p.case.id: p for p in prepare(["integrals", "walks"])}
    rows = []
    print(f"device: {device.info['device']}, PoCL {device.info['pocl']}; "
          f"{'quick smoke run' if quick else 'full run'}; best of 2 for the kernels and C")
    print(f"{'workload':36s} {'NumPy':>10s} {'C (ceiling)':>12s} {'mc-harness':>11s} {'vs NumPy':>9s} {'vs C':>6s}")
    for name, cid in WORKLOADS.items():
        p = prepared[cid]
        np_rate = time_numpy(p.case, 0.2 if quick else 1.5)
        trials = (1 << 21) if quick else (1 << 25) // max(1, p.case.draws_per_trial // 4)
        ours = time_kernel(device, p, trials)
        c = cref.run(p.case, trials, 2, p.truth.mean)
        c_rate = c[0] if c else None
        vs_c = ours / c_rate if c_rate else None
        print(f"{name:36s} {np_rate / 1e6:8.1f} M {(f'{c_rate / 1e6:10.1f} M') if c_rate else '         —':>12s} "
              f"{ours / 1e6:9.1f} M {ours / np_rate:8.1f}× {(f'{vs_c:5.2f}×') if vs_c else '    —':>6s}")
        rows.append({"workload": name, "case": cid, "implementation": "numpy", "throughput": np_rate,
                     "ratio_vs_numpy": 1.0, "ratio_vs_c": np_rate / c_rate if c_rate else None})
        if c_rate:
            rows.append({"workload": name, "case": cid, "implementation": "c", "throughput": c_rate,
                         "ratio_vs_numpy": c_rate / np_rate, "ratio_vs_c": 1.0, "flags": " ".join(cref.CFLAGS),
                         "mean": c[1]})
        rows.append({"workload": name, "case": cid, "implementation": "mc-harness", "throughput": ours,
                     "ratio_vs_numpy": ours / np_rate, "ratio_vs_c": vs_c, "lanes": spec_for(p.case).lanes,
                     "precision": p.case.precision})
    if json_path:
        write_atomic(json_path, json.dumps({"device": device.info, "quick": quick, "results": rows}, indent=1) + "\n")
    return 0
