"""CIEDE2000 colour differences between two renders as a person would see them: both tone-mapped
with the same exposure (the reference's, io.auto_exposure) to display sRGB in [0, 1], then to
CIELAB (D65) with colour-science, then ΔE00 per pixel. Information beside the verdict, not a
test: Monte Carlo noise in either image adds to ΔE, and a tone map hides what it clips."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import HarnessError
from .io import auto_exposure

PERCENTILES = (50, 90, 99, 100)


@dataclass(frozen=True)
class ColourDifference:
    delta_e: np.ndarray         # (H, W) CIEDE2000
    exposure: float             # log2 scale applied to both images

    def percentiles(self) -> dict[str, float]:
        return {("max" if q == 100 else f"p{q}"): float(np.percentile(self.delta_e, q)) for q in PERCENTILES}


def _colour():
    try:
        import colour
    except ImportError:
        raise HarnessError("colour differences need colour-science: pip install colour-science "
                           "(./setup.sh installs it)") from None
    return colour


def display_srgb(linear: np.ndarray, exposure: float) -> np.ndarray:
    """Encoded sRGB in [0, 1]: the linear image scaled by 2^exposure, clipped, the sRGB curve."""
    x = np.clip(np.nan_to_num(linear, nan=0.0, posinf=0.0) * 2.0 ** exposure, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def to_lab(linear: np.ndarray, exposure: float) -> np.ndarray:
    colour = _colour()
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    xyz = colour.sRGB_to_XYZ(display_srgb(linear, exposure), illuminant=d65)
    return colour.XYZ_to_Lab(xyz, illuminant=d65)


def colour_difference(test: np.ndarray, reference: np.ndarray, exposure: float | None = None) -> ColourDifference:
    colour = _colour()
    ev = auto_exposure(reference) if exposure is None else exposure
    de = colour.delta_E(to_lab(test, ev), to_lab(reference, ev), method="CIE 2000")
    return ColourDifference(np.asarray(de, dtype=np.float64), ev)


def delta_e_map(de: np.ndarray, top: float = 10.0) -> np.ndarray:
    """8-bit image of ΔE: black at 0 through magma, saturated at `top`."""
    from matplotlib import colormaps
    rgba = colormaps["magma"](np.clip(de / top, 0, 1))
    return np.round(rgba[..., :3] * 255).astype(np.uint8)
