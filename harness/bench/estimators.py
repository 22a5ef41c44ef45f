"""The integrals and walks in the benchmark: throughput of our kernels against NumPy written as
a user would write it (numpy_ref) and against the plain C ceiling (cref), measured in the same
run; the native-maths cost; how cost scales with trials, samples, walk length and suite size.

Absolute numbers on a shared machine are noise; the ratio is the result."""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..core.device import Device
from ..estimators.cases import Case
from ..estimators.kernel import spec_for
from ..estimators.records import CaseRun
from ..estimators.run import run_case
from . import cref
from .numpy_ref import time_numpy

# workload name -> case of the integrals suite
WORKLOADS = {
    "secondary estimate (N=16)": "secondary-smooth-16",
    "primary estimate": "uniform-smooth",
    "stratified (16 strata)": "stratified-smooth-16",
    "importance sampling": "importance-linear-smooth",
    "MIS balance, 2 techniques": "mis-balance",
    "roulette, P = 0.5": "roulette-half",
    "roulette walk, constant kernel 0.9": "walk-const-0.9-roulette",
    "roulette walk, K = 0.9, source x": "walk-const-0.9-roulette-source-x",
    "collision walk, K = 0.9, source x": "walk-const-0.9-collision-source-x",
    "roulette walk, separable (source, survival, pdf of x)": "walk-separable-roulette",
    "collision walk, separable (source, survival, pdf of x)": "walk-separable-collision",
    "next-event walk, separable kernel": "walk-separable-next-event",
}



def _best(runs: list[CaseRun]) -> tuple[float, float, CaseRun]:
    """(best trials per second, best trials per CPU second, the first run)."""
    return max(r.trials_per_second for r in runs), max(r.trials_per_cpu_second for r in runs), runs[0]


def time_kernel(device: Device, p, trials: int, rounds: int = 2) -> tuple[float, float, CaseRun]:
    """Best of `rounds`: (trials per second, trials per CPU second, the run of seed 2)."""
    run_case(device, p.case, p.truth, 1 << 18, 1)          # build and warm up outside the timing
    return _best([run_case(device, p.case, p.truth, trials, 2 + rep) for rep in range(rounds)])


ROUNDS = {False: 5, True: 2}     # full, quick: rounds of the kernel and the C program, alternating


def time_against_c(device: Device, p, trials: int, rounds: int):
    """The kernel and its C ceiling in alternating rounds, best of each, so that a slow spell of
    the shared machine hits both: (ours per second, ours per CPU second, the run of seed 2,
    C per second, C per CPU second, C's mean), C's three None where there is no C program."""
    run_case(device, p.case, p.truth, 1 << 18, 1)          # build and warm up outside the timing
    runs, refs = [], []
    with cref.Reference(p.case) as ref:
        for r in range(rounds):
            runs.append(run_case(device, p.case, p.truth, trials, 2 + r))
            m = ref.measure(trials, 2, p.truth.mean, reps=cref.reps_for(trials))
            if m:
                refs.append(m)
    c = (max(m["rate"] for m in refs), max(m["rate_cpu"] for m in refs), refs[0]["mean"]) if refs else (None,) * 3
    return (*_best(runs), *c)


_MATH_CALLS = ("mch_sin(", "mch_cos(", "mch_tan(", "mch_exp(", "mch_log(", "mch_sqrt(")


def native_cost(device: Device, p, accurate: CaseRun, rounds: int) -> dict | None:
    """math = "native" on the same trials: its speed against accurate maths in alternating rounds
    (best of each, so that a slow spell of the machine hits both), and what it moves the mean by
    (the same uniforms, so the whole shift is the maths), in standard errors at these trials."""
    if p.case.precision != "float" or not any(c in accurate.spec.source for c in _MATH_CALLS):
        return None
    trials = accurate.trials
    native_case = replace(p.case, math="native")
    run_case(device, native_case, p.truth, 1 << 18, 1)     # build and warm up outside the timing
    acc_rate, nat_rate, native = 0.0, 0.0, None
    for r in range(rounds):
        acc_rate = max(acc_rate, run_case(device, p.case, p.truth, trials, 2 + r).trials_per_second)
        run = run_case(device, native_case, p.truth, trials, 2 + r)
        nat_rate, native = max(nat_rate, run.trials_per_second), native or run    # the run of seed 2
    acc, nat = accurate.chunks.total(), native.chunks.total()
    mean, shift = float(acc.mean[0]), float(nat.mean[0] - acc.mean[0])
    se = math.sqrt(acc.variance / trials)
    return {"throughput": nat_rate, "speedup": nat_rate / acc_rate, "mean_shift": shift,
            "relative_shift": shift / abs(mean) if mean else None, "shift_in_se": shift / se if se else None,
            "trials": trials}


def workloads(device: Device, prepared: dict, quick: bool) -> list[dict]:
    rows = []
    print(f"{'workload':36s} {'NumPy':>10s} {'C (ceiling)':>12s} {'mc-harness':>11s} {'vs NumPy':>9s} {'vs C':>6s}"
          f" {'per CPU-s':>9s}  {'native math':>12s}")
    for name, cid in WORKLOADS.items():
        p = prepared[cid]
        np_rate = time_numpy(p.case, 0.2 if quick else 1.5)
        trials = (1 << 21) if quick else (1 << 25) // max(1, p.case.draws_per_trial // 4)
        ours, ours_cpu, first, c_rate, c_cpu, c_mean = time_against_c(device, p, trials, ROUNDS[quick])
        vs_c = ours / c_rate if c_rate else None
        vs_c_cpu = ours_cpu / c_cpu if c_cpu else None
        nat = native_cost(device, p, first, ROUNDS[quick])
        print(f"{name:36s} {np_rate / 1e6:8.1f} M {(f'{c_rate / 1e6:10.1f} M') if c_rate else '         —':>12s} "
              f"{ours / 1e6:9.1f} M {ours / np_rate:8.1f}× {(f'{vs_c:5.2f}×') if vs_c else '    —':>6s}"
              f" {(f'{vs_c_cpu:5.2f}×') if vs_c_cpu else '    —':>9s}"
              + (f"  {nat['speedup']:4.2f}× ({nat['shift_in_se']:+.2f} s.e.)" if nat else ""))
        rows.append({"workload": name, "case": cid, "implementation": "numpy", "throughput": np_rate,
                     "ratio_vs_numpy": 1.0, "ratio_vs_c": np_rate / c_rate if c_rate else None})
        if c_rate:
            rows.append({"workload": name, "case": cid, "implementation": "c", "throughput": c_rate,
                         "throughput_per_cpu_second": c_cpu, "ratio_vs_numpy": c_rate / np_rate, "ratio_vs_c": 1.0,
                         "flags": " ".join(cref.CFLAGS), "mean": c_mean})
        spec = first.spec
        rows.append({"workload": name, "case": cid, "implementation": "mc-harness", "throughput": ours,
                     "throughput_per_cpu_second": ours_cpu, "ratio_vs_c_per_cpu_second": vs_c_cpu,
                     "ratio_vs_numpy": ours / np_rate, "ratio_vs_c": vs_c, "lanes": spec.lanes,
                     "kernel_path": spec.path, "precision": p.case.precision, "native_math": nat,
                     **({"walk_moments": device.walk_moments(spec)} if p.case.estimator == "walk" else {})})
    return rows


def constant_walk(case: Case, k: float) -> Case:
    """The case's walk on the constant kernel k with survival k: k / (1 - k) steps on average."""
    from ..estimators.expr import parse
    return replace(case, id=f"{case.id}-K{k:g}", walk_kernel=parse(repr(k), ("x", "y")),
                   walk_survival=parse(repr(k), ("x",)), mean=None, variance=None)


def scaling(device: Device, prepared: dict, suite: list, quick: bool) -> dict:
    """How cost grows: with trials (it must be linear), samples per trial, walk length
    (near-critical kernels), and the number of cases in a suite (builds amortised)."""
    from ..estimators.truth import derive
    out: dict = {}
    p = prepared["uniform-smooth"]
    run_case(device, p.case, p.truth, 1 << 18, 1)
    sizes = [1 << k for k in ((20, 21, 22) if quick else (20, 22, 24, 26, 28))]
    rows = []
    for n in sizes:
        t = min(run_case(device, p.case, p.truth, n, 3).seconds for _ in range(2))   # best of 2: steal is noise
        rows.append({"trials": n, "seconds": t, "throughput": n / t})
    n_, t_ = np.array([r["trials"] for r in rows], float), np.array([r["seconds"] for r in rows])
    # relative residuals: timing noise grows with the time, and the small sizes carry the overhead
    overhead, per_trial = np.linalg.lstsq(np.stack([np.ones_like(n_), n_], 1) / t_[:, None], np.ones_like(t_),
                                          rcond=None)[0]
    slope = float(np.log(t_[-1] / t_[-2]) / np.log(n_[-1] / n_[-2]))
    out["trials"] = {"case": p.case.id, "rows": rows, "exponent": slope, "overhead_seconds": float(overhead),
                     "marginal_throughput": float(1 / per_trial) if per_trial > 0 else None}
    rate = f"{1 / per_trial / 1e6:.0f} M/s" if per_trial > 0 else "(noise: no positive slope)"
    print(f"cost against trials ({p.case.id}): t = {overhead * 1e3:.2f} ms + trials / {rate}; "
          f"between the two largest sizes t ∝ trials^{slope:.3f}")

    rows = []
    for n in ((1, 4, 16) if quick else (1, 2, 4, 8, 16, 64)):
        c = replace(p.case, samples=n)
        rate = time_kernel(device, replace(p, case=c), (1 << 21 if quick else 1 << 24) // n)[0]
        rows.append({"samples": n, "throughput": rate, "samples_per_second": rate * n})
    out["samples"] = {"case": p.case.id, "rows": rows}
    print("samples per trial: " + ", ".join(f"N={r['samples']}: {r['samples_per_second'] / 1e6:.0f} M samples/s"
                                            for r in rows))

    w = prepared["walk-const-0.9-roulette"]
    rows = []
    for lam in ((0.5, 0.9, 0.99) if quick else (0.5, 0.9, 0.99, 0.999)):
        c = constant_walk(w.case, lam)
        t = derive(c)
        steps = t.mean_steps
        n = max(1 << 18, int((1 << 22 if quick else 1 << 26) / (1 + steps)))
        run_case(device, c, t, 1 << 16, 1)
        r = run_case(device, c, t, n, 2)
        rows.append({"kernel": lam, "mean_steps": steps, "walks_per_second": r.trials_per_second,
                     "steps_per_second": r.trials_per_second * steps})
    out["walk_length"] = {"case": w.case.id, "rows": rows}
    print("walk length: " + ", ".join(f"K={r['kernel']:g} ({r['mean_steps']:.0f} steps): "
                                      f"{r['walks_per_second'] / 1e6:.2f} M walks/s, "
                                      f"{r['steps_per_second'] / 1e6:.0f} M steps/s" for r in rows))

    cases = suite
    rows = []
    for k in sorted({1, 4, 8, len(cases)} if not quick else {1, 4}):
        fresh = Device()                     # builds from PoCL's disk cache, not this process's memo
        t0 = time.perf_counter()
        fresh.build_all([(spec_for(q.case), q.case.where) for q in cases[:k]])
        t_build = time.perf_counter() - t0
        for q in cases[:k]:
            run_case(fresh, q.case, q.truth, 1 << 20, 1)
        total = time.perf_counter() - t0
        rows.append({"cases": k, "build_seconds": t_build, "total_seconds": total, "seconds_per_case": total / k})
    out["cases"] = {"trials_per_case": 1 << 20, "rows": rows}
    print("cases in a suite (2^20 trials each, warm caches): " + ", ".join(
        f"{r['cases']}: {r['total_seconds']:.2f} s ({r['build_seconds']:.2f} s builds)" for r in rows))
    return out
