"""The `images` command's inputs: image files from any renderer, read with OpenImageIO, as
per-pixel means with their squared standard errors (ImageMoments), or as an exact reference.

One argument (TEST or REFERENCE) names a file, a folder, a glob pattern (quoted, so that the
shell leaves it alone) or a comma-separated list of these. One file is read by its channels:

  mean and variance  R, G, B and variance.R, variance.G, variance.B: the mean and its squared
                     standard error (our EXR convention, `render --exr`), or R, G, B with the
                     squared standard errors in a second file (--test-variance FILE: its R, G, B
                     or its variance.R/G/B). An `spp` attribute (int), if present, sizes blocks.
  sums               sum.R/G/B and sum2.R/G/B (per-pixel sums of the samples and of their
                     squares), optionally sum3.R/G/B (cubes: the samples' skewness sizes blocks),
                     and the sample count per pixel: a `count` channel, or an `spp` attribute.
  mean only          R, G, B: taken as exact (a reference without noise: a one-sample test);
                     a TEST needs a variance.

Several files are a stack of independent renders of the same scene: the mean over the stack,
the squared standard error of that mean (sample variance / n), and the variance of a block's
mean from the stack's block means (so pixels correlated within a render, by a reconstruction
filter wider than a pixel, are allowed for), with n − 1 degrees of freedom. Each render's R, G,
B (or sum/count) is its value; other channels (A, variance.*) are ignored.

A `mask` channel (1: compare, 0: leave out; `truth --exr` writes one, 0 where a truth covers
no pixel) in either input leaves those pixels out: apply_mask zeroes them, mean and variance,
in both inputs, so that every block's and the whole image's statistic is that of its other
pixels alone (a block with none left tests nothing, p = 1, and still counts in Holm's m).

Values must be finite (where not masked out) and variances non-negative; sizes must agree.
Every problem is a HarnessError naming the file, the problem and the fix.
"""
from __future__ import annotations

import glob as globbing
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.errors import HarnessError
from .stats import ImageMoments

RGB = ("R", "G", "B")
VARIANCE = tuple(f"variance.{c}" for c in RGB)
SUM, SUM2, SUM3 = (tuple(f"{k}.{c}" for c in RGB) for k in ("sum", "sum2", "sum3"))
COUNT = "count"
MASK = "mask"
FORMATS = "EXR, HDR, TIFF or PFM"
# relative rounding of the storage format: block differences below it are not tested
_ROUNDING = {"half": 2.0 ** -11, "float": 2.0 ** -24, "double": 2.0 ** -53, "uint8": 2.0 ** -8,
             "uint16": 2.0 ** -16}


@dataclass(frozen=True)
class Picture:
    """One file as read: its pixels by channel name, size, attributes, storage rounding."""
    path: Path
    channels: dict[str, np.ndarray]     # name -> (H, W) float64
    width: int
    height: int
    spp: int | None
    rounding: float

    def has(self, names) -> bool:
        return all(n in self.channels for n in names)

    def stack(self, names) -> np.ndarray:
        return np.stack([self.channels[n] for n in names], axis=-1)

    def need(self, names, what: str) -> np.ndarray:
        if not self.has(names):
            raise HarnessError(f"{self.path}: channels {', '.join(self.channels) or 'none'}; {what} needs "
                               f"{', '.join(names)} (see `python -m harness images --help` for the conventions)")
        return self.stack(names)


@dataclass(frozen=True)
class Input:
    """TEST or REFERENCE: the mean image and, unless exact, its moments."""
    label: str
    paths: tuple[Path, ...]
    kind: str                        # "mean+variance", "sums", "stack", "exact"
    mean: np.ndarray                 # (H, W, 3)
    moments: ImageMoments | None     # None: exact
    spp: float | None                # samples per pixel (per render for a stack), if known
    rounding: float                  # relative rounding of the storage format
    mask: np.ndarray | None = None   # (H, W) bool: the pixels compared; None: all

    @property
    def exact(self) -> bool:
        return self.moments is None

    @property
    def renders(self) -> int:
        return len(self.paths) if self.kind == "stack" else 1

    @property
    def shape(self) -> tuple[int, int]:
        return self.mean.shape[:2]

    def describe(self) -> str:
        n = f", {self.spp:g} spp" if self.spp else ""
        if self.kind == "stack":
            each = f" of {self.spp:g} spp each" if self.spp else ""
            return f"a stack of {self.renders} independent renders{each} (variances from the stack)"
        if self.kind == "sums":
            return f"per-pixel sums and sums of squares{n}"
        if self.kind == "mean+variance":
            return f"means with their squared standard errors{n}"
        return "exact (no variance given: a one-sample test against it)"


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError:
        raise HarnessError("reading images needs OpenImageIO: pip install OpenImageIO (./setup.sh installs it)") from None
    return oiio


def read_picture(path: Path) -> Picture:
    oiio = _oiio()
    path = Path(path)
    if not path.is_file():
        raise HarnessError(f"{path}: no such file; give an image file, a folder of them, or a glob pattern")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        err = " ".join(oiio.geterror().split()) or "unknown format"
        raise HarnessError(f"{path}: cannot read as an image ({err}); give a file OpenImageIO reads ({FORMATS})")
    try:
        spec = inp.spec()
        px = inp.read_image(oiio.FLOAT)
        err = inp.geterror()
    finally:
        inp.close()
    if px is None or not isinstance(px, np.ndarray):
        raise HarnessError(f"{path}: cannot read its pixels ({' '.join(str(err).split())}); the file may be "
                           f"truncated: write it again")
    px = np.asarray(px, dtype=np.float64).reshape(spec.height, spec.width, spec.nchannels)
    names = list(spec.channelnames)
    if len(names) == 1 and names[0] in ("Y", "A", ""):
        names = ["Y"]
    chans = {n: px[..., i] for i, n in enumerate(names)}
    spp = spec.getattribute("spp")
    try:
        spp = int(spp) if spp is not None and int(spp) > 0 else None
    except (TypeError, ValueError):
        spp = None
    rounding = _ROUNDING.get(str(spec.format), 2.0 ** -24)
    return Picture(path, chans, spec.width, spec.height, spp, rounding)


def expand(label: str) -> list[Path]:
    """A file, a folder (its image files, sorted), a glob pattern, or a comma list of these."""
    out: list[Path] = []
    for part in (p.strip() for p in label.split(",")):
        if not part:
            continue
        p = Path(part)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith(".")
                           and f.suffix.lower().lstrip(".") in _extensions())
            if not files:
                raise HarnessError(f"{p}: a folder with no image files; put the renders ({FORMATS}) in it")
            out.extend(files)
        elif any(ch in part for ch in "*?["):
            files = sorted(Path(f) for f in globbing.glob(part) if Path(f).is_file())
            if not files:
                raise HarnessError(f"{part}: the pattern matches no file; check the path (quote it so the shell "
                                   "does not expand it)")
            out.extend(files)
        else:
            out.append(p)
    if not out:
        raise HarnessError(f"{label!r}: names no image; give a file, a folder, a glob pattern or a comma list")
    return out


def _extensions() -> set[str]:
    oiio = _oiio()
    exts: set[str] = set()
    for entry in oiio.get_string_attribute("extension_list").split(";"):
        exts.update(entry.partition(":")[2].split(","))
    return exts or {"exr", "hdr", "pfm", "tif", "tiff"}


def _finite(path: Path, a: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        y, x, c = (int(v[0]) for v in np.nonzero(bad))
        raise HarnessError(f"{path}: {int(bad.sum())} {what} values are NaN or infinite (first at x={x}, y={y}, "
                           f"channel {'RGB'[c] if a.shape[-1] == 3 else c}); fix the renderer's output "
                           "(or drop the render from the stack)")


def _size(p: Picture, ref: Picture | tuple[Path, int, int]) -> None:
    path, w, h = (ref.path, ref.width, ref.height) if isinstance(ref, Picture) else ref
    if (p.width, p.height) != (w, h):
        raise HarnessError(f"{p.path}: {p.width}×{p.height} pixels but {path} is {w}×{h}; "
                           "render both at the same resolution")


def _value(p: Picture, what: str) -> np.ndarray:
    """A render's per-pixel value: its R, G, B, or its sums over its count."""
    if p.has(RGB):
        return p.stack(RGB)
    if p.has(SUM):
        return p.stack(SUM) / _count(p)[..., None]
    return p.need(RGB, what)


def _count(p: Picture) -> np.ndarray:
    if COUNT in p.channels:
        n = p.channels[COUNT]
        if not np.all(np.isfinite(n)) or np.any(n < 2) or np.any(n != np.round(n)):
            raise HarnessError(f"{p.path}: its `count` channel must hold whole sample counts >= 2 per pixel; "
                               "write the number of samples each pixel summed")
        return n
    if p.spp is None:
        raise HarnessError(f"{p.path}: sums (sum.*, sum2.*) without a sample count; add a `count` channel or an "
                           "integer `spp` attribute")
    if p.spp < 2:
        raise HarnessError(f"{p.path}: spp = {p.spp}; a variance from sums needs at least 2 samples per pixel")
    return np.full((p.height, p.width), float(p.spp))


def _from_sums(p: Picture) -> tuple[ImageMoments, float | None]:
    s1, s2 = p.need(SUM, "sums"), p.need(SUM2, "sums")
    n = _count(p)
    _finite(p.path, s1, "sum")
    _finite(p.path, s2, "sum2")
    s3 = p.stack(SUM3) if p.has(SUM3) else None
    nn = n[..., None]
    mean = s1 / nn
    m2 = s2 / nn - mean * mean
    if np.any(m2 < -1e-5 * np.maximum(mean * mean, 1e-30)):
        raise HarnessError(f"{p.path}: sum2 is below sum²/count in some pixels (a negative variance); "
                           "sum2 must hold the sums of the squared samples")
    if s3 is not None:
        _finite(p.path, s3, "sum3")
        m = ImageMoments.from_sums(s1, s2, s3, n)
    else:
        var = np.maximum(m2, 0.0) * nn / (nn - 1)
        m = ImageMoments(mean, var / nn, np.full_like(mean, np.nan), n)
    spp = float(np.median(n))
    return m, spp


def _mask(pics: list[Picture]) -> np.ndarray | None:
    """The pixels to compare: where every file's `mask` channel (if it has one) is 1."""
    masks = []
    for p in pics:
        if MASK in p.channels:
            m = p.channels[MASK]
            if not np.all((m == 0) | (m == 1)):
                raise HarnessError(f"{p.path}: its `mask` channel must be 0 (leave the pixel out) or 1 (compare "
                                   "it) in every pixel; write it as 0/1")
            masks.append(m == 1)
    return np.logical_and.reduce(masks) if masks else None


def apply_mask(test: Input, reference: Input) -> tuple[Input, Input, int]:
    """Both inputs with the pixels either one masks out zeroed (mean, variance, batches): (test,
    reference, how many pixels are left out)."""
    masks = [m for m in (test.mask, reference.mask) if m is not None]
    if not masks:
        return test, reference, 0
    check_sizes(test, reference)
    keep = np.logical_and.reduce(masks)
    if not keep.any():
        raise HarnessError(f"{(reference if reference.mask is not None else test).paths[0]}: its mask leaves out "
                           "every pixel: nothing to compare; check its `mask` channel (1: compare)")
    return _zeroed(test, keep), _zeroed(reference, keep), int((~keep).sum())


def _zeroed(i: Input, keep: np.ndarray) -> Input:
    k = keep[..., None]
    m = i.moments
    if m is not None:
        m = replace(m, mean=np.where(k, m.mean, 0.0), sem2=np.where(k, m.sem2, 0.0),
                    skewness=np.where(k, m.skewness, np.nan),
                    batches=None if m.batches is None else np.where(k[None], m.batches, 0.0))
    return replace(i, mean=np.where(k, i.mean, 0.0), moments=m, mask=keep)


def _stack(label: str, pics: list[Picture]) -> Input:
    first = pics[0]
    vals = []
    for p in pics:
        _size(p, first)
        v = _value(p, "a render in a stack")
        _finite(p.path, v, "pixel")
        vals.append(v)
    x = np.stack(vals)                      # (n, H, W, 3)
    n = x.shape[0]
    mean = x.mean(axis=0)
    var = x.var(axis=0, ddof=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        m3 = ((x - mean) ** 3).mean(axis=0)
        m2 = ((x - mean) ** 2).mean(axis=0)
        skew = np.where(m2 > 0, m3 / m2 ** 1.5, np.nan) if n >= 3 else np.full_like(mean, np.nan)
    moments = ImageMoments(mean, var / n, skew, np.full(mean.shape[:2], n), batches=x)
    spps = {p.spp for p in pics}
    spp = float(spps.pop()) if len(spps) == 1 and None not in spps else None
    return Input(label, tuple(p.path for p in pics), "stack", mean, moments, spp, max(p.rounding for p in pics),
                 _mask(pics))


def read_input(label: str, role: str, variance: Path | None = None) -> Input:
    """TEST or REFERENCE (role "test" or "reference") from its command-line argument; a TEST
    without any variance is refused (HarnessError)."""
    paths = expand(label)
    option = f"--{role}-variance"
    if len(paths) > 1:
        if variance is not None:
            raise HarnessError(f"{option} {variance}: goes with a single {role} image, not a stack of {len(paths)}; "
                               "drop it (a stack's variances come from its renders)")
        return _stack(label, [read_picture(p) for p in paths])
    p = read_picture(paths[0])
    if p.has(SUM) and not p.has(RGB):
        if variance is not None:
            raise HarnessError(f"{option} {variance}: {p.path} holds sums, whose variances come from sum2; drop it")
        m, spp = _from_sums(p)
        return Input(label, (p.path,), "sums", m.mean, m, spp, p.rounding, _mask([p]))
    mask = _mask([p])
    mean = p.need(RGB, "an image")
    if mask is not None:                  # what is left out need not be finite
        mean = np.where(mask[..., None], mean, 0.0)
    _finite(p.path, mean, "pixel")
    if variance is not None:
        v = read_picture(variance)
        _size(v, p)
        sem2 = v.stack(VARIANCE) if v.has(VARIANCE) else v.need(RGB, f"{option}")
    elif p.has(VARIANCE):
        sem2 = p.stack(VARIANCE)
        v = p
    else:
        if role == "test":
            raise HarnessError(f"{p.path}: an image without variances cannot be tested; give variance.R/G/B "
                               f"channels, {option} FILE, a stack of independent renders (a folder, a glob or a "
                               "comma list), or sums (sum.*, sum2.* and a count)")
        return Input(label, (p.path,), "exact", mean, None, None, p.rounding, mask)
    _finite(v.path, sem2, "variance")
    if np.any(sem2 < 0):
        raise HarnessError(f"{v.path}: {int((sem2 < 0).sum())} negative variance values; variances are squared "
                           "standard errors, >= 0")
    n = np.full(mean.shape[:2], float(p.spp) if p.spp else math.nan)
    m = ImageMoments(mean, sem2, np.full_like(mean, np.nan), n)
    return Input(label, (p.path,), "mean+variance", mean, m, float(p.spp) if p.spp else None, p.rounding, mask)


def check_sizes(test: Input, reference: Input) -> None:
    if test.shape != reference.shape:
        (h, w), (rh, rw) = test.shape, reference.shape
        raise HarnessError(f"{test.paths[0]}: {w}×{h} pixels but the reference {reference.paths[0]} is {rw}×{rh}; "
                           "render both at the same resolution")
