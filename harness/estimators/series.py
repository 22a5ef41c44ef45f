"""Small data series for the report's plots, computed at run time from what the JSON cannot
hold (the per-chunk moments, the case's expressions). Pure NumPy: no OpenCL here.

Every series is short (tens to a few hundred numbers) and rounded, so the JSON stays small.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.moments import Moments

MIN_BLOCKS = 8          # fewer disjoint blocks than this make a poor RMSE estimate
MIS_POINTS = 200        # grid of t for the transformed integrands
MIS_QUAD_POINTS = 1 << 16  # graded grid for the contributions ∫ g_i dt
# Heuristics the report compares for every MIS case (the case's own is added if absent).
HEURISTICS = (("average", None), ("maximum", None), ("balance", None), ("power", 2.0))


def _r(x: float) -> float | None:
    """Seven significant digits, None for non-finite (JSON has neither NaN nor Inf)."""
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.7g}")


def _rl(a: np.ndarray) -> list[float | None]:
    return [_r(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def prefix_series(chunks: Moments, truth_mean: float) -> dict[str, list]:
    """The running estimate after the first 2^k chunks (k = 0, 1, ...) and after all of them:
    its mean, its standard error sqrt(s²/N), and |mean − truth|."""
    n = len(chunks)
    sizes = [1 << k for k in range(n.bit_length()) if (1 << k) <= n]
    if sizes[-1] != n:
        sizes.append(n)
    out: dict[str, list] = {"trials": [], "mean": [], "std_error": [], "abs_error": []}
    for m in sizes:
        t = chunks.take(slice(0, m)).total()
        count = float(t.n[0])
        var = t.variance
        out["trials"].append(int(count))
        out["mean"].append(_r(t.mean[0]))
        out["std_error"].append(_r(math.sqrt(var / count)) if count > 1 and math.isfinite(var) else None)
        out["abs_error"].append(_r(abs(float(t.mean[0]) - truth_mean)) if math.isfinite(truth_mean) else None)
    return out


def block_rmse(chunks: Moments, truth_mean: float, min_blocks: int = MIN_BLOCKS) -> dict[str, list]:
    """The empirical RMSE of an estimate from N trials, N = 2^k chunks: the run is cut into
    disjoint blocks of N trials and the block means are compared with the truth. Unlike the
    standard error, this includes any bias, so a biased estimator's curve flattens."""
    out: dict[str, list] = {"trials": [], "blocks": [], "rmse": []}
    if not math.isfinite(truth_mean):
        return out
    w, s = chunks.n, chunks.n * (chunks.mean - truth_mean)   # sums of deviations, per chunk
    b = 1
    while len(chunks) // b >= min_blocks:
        m = len(chunks) // b
        cnt = w[:m * b].reshape(m, b).sum(axis=1)
        dev = s[:m * b].reshape(m, b).sum(axis=1) / np.where(cnt > 0, cnt, 1.0)
        out["trials"].append(int(cnt.mean()))
        out["blocks"].append(int(m))
        out["rmse"].append(_r(math.sqrt(float(np.mean(dev * dev)))))
        b *= 2
    return out


def loglog_slope(x: list | np.ndarray, y: list | np.ndarray, weights: list | np.ndarray | None = None) -> float | None:
    """Least-squares slope of log y against log x (over positive, finite pairs)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray([np.nan if v is None else v for v in y], dtype=np.float64)
    w = np.ones_like(x) if weights is None else np.asarray(weights, dtype=np.float64)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    lx, ly, w = np.log(x[ok]), np.log(y[ok]), w[ok]
    mx, my = np.average(lx, weights=w), np.average(ly, weights=w)
    den = np.sum(w * (lx - mx) ** 2)
    return float(np.sum(w * (lx - mx) * (ly - my)) / den) if den > 0 else None


def convergence(chunks: Moments, truth_mean: float, chunk_trials: int) -> dict[str, Any]:
    """What the convergence plot needs: the running estimate, the block RMSE, and the slope
    of log RMSE on log N (−½ for an unbiased estimator of finite variance). The slope is
    weighted by the number of blocks, since an RMSE from few blocks is noisy."""
    prefix = prefix_series(chunks, truth_mean)
    blocks = block_rmse(chunks, truth_mean)
    slope = loglog_slope(blocks["trials"], blocks["rmse"], blocks["blocks"])
    return {"chunk_trials": chunk_trials, "prefix": prefix, "blocks": blocks,
            "slope": _r(slope) if slope is not None else None}


# ---------------------------------------------------------------- MIS

def _heuristic_label(h: str, beta: float | None) -> str:
    return f"power β = {beta:g}" if h == "power" else h


def _graded(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes t and weights for ∫_0^1 dt, dense at both ends (quintic smoothstep
    substitution), so integrable end-point singularities of g_i are resolved."""
    s = (np.arange(points) + 0.5) / points
    t = s ** 3 * (10 - 15 * s + 6 * s * s)
    dt = 30 * s * s * (1 - s) ** 2 / points
    return t, dt


def mis_terms(case: Any, t: np.ndarray, heuristic: str, beta: float | None) -> np.ndarray:
    """g_i(t) = w_i(P_i⁻¹(t)) f(P_i⁻¹(t)) / p_i(P_i⁻¹(t)) for each technique i (rows), under
    the given heuristic: I = Σ_i ∫_0^1 g_i(t) dt whatever the heuristic."""
    from .truth import mis_weights   # truth needs SciPy; keep it out of this module's import
    c = replace(case, heuristic=heuristic, beta=case.beta if beta is None else beta)
    f = case.integrand.to_numpy("x")
    rows = []
    with np.errstate(all="ignore"):
        for i, tech in enumerate(case.techniques):
            x = np.broadcast_to(np.asarray(tech.sample.to_numpy()(t), dtype=np.float64), t.shape)
            p = np.broadcast_to(np.asarray(tech.pdf.to_numpy()(x), dtype=np.float64), t.shape)
            fx = np.broadcast_to(np.asarray(f(x), dtype=np.float64), t.shape)
            w = mis_weights(c, x)[i]
            rows.append(np.where(w == 0, 0.0, w * fx / p))
    return np.array(rows)


def mis_transform(case: Any, points: int = MIS_POINTS) -> dict[str, Any]:
    """The transformed integrand of each technique over t, for the case's heuristic and the
    others, with each technique's contribution ∫ g_i dt to the integral."""
    t = (np.arange(points) + 0.5) / points
    tq, dtq = _graded(MIS_QUAD_POINTS)
    own = (case.heuristic, case.beta if case.heuristic == "power" else None)
    hs = list(HEURISTICS)
    if own not in hs:
        hs.append(own)
    out = []
    for h, b in hs:
        g = mis_terms(case, t, h, b)
        gq = mis_terms(case, tq, h, b)
        contrib = [_r(np.sum(row * dtq)) for row in gq]
        out.append({"heuristic": h, "beta": b, "label": _heuristic_label(h, b), "this_case": (h, b) == own,
                    "terms": [_rl(row) for row in g], "contributions": contrib})
    return {"heuristic": case.heuristic, "beta": case.beta if case.heuristic == "power" else None,
            "t": _rl(t),
            "techniques": [{"pdf": x.pdf.text, "sample": x.sample.text, "samples": x.samples} for x in case.techniques],
            "heuristics": out}
