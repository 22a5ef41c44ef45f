"""Truth for random walks: the solution of f = g + T f and the second moment of each walk
estimator, by Nyström discretisation on composite Gauss–Legendre rules, refined until
successive levels agree (docs/theory.md §6–8).

Second-moment equations (X(x) is one walk's estimate of f(x)):
- weighted walk with roulette P(x) and proposals p(y|x) (§7):
      m(x) = 2 g f − g² + ∫ K²/(P p) m dy,                      Var = m − f²
- truncated at depth D (P = 1, stop after D steps): the same recursion D times,
      f_d = g + T f_{d−1},  m_d = 2 g f_d − g² + ∫ K²/p m_{d−1},  f_0 = g, m_0 = g²
- next-event (§8), f = g + H with H(x) = N(x) + [survive] H(ξ), N = K(x,ζ) g(ζ)/q(ζ):
      s(x) = n₂ + 2 n₁ (h − n₁) + ∫ K s dy,  n₁ = ∫ K g, n₂ = ∫ K² g²/q,  Var = s − h²
The second moment is infinite when its operator's spectral radius is ≥ 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cases import Case
from ..core.errors import CaseError

NODES = 16                      # Gauss–Legendre nodes per panel
LEVELS = (4, 8, 16, 32, 64, 128)  # panels; dyadic, so kinks at dyadic points sit on panel edges
TOL = 1e-11


@dataclass(frozen=True)
class WalkTruth:
    solution: float              # f(at)
    estimator_mean: float        # E[X(at)]: f(at), or f_D(at) for a truncated walk
    variance: float              # of one walk; inf when the second moment diverges
    solution_error: float
    variance_error: float
    spectral_radius: float       # of T (must be < 1)
    second_moment_radius: float  # of the second-moment operator (≥ 1: infinite variance)
    mean_steps: float            # expected walk length (steps after the start)


def _grid(panels: int) -> tuple[np.ndarray, np.ndarray]:
    t, w = np.polynomial.legendre.leggauss(NODES)
    t, w = (t + 1) / 2, w / 2
    x = ((np.arange(panels)[:, None] + t[None, :]) / panels).ravel()
    return x, np.tile(w / panels, panels)


def _fns(case: Case):
    g = case.walk_source.to_numpy("x")
    K = case.walk_kernel.to_numpy("x", "y")
    p = case.sampling_pdf.to_numpy("x", "y")
    P = case.walk_survival.to_numpy("x") if case.walk_survival is not None else (lambda x: np.ones_like(x))
    q = case.nee_pdf.to_numpy("x") if case.nee_pdf is not None else None
    return g, K, p, P, q


def _arr(v, shape) -> np.ndarray:
    return np.broadcast_to(np.asarray(v, dtype=np.float64), shape)


def _level(case: Case, panels: int) -> tuple[float, float, float, float, float, float]:
    g, K, p, P, q = _fns(case)
    y, w = _grid(panels)
    n = y.size
    pts = np.concatenate([y, [case.at]])                  # the nodes, then the point
    X, Y = pts[:, None], y[None, :]
    Kxy = _arr(K(X, Y), (n + 1, n))
    gy = _arr(g(y), (n,))
    g_at = float(_arr(g(np.array([case.at])), (1,))[0])
    A = Kxy[:n] * w                                       # Nyström matrix of T
    f_nodes = np.linalg.solve(np.eye(n) - A, gy)
    f_at = g_at + float((Kxy[n] * w) @ f_nodes)
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if n <= 1024 else math.nan
    gpts = np.concatenate([gy, [g_at]])

    method = case.method
    if method == "next_event":
        # s = n2 + 2 n1 (h − n1) + T s, all on the nodes and at the point
        qy = _arr(q(y), (n,))
        with np.errstate(all="ignore"):
            g2q = np.where(gy != 0, gy ** 2 / qy, 0.0)     # q may vanish where g does
            n2 = np.where(Kxy != 0, Kxy ** 2 * g2q, 0.0) @ w
        n1 = (Kxy * gy) @ w
        fpts = np.concatenate([f_nodes, [f_at]])
        h = fpts - gpts
        rhs = n2 + 2 * n1 * (h - n1)
        s_nodes = np.linalg.solve(np.eye(n) - A, rhs[:n])
        s_at = rhs[n] + float((Kxy[n] * w) @ s_nodes)
        var = s_at - h[n] ** 2
        return f_at, f_at, var, rho, rho, _mean_steps(case, y, w, Kxy, n)

    pxy = _arr(p(X, Y), (n + 1, n))
    Ppts = _arr(P(pts), (n + 1,)) if method != "truncated" else np.ones(n + 1)
    with np.errstate(all="ignore"):
        Bfull = np.where(Kxy != 0, Kxy ** 2 / (Ppts[:, None] * pxy), 0.0) * w
    if method == "truncated":
        fd, md = gpts.copy(), gpts ** 2
        for _ in range(case.depth):
            fd = gpts + Kxy @ (w * fd[:n])
            md = 2 * gpts * fd - gpts ** 2 + Bfull @ md[:n]
        rho_m = float(np.max(np.abs(np.linalg.eigvals(Bfull[:n])))) if n <= 1024 else math.nan
        return f_at, float(fd[n]), float(md[n] - fd[n] ** 2), rho, rho_m, float(case.depth)
    B = Bfull[:n]
    rho_m = float(np.max(np.abs(np.linalg.eigvals(B)))) if n <= 1024 else math.nan
    if rho_m >= 1:
        return f_at, f_at, math.inf, rho, rho_m, _mean_steps(case, y, w, Kxy, n)
    fpts = np.concatenate([f_nodes, [f_at]])
    rhs = 2 * gpts * fpts - gpts ** 2
    m_nodes = np.linalg.solve(np.eye(n) - B, rhs[:n])
    m_at = rhs[n] + float(Bfull[n] @ m_nodes)
    return f_at, f_at, m_at - f_at ** 2, rho, rho_m, _mean_steps(case, y, w, Kxy, n)


def _mean_steps(case: Case, y, w, Kxy, n) -> float:
    """Expected steps L(x) = P(x) (1 + E_p[L(ξ)]): with p = K/P, L = P + T L."""
    P = case.walk_survival.to_numpy("x")
    pts = np.concatenate([y, [case.at]])
    Ppts = _arr(P(pts), (n + 1,))
    if case.method in ("collision", "next_event"):
        L = np.linalg.solve(np.eye(n) - Kxy[:n] * w, Ppts[:n])
        return float(Ppts[n] + (Kxy[n] * w) @ L)
    p = case.sampling_pdf.to_numpy("x", "y")
    pxy = _arr(p(pts[:, None], y[None, :]), (n + 1, n))
    M = Ppts[:, None] * pxy * w                            # continue, then move by p
    L = np.linalg.solve(np.eye(n) - M[:n], Ppts[:n])
    return float(Ppts[n] + M[n] @ L)


def tail_exponent(case: Case, panels: int = 16) -> float | None:
    """κ with P(X > x) ~ x^-κ for a roulette walk's estimate X (Kesten–Goldie: the weights
    multiply, K/(P p) per step): the s where the operator with kernel K^s (P p)^(1-s) has
    spectral radius 1. At s = 1 it is T (radius < 1), at s = 2 the second-moment operator, and
    log radius is convex in s, so when the variance is infinite κ is the one root in (1, 2];
    bisection returns its lower end. None when the variance is finite, and for walks whose
    weights are all 1 (collision, next-event) or that stop at a fixed depth."""
    if case.method != "roulette":
        return None
    _, K, p, P, _ = _fns(case)
    y, w = _grid(panels)
    n = y.size
    Kxy = _arr(K(y[:, None], y[None, :]), (n, n))
    Pp = _arr(P(y), (n,))[:, None] * _arr(p(y[:, None], y[None, :]), (n, n))

    def radius(s: float) -> float:
        with np.errstate(all="ignore"):
            M = np.where(Kxy != 0, np.abs(Kxy) ** s * Pp ** (1 - s), 0.0) * w
        return float(np.max(np.abs(np.linalg.eigvals(M))))

    if radius(2.0) < 1:
        return None
    lo, hi = 1.0, 2.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) < 1 else (lo, mid)
    return lo


def derive_walk(case: Case) -> WalkTruth:
    prev = cur = None
    for panels in LEVELS:
        prev, cur = cur, _level(case, panels)
        if cur[3] >= 1 and not math.isnan(cur[3]):
            raise CaseError(case.field_where("kernel"),
                            f"the integral operator has spectral radius {cur[3]:.6g} ≥ 1: the Neumann series, and "
                            "every walk estimator, diverges", "use a kernel with ∫K(x,y)dy < 1 (subcritical)")
        if prev is not None:
            df, dv = abs(cur[0] - prev[0]), abs(cur[2] - prev[2]) if math.isfinite(cur[2]) else 0.0
            dm = abs(cur[1] - prev[1])
            if df <= TOL * abs(cur[0]) and dm <= TOL * abs(cur[1]) and (
                    not math.isfinite(cur[2]) or dv <= max(1e-9 * cur[2], 1e-12 * cur[1] ** 2)):
                break
    f, fm, var, rho, rho_m, steps = cur
    err_f = abs(cur[0] - prev[0]) if prev else math.inf
    err_v = abs(cur[2] - prev[2]) if prev and math.isfinite(var) else 0.0
    # smooth kernels converge to TOL; kinked ones (exp(−|x−y|)) more slowly, which is accepted
    # while the error stays far below any bias a run can resolve (and is reported)
    if err_f > 1e-6 * abs(f):
        raise CaseError(case.field_where("kernel"),
                        f"the Nyström solution did not converge (f(at) = {f:.12g}, change {err_f:.2g} at the finest "
                        "level)", "smooth the kernel and source, or give mean = ... (and variance)")
    if math.isfinite(var) and var < 1e-12 * fm * fm:
        var = 0.0       # m − f² cancels to rounding: a deterministic walk (constant kernel, say)
    return WalkTruth(f, fm, var, err_f, err_v, rho, rho_m, steps)
