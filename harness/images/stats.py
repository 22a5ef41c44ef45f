"""Statistics on images (no OpenCL): per-pixel means and their squared standard errors,
blocks of pixels sized so that block means are near-normal, z tests of blocks against a
truth and Welch tests against another render, with Holm over blocks and channels.

A block's mean is the average of its pixels' means; its variance, the sum of their squared
standard errors over B² (B pixels), or, for a render that splats, the variance of the block's
mean over independent batch images. The block side is the smallest power of two whose block
means are normal enough for the test's most extreme quantile: a studentized mean of skewness
γ_m (the block mean's own skewness, γ/√N for N samples of skewness γ) has a two-sided tail at x
too heavy by the relative amount x²(x⁴ + 2x² − 3)·γ_m²/18 (Hall's Edgeworth expansion of the
t statistic; theory.md §16), which at the Bonferroni quantile over the blocks, x ≈ 4.4 for 256
blocks, is ~1000·γ_m²: γ_m = 0.1 would double the false alarms there, so the rule keeps the
excess below TAIL_EXCESS. Without batches, a block also holds at least MIN_BLOCK_SAMPLES
samples, so that its variance estimate is itself accurate. From there blocks double while the
bias they would find (uniform over a block, with power POWER at family-wise 1 %) exceeds
BLOCK_TARGET of the image's mean: the finest blocks that are both valid and able to see a 5 %
error, where the samples allow.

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

TAIL_EXCESS = 0.2          # the most the t test's two-sided tail may exceed nominal, at the blocks' quantile
BLOCK_EXCESS = 10.0        # a block whose own excess is larger is not tested (too few samples hit it: _compare)
MIN_SKEW_BATCHES = 64      # batches enough to read the block means' skewness from them
DESIGN_ALPHA = 0.01        # the level at which that quantile is taken (Bonferroni over blocks and channels)
MIN_BLOCK_SAMPLES = 4096   # samples per block: the block variance to ±2 %
BLOCK_TARGET = 0.05        # blocks grow until a bias of this fraction, uniform over a block, is found (module doc)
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


def tail_excess(x: float, skew: float) -> float:
    """The relative excess of P(|T| > x) over the normal's for the studentized mean of skewness
    `skew`: Hall's (1987) n⁻¹ term for the skewness (the kurtosis term lowers it; left out, so
    the rule errs towards larger blocks), with γ²/n written as the mean's own skewness squared."""
    return x * x * (x ** 4 + 2 * x * x - 3) * skew * skew / 18


def block_skewness(m: ImageMoments, side: int) -> np.ndarray:
    """(by, bx, 3): the skewness of each side×side block's mean estimate. From the pixels' third
    cumulants (κ3 of a pixel mean is κ3/n²), exact for a sum of independent pixel means; for a
    render that splats into MIN_SKEW_BATCHES batches or more (its pixels correlated within a
    batch), from the sample skewness of the block's batch means over √B, its squared sampling
    noise under normality (6/B) removed and pooled over blocks (64 values are too few to read
    one block's). A stack of a few renders has independent pixels, and too few batches."""
    if m.batches is None or m.batches.shape[0] < MIN_SKEW_BATCHES:
        with np.errstate(invalid="ignore", divide="ignore"):
            g = _pixel_cumulant_sums(m, side) / block_sums(m.sem2, side)[0] ** 1.5
        return np.nan_to_num(g)
    B = m.batches.shape[0]
    means = np.stack([block_sums(b, side)[0] for b in m.batches])
    c = means - means.mean(axis=0)
    m2, m3 = (c ** 2).mean(axis=0), (c ** 3).mean(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        g2 = np.nan_to_num(m3 * m3 / m2 ** 3)
    noise = 6.0 * (B - 2) / ((B + 1) * (B + 3))
    pooled = max(0.0, float(g2.mean()) - noise)
    return np.full(g2.shape, math.sqrt(pooled / B))


def _pixel_cumulant_sums(m: ImageMoments, side: int) -> np.ndarray:
    """(by, bx, 3): the third cumulant of each side×side block's summed pixel means, from the
    pixels' own (κ3 of a pixel mean is κ3/n²)."""
    n = np.maximum(m.n, 1)[..., None]
    return block_sums(np.nan_to_num(m.skewness) * m.sem2 ** 1.5 / np.sqrt(n), side)[0]


def block_third_cumulant(m: ImageMoments, side: int) -> np.ndarray | None:
    """As _pixel_cumulant_sums, for _compare's per-block rule; None with batches: a render that
    splats has pixels correlated within a batch, and a stack of a few renders' skewness is
    mostly noise."""
    return None if m.batches is not None else _pixel_cumulant_sums(m, side)


def detectable(se: np.ndarray, ref: float, tests: int, alpha: float, dof: float = math.inf,
               power: float = POWER) -> tuple[float, float]:
    """The bias found with `power` by a two-sided test at level alpha/tests (Bonferroni) whose
    statistic has standard error `se` (the median over blocks), absolute and relative to `ref`."""
    if math.isinf(dof):
        q = norm_ppf(1 - alpha / (2 * tests)) + norm_ppf(power)
    else:   # Student's t: the noncentral t's quantile shifted by the central one's (close for ν ≥ 5)
        q = float(special.stdtrit(dof, 1 - alpha / (2 * tests)) + special.stdtrit(dof, power))
    d = float(np.median(q * se))
    return d, d / ref if ref > 0 else math.nan


def block_side(m: ImageMoments, min_samples: float = MIN_BLOCK_SAMPLES, target: float = BLOCK_TARGET) -> int:
    """The smallest power-of-two block side whose block means are normal enough, grown while its
    blocks could not find a bias of `target` (module doc). The normality is judged at the 90 %
    quantile of the blocks' skewness, so most blocks are better."""
    spp = float(np.median(m.n))
    side, top = 1, max(m.shape)
    ref = float(np.mean(np.abs(m.mean)))
    valid = False
    while side < top:
        if valid or m.batches is not None or side * side * spp >= min_samples:
            if not valid:
                g = np.abs(block_skewness(m, side))
                x = norm_ppf(1 - DESIGN_ALPHA / (2 * g.size))
                valid = tail_excess(x, float(np.quantile(g, 0.9))) <= TAIL_EXCESS
            if valid:
                var = m.block_variance(side)
                _, rel = detectable(np.sqrt(var), ref, var.size, DESIGN_ALPHA, m.block_dof())
                if not rel > target:        # NaN (a black image) stops too
                    break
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
    image_se2: np.ndarray | None = None       # (3,) the whole image mean's squared standard error
    untested: int = 0                         # blocks × channels without variance whose mean differs (_compare)
    skewed: int = 0                           # blocks × channels too skewed to test (_compare)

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
        return detectable(self.block_se, float(np.mean(np.abs(self.block_reference))), self.p.size, alpha,
                          float(np.median(self.dof)), power)

    def image_detectable_bias(self, alpha: float, power: float = POWER) -> tuple[float, float]:
        """As detectable_bias, for the whole image's mean (Bonferroni over its channels)."""
        se = np.sqrt(self.image_se2)
        return detectable(se, float(np.mean(np.abs(self.block_reference))), se.size, alpha,
                          float(np.median(self.image_dof)), power)

    def summary(self) -> str:
        worst = np.unravel_index(int(np.argmin(self.p)), self.p.shape)
        return (f"{self.blocks} blocks of {self.side}×{self.side} px against {self.against}: worst block "
                f"(row {worst[0]}, col {worst[1]}, {CHANNELS[worst[2]]}) z = {self.z[worst]:+.2f}, "
                f"Holm p = {self.p_value:.3g}; whole image z = " + "/".join(f"{x:+.2f}" for x in self.image_z)
                + (f"; {self.untested} block channels without variance differ from {self.against} and are not tested"
                   if self.untested else "")
                + (f"; {self.skewed} block channels too skewed to test (few samples hit them: edges of small lights)"
                   if self.skewed else ""))


def _compare(against: str, side: int, diff: np.ndarray, var: np.ndarray, image_var: np.ndarray, ref: np.ndarray,
             error: np.ndarray, resolution: float, dof=math.inf, image_dof=math.inf,
             k3: np.ndarray | None = None) -> ImageTest:
    """Per-pixel differences `diff` whose side×side block means have variances `var` (and the
    whole image's mean `image_var`), against a reference `ref` known to within `error`: z of
    every block and of the whole image. Differences within the error plus `resolution`
    (relative to the reference) are not tested, nor are blocks whose own skewness (from `k3`,
    the third cumulant of the blocks' summed differences) puts their tail excess above
    BLOCK_EXCESS."""
    cnt = block_sums(diff[..., :1], side)[1][..., None]

    def block_mean(a: np.ndarray) -> np.ndarray:
        return block_sums(a, side)[0] / cnt

    def z_p(d: np.ndarray, v: np.ndarray, e: np.ndarray, r: np.ndarray, nu) -> tuple[np.ndarray, np.ndarray]:
        return _two_sided(np.sign(d) * np.maximum(0.0, np.abs(d) - (e + resolution * np.abs(r))), v, nu)

    d, r = block_mean(diff), block_mean(ref)
    z, p = z_p(d, var, block_mean(error), r, dof)
    # a block whose samples were all equal (no variance) but whose mean is not its reference's:
    # a sliver of light that no sample hit, or a constant wrong value; its samples cannot say
    # which (the chance of missing a rare value is unbounded without a bound on the values), so
    # it is not tested; a wrong constant shows in the whole image's test (and in its neighbours)
    silent = ~np.isfinite(z)
    # a block that few samples hit (a pixel that one path of thousands found the edge of a small
    # light through): its mean is far from normal and its variance estimate says little (one
    # hit: the block mean's skewness ~1, a tail excess in the hundreds); the block side is chosen
    # for the image's blocks at large, so these are left to the whole image's test
    skewed = np.zeros(z.shape, bool)
    if k3 is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.nan_to_num(k3 / (cnt * cnt * cnt) / var ** 1.5)
        skewed = ~silent & (tail_excess(norm_ppf(1 - DESIGN_ALPHA / (2 * z.size)), g) > BLOCK_EXCESS)
    off = silent | skewed
    z, p = np.where(off, 0.0, z), np.where(off, 1.0, p)
    _, adj = holm(p.ravel().tolist(), 0.05)
    P = diff[..., 0].size
    iz, ip = z_p(diff.sum(axis=(0, 1)) / P, image_var, error.sum(axis=(0, 1)) / P, ref.sum(axis=(0, 1)) / P,
                 image_dof)
    return ImageTest(against, side, z, p, np.array(adj).reshape(p.shape), np.sqrt(var), r, iz, ip, dof, image_dof,
                     image_var, int(silent.sum()), int(skewed.sum()))


def compare_to_truth(m: ImageMoments, truth: np.ndarray, truth_error: np.ndarray, resolution: float,
                     side: int | None = None, student: bool = False) -> ImageTest:
    """Block means against the truth's block means. Differences below the truth's own error
    plus `resolution` (relative: float arithmetic) are not tested. student: t with the
    moments' block_dof (module doc)."""
    side = side or block_side(m)
    nu = m.block_dof() if student else math.inf
    return _compare("truth", side, m.mean - truth, m.block_variance(side), m.image_variance, truth, truth_error,
                    resolution, nu, nu, block_third_cumulant(m, side))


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
    ka, kb = block_third_cumulant(a, side), block_third_cumulant(b, side)
    k3 = None if ka is None or kb is None else ka - kb      # κ3 of a difference of independent means
    return _compare(other, side, a.mean - b.mean, va + vb, ia + ib, b.mean, np.zeros_like(b.mean), resolution,
                    nu, inu, k3)
