"""A sampler run's checks (THEORY §13): every sample finite and in its domain, the density it
carries equal to pdf at it, ∫pdf against the fraction of successful samples, Pearson's χ² on
each grid, and with eval the weights: w·p = f at the samples, E[w] = ∫f, ∫f ≤ 1."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.statistics import PearsonTest, binomial_two_sided, norm_sf, pearson_test
from ..core.verdicts import RESOLUTION, Check, VerdictMixin
from .kernel import DENSITY_TOL, GROSS_TOL, MISMATCH_FRACTION
from .run import SamplerRun

MAX_QUADRATURE_BLUR = 0.5      # a cell's quadrature error, in its count's standard deviations, at most
                               # (it joins the cell's variance: beyond this, power is lost unseen)
DETECT_MASS = 0.1              # the detectable density error is over a tenth of the mass


@dataclass(frozen=True)
class SamplerVerdict(VerdictMixin):
    run: SamplerRun
    checks: tuple[Check, ...]
    tests: tuple[PearsonTest | None, ...]       # per grid (None where not applicable)

    @property
    def bad(self) -> int:
        s = self.run.stats
        return int(s["non_finite"] + s["outside"] + s["pdf_bad"])

    @property
    def counted(self) -> int:
        """Samples the χ² counts: all but those that are not samples at all (domain check)."""
        return self.run.samples - self.bad

    @property
    def caught(self) -> bool:
        """A twin is caught when a check it names (or, naming none, any check) fails."""
        names = self.run.case.fails
        return any(c.outcome == "fail" and (not names or any(c.name.startswith(f) for f in names)) for c in self.checks)

    @property
    def verdict(self) -> str:
        if self.run.case.expect == "fail":
            return "pass" if self.caught else "fail"
        return "fail" if self.failed else "pass"

    @property
    def failed_reasons(self) -> list[str]:
        if self.run.case.expect == "fail" and not self.caught:
            named = f" by {', '.join(self.run.case.fails)}" if self.run.case.fails else ""
            return [f"expected to fail{named} (expect = \"fail\"), but it was not caught"]
        return [f"{c.name}: {c.reason}" for c in self.checks if c.outcome == "fail"]

    def detectable_density_error(self, alpha: float, family_size: int) -> float | None:
        """Holm's first step is Bonferroni's α/m."""
        errs = [t.detectable_relative_error(alpha / max(1, family_size), self.counted, DETECT_MASS)
                for t in self.tests if t is not None]
        return min(errs) if errs else None


def _u(run: SamplerRun, key: str) -> str:
    u = run.u_at.get(key)
    return f"sample #{int(run.stats[key])} at u = ({u[0]:.9g}, {u[1]:.9g})" if u else ""


def examine(run: SamplerRun) -> SamplerVerdict:
    t, s, n = run.truth, run.stats, run.samples
    checks: list[Check] = []
    bad = int(s["non_finite"] + s["outside"] + s["pdf_bad"])
    if bad:
        checks.append(Check("domain", "fail", None,
                            f"{s['non_finite']} of {n} samples not finite (or with a negative density), "
                            f"{s['outside']} outside the {run.case.domain}, {s['pdf_bad']} where pdf is not finite "
                            f"or negative; the first is {_u(run, 'first_bad')}"))
    else:
        checks.append(Check("domain", "pass", None, f"all {n} samples finite and in the {run.case.domain}"))
    checks.append(_agreement(run, "density", "mismatch", "max_rel", "first_mismatch",
                             "carry a density that differs from pdf at the sample", "the density of every sample equals pdf there"))
    checks.append(_pdf_integral(run, bad))
    checks.append(_mean(run, n - bad - int(s["failed"])))
    counted = n - bad
    tests: list[PearsonTest | None] = []
    failed_e = counted * max(0.0, 1.0 - t.pdf_integral)
    for g, obs, mass, merr in zip(t.grids, run.grid_counts(), t.mass, t.mass_error):
        e = counted * mass
        with np.errstate(divide="ignore", invalid="ignore"):
            blur = float(np.max(np.where(e > 0, counted * merr / np.sqrt(e), 0.0), initial=0.0))
        name = f"chi2 {g.name}"
        if not np.isfinite(e).all() or blur > MAX_QUADRATURE_BLUR:
            why = ("pdf is not finite somewhere in the domain" if not np.isfinite(e).all() else
                   f"the quadrature of pdf is not accurate enough for {counted} samples (its error in a cell reaches "
                   f"{blur:.3g} of the count's standard deviation)")
            checks.append(Check(name, "not_applicable", None, why))
            tests.append(None)
            continue
        pt = pearson_test(np.append(obs, s["failed"]), np.append(e, failed_e),
                          np.append(counted * merr, counted * t.quadrature_error))
        tests.append(pt)
        checks.append(Check(name, "pending", pt.p_value,
                            f"X² = {pt.statistic:.6g} on {pt.dof} dof ({g.cells} cells, {pt.pooled} pooled"
                            f"{', and failed samples' if s['failed'] or failed_e >= 5 else ''}), p = {pt.p_value:.3g}"))
    if all(x is None for x in tests):
        # a test that cannot be made is not a pass: say why, and fail
        checks.append(Check("quadrature", "fail", None,
                            "no grid's χ² could be made: " + next(c.reason for c in checks if c.name.startswith("chi2"))
                            + f" (∫pdf = {t.pdf_integral:.6g} ± {t.quadrature_error:.2g}); fewer samples need less "
                            "accuracy, or the pdf's support has edges this quadrature cannot follow"))
    if run.case.has_eval:
        checks += _weights(run)
    return SamplerVerdict(run, tuple(checks), tuple(tests))


def _agreement(run: SamplerRun, name: str, count: str, largest: str, first: str, differ: str, agree: str) -> Check:
    """Two values every sample carries (density and pdf; weight × density and eval) agree to
    DENSITY_TOL relative, but in MISMATCH_FRACTION of the samples (a steep function's rounding
    where a float direction pins it only so well), and in every one to GROSS_TOL."""
    s, prec = run.stats, run.case.precision
    tol, gross = float(DENSITY_TOL[prec]), float(GROSS_TOL[prec])
    k, top = s[count], s[largest]
    if top > gross or k > MISMATCH_FRACTION * run.samples:
        return Check(name, "fail", None, f"{k} samples {differ} by more than {tol:g} relative (largest {top:.3g}); "
                                         f"the first is {_u(run, first)}")
    if k:
        return Check(name, "pass", None, f"{k} samples (at most {MISMATCH_FRACTION:g} of them are allowed) {differ} by "
                                         f"more than {tol:g} but none by {gross:g} (largest {top:.2g}): a steep "
                                         f"function's rounding; the first is {_u(run, first)}")
    return Check(name, "pass", None, f"{agree} (largest relative difference {top:.2g})")


def _pdf_integral(run: SamplerRun, bad: int) -> Check:
    t, n = run.truth, run.samples
    q = t.pdf_integral
    tol = max(2 * t.quadrature_error, RESOLUTION[run.case.precision])     # a pdf is rounded too
    ok = n - bad - int(run.stats["failed"])
    what = f"∫pdf = {q:.9g} (quadrature error ≤ {tol:.2g}); {ok} of {n} samples succeeded ({ok / n:.9g})"
    if not math.isfinite(q):
        return Check("pdf_integral", "fail", None, what + "; pdf is not finite somewhere in the domain")
    if q > 1 + tol:
        return Check("pdf_integral", "fail", None, what + "; a density integrates to at most 1: pdf is not normalised")
    lo, hi = max(0.0, q - tol), min(1.0, q + tol)
    p = max(binomial_two_sided(ok, n, x) for x in (lo, hi, min(hi, max(lo, ok / n))))
    return Check("pdf_integral", "pending", p, what + f", p = {p:.3g}")


def _mean(run: SamplerRun, ok: int) -> Check:
    """Hotelling's T² of the successful samples' mean point against ∫x pdf / ∫pdf: one test
    along the direction a smooth distortion moves the mass (a shift, a squeeze), which the χ²'s
    thousands of cells each see only a little of."""
    from scipy import stats
    t = run.truth
    d = 3 if run.case.domain == "sphere" else 2
    if ok < 2:
        return Check("mean", "not_applicable", None, "fewer than two successful samples")
    if not (np.isfinite(t.mean).all() and np.isfinite(t.mean_error).all()):
        return Check("mean", "not_applicable", None, "pdf is not finite somewhere in the domain: no mean to compare with")
    s1, s2 = run.moments()
    m = s1[:d] / ok
    cov = s2[:d, :d] / ok - np.outer(m, m)
    v = cov / ok + np.diag(t.mean_error[:d] ** 2)
    diff = m - t.mean[:d]
    rank = int(np.linalg.matrix_rank(v, tol=1e-12 * max(1e-300, float(np.abs(v).max()))))
    if rank == 0:
        p = 1.0 if np.allclose(diff, 0) else 0.0
        t2 = 0.0 if p else math.inf
    else:
        t2 = float(diff @ np.linalg.pinv(v, rcond=1e-12) @ diff)
        p = float(stats.chi2.sf(t2, rank))
    axes = "xyz"[:d]
    shown = ", ".join(f"{a} {x:.6g} (pdf: {y:.6g})" for a, x, y in zip(axes, m, t.mean[:d]))
    return Check("mean", "pending", p, f"the samples' mean point {shown}: T² = {t2:.4g} on {rank} dof, p = {p:.3g}")


def _weights(run: SamplerRun) -> list[Check]:
    t = run.truth
    out = []
    out.append(_agreement(run, "weight", "weight_mismatch", "max_weight_rel", "first_weight",
                          "have weight × density that differs from eval", "weight × density = eval at every sample"))
    albedo, aerr = t.eval_integral, t.eval_error
    mean, se = run.weight_mean()
    scale = math.hypot(se, aerr)
    z = abs(mean - albedo) / scale if scale > 0 else (0.0 if mean == albedo else math.inf)
    p = float(min(1.0, 2 * norm_sf(z))) if math.isfinite(z) else 0.0
    out.append(Check("weight_mean", "pending", p,
                     f"E[weight] = {mean:.7g} ± {se:.2g} against ∫eval = {albedo:.7g} ± {aerr:.2g} (quadrature), p = {p:.3g}"))
    lim = 1 + max(10 * aerr, 1e-9)
    out.append(Check("albedo", "pass" if albedo <= lim else "fail", None,
                     f"∫eval (the directional albedo) = {albedo:.7g}" + (" ≤ 1" if albedo <= lim else
                                                                         " > 1: the BSDF creates energy")))
    return out
