"""The sphere furnace for any isotropic BSDF (docs/theory.md §14): inside a closed sphere whose
wall emits Le and reflects with one isotropic BSDF, the radiance leaving the wall depends only on
its angle θ to the (inward) normal, and solves the Fredholm equation of the second kind

    L(θ) = Le + ∫₀^{π/2} k(θ, θ') L(θ') dθ',   k(θ, θ') = sin θ' ∫₀^{2π} f cos θ' dΔφ,

since a chord meets the wall at equal angles at both ends. Solved by Nyström (docs/theory.md §6)
on composite Gauss–Legendre panels in θ', each panel no wider than the BSDF's lobe, with
the azimuthal integral by a rule that follows the specular peak (azimuthal_rule); resolutions
are doubled until successive solutions agree, and their difference is the error estimate.
L at any θ interpolates the solution on each panel's nodes (a panel edge at every kink of f in θ),
checked against the Nyström formula L(θ) = Le + Σ w_k k(θ, θ_k) L_k at the panels' midpoints."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

NODES = 16                      # Gauss–Legendre nodes per θ' panel
AZIMUTH_PANELS, AZIMUTH_NODES = 4, 16
MAX_NODES = 1024                # the finest θ' grid tried (α ≥ 0.025 converges within it)
CHUNK = 1 << 14                 # (θ, θ') pairs per kernel evaluation
TOL = 1e-9                      # relative agreement of successive resolutions

Eval = Callable[[np.ndarray, np.ndarray], np.ndarray]   # (wi, wo) -> f·cos θo (..., channels)


class NotConverged(ValueError):
    pass


def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    t, w = np.polynomial.legendre.leggauss(n)
    return (t + 1) / 2, w / 2


def _direction(theta, phi):
    s = np.sin(theta)
    return np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), np.cos(theta)), -1)


def azimuthal_rule(theta, theta_p, width: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Nodes Δφ and weights (..., M) for ∫₀^{2π} g(Δφ) dΔφ of an isotropic lobe about the mirror
    direction Δφ = π, g even about it. With u = π − Δφ the half vector's tan²θh is
    a² + b² sin²(u/2) (a = (sin θ − sin θ')/(cos θ + cos θ'), b = 2√(sin θ sin θ')/(cos θ + cos θ')),
    so a lobe of width α in tan θh has its poles at u = ±iε, ε = 2 asinh(α/b); u = ε sinh y
    puts them at y = ±iπ/2 at every α and angle, and Gauss–Legendre on panels of y in
    [0, asinh(π/ε)] converges at a fixed rate. width None (no lobe): ε large, u nearly linear."""
    s, sp = np.sin(theta), np.sin(theta_p)
    b = 2 * np.sqrt(s * sp) / (np.cos(theta) + np.cos(theta_p))
    with np.errstate(divide="ignore"):
        eps = np.minimum(2 * np.arcsinh(width / b), 1e6) if width is not None else np.full_like(b, 1e6)
    Y = np.arcsinh(math.pi / eps)[..., None]
    t, w = _gauss(AZIMUTH_NODES)
    t = ((np.arange(AZIMUTH_PANELS)[:, None] + t) / AZIMUTH_PANELS).ravel()
    w = np.tile(w / AZIMUTH_PANELS, AZIMUTH_PANELS)
    y = Y * t
    e = eps[..., None]
    return math.pi - e * np.sinh(y), 2 * e * np.cosh(y) * Y * w


def kernel(f: Eval, theta, theta_p, width: float | None) -> np.ndarray:
    """k(θ, θ') (..., channels) on broadcast grids of θ (outgoing) and θ' (incoming)."""
    theta, theta_p = np.broadcast_arrays(np.asarray(theta, float), np.asarray(theta_p, float))
    shape, theta, theta_p = theta.shape, theta.ravel(), theta_p.ravel()
    out = []
    for at in range(0, max(theta.size, 1), CHUNK):         # bounded memory: pairs × M × channels
        a, b = theta[at:at + CHUNK], theta_p[at:at + CHUNK]
        dphi, w = azimuthal_rule(a, b, width)
        values = f(_direction(a[:, None], 0.0), _direction(b[:, None], dphi))
        out.append(np.sin(b)[:, None] * np.einsum("nm,nmc->nc", w, values))
    k = np.concatenate(out)
    return k.reshape(shape + k.shape[-1:])


def _panels(width: float | None, kinks, count: int) -> np.ndarray:
    """Panel edges on [0, π/2]: the kinks, and each piece cut into equal panels no wider than
    the lobe's scale (2 α in θ'), `count` times as many as that asks for."""
    edges = np.unique(np.concatenate([[0.0, math.pi / 2], [k for k in kinks if 0 < k < math.pi / 2]]))
    scale = 2 * width if width is not None else math.pi / 2
    out = [edges[:1]]
    for a, b in zip(edges[:-1], edges[1:]):
        n = count * max(1, math.ceil((b - a) / scale))
        out.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(out)


@dataclass(frozen=True)
class FurnaceSolution:
    edges: np.ndarray           # (P + 1,) panel edges in θ
    theta: np.ndarray           # (N,) nodes, NODES per panel
    weights: np.ndarray         # (N,)
    L: np.ndarray               # (N, channels) the radiance at the nodes
    error: np.ndarray           # (channels,) estimate of the absolute error of L(θ) on [0, upto]
    spectral_radius: float      # of the Nyström matrix (largest over channels)

    def __call__(self, theta) -> np.ndarray:
        """L(θ) (..., channels), by Lagrange interpolation on the nodes of θ's panel."""
        theta = np.asarray(theta, dtype=np.float64)
        p = np.clip(np.searchsorted(self.edges, theta, side="right") - 1, 0, len(self.edges) - 2)
        nodes = self.theta.reshape(-1, NODES)[p]                       # (..., NODES)
        values = self.L.reshape(-1, NODES, self.L.shape[-1])[p]        # (..., NODES, channels)
        diff = theta[..., None] - nodes
        exact = diff == 0
        # barycentric weights of Gauss–Legendre nodes are the same on every panel up to scale
        bw = _barycentric(NODES)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = bw / diff
        q = np.where(exact.any(-1, keepdims=True), exact.astype(float), q)
        return np.einsum("...n,...nc->...c", q, values) / q.sum(-1)[..., None]


@functools.cache
def _barycentric(n: int) -> np.ndarray:
    t, _ = _gauss(n)
    d = t[:, None] - t[None, :]
    np.fill_diagonal(d, 1.0)
    w = 1 / d.prod(1)
    return w / np.abs(w).max()


def _operator(f: Eval, theta, width, reciprocal: bool) -> np.ndarray:
    """The kernel on the nodes, K[i, j] = k(θ_i, θ_j) (N, N, channels). A reciprocal f has
    k(θ, θ') = sin θ' cos θ' S(θ, θ') with S = ∫ f dΔφ symmetric: half the pairs are computed."""
    n = len(theta)
    if not reciprocal:
        return kernel(f, theta[:, None], theta[None, :], width)
    i, j = np.triu_indices(n)
    k = kernel(f, theta[i], theta[j], width) / (np.sin(theta[j]) * np.cos(theta[j]))[:, None]
    S = np.zeros((n, n, k.shape[-1]))
    S[i, j] = S[j, i] = k
    return S * (np.sin(theta) * np.cos(theta))[None, :, None]


def _spectral_radius(A: np.ndarray, steps: int = 200) -> float:
    """An upper bound on the spectral radius of each nonnegative A (channels, N, N), largest over
    channels: Collatz–Wielandt's max (Ax)_i/x_i after power iteration from x = 1."""
    x = np.ones(A.shape[:2])
    for _ in range(steps):
        y = np.einsum("cij,cj->ci", A, x)
        bound = np.max(y / x, axis=1)
        x = y / np.maximum(y.max(1, keepdims=True), 1e-300)
    return float(np.max(bound))


def _solve(f: Eval, Le: np.ndarray, width, kinks, count: int, terms: int, reciprocal: bool):
    edges = _panels(width, kinks, count)
    t, w = _gauss(NODES)
    h = np.diff(edges)[:, None]
    theta = (edges[:-1, None] + h * t).ravel()
    weights = (h * w).ravel()
    K = _operator(f, theta, width, reciprocal)               # (N, N, channels)
    A = np.moveaxis(K * weights[None, :, None], -1, 0)               # (channels, N, N)
    n = len(theta)
    rho = _spectral_radius(A)
    Le = np.broadcast_to(Le, (A.shape[0],))
    rhs = np.broadcast_to(Le, (n, len(Le)))
    if terms < 0:
        if rho >= 1:
            raise NotConverged(f"the reflection operator has spectral radius {rho:.6g} ≥ 1 (no light is lost): "
                               "the radiance is infinite")
        L = np.stack([np.linalg.solve(np.eye(n) - a, rhs[:, c]) for c, a in enumerate(A)], -1)
    else:
        L = _iterate(K, weights, Le, terms)
    return edges, theta, weights, L, rho, K


def solve(f: Eval, Le, width: float | None = None, kinks=(), upto: float = math.pi / 2, tol: float = TOL,
          terms: int = -1, reciprocal: bool = True) -> FurnaceSolution:
    """L(θ) of the sphere furnace with wall BSDF f (its eval, f·cos θo in the local frame) and
    emission Le (channels,); width: the lobe's roughness α (None for a lobe without a peak);
    kinks: angles where f is not smooth in θ; reciprocal: f(ωi, ωo) = f(ωo, ωi). The solution
    must converge for θ in [0, upto] (a camera off the centre by d sees θ ≤ asin(d/R)):
    there successive resolutions agree to tol relative, and error is their difference (plus
    the interpolant's, at the panels' midpoints there). terms >= 1: Le Σ_{k<terms} T^k
    instead (paths of at most `terms` segments from the eye). Raises NotConverged when the
    resolutions do not agree (or when the operator loses no light)."""
    Le = np.atleast_1d(np.asarray(Le, dtype=np.float64))
    check = lambda sol: np.concatenate([[0.0, upto], sol.theta[sol.theta <= upto]])
    count, prev = 1, None
    while True:
        edges, theta, weights, L, rho, K = _solve(f, Le, width, kinks, count, terms, reciprocal)
        sol = FurnaceSolution(edges, theta, weights, L, np.full(len(Le), np.inf), rho)
        if prev is not None:
            x = check(sol)
            change = np.abs(prev(x) - sol(x)).max(0)
            if np.all(change <= tol * np.abs(sol(x)).max(0)):
                break
        if 2 * len(theta) > MAX_NODES:
            raise NotConverged(f"the sphere furnace's Nyström solution did not converge on {len(theta)} nodes "
                               f"(change {np.max(change):.3g})")
        prev, count = sol, 2 * count
    # the interpolant against the Nyström formula at the midpoints of the panels it is used on
    mid = (edges[:-1] + edges[1:]) / 2
    mid = mid[edges[:-1] <= upto]
    direct = Le + np.einsum("mkc,k,kc->mc", kernel(f, mid[:, None], theta[None, :], width), weights,
                            L if terms < 0 else _iterate(K, weights, Le, terms - 1))
    interp = np.abs(sol(mid) - direct).max(0)
    return FurnaceSolution(edges, theta, weights, L, change + interp, rho)


def _iterate(K, weights, Le, terms):
    L = np.zeros((len(weights), len(Le)))
    for _ in range(max(terms, 0)):
        L = Le + np.einsum("ijc,j,jc->ic", K, weights, L)
    return L


def albedo(f: Eval, theta, width: float | None = None, kinks=(), panels: int = 4) -> np.ndarray:
    """The single-scattering albedo ∫₀^{π/2} k(θ, θ') dθ' (channels,) at each θ (...)."""
    edges = _panels(width, kinks, panels)
    t, w = _gauss(NODES)
    h = np.diff(edges)[:, None]
    tp, wp = (edges[:-1, None] + h * t).ravel(), (h * w).ravel()
    theta = np.asarray(theta, dtype=np.float64)
    return np.einsum("...kc,k->...c", kernel(f, theta[..., None], tp, width), wp)
