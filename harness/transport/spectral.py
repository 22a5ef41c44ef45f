"""Spectral colour (docs/theory.md §11), computed from colour-science's data, never typed in.

A spectrum is a function of wavelength on [360, 830] nm, linear between the knots of a 1 nm
grid: the grid of colour-science's CIE 1931 2° colour-matching functions. Sampled spectra
(wavelength, value pairs) are linear between their samples, constant beyond their ends, and
resampled to the grid; RGB values are upsampled by a named colour-science method (reflectances
as they are; emission as that reflectance shape times D65, scaled, Mitsuba's convention).

A render's linear sRGB is M·XYZ with XYZ = ∫ L(λ) (x̄, ȳ, z̄)(λ) dλ / ∫ ȳ(λ) dλ: an equal-energy
radiance of 1 has Y = 1, and D65 normalised to Y = 1 (how named illuminants are scaled) maps to
sRGB (1, 1, 1). The kernel gets the grid of M·(x̄, ȳ, z̄)/∫ȳ and interpolates it linearly, so
the estimator's expectation is ∫ L(λ) c̄(λ) dλ with every factor linear between knots, and the
truths integrate exactly that model: Gauss–Legendre on each 1 nm interval, whose error (against
a higher order) is far below anything a render resolves.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

LAMBDA_MIN, LAMBDA_MAX, STEP = 360.0, 830.0, 1.0
KNOTS = int(round((LAMBDA_MAX - LAMBDA_MIN) / STEP)) + 1          # 471
GRID = LAMBDA_MIN + STEP * np.arange(KNOTS)
HERO_WAVELENGTHS = 4                 # Wilkie et al. 2014: λ0 + kΛ/4, k = 0..3, one path
# how a path's wavelengths are drawn: (wavelengths per path, pdf of the first)
WAVELENGTHS = {"hero": (HERO_WAVELENGTHS, "visible"), "hero-uniform": (HERO_WAVELENGTHS, "uniform"),
               "single": (1, "visible"), "single-uniform": (1, "uniform")}
# the visible pdf, Mitsuba 3's for RGB rendering: ∝ 1/cosh²(a(λ − centre)) on [360, 830] nm,
# sampled by inverting its CDF, tanh
VISIBLE_A, VISIBLE_CENTRE = 0.0072, 538.0


def visible_pdf_constants() -> dict[str, float]:
    """tanh at the ends (t0, t1) and the normalisation c of c/cosh²(a(λ − centre))."""
    import math
    t0 = math.tanh(VISIBLE_A * (LAMBDA_MIN - VISIBLE_CENTRE))
    t1 = math.tanh(VISIBLE_A * (LAMBDA_MAX - VISIBLE_CENTRE))
    return {"a": VISIBLE_A, "centre": VISIBLE_CENTRE, "t0": t0, "t1": t1, "c": VISIBLE_A / (t1 - t0)}
UPSAMPLING = ("Jakob 2019", "Mallett 2019", "Otsu 2018", "Smits 1999", "Meng 2015")
DEFAULT_UPSAMPLING = "Jakob 2019"    # Mitsuba 3's method
CMFS_NAME = "CIE 1931 2 Degree Standard Observer"
GAUSS_ORDER = 4


def _colour():
    try:
        import colour
    except ImportError:
        from ..core.errors import HarnessError
        raise HarnessError("spectral scenes need colour-science: pip install colour-science "
                           "(./setup.sh installs it)") from None
    return colour


def _shape():
    return _colour().SpectralShape(LAMBDA_MIN, LAMBDA_MAX, STEP)


@functools.cache
def cmfs() -> np.ndarray:
    """(KNOTS, 3) x̄, ȳ, z̄ on the grid."""
    colour = _colour()
    return np.array(colour.MSDS_CMFS[CMFS_NAME].copy().align(_shape()).values, dtype=np.float64)


@functools.cache
def xyz_to_srgb() -> np.ndarray:
    return np.array(_colour().RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB, dtype=np.float64)


def _integral(f: np.ndarray) -> np.ndarray:
    """∫ of a function linear between the grid's knots (trapezoid: exact), over the first axis."""
    return STEP * (f[1:] + f[:-1]).sum(axis=0) / 2


@functools.cache
def y_integral() -> float:
    return float(_integral(cmfs()[:, 1]))


@functools.cache
def rgb_matching() -> np.ndarray:
    """(KNOTS, 3): M·(x̄, ȳ, z̄)(λ)/∫ȳ, the kernel's table: ∫ L c̄ dλ is L's linear sRGB."""
    return cmfs() @ xyz_to_srgb().T / y_integral()


def _interp(values: np.ndarray, lam: np.ndarray) -> np.ndarray:
    return np.interp(lam, GRID, values)


@functools.cache
def _nodes(order: int = GAUSS_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes of every 1 nm interval and their weights."""
    x, w = np.polynomial.legendre.leggauss(order)
    lo = GRID[:-1, None]
    lam = lo + STEP * (x[None] + 1) / 2
    return lam.ravel(), np.broadcast_to(STEP * w / 2, lam.shape).ravel()


def at_nodes(knots: np.ndarray, order: int = GAUSS_ORDER) -> np.ndarray:
    """A spectrum's values (..., KNOTS) at the quadrature nodes (..., nodes)."""
    lam, _ = _nodes(order)
    knots = np.asarray(knots, dtype=np.float64)
    flat = knots.reshape(-1, KNOTS)
    return np.stack([_interp(k, lam) for k in flat]).reshape(knots.shape[:-1] + lam.shape)


@functools.cache
def _weighted_matching(order: int) -> np.ndarray:
    """(nodes, 3): the quadrature weights times the sRGB matching functions at the nodes."""
    lam, w = _nodes(order)
    return w[:, None] * np.stack([_interp(rgb_matching()[:, i], lam) for i in range(3)], axis=-1)


def rgb_of_nodes(values: np.ndarray, order: int = GAUSS_ORDER) -> np.ndarray:
    """Linear sRGB (..., 3) of a radiance given at the quadrature nodes (..., nodes)."""
    return np.asarray(values) @ _weighted_matching(order)


def rgb_of(f, order: int = GAUSS_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Linear sRGB of the radiance f(values at nodes -> values at nodes) of spectra, and an
    estimate of the quadrature's error (against twice the order). f maps a function `S` that
    turns a spectrum's knots into its node values, to the radiance at the nodes."""
    hi = rgb_of_nodes(f(lambda k: at_nodes(k, 2 * order)), 2 * order)
    lo = rgb_of_nodes(f(lambda k: at_nodes(k, order)), order)
    return lo, np.abs(hi - lo)


@dataclass(frozen=True, eq=True)
class Spectrum:
    """Values on the grid's knots, and where they came from (for messages and the report)."""
    knots: tuple[float, ...]
    source: str

    def __iter__(self):
        return iter(self.knots)

    def __len__(self) -> int:
        return KNOTS

    def __getitem__(self, i):
        return self.knots[i]

    @property
    def rgb(self) -> np.ndarray:
        """The spectrum's linear sRGB as a radiance (exact for the piecewise-linear model)."""
        return rgb_of(lambda S: S(np.array(self.knots)))[0]


def as_spectrum(c) -> Spectrum:
    """A scene colour in a spectral scene: its spectrum, or for the grey triples scenes use
    where no colour is given (glass, null: (1, 1, 1)) the constant spectrum."""
    if isinstance(c, Spectrum):
        return c
    if len(set(c)) != 1:
        raise ValueError(f"a colour triple {list(c)} in a spectral scene: only grey triples have a spectrum")
    return Spectrum((float(c[0]),) * KNOTS, f"constant {c[0]:g}")


def sampled(pairs: list[tuple[float, float]], source: str) -> Spectrum:
    lam = np.array([p[0] for p in pairs], dtype=np.float64)
    val = np.array([p[1] for p in pairs], dtype=np.float64)
    return Spectrum(tuple(float(x) for x in np.interp(GRID, lam, val)), source)


def _reflectance_sd(rgb: np.ndarray, method: str):
    colour = _colour()
    if method == "Mallett 2019":
        return colour.recovery.RGB_to_sd_Mallett2019(rgb)
    if method == "Smits 1999":
        return colour.recovery.RGB_to_sd_Smits1999(rgb)
    XYZ = colour.RGB_to_XYZ(rgb, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    kw = {"cmfs": colour.MSDS_CMFS[CMFS_NAME].copy().align(_shape()), "illuminant": d65_sd()}
    if method == "Otsu 2018":
        kw = {"cmfs": kw["cmfs"]}
    return colour.XYZ_to_sd(XYZ, method=method, **kw)


@functools.cache
def d65_sd():
    return _colour().SDS_ILLUMINANTS["D65"].copy().align(_shape())


@functools.cache
def illuminant(name: str) -> np.ndarray:
    """A CIE illuminant's knots scaled to Y = 1 (KeyError if colour-science does not know it)."""
    sd = d65_sd() if name == "D65" else _colour().SDS_ILLUMINANTS[name].copy().align(_shape())
    v = np.array(sd.values, dtype=np.float64)
    return v / (_integral(v * cmfs()[:, 1]) / y_integral())


def illuminants() -> list[str]:
    return sorted(_colour().SDS_ILLUMINANTS)


@functools.cache
def _upsampled(rgb: tuple[float, float, float], method: str) -> tuple[float, ...]:
    sd = _reflectance_sd(np.array(rgb, dtype=np.float64), method).copy().align(_shape())
    return tuple(float(x) for x in np.clip(sd.values, 0.0, None))


def upsample_reflectance(rgb, method: str) -> Spectrum:
    """An RGB reflectance in [0, 1] as a spectrum by the named method (values clipped at 0)."""
    rgb = tuple(float(x) for x in rgb)
    if max(rgb) == 0:                # black stays black (a sigmoid fit never reaches 0)
        return Spectrum((0.0,) * KNOTS, "rgb [0, 0, 0]")
    return Spectrum(_upsampled(rgb, method), f"rgb {list(rgb)} upsampled by {method}")


def upsample_emission(rgb, method: str) -> Spectrum:
    """An RGB radiance as m·ρ(λ)·D65(λ), ρ the reflectance upsampled from rgb/m, m = max(rgb)."""
    rgb = np.array(rgb, dtype=np.float64)
    m = float(rgb.max())
    if m == 0:
        return Spectrum((0.0,) * KNOTS, "rgb [0, 0, 0]")
    shape = np.array(_upsampled(tuple(float(x) for x in rgb / m), method))
    return Spectrum(tuple(float(x) for x in m * shape * illuminant("D65")),
                    f"rgb {list(map(float, rgb))} upsampled by {method}, times D65")


def scaled_illuminant(name: str, scale: float) -> Spectrum:
    return Spectrum(tuple(float(x) for x in scale * illuminant(name)), f"CIE {name} at luminance {scale:g}")
