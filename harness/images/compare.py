"""The `images` command's statistics: TEST against REFERENCE block by block and as a whole.

Blocks: side×side pixels, the same for both images; the smallest power of two whose block means
are near-normal (stats.block_side: the t test's tail at the blocks' Bonferroni quantile within
20 % of nominal, from the block means' skewness where sum3 gives it), grown until a block finds
a 5 % bias: for sums or an `spp` attribute, from the samples (at least 4096 a block); for a stack,
from the renders, each render's pixel one sample with the skewness measured over the stack (at
least STACK_MIN_SAMPLES render-pixels a block); for means with variances and no sample count,
UNKNOWN_SPP_SIDE. --block overrides.

Tests: a block's difference over its standard error. Two renders: Welch's test, with Student's
t and the Welch–Satterthwaite degrees of freedom where a variance comes from a stack (a block's
variance from n renders has n − 1 degrees of freedom), else normal. An exact reference (no
variance): a one-sample test, z (or t) against it. The whole image's mean is tested too.

Verdict: Holm over every block and channel gives the blocks' p-value; Holm over it and the
whole image's (Bonferroni over channels) gives the verdict at family-wise alpha. Where they
differ: Benjamini–Hochberg q-values over blocks and channels, a map of the blocks found at
false-discovery rate `fdr`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import special

from .inputs import Input, check_sizes
from .stats import BLOCK_TARGET, CHANNELS, MIN_BLOCK_SAMPLES, ImageTest, block_side, compare_renders, compare_to_truth

STACK_MIN_SAMPLES = 64      # render-pixels a block, for a stack (its variance's accuracy is the t's business)
UNKNOWN_SPP_SIDE = 8        # block side for means with variances and no sample count
DEFAULT_ALPHA = 0.01


@dataclass(frozen=True)
class ImageComparison:
    test: Input
    reference: Input
    result: ImageTest
    alpha: float
    fdr: float
    q: np.ndarray               # (by, bx, 3) Benjamini–Hochberg q-values
    side_reason: str

    @property
    def blocks_p(self) -> float:
        return self.result.p_value

    @property
    def image_p(self) -> float:
        return self.result.image_p_value

    @property
    def p_value(self) -> float:
        """Holm over the blocks' p-value and the whole image's."""
        return float(min(1.0, 2 * min(self.blocks_p, self.image_p)))

    @property
    def same(self) -> bool:
        return self.p_value > self.alpha

    @property
    def z_equivalent(self) -> np.ndarray:
        """Each block's statistic as the normal z of equal two-sided p (t with few degrees of freedom
        reads as a smaller z), signed."""
        with np.errstate(divide="ignore"):
            return np.sign(self.result.z) * -special.ndtri(np.clip(self.result.p / 2, 1e-300, 0.5))

    @property
    def worst(self) -> dict:
        t = self.result
        i = np.unravel_index(int(np.argmin(t.p)), t.p.shape)
        dof = float(np.broadcast_to(t.dof, t.p.shape)[i])
        return {"row": int(i[0]), "col": int(i[1]), "channel": CHANNELS[i[2]], "statistic": float(t.z[i]),
                "z": float(self.z_equivalent[i]), "p": float(t.p[i]), "holm": float(t.adjusted[i]),
                "dof": dof if math.isfinite(dof) else None, "x0": int(i[1] * t.side), "y0": int(i[0] * t.side)}

    @property
    def discoveries(self) -> np.ndarray:
        """(by, bx): blocks where some channel's q <= fdr."""
        return self.q.min(axis=-1) <= self.fdr

    def detectable_bias(self) -> tuple[float, float]:
        return self.result.detectable_bias(self.alpha / 2)

    def summary(self) -> str:
        t, w = self.result, self.worst
        d_abs, d_rel = self.detectable_bias()
        h, wd = self.test.shape
        stat = f"t = {w['statistic']:+.2f} ({w['dof']:.0f} dof, z-equivalent {w['z']:+.2f})" if w["dof"] else \
            f"z = {w['z']:+.2f}"
        return (f"{'same' if self.same else 'DIFFER'}: p = {self.p_value:.3g} at alpha {self.alpha:g} "
                f"({wd}×{h} px, {t.blocks} blocks of {t.side}×{t.side}; worst block at x={w['x0']}, y={w['y0']} "
                f"{w['channel']}: {stat}, Holm p = {self.blocks_p:.3g}; whole image z = "
                + "/".join(f"{x:+.2f}" for x in t.image_z) + f", p = {self.image_p:.3g}; "
                f"{int(self.discoveries.sum())} blocks differ at FDR {self.fdr:g}; detectable bias per pixel "
                f"{d_abs:.3g} ({100 * d_rel:.2g} % of the reference's mean))")


def benjamini_hochberg(p: np.ndarray) -> np.ndarray:
    """BH-adjusted p-values (q-values), same shape as p."""
    flat = np.asarray(p, dtype=np.float64).ravel()
    m = flat.size
    if not m:
        return np.asarray(p, dtype=np.float64)
    order = np.argsort(flat)
    ranked = flat[order] * m / np.arange(1, m + 1)
    q = np.minimum.accumulate(ranked[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(q, 1.0)
    return out.reshape(np.shape(p))


def _side_of(inp: Input) -> tuple[int | None, str]:
    m = inp.moments
    if m is None:
        return None, ""
    if inp.kind == "stack":
        return block_side(m, STACK_MIN_SAMPLES), (
            f"{inp.renders} renders: each render's pixel a sample, skewness from the stack, "
            f"at least {STACK_MIN_SAMPLES} render-pixels a block, block means normal enough for the "
            f"blocks' Bonferroni quantile, grown until a block finds a {BLOCK_TARGET:.0%} bias")
    if not np.all(np.isfinite(m.n)):
        return UNKNOWN_SPP_SIDE, f"no sample count (no spp attribute): {UNKNOWN_SPP_SIDE} px"
    skew = "skewness from sum3" if np.isfinite(m.skewness).any() else "no skewness given"
    return block_side(m), (f"{np.median(m.n):g} spp, {skew}: at least {MIN_BLOCK_SAMPLES} samples a block, "
                           "block means normal enough for the blocks' Bonferroni quantile, grown until a block finds "
                           f"a {BLOCK_TARGET:.0%} bias")


def compare_images(test: Input, reference: Input, alpha: float = DEFAULT_ALPHA, fdr: float | None = None,
                   side: int | None = None, resolution: float = 0.0) -> ImageComparison:
    """TEST against REFERENCE (module doc). `resolution`: relative differences not tested, beyond
    the storage formats' rounding."""
    check_sizes(test, reference)
    if test.exact:
        raise ValueError("the test image needs a variance")     # inputs.read_input refuses it first
    fdr = alpha if fdr is None else fdr
    if side:
        reason = "--block"
    else:
        sides = [s for s in (_side_of(test), _side_of(reference)) if s[0]]
        side, reason = max(sides, key=lambda s: s[0])
    side = min(side, max(test.shape))
    res = max(resolution, test.rounding, reference.rounding)
    student = test.kind == "stack" or reference.kind == "stack"
    if reference.exact:
        t = compare_to_truth(test.moments, reference.mean, np.zeros_like(reference.mean), res, side=side,
                             student=student)
        t = replace(t, against="reference")
    else:
        t = compare_renders(test.moments, reference.moments, "reference", res, side=side, student=student)
    return ImageComparison(test, reference, t, alpha, fdr, benjamini_hochberg(t.p), reason)

