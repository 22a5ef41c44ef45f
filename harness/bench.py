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


def time_numpy(case: Case, seconds: float, chunk: int = 1 << 18) -> float:
    rng = np.random.default_rng(1)
    done, t0 = 0, time.perf_counter()
    while True:
        x = numpy_trials(case, rng, chunk)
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
    device = Device()
    prepared = {p.case.id: p for p in prepare(["integrals"])}
    rows = []
    print(f"device: {device.info['device']}, PoCL {device.info['pocl']}; "
          f"{'quick smoke run' if quick else 'full run'}; best of 2 for the kernels")
    print(f"{'workload':30s} {'NumPy (trials/s)':>18s} {'mc-harness (trials/s)':>22s} {'ratio':>8s}")
    for name, cid in WORKLOADS.items():
        p = prepared[cid]
        np_rate = time_numpy(p.case, 0.2 if quick else 1.5)
        ours = time_kernel(device, p, (1 << 21) if quick else (1 << 25) // max(1, p.case.draws_per_trial // 4))
        ratio = ours / np_rate
        print(f"{name:30s} {np_rate / 1e6:16.1f} M {ours / 1e6:20.1f} M {ratio:7.1f}×")
        rows.append({"workload": name, "case": cid, "implementation": "numpy", "throughput": np_rate,
                     "ratio_vs_numpy": 1.0, "ratio_vs_c": None})
        rows.append({"workload": name, "case": cid, "implementation": "mc-harness", "throughput": ours,
                     "ratio_vs_numpy": ratio, "ratio_vs_c": None, "lanes": spec_for(p.case).lanes,
                     "precision": p.case.precision})
    if json_path:
        write_atomic(json_path, json.dumps({"device": device.info, "quick": quick, "results": rows}, indent=1) + "\n")
    return 0
