"""Images out: EXR through OpenImageIO (means in R, G, B and their squared standard
errors in variance.R, variance.G, variance.B), tone-mapped sRGB PNG for people, and PNG
data URIs so a report stays one file. Files are written beside the target and renamed into
place, so an interrupted run never leaves half an image."""
from __future__ import annotations

import base64
import io
from pathlib import Path

import numpy as np

from ..core.atomic import replace_atomic
from ..core.errors import HarnessError

EXR_CHANNELS = ("R", "G", "B", "variance.R", "variance.G", "variance.B")


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError:
        raise HarnessError("writing EXR needs OpenImageIO: pip install OpenImageIO (./setup.sh installs it)") from None
    return oiio


def write_exr(path: Path, mean: np.ndarray, sem2: np.ndarray, attributes: dict) -> None:
    """mean, sem2: (H, W, 3). Attributes: ints stay ints, everything else becomes a string."""
    write_channels(path, np.concatenate([mean, sem2], axis=-1), EXR_CHANNELS, attributes)


def write_channels(path: Path, pixels: np.ndarray, names: tuple[str, ...], attributes: dict | None = None) -> None:
    """pixels (H, W, C) as float EXR channels `names`, atomically."""
    oiio = _oiio()
    H, W, C = pixels.shape
    if C != len(names):
        raise ValueError(f"{C} channels but {len(names)} names")
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    spec = oiio.ImageSpec(W, H, C, oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")
    for k, v in (attributes or {}).items():
        spec.attribute(k, int(v) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else str(v))

    def write(tmp: str) -> None:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise HarnessError(f"{path}: cannot write EXR ({oiio.geterror()})")
        ok = out.write_image(pixels)
        out.close()
        if not ok:
            raise HarnessError(f"{path}: cannot write EXR ({out.geterror()})")
    replace_atomic(path, write)


def auto_exposure(linear: np.ndarray) -> float:
    """log2 of the scale that maps the image's key (the geometric mean luminance of its lit
    pixels, Reinhard's) to middle grey 0.18: small bright emitters do not darken the rest."""
    x = np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0, posinf=0.0)
    lum = x @ np.array([0.2126, 0.7152, 0.0722]) if x.ndim == 3 else x
    lit = lum[lum > 0]
    if not lit.size:
        return 0.0
    return float(np.log2(0.18 / np.exp(np.mean(np.log(lit)))))


def srgb(linear: np.ndarray, exposure: float | None = None) -> np.ndarray:
    """8-bit sRGB of linear values scaled by 2^exposure (auto_exposure by default), clipped."""
    x = np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0, posinf=0.0)
    scale = 2.0 ** (exposure if exposure is not None else auto_exposure(x))
    x = np.clip(x * scale, 0, 1)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(x * 255).astype(np.uint8)


def png_bytes(rgb8: np.ndarray, scale: int = 1) -> bytes:
    """PNG of an 8-bit (H, W, 3) image, each pixel repeated scale×scale (crisp small images)."""
    from matplotlib import image
    if scale > 1:
        rgb8 = np.repeat(np.repeat(rgb8, scale, axis=0), scale, axis=1)
    buf = io.BytesIO()
    image.imsave(buf, rgb8, format="png", pil_kwargs={"optimize": True})
    return buf.getvalue()


def write_png(path: Path, linear: np.ndarray) -> None:
    data = png_bytes(srgb(linear))
    replace_atomic(path, lambda tmp: Path(tmp).write_bytes(data))


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def z_map(z: np.ndarray, side: int) -> np.ndarray:
    """Blocks' z (by, bx, 3) -> an 8-bit image: the channel with the largest |z| per block,
    blue for negative, red for positive, white at 0, saturated at |z| = 5."""
    idx = np.argmax(np.abs(z), axis=-1)
    zz = np.take_along_axis(z, idx[..., None], axis=-1)[..., 0]
    t = np.clip(np.abs(zz) / 5.0, 0, 1)[..., None]
    hot, cold, white = np.array([178, 24, 43]), np.array([33, 102, 172]), np.array([247, 247, 247])
    rgb = np.where(zz[..., None] >= 0, white + t * (hot - white), white + t * (cold - white))
    rgb = np.repeat(np.repeat(rgb, side, axis=0), side, axis=1)
    return rgb.astype(np.uint8)


def blocks_to_pixels(a: np.ndarray, side: int, shape: tuple[int, int]) -> np.ndarray:
    """(by, bx, ...) per block -> (H, W, ...) per pixel, each block's value over its pixels."""
    big = np.repeat(np.repeat(a, side, axis=0), side, axis=1)
    return big[:shape[0], :shape[1]]


def p_map(p: np.ndarray, side: int, top: float = 10.0) -> np.ndarray:
    """Blocks' two-sided p (by, bx, 3) -> an 8-bit image of -log10 of the smallest p over channels:
    white at p = 1, dark red at p <= 10^-top."""
    from matplotlib import colormaps
    lp = -np.log10(np.clip(p.min(axis=-1), 1e-300, 1.0))
    rgb = colormaps["Reds"](np.clip(lp / top, 0, 1))[..., :3]
    return np.repeat(np.repeat(np.round(rgb * 255).astype(np.uint8), side, axis=0), side, axis=1)


def signed_map(d: np.ndarray, scale: float) -> np.ndarray:
    """(H, W) signed values -> 8-bit diverging image: blue negative, white 0, red positive,
    saturated at |d| = scale."""
    t = np.clip(np.abs(np.nan_to_num(d)) / scale if scale > 0 else 0.0, 0, 1)[..., None]
    hot, cold, white = np.array([178, 24, 43]), np.array([33, 102, 172]), np.array([247, 247, 247])
    rgb = np.where(d[..., None] >= 0, white + t * (hot - white), white + t * (cold - white))
    return rgb.astype(np.uint8)
