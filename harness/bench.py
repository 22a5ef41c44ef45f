"""Throughput of our kernels against NumPy written as a user would write it
(np.random.default_rng(), float64, vectorised in chunks), measured in the same run.

Absolute numbers on a shared machine are noise; the ratio is the result."""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .estimators.cases import Case
from .core.device import Device
from .estimators.kernel import spec_for
from .core.atomic import write_atomic
from .core.records import CaseRun
from .estimators.run import run_case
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
    "roulette walk, K = 0.9, source x": "walk-const-0.9-roulette-source-x",
    "collision walk, K = 0.9, source x": "walk-const-0.9-collision-source-x",
    "roulette walk, separable (source, survival, pdf of x)": "walk-separable-roulette",
    "collision walk, separable (source, survival, pdf of x)": "walk-separable-collision",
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
    from . import cref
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
    from . import cref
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
    from .estimators.expr import parse
    return replace(case, id=f"{case.id}-K{k:g}", walk_kernel=parse(repr(k), ("x", "y")),
                   walk_survival=parse(repr(k), ("x",)), mean=None, variance=None)


def scaling(device: Device, prepared: dict, suite: list, quick: bool) -> dict:
    """How cost grows: with trials (it must be linear), samples per trial, walk length
    (near-critical kernels), and the number of cases in a suite (builds amortised)."""
    from .estimators.truth import derive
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


def suite_times() -> dict:
    """`run integrals` end to end in a fresh process, from empty caches and then warm."""
    import subprocess
    import sys
    import tempfile
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "MC_HARNESS_CACHE": d}
        env.pop("POCL_CACHE_DIR", None)
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "harness", "run", "integrals", "--json", str(Path(d) / "r.json")],
                               env=env, capture_output=True, text=True)
            out[label] = {"seconds": time.perf_counter() - t0, "exit_code": r.returncode}
    print(f"`run integrals`: {out['cold']['seconds']:.1f} s from cold caches, {out['warm']['seconds']:.1f} s warm "
          f"(exit codes {out['cold']['exit_code']}, {out['warm']['exit_code']})")
    return out


def host_info() -> dict:
    """The machine, as far as it says: CPU model and vector extensions (a VM may hide the model),
    logical CPUs, and the C compiler the ceiling was built with."""
    import platform
    import subprocess
    from . import cref
    info: dict[str, str] = {}
    try:                                   # Linux; elsewhere only what platform knows
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or platform.machine()
    flags = set(info.get("flags", info.get("Features", "")).split())
    cc = cref.compiler()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[:1] if cc else []
    return {"cpu": model, "logical_cpus": os.cpu_count(), "machine": platform.machine(),
            "vector_extensions": [f for f in ("avx2", "avx512f", "avx512dq", "amx_tile", "sve", "asimd") if f in flags],
            "c_compiler": version[0] if version else None}


def main(quick: bool = False, json_path: Path | None = None, html_path: Path | None = None) -> int:
    from . import mathcost
    device = Device()
    suite = prepare(["integrals"])
    prepared = {p.case.id: p for p in suite + prepare(["walks"])}
    print(f"device: {device.info['device']}, PoCL {device.info['pocl']}; "
          f"{'quick smoke run' if quick else 'full run'}; kernel and C alternate, best of {ROUNDS[quick]} rounds each")
    host = host_info()
    print(f"host: {host['cpu']}, {host['logical_cpus']} logical CPUs, {' '.join(host['vector_extensions']) or 'no'} "
          f"vector extensions of note; C compiler: {host['c_compiler'] or 'none'}")
    result = {"device": device.info, "host": host, "quick": quick, "results": workloads(device, prepared, quick)}
    result["math"] = mathcost.table(device, n=1 << 16 if quick else mathcost.N_POINTS)
    print("float maths, max error in ulps (accurate / PoCL builtin / native_): " + "; ".join(
        f"{r['function']} {r['range']}: {r['accurate']:.1f}/{r['builtin']:.1f}/{r['native']:.3g}"
        for r in result["math"] if r["function"] in ("sin", "tan") and "≤" in r["range"]))
    result["scaling"] = scaling(device, prepared, suite, quick)
    from .transport.bench import transport_bench
    result["transport"] = transport_bench(device, quick)
    if not quick:
        result["suite"] = suite_times()
    if json_path:
        write_atomic(json_path, json.dumps(result, indent=1) + "\n")
    if html_path:
        from reports.bench import render_bench
        write_atomic(html_path, render_bench(result))
    return 0
