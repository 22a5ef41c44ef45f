"""A transport case's checks: finite samples, no path cut at the safety depth, and its blocks
against the truth (z) or against another render of the same scene (Welch). Each block test
enters the run's Holm procedure as one p-value, Holm's smallest over its blocks and channels,
so the family-wise rate holds over blocks, channels and cases together."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..core.verdicts import RESOLUTION, Check, VerdictMixin
from ..images.stats import ImageTest, compare_renders, compare_to_truth
from .run import TransportRun


@dataclass(frozen=True)
class TransportVerdict(VerdictMixin):
    run: TransportRun
    checks: tuple[Check, ...] = field(default_factory=tuple)
    tests: tuple[ImageTest, ...] = ()
    sequential: dict | None = None       # a sequential render's looks (sequential.py), or why it ran fixed-n


def _zs(z) -> str:
    return "/".join(f"{x:+.2f}" for x in z)


def examine_transport(run: TransportRun) -> TransportVerdict:
    s = run.sums
    checks = [
        Check("finite", "fail" if s.non_finite else "pass", None,
              f"{s.non_finite} of {run.trials} samples were not finite (NaN or Inf)" if s.non_finite
              else "every sample finite"),
        Check("path_cap", "fail" if s.capped else "pass", None,
              f"{s.capped} paths reached the safety depth and were cut" if s.capped
              else "no path reached the safety depth"),
    ]
    tests: list[ImageTest] = []
    if run.truth is not None:
        t = compare_to_truth(run.moments, run.truth.mean, run.truth.error, RESOLUTION["float"])
        tests.append(t)
        checks.append(Check("blocks", "pending", t.p_value, t.summary()))
        checks.append(Check("image", "pending", t.image_p_value,
                            f"whole-image mean against the truth: z = {_zs(t.image_z)}, p = {t.image_p_value:.3g} "
                            "(Bonferroni over channels)"))
    if run.solution is not None:
        # truncated at max_depth: biased by design; against the untruncated truth the bias should
        # show (`expect = "biased"` makes finding it the expected outcome, as for truncated walks)
        sol = compare_to_truth(run.moments, run.solution.mean, run.solution.error, RESOLUTION["float"])
        bias = run.truth.mean.mean(axis=(0, 1)) - run.solution.mean.mean(axis=(0, 1)) if run.truth is not None \
            else None
        checks.append(Check("solution", "pending", sol.image_p_value,
                            f"whole-image mean against the untruncated truth: z = {_zs(sol.image_z)}"
                            + ("; theory's truncation bias " + "/".join(f"{x:+.3g}" for x in bias) if bias is not None
                               else "")))
    return TransportVerdict(run, tuple(checks), tuple(tests))


def agree(v: TransportVerdict, o: TransportVerdict) -> TransportVerdict:
    """Welch's block test of v's render against another render of the same scene, o."""
    other = o.run.case.id
    t = compare_renders(v.run.moments, o.run.moments, other, RESOLUTION["float"])
    return replace(v, tests=v.tests + (t,), checks=v.checks + (
        Check("agreement", "pending", t.p_value, t.summary()),
        Check("agreement_image", "pending", t.image_p_value,
              f"whole-image mean against {other}'s: z = {_zs(t.image_z)}, p = {t.image_p_value:.3g} "
              "(Bonferroni over channels)")))
