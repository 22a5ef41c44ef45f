"""The truth of a case: its true mean and the analytic variance of one trial, derived
from the case by the formulas of docs/theory.md, by adaptive quadrature (1-D) or refined
Gauss-Legendre product rules (2-D), to a relative accuracy of 1e-10 or better.

Before deriving anything, the case is checked against what the theory requires
(`check_theory`): a pdf that integrates to 1, is non-negative and positive wherever the
integrand is not zero; an inverse CDF that matches its pdf; MIS weights that sum to 1;
a control integral that is the integral of the control.

Variances are integrated as integrals of squared deviations, never as E[X^2] - E[X]^2,
so that a good estimator's small variance is not lost to cancellation.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .cases import Case
from ..core.errors import CaseError

RTOL = 1e-10          # accuracy promised for every derived number
_PANELS = 64          # [0,1] is integrated as this many panels, so quad sees kinks and peaks
_GRID = np.concatenate([np.linspace(0, 1, 20001)[1:-1], np.geomspace(1e-12, 1e-3, 200),
                        1 - np.geomspace(1e-12, 1e-3, 200)])
_GRID.sort()

Fn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Truth:
    mean: float
    variance: float | None          # of one trial; math.inf when the second moment diverges
    mean_source: str                # "derived" or "case"
    variance_source: str            # "derived", "case" or "unknown"
    mean_error: float = 0.0         # quadrature error estimate
    variance_error: float = 0.0
    estimator_mean: float | None = None   # E[trial] when the estimator is biased by design (truncated walks)
    mean_steps: float | None = None       # walks: expected steps per walk
    tail_exponent: float | None = None    # infinite variance: α with P(|trial| > x) ~ x^-α (ξ = 1/α), where derived


class Divergent(Exception):
    pass


_G_HI = np.polynomial.legendre.leggauss(21)
_G_LO = np.polynomial.legendre.leggauss(10)
_G_LO2 = np.polynomial.legendre.leggauss(7)
_NODES = np.concatenate([_G_HI[0], _G_LO[0], _G_LO2[0]])
_QUAD_LIMIT = 2000


def _gl_pair(fn: Fn, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """21-point Gauss-Legendre on each interval, and as its error the larger difference from the
    10- and 7-point rules (with one, a kink can make both rules agree by chance, wrongly)."""
    half, mid = (hi - lo) / 2, (hi + lo) / 2
    x = mid[:, None] + half[:, None] * _NODES[None, :]
    with np.errstate(all="ignore"):
        fx = _grid_eval(fn, x.ravel()).reshape(x.shape)
        k = half * (fx[:, :21] @ _G_HI[1])
        e = np.maximum(np.abs(k - half * (fx[:, 21:31] @ _G_LO[1])), np.abs(k - half * (fx[:, 31:] @ _G_LO2[1])))
    return k, np.where(np.isfinite(e), e, np.inf)


def _quad(fn: Fn, a: float, b: float, epsabs: float = 0.0, epsrel: float = 1e-13) -> tuple[float, float]:
    """∫_a^b fn by global adaptive bisection with every interval to split evaluated in one
    vectorised call (scalar callbacks were most of a cold run). Intervals whose error exceeds
    an equal share of the tolerance are halved until the summed error is within it, or until
    _QUAD_LIMIT intervals, when the remaining error is returned (so divergence shows)."""
    lo, hi = np.array([a], float), np.array([b], float)
    k, e = _gl_pair(fn, lo, hi)
    while True:
        finite = np.isfinite(k)
        total = float(np.sum(k))
        tol = max(epsabs, epsrel * abs(float(np.sum(k[finite]))))
        err = float(np.sum(e))
        if err <= tol or lo.size >= _QUAD_LIMIT:
            return total, err
        # every share met but not the sum (rounding), or nothing left wide enough to halve
        split = (e > tol / lo.size) & ((hi - lo) > 1e-300 + 4 * np.spacing(np.abs(hi)))
        if not np.any(split):
            return total, err
        mid = (lo[split] + hi[split]) / 2
        nlo, nhi = np.concatenate([lo[split], mid]), np.concatenate([mid, hi[split]])
        nk, ne = _gl_pair(fn, nlo, nhi)
        keep = ~split
        lo, hi = np.concatenate([lo[keep], nlo]), np.concatenate([hi[keep], nhi])
        k, e = np.concatenate([k[keep], nk]), np.concatenate([e[keep], ne])


def integrate01(fn: Fn, edges: np.ndarray | None = None, floor: float = 0.0) -> tuple[float, float]:
    """∫_0^1 fn over panels; raises Divergent when the integral is infinite. Absolute
    errors below `floor` count as converged (a variance that is zero up to rounding)."""
    edges = np.linspace(0.0, 1.0, _PANELS + 1) if edges is None else edges
    total, err = 0.0, 0.0
    for a, b in zip(edges[:-1], edges[1:]):
        v, e = _quad(fn, a, b, floor * (b - a) * 1e-3)
        if not math.isfinite(v) or e > max(1e-6 * abs(v), floor):
            v, e = _endpoint_check(fn, a, b)
        total += v
        err += e
    return total, err


def _endpoint_check(fn: Fn, a: float, b: float) -> tuple[float, float]:
    """quad did not converge: tell an integrable endpoint singularity from a divergent one
    by integrating up to δ from each end and watching the increments as δ shrinks by 100s;
    what a steady geometric fall still owes beyond the last δ is added (_geometric_tail)."""
    mid = 0.5 * (a + b)
    total, err = 0.0, 0.0
    for lo, hi, toward in ((a, mid, a), (mid, b, b)):
        prev, incs = None, []
        for k in range(2, 17, 2):
            d = (hi - lo) * 10.0 ** (-k)
            # doubles crowd 1 a million times less densely than 0: past this, hi − d and the
            # nodes next to it round onto hi itself, and a finite singularity looks infinite
            if d < 4096 * np.spacing(abs(toward)):
                break
            v, e = _quad(fn, lo + d, hi) if toward == lo else _quad(fn, lo, hi - d)
            if not math.isfinite(v):
                raise Divergent
            if prev is not None:
                incs.append(v - prev)
            prev = v
        # convergent: increments fall geometrically (∫_0^δ x^-a ∝ δ^(1−a): by 100^(a−1) per
        # step); divergent (∫dx/x and worse): they do not fall. 0.9 tells x^-0.98 from x^-1.
        a_inc = [abs(i) for i in incs]
        if len(incs) >= 3 and a_inc[-1] > 0.9 * a_inc[-2] and a_inc[-1] > 1e-9 * abs(prev):
            raise Divergent
        tail, tail_err = _geometric_tail(incs)
        total += prev + tail
        err += tail_err if incs else e
    return total, err


def _geometric_tail(incs: list[float]) -> tuple[float, float]:
    """What the integral still gains from the last δ to the end, when the increments per
    factor 100 in δ fall by a steady ratio r (a power-law singularity: ∫_0^δ x^-a ∝ δ^(1−a)):
    incs[-1] r / (1 − r), with 4× the drift of r as its error (measured: 2× the actual on
    ∫(1−x)^-0.5, where rounding near 1 makes the drift). Where it is not steady, nothing
    is added and the last increment is the error. This is what lets a singularity at 1 be
    integrated: doubles stop 2e-16 short of it, where ∫(1−x)^-0.5 still lacks 3e-8."""
    if len(incs) < 3 or incs[-2] == 0 or incs[-3] == 0:
        return 0.0, abs(incs[-1]) if incs else 0.0
    r, r_prev = incs[-1] / incs[-2], incs[-2] / incs[-3]
    if not (0 < r < 0.9 and 0 < r_prev < 0.9) or abs(r - r_prev) > 0.1 * r:
        return 0.0, abs(incs[-1])
    tail = incs[-1] * r / (1 - r)
    return tail, abs(tail) * max(4 * abs(r - r_prev) / r, 1e-6)


def _grid_eval(fn: Fn, x: np.ndarray) -> np.ndarray:
    return np.broadcast_to(np.asarray(fn(x), dtype=np.float64), x.shape)


def check_theory(case: Case) -> None:
    """Refuse, with a clear message, a case whose estimator the theory says is invalid."""
    if case.estimator == "kernel":
        return
    if case.estimator == "walk":
        _check_walk(case)
        return
    f = case.integrand.to_numpy("x", "y") if case.dims == 2 else case.integrand.to_numpy("x")
    if case.dims == 1:
        fx = _grid_eval(f, _GRID)
        bad = ~np.isfinite(fx)
        if bad.mean() > 0.001:
            x0 = _GRID[bad][0]
            raise CaseError(case.field_where("integrand"), f"is not finite at x = {x0:.6g} (value {fx[bad][0]})",
                            "the integrand must be finite on (0,1) except at isolated points")
    if case.estimator == "importance":
        _check_density(case, "pdf", "sample", case.pdf.to_numpy(), case.sample.to_numpy(), f)
    elif case.estimator == "mis":
        for j, t in enumerate(case.techniques):
            _check_density(case, f"techniques[{j}].pdf", f"techniques[{j}].sample",
                           t.pdf.to_numpy(), t.sample.to_numpy(), None)
        _check_mis_weights(case, f)
    elif case.estimator == "control_variate" and case.control_integral is not None:
        j, err = integrate01(case.control.to_numpy())
        if abs(j - case.control_integral) > 1e-9 * max(1.0, abs(j)) + 10 * err:
            raise CaseError(case.field_where("control_integral"),
                            f"is {case.control_integral!r} but the integral of the control over [0,1] is {j!r}",
                            "correct it, or omit it to have it derived")


def _check_density(case: Case, pdf_name: str, sample_name: str, p: Fn, s: Fn, f: Fn | None) -> None:
    px = _grid_eval(p, _GRID)
    if np.any(~np.isfinite(px) & (np.arange(px.size) % 997 != 0)) and (~np.isfinite(px)).mean() > 0.001:
        x0 = _GRID[~np.isfinite(px)][0]
        raise CaseError(case.field_where(pdf_name), f"is not finite at x = {x0:.6g}")
    if np.any(px < 0):
        x0 = _GRID[px < 0][0]
        raise CaseError(case.field_where(pdf_name), f"is negative at x = {x0:.6g} ({float(p(np.float64(x0))):.6g})",
                        "a density must be >= 0")
    try:
        total, _ = integrate01(p)
    except Divergent:
        raise CaseError(case.field_where(pdf_name), "does not have a finite integral over [0,1]") from None
    if abs(total - 1.0) > 1e-8:
        raise CaseError(case.field_where(pdf_name), f"integrates to {total:.12g} over [0,1], not 1",
                        f"normalise it (divide by {total:.12g})")
    if f is not None:
        fx = _grid_eval(f, _GRID)
        zero = (px == 0) & np.isfinite(fx) & (np.abs(fx) > 0)
        if np.any(zero):
            x0 = _GRID[zero][0]
            raise CaseError(case.field_where(pdf_name), f"is zero at x = {x0:.6g} where the integrand is not "
                            f"({float(fx[zero][0]):.6g}): the estimator would miss that part of the integral",
                            "use a pdf that is positive wherever the integrand is non-zero")
    # The inverse CDF must satisfy P(sample(u)) = u: compare with the integrated pdf.
    us = np.array([1e-6, 1e-3, 0.01, 0.1, 0.25, 0.37, 0.5, 0.63, 0.75, 0.9, 0.99, 0.999, 1 - 1e-6])
    xs = _grid_eval(s, us)
    if np.any(~np.isfinite(xs)) or np.any(xs < 0) or np.any(xs > 1):
        k = int(np.flatnonzero(~(np.isfinite(xs) & (xs >= 0) & (xs <= 1)))[0])
        raise CaseError(case.field_where(sample_name), f"maps u = {us[k]:g} to {xs[k]!r}, outside [0,1]",
                        "sample must be the inverse CDF of the pdf, mapping (0,1) into [0,1]")
    if np.any(np.diff(xs) < 0):
        raise CaseError(case.field_where(sample_name), "is not increasing in u, so it is not an inverse CDF")
    # the CDF at every x by pieces between the panel edges (kinks at dyadic points sit on edges)
    edges = np.union1d(np.linspace(0.0, 1.0, _PANELS + 1), xs)
    pieces = np.cumsum([0.0] + [_quad(p, float(a), float(b))[0] for a, b in zip(edges[:-1], edges[1:])])
    for u, x in zip(us, xs):
        cdf = float(pieces[np.searchsorted(edges, x)])
        if abs(cdf - u) > 1e-6:
            raise CaseError(case.field_where(sample_name),
                            f"does not invert the pdf's CDF: sample({u:g}) = {x:.9g} but CDF({x:.9g}) = {cdf:.9g}",
                            f"make sample the inverse of the CDF of {pdf_name}")


def mis_weights(case: Case, x: np.ndarray) -> np.ndarray:
    """w_i(x) for every technique i (rows), as the kernel computes them from q_k = n_k p_k."""
    q = np.array([t.samples * _grid_eval(t.pdf.to_numpy(), x) for t in case.techniques])
    n = len(case.techniques)
    with np.errstate(all="ignore"):
        if case.heuristic == "average":
            return np.full_like(q, 1.0 / n)
        if case.heuristic == "balance":
            return q / q.sum(axis=0)
        if case.heuristic == "power":
            qmax = q.max(axis=0)
            r = (q / qmax) ** case.beta
            return r / r.sum(axis=0)
        # maximum: ties to the lowest index
        w = np.zeros_like(q)
        w[np.argmax(q, axis=0), np.arange(x.size)] = 1.0
        return w


def _check_mis_weights(case: Case, f: Fn) -> None:
    w = mis_weights(case, _GRID)
    fx = _grid_eval(f, _GRID)
    s = np.nan_to_num(w.sum(axis=0))     # 0/0 where every pdf is zero: no weight at all
    bad = (np.abs(fx) > 0) & ~(np.abs(s - 1.0) <= 1e-9)
    if np.any(bad):
        x0 = _GRID[bad][0]
        raise CaseError(case.field_where("techniques"),
                        f"the {case.heuristic} weights sum to {s[bad][0]:.6g} at x = {x0:.6g}, where the integrand "
                        "is non-zero (every technique's pdf is zero there?)",
                        "MIS weights must sum to 1 wherever the integrand is non-zero")


# ---------------------------------------------------------------- derivation

def derive(case: Case) -> Truth:
    """The true mean and one trial's analytic variance (docs/theory.md §1-5, §7; walks §6-8)."""
    if case.estimator == "kernel":
        return Truth(case.mean, case.variance, "case", "case" if case.variance is not None else "unknown")
    if case.estimator == "walk":
        from .nystrom import derive_walk, tail_exponent
        w = derive_walk(case)
        return Truth(
            mean=case.mean if case.mean is not None else w.solution,
            variance=case.variance if case.variance is not None else w.variance,
            mean_source="case" if case.mean is not None else "derived",
            variance_source="case" if case.variance is not None else "derived",
            mean_error=w.solution_error, variance_error=w.variance_error,
            estimator_mean=w.estimator_mean if w.estimator_mean != w.solution else None,
            mean_steps=w.mean_steps,
            tail_exponent=tail_exponent(case) if case.variance is None and math.isinf(w.variance) else None)
    try:
        if case.dims == 2:
            mean, var, me, ve = _derive_2d(case)
        else:
            mean, var, me, ve = _derive_1d(case)
    except Divergent:
        raise CaseError(case.field_where("integrand"), "its integral over [0,1] is not finite",
                        "the harness estimates finite integrals only" + _upper_singularity_hint(case)) from None
    if me > RTOL * max(abs(mean), 1e-300) and case.mean is None:
        raise CaseError(case.field_where("integrand"),
                        f"the true mean could not be derived to 1e-10 (quadrature error {me:.2g} on {mean:.12g})",
                        "give mean = ... (and variance) in the case" + _upper_singularity_hint(case))
    if var is not None and math.isfinite(var) and ve > max(RTOL * var, ZERO_VARIANCE * mean * mean) \
            and case.variance is None:
        raise CaseError(case.field_where("integrand"),
                        f"the analytic variance could not be derived accurately (error {ve:.2g} on {var:.12g})",
                        "give variance = ... in the case" + _upper_singularity_hint(case))
    return Truth(
        mean=case.mean if case.mean is not None else mean,
        variance=case.variance if case.variance is not None else var,
        mean_source="case" if case.mean is not None else "derived",
        variance_source="case" if case.variance is not None else "derived",
        mean_error=0.0 if case.mean is not None else me,
        variance_error=0.0 if case.variance is not None else ve,
        tail_exponent=_tail_exponent_1d(case) if case.variance is None and var is not None and math.isinf(var) else None,
    )


def _upper_singularity_hint(case: Case) -> str:
    """Doubles stop 1e-16 short of x = 1 (against 1e-308 at 0), so a singularity there is
    integrated far less well than the same one at 0: say so where the integrand blows up at 1."""
    if case.dims != 1:
        return ""
    with np.errstate(all="ignore"):
        v = np.abs(_grid_eval(case.integrand.to_numpy("x"), np.array([0.5, 1 - 1e-12])))
    if np.isfinite(v[0]) and (not np.isfinite(v[1]) or v[1] > 1e3 * max(v[0], 1e-300)):
        return ("; or move the singularity at x = 1 to x = 0 (write the integrand in 1 − x), where "
                "double precision resolves it")
    return ""


def _tail_exponent_1d(case: Case) -> float | None:
    """α with P(|trial| > x) ~ x^-α, from the power laws, at the ends of [0, 1] and at the
    quadrature's panel edges, of the functions of one uniform whose sums or averages make a
    trial (g ~ |u − u0|^-a there gives α = 1/a; averaging iid samples keeps α). None where that
    does not explain the infinite variance: a singularity elsewhere, or a 2-D integrand."""
    if case.dims != 1:
        return None
    terms = _trial_terms(case, case.integrand.to_numpy("x"))
    d = np.array([1e-9, 1e-12])
    # where a singularity can sit: the ends, and the panel edges (dyadic, as integrate01's),
    # approached from either side
    edges = np.linspace(0.0, 1.0, _PANELS + 1)
    approaches = [d, 1 - d] + [x0 + sgn * d for x0 in edges[1:-1] for sgn in (-1, 1)]
    alphas = []
    with np.errstate(all="ignore"):
        for g in terms:
            for u in approaches:
                v = np.abs(_grid_eval(g, u))
                if np.all(np.isfinite(v)) and np.all(v > 0) and v[1] > v[0]:
                    a = math.log(v[1] / v[0]) / math.log(1e3)      # g ~ δ^-a as δ → 0
                    if a > 0.45:               # a < 1/2: this point alone keeps the variance finite
                        alphas.append(min(2.0, 1 / a))
    return min(alphas) if alphas else None


ZERO_VARIANCE = 1e-24   # relative to mean²: below this a variance is rounding, i.e. zero


def _variance(fn: Fn, centre: float, edges: np.ndarray | None = None) -> tuple[float, float]:
    floor = ZERO_VARIANCE * max(centre * centre, 1e-300)
    try:
        v, e = integrate01(lambda x: (fn(x) - centre) ** 2, edges, floor)
    except Divergent:
        return math.inf, 0.0
    return (0.0, e) if v < floor else (v, e)


def _derive_1d(case: Case) -> tuple[float, float, float, float]:
    f = case.integrand.to_numpy("x")
    mean, me = integrate01(f)
    n = case.samples
    est = case.estimator
    if est == "uniform":
        var, ve = _variance(f, mean)
        return mean, var / n, me, ve / n
    if est == "stratified":
        # σ² = (1/N) Σ_i ∫_{A_i} (f − N I_i)² dx, one sample in each of N equal strata
        N = case.strata
        var = err = 0.0
        for i in range(N):
            a, b = i / N, (i + 1) / N
            edges = np.linspace(a, b, max(2, _PANELS // N) + 1)
            Ii, ei = integrate01(f, edges)
            vi, vei = _variance(f, N * Ii, edges)
            var += vi
            err += vei
        return mean, var / N, me, err / N
    if est == "importance":
        # in u-space: the trial is f(P⁻¹(u))/p(P⁻¹(u)), u uniform
        var, ve = _variance(_trial_terms(case, f)[0], mean)
        return mean, var / n, me, ve / n
    if est == "mis":
        # σ² = Σ_i (1/n_i) Var_u[w_i f / p_i (P_i⁻¹(u))] (Veach's multi-sample model, docs/theory.md §4)
        var = err = 0.0
        for t, term in zip(case.techniques, _trial_terms(case, f)):
            mi, _ = integrate01(term)
            vi, vei = _variance(term, mi)
            var += vi / t.samples
            err += vei / t.samples
        return mean, var, me, err
    if est == "control_variate":
        J = case.control_integral
        if J is None:
            J, _ = integrate01(case.control.to_numpy())
        var, ve = _variance(_trial_terms(case, f)[0], mean - J)
        return mean, var / n, me, ve / n
    if est == "roulette":
        # X = f(ξ/P)/P if ξ < P else 0: Var = P ∫ (f/P − I)² dx + (1 − P) I²
        P = case.survival
        v, ve = _variance(lambda x: f(x) / P, mean)
        var = P * v + (1 - P) * mean * mean
        return mean, var / n, me, (P * ve + 2 * (1 - P) * abs(mean) * me) / n
    raise AssertionError(est)


def _trial_terms(case: Case, f: Fn) -> list[Fn]:
    """The functions of one uniform whose sums or averages make a 1-D trial, up to constants:
    f (uniform; stratified, in pieces; roulette, over P), f/p at x = P⁻¹(u) (importance), f − g
    (control variate, before J is added), each technique's term (MIS)."""
    est = case.estimator
    if est == "importance":
        return [_ratio(f, case.pdf.to_numpy(), case.sample.to_numpy())]
    if est == "mis":
        return _mis_terms(case, f)
    if est == "control_variate":
        g = case.control.to_numpy()
        return [lambda x: f(x) - g(x)]
    return [f]


def _mis_terms(case: Case, f: Fn) -> list[Fn]:
    """Technique i's contribution w_i f / p_i at x = P_i⁻¹(u), as a function of its uniform u."""
    terms = []
    for i, t in enumerate(case.techniques):
        s, p = t.sample.to_numpy(), t.pdf.to_numpy()

        def term(u: np.ndarray, s=s, p=p, i=i) -> np.ndarray:
            x = _grid_eval(s, np.atleast_1d(u))
            with np.errstate(all="ignore"):
                v = mis_weights(case, x)[i] * f(x) / _grid_eval(p, x)
            return np.where(np.isfinite(v), v, 0.0).reshape(np.shape(u))
        terms.append(term)
    return terms


def _ratio(f: Fn, p: Fn, s: Fn) -> Fn:
    def g(u: np.ndarray) -> np.ndarray:
        x = s(u)
        with np.errstate(all="ignore"):
            return f(x) / p(x)
    return g


# ---------------------------------------------------------------- 2-D

def _gl_grid(panels: int, nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes on [0,1] split into equal panels; also each node's panel."""
    t, w = np.polynomial.legendre.leggauss(nodes)
    t, w = (t + 1) / 2, w / 2
    x = ((np.arange(panels)[:, None] + t[None, :]) / panels).ravel()
    wx = np.tile(w / panels, panels)
    return x, wx, np.repeat(np.arange(panels), nodes)


def _moments_2d(case: Case, nodes: int) -> tuple[float, float]:
    f = case.integrand.to_numpy("x", "y")
    N = case.strata if case.estimator == "stratified" else 1
    panels = N * max(1, 32 // N)
    x, w, panel = _gl_grid(panels, nodes)
    X, Y = np.meshgrid(x, x, indexing="ij")
    F = np.broadcast_to(np.asarray(f(X, Y), dtype=np.float64), X.shape)
    if not np.all(np.isfinite(F)):
        raise CaseError(case.field_where("integrand"), "is not finite on [0,1]²",
                        "2-D integrands must be bounded (give mean and variance for others)")
    mean = float(w @ F @ w)
    if case.estimator == "uniform":
        return mean, float(w @ ((F - mean) ** 2) @ w) / case.samples
    # N-rooks (Latin hypercube) with N points: Var = σ²/N + (N−1)/N · Cov(f(X1), f(X2)), where a pair
    # of distinct design points has, per axis, density N/(N−1) off the same-stratum blocks.
    stratum = panel * N // panels
    sigma2 = float(w @ ((F - mean) ** 2) @ w)
    G = (F - mean) * w[:, None] * w[None, :]          # centred: Cov = E[(f1−I)(f2−I)]
    tot = G.sum() ** 2
    both = np.zeros((N, N))
    np.add.at(both, (stratum[:, None], stratum[None, :]), G)
    same_x = float(np.sum(_block_sq(G, stratum, axis=0)))
    same_y = float(np.sum(_block_sq(G, stratum, axis=1)))
    same_xy = float(np.sum(both ** 2))
    cov = (N / (N - 1)) ** 2 * (tot - same_x - same_y + same_xy) if N > 1 else 0.0
    return mean, sigma2 / N + (N - 1) / N * cov


def _block_sq(G: np.ndarray, stratum: np.ndarray, axis: int) -> np.ndarray:
    """Σ_s (Σ over pairs whose `axis` coordinates share stratum s) = Σ_s Σ_{b,b'} (Σ_{a∈s} G_ab)(Σ_{a'∈s} G_a'b')."""
    N = stratum.max() + 1
    H = np.zeros((N, G.shape[1 - axis]))
    if axis == 0:
        np.add.at(H, stratum, G)
    else:
        np.add.at(H, stratum, G.T)
    return H.sum(axis=1) ** 2


def _derive_2d(case: Case) -> tuple[float, float, float, float]:
    m1, v1 = _moments_2d(case, 12)
    m2, v2 = _moments_2d(case, 24)
    return m2, v2, abs(m2 - m1), abs(v2 - v1)


_X_PROBES = np.array([1e-9, 0.01, 0.137, 0.25, 0.5, 0.618, 0.75, 0.9, 1 - 1e-9])


def _check_walk(case: Case) -> None:
    K = case.walk_kernel.to_numpy("x", "y")
    g = case.walk_source.to_numpy("x")
    gx = _grid_eval(g, _GRID)
    if not np.all(np.isfinite(gx)):
        raise CaseError(case.field_where("source"), f"is not finite at x = {_GRID[~np.isfinite(gx)][0]:.6g}")
    if case.walk_survival is not None:
        P = _grid_eval(case.walk_survival.to_numpy("x"), _GRID)
        if not np.all((P > 0) & (P <= 1)):
            x0 = _GRID[~((P > 0) & (P <= 1))][0]
            raise CaseError(case.field_where("survival"), f"must lie in (0, 1] but is {float(P[_GRID == x0][0]):.6g} "
                            f"at x = {x0:.6g}")
    pf = case.sampling_pdf.to_numpy("x", "y")
    sf = case.sampling_sample.to_numpy("x", "u")
    for x0 in _X_PROBES:
        kx = (lambda y, x0=x0: K(np.full_like(y, x0), y))
        try:
            _check_density(case, "sampling.pdf", "sampling.sample",
                           lambda y, x0=x0: pf(np.full_like(np.asarray(y, dtype=float), x0), y),
                           lambda u, x0=x0: sf(np.full_like(np.asarray(u, dtype=float), x0), u), kx)
        except CaseError as e:
            raise CaseError(e.where, f"{e.problem} (for the walk at x = {x0:.6g}, the density is over y)", e.fix) from None
        if case.method in ("collision", "next_event"):
            # the subcritical walk: K(x, y) = P(x) p(y|x), so every weight is 1
            y = _GRID
            lhs = _grid_eval(kx, y)
            rhs = float(_grid_eval(case.walk_survival.to_numpy("x"), np.array([x0]))[0]) * _grid_eval(
                lambda yy: pf(np.full_like(yy, x0), yy), y)
            bad = np.abs(lhs - rhs) > 1e-9 * np.maximum(np.abs(lhs), 1e-300) + 1e-300
            if np.any(bad):
                y0 = y[bad][0]
                raise CaseError(case.field_where("sampling"),
                                f"K(x,y) = {float(lhs[bad][0]):.9g} but P(x)·p(y|x) = {float(rhs[bad][0]):.9g} at "
                                f"x = {x0:.6g}, y = {y0:.6g}: method {case.method!r} needs the subcritical walk",
                                "give survival = ∫K(x,y)dy and sampling.pdf = K(x,y)/survival")
    if case.method == "next_event":
        _check_density(case, "next_event.pdf", "next_event.sample", case.nee_pdf.to_numpy("x"),
                       case.nee_sample.to_numpy("u"), g)


# ---------------------------------------------------------------- cache
# Derivations are deterministic functions of the case's mathematics and of this code, and take
# most of a cold run (quadrature with scalar callbacks); warm runs read them back.
_TRUTH_CODE = ("truth.py", "nystrom.py", "expr.py", "cases.py")
_NOT_MATHS = {"id", "where", "description", "trials", "expect", "agrees_with", "math"}


def _canonical(v):
    from .expr import Expr
    if isinstance(v, Expr):
        return {"expr": v.text, "names": sorted(v.variables)}
    if dataclasses.is_dataclass(v):
        return {f.name: _canonical(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
        return [_canonical(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    return v


def truth_key(case: Case) -> str:
    import hashlib
    import json
    here = Path(__file__).parent
    h = hashlib.sha256()
    for name in _TRUTH_CODE:
        h.update((here / name).read_bytes())
    maths = {k: v for k, v in _canonical(case).items() if k not in _NOT_MATHS}
    h.update(json.dumps(maths, sort_keys=True).encode())
    return h.hexdigest()[:32]


def derive_cached(case: Case, cache_dir: Path | None) -> Truth:
    """derive(case), from cache_dir/truth when this code derived it before."""
    import json
    if cache_dir is None:
        return derive(case)
    path = cache_dir / "truth" / f"{truth_key(case)}.json"
    try:
        return Truth(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        pass
    t = derive(case)
    try:
        from ..core.atomic import write_atomic
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(dataclasses.asdict(t)))
    except OSError:
        pass                                  # a read-only cache only costs time
    return t
