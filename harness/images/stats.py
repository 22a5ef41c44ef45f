"""Statistics on images (no OpenCL): per-pixel means and their squared standard errors,
blocks of pixels sized so that block means are near-normal, z tests of blocks against a
truth and Welch tests against another render, with Holm over blocks and channels.

A block's mean is the average of its pixels' means; its variance, the sum of their squared
standard errors over B² (B pixels), or, for a render that splats, the variance of the block's
mean over independent batch images. With N samples in a block, the block mean's skewness is the
samples' γ/√N, so the block side is the smallest power of two with |γ|/√N <= SKEW_TARGET
and at least MIN_BLOCK_SAMPLES samples (so its variance estimate is itself accurate).

With `student=True` the tests allow for variances that are themselves estimated from few
independent renders (batches): a block's variance from B batches has B − 1 degrees of freedom, a
difference of two renders' blocks the Welch–Satterthwaite degrees of freedom, and p-values come
from Student's t. Without batches the degrees of freedom are taken as infinite (a block's variance
pools thousands of samples), as `run` does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.statistics import POWER, holm, norm_ppf
from scipy import special

SKEW_TARGET = 0.1          # skewness of a block mean: the normal approximation's error is ~γ/6 in p
MIN_BLOCK_SAMPLES = 4096   # samples per block: the block variance to ±2 %
CHANNELS = ("R", "G", "B")


@dataclass(frozen=True)
class ImageMoments:
    """Per pixel and channel: the mean of the samples, its squared standard error, and the
    samples' skewness (NaN where undefined)."""
    mean: np.ndarray        # (H, W, 3)
    sem2: np.ndarray        # (H, W, 3): the variance of the mean, not of one sample
    skewness: np.ndarray    # (H, W, 3)
    n: np.ndarray           # (H, W) samples
    batches: np.ndarray | None = None   # (B, H, W, 3): independent batch images of a splatting render,
                                        # whose pixels are correlated within a batch

    @classmethod
    def from_sums(cls, s1: np.ndarray, s2: np.ndarray, s3: np.ndarray, n: np.ndarray,
                  batches: np.ndarray | None = None) -> "ImageMoments":
        """From per-pixel sums of n samples (of a splatting render: its batch images' sums)."""
        nn = np.maximum(n, 1)[..., None].astype(np.float64)
        mean = s1 / nn
        m2 = np.maximum(s2 / nn - mean * mean, 0.0)
        m3 = s3 / nn - 3 * mean * s2 / nn + 2 * mean ** 3
        var = m2 * nn / np.maximum(nn - 1, 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            skew = np.where(m2 > 0, m3 / m2 ** 1.5, np.nan)
        return cls(mean, var / nn, skew, n, batches)

    def block_variance(self, side: int) -> np.ndarray:
        """The variance of each side×side block's mean: from the batches' block means where the
        pixels of a batch are correlated (one light path splats into many), else the sum of the
        pixels' squared standard errors over the block's pixel count squared."""
        if self.batches is None:
            s, cnt = block_sums(self.sem2, side)
            return s / cnt[..., None] / cnt[..., None]
        B = self.batches.shape[0]
        cnt = block_sums(self.sem2[..., :1], side)[1][None, ..., None]
        means = np.stack([block_sums(b, side)[0] for b in self.batches]) / cnt
        return means.var(axis=0, ddof=1) / B

    def block_dof(self) -> float:
        """Degrees of freedom of block_variance: B − 1 with B batches, else infinite."""
        return float(self.batches.shape[0] - 1) if self.batches is not None else math.inf

    @property
    def image_variance(self) -> np.ndarray:
        """(3,): the variance of the whole image's mean, as block_variance."""
        if self.batches is None:
            return self.sem2.sum(axis=(0, 1)) / self.sem2[..., 0].size ** 2
        return self.batches.mean(axis=(1, 2)).var(axis=0, ddof=1) / self.batches.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.mean.shape[:2]


def block_side(m: ImageMoments, min_samples: float = MIN_BLOCK_SAMPLES) -> int:
    """The smallest power-of-two block side whose block means are near-normal (module doc);
    the skewness is a high quantile over pixels, so most blocks are better than the target."""
    spp = float(np.median(m.n))
    sk = np.abs(m.skewness[np.isfinite(m.skewness)])
    gamma = float(np.quantile(sk, 0.9)) if sk.size else 0.0
    need = max(min_samples, (gamma / SKEW_TARGET) ** 2)
    side, top = 1, max(m.shape)
    while side * side * spp < need and side < top:
        side *= 2
    return side


def block_sums(a: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Sums of a (H, W, ...) over side×side blocks (partial blocks at the right and bottom
    edges), and the pixel count of each block."""
    H, W = a.shape[:2]
    by, bx = math.ceil(H / side), math.ceil(W / side)
    pad = np.zeros((by * side, bx * side) + a.shape[2:])
    pad[:H, :W] = a
    s = pad.reshape(by, side, bx, side, *a.shape[2:]).sum(axis=(1, 3))
    cnt = np.zeros((by * side, bx * side))
    cnt[:H, :W] = 1
    return s, cnt.reshape(by, side, bx, side).sum(axis=(1, 3))


def _two_sided(excess: np.ndarray, var: np.ndarray, dof=math.inf) -> tuple[np.ndarray, np.ndarray]:
    """z (or Student's t with `dof` degrees of freedom) and its two-sided p-value."""
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(var > 0, excess / np.sqrt(var), np.where(excess == 0, 0.0, np.sign(excess) * np.inf))
    if np.all(np.isinf(dof)):
        return z, 2 * special.ndtr(-np.abs(z))
    return z, 2 * special.stdtr(dof, -np.abs(z))


def welch_dof(va: np.ndarray, dof_a: float, vb: np.ndarray, dof_b: float) -> np.ndarray:
    """Welch–Satterthwaite degrees of freedom of va + vb, variances estimated with dof_a and dof_b
    degrees of freedom (infinite: known)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        den = (va * va / dof_a if math.isfinite(dof_a) else 0.0) + (vb * vb / dof_b if math.isfinite(dof_b) else 0.0)
        nu = np.where(den > 0, (va + vb) ** 2 / np.where(den > 0, den, 1.0), math.inf)
    return np.maximum(nu, min(dof_a, dof_b))


@dataclass(frozen=True)
class ImageTest:
    """Blocks of one image tested against a truth or a second render."""
    against: str                 # "truth" or the other case's id
    side: int                    # block side in pixels
    z: np.ndarray                # (by, bx, 3) signed
    p: np.ndarray                # (by, bx, 3) raw two-sided
    adjusted: np.ndarray         # Holm over blocks and channels
    block_se: np.ndarray         # (by, bx, 3) standard error of each block mean
    block_reference: np.ndarray  # (by, bx, 3) the truth's (or other render's) block mean
    image_z: np.ndarray          # (3,) the whole image's mean, per channel
    image_p: np.ndarray
    dof: np.ndarray | float = math.inf        # (by, bx, 3) degrees of freedom of each block's t (inf: z)
    image_dof: np.ndarray | float = math.inf  # (3,)

    @property
    def blocks(self) -> int:
        return int(self.p[..., 0].size)

    @property
    def p_value(self) -> float:
        """Holm's smallest adjusted p over blocks and channels: the p-value of 'no block differs'."""
        return float(self.adjusted.min()) if self.adjusted.size else 1.0

    @property
    def image_p_value(self) -> float:
        return float(min(1.0, 3 * self.image_p.min()))

    def rejected_fraction(self, alpha: float) -> float:
        return float((self.adjusted.min(axis=-1) <= alpha).mean())

    def detectable_bias(self, alpha: float, power: float = POWER) -> tuple[float, float]:
        """The bias per pixel, uniform over one block, that the block test finds with the given
        power at family-wise alpha (Bonferroni over blocks and channels): the median over blocks,
        absolute and relative to the reference image's mean (dark blocks would make a
        block-by-block ratio meaningless)."""
        nu = float(np.median(self.dof))
        if math.isinf(nu):
            q = norm_ppf(1 - alpha / (2 * self.p.size)) + norm_ppf(power)
        else:   # Student's t: the noncentral t's quantile shifted by the central one's (close for ν ≥ 5)
            q = float(special.stdtrit(nu, 1 - alpha / (2 * self.p.size)) + special.stdtrit(nu, power))
        d = float(np.median(q * self.block_se))
        ref = float(np.mean(np.abs(self.block_reference)))
        return d, d / ref if ref > 0 else math.nan

    def summary(self) -> str:
        worst = np.unravel_index(int(np.argmin(self.p)), self.p.shape)
        return (f"{self.blocks} blocks of {self.side}×{self.side} px against {self.against}: worst block "
                f"(row {worst[0]}, col {worst[1]}, {CHANNELS[worst[2]]}) z = {self.z[worst]:+.2f}, "
                f"Holm p = {self.p_value:.3g}; whole image z = " + "/".join(f"{x:+.2f}" for x in self.image_z))


def _compare(against: str, side: int, diff: np.ndarray, var: np.ndarray, image_var: np.ndarray, ref: np.ndarray,
             error: np.ndarray, resolution: float, dof=math.inf, image_dof=math.inf) -> ImageTest:
    """Per-pixel differences `diff` whose side×side block means have variances `var` (and the
    whole image's mean `image_var`), against a reference `ref` known to within `error`: z of
    every block and of the whole image. Differences within the error plus `resolution`
    (relative to the reference) are not tested."""
    cnt = block_sums(diff[..., :1], side)[1][..., None]

    def block_mean(a: np.ndarray) -> np.ndarray:
        return block_sums(a, side)[0] / cnt

    def z_p(d: np.ndarray, v: np.ndarray, e: np.ndarray, r: np.ndarray, nu) -> tuple[np.ndarray, np.ndarray]:
        return _two_sided(np.sign(d) * np.maximum(0.0, np.abs(d) - (e + resolution * np.abs(r))), v, nu)

    d, r = block_mean(diff), block_mean(ref)
    z, p = z_p(d, var, block_mean(error), r, dof)
    _, adj = holm(p.ravel().tolist(), 0.05)
    P = diff[..., 0].size
    iz, ip = z_p(diff.sum(axis=(0, 1)) / P, image_var, error.sum(axis=(0, 1)) / P, ref.sum(axis=(0, 1)) / P,
                 image_dof)
    return ImageTest(against, side, z, p, np.array(adj).reshape(p.shape), np.sqrt(var), r, iz, ip, dof, image_dof)


def compare_to_truth(m: ImageMoments, truth: np.ndarray, truth_error: np.ndarray, resolution: float,
                     side: int | None = None, student: bool = False) -> ImageTest:
    """Block means against the truth's block means. Differences below the truth's own error
    plus `resolution` (relative: float arithmetic) are not tested. student: t with the
    moments' block_dof (module doc)."""
    side = side or block_side(m)
    nu = m.block_dof() if student else math.inf
    return _compare("truth", side, m.mean - truth, m.block_variance(side), m.image_variance, truth, truth_error,
                    resolution, nu, nu)


def compare_renders(a: ImageMoments, b: ImageMoments, other: str, resolution: float,
                    side: int | None = None, student: bool = False) -> ImageTest:
    """Welch's test of block means of two independent renders of the same scene (the
    block variance has thousands of degrees of freedom, so its z is normal; with
    student=True, Student's t with the Welch–Satterthwaite degrees of freedom)."""
    if a.shape != b.shape:
        raise ValueError(f"images of different sizes: {a.shape} and {b.shape}")
    side = side or max(block_side(a), block_side(b))
    va, vb = a.block_variance(side), b.block_variance(side)
    ia, ib = a.image_variance, b.image_variance
    nu = inu = math.inf
    if student:
        nu = welch_dof(va, a.block_dof(), vb, b.block_dof())
        inu = welch_dof(ia, a.block_dof(), ib, b.block_dof())
    return _compare(other, side, a.mean - b.mean, va + vb, ia + ib, b.mean, np.zeros_like(b.mean), resolution,
                    nu, inu)
