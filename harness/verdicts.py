"""From a case's moments to its checks, and from a run's checks to verdicts, with Holm's
procedure holding the family-wise false-alarm rate of the whole run at α."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from .moments import Moments
from .run import CaseRun
from .statistics import BATCHES, BiasTest, TailDiagnostic, VarianceTest, bias_test, holm, tail_diagnostic, variance_test

# What the arithmetic of each precision cannot resolve, relative to the mean: a bias this
# small is rounding (of f/p in float, say), and a zero-variance estimator's variance
# is at most its square. Both are far below the 0.5 % the default trial counts resolve.
RESOLUTION = {"float": 2.0 ** -22, "double": 2.0 ** -50}


@dataclass(frozen=True)
class Check:
    name: str
    outcome: str               # "pass" | "fail" | "not_applicable"
    p_value: float | None      # raw
    reason: str
    adjusted_p: float | None = None   # Holm-adjusted over the run


@dataclass(frozen=True)
class CaseVerdict:
    run: CaseRun
    total: Moments
    bias: BiasTest
    variance: VarianceTest
    tail: TailDiagnostic
    checks: tuple[Check, ...] = field(default_factory=tuple)

    @property
    def verdict(self) -> str:
        return "fail" if any(c.outcome == "fail" for c in self.checks) else "pass"

    @property
    def failed_reasons(self) -> list[str]:
        return [f"{c.name}: {c.reason}" for c in self.checks if c.outcome == "fail"]


def examine(run: CaseRun) -> CaseVerdict:
    """The checks of one case, before multiple-testing control (outcomes of p-valued
    checks are decided by `decide`)."""
    chunks = run.chunks
    total = chunks.total()
    batches = chunks.batches(BATCHES)
    truth = run.truth
    res = RESOLUTION[run.case.precision] * abs(truth.mean)
    bias = bias_test(batches, truth.mean, res)
    tail = tail_diagnostic(chunks, total)
    tol = max(res * res, 1e-300)
    var = variance_test(total, truth.variance, tail, tol)
    bad = int(total.non_finite[0])
    checks = [
        Check("finite", "fail" if bad else "pass", None,
              f"{bad} of {run.trials} trials were not finite (NaN or Inf)" if bad else "every trial value finite"),
        Check("bias", "pending", bias.p_value, bias.summary()),
    ]
    if var.p_value is not None:
        checks.append(Check("variance", "pending", var.p_value, var.reason))
    elif var.outcome == "zero":
        checks.append(Check("variance", "pass" if "within" in var.reason else "fail", None, var.reason))
    elif var.outcome == "unknown":
        checks.append(Check("variance", "not_applicable", None, var.reason))
    else:
        checks.append(Check("variance", "fail", None, var.reason))
    return CaseVerdict(run, total, bias, var, tail, tuple(checks))


def decide(verdicts: list[CaseVerdict], alpha: float) -> list[CaseVerdict]:
    """Holm over every p-valued check of the run."""
    slots = [(i, j) for i, v in enumerate(verdicts) for j, c in enumerate(v.checks) if c.outcome == "pending"]
    rejected, adjusted = holm([verdicts[i].checks[j].p_value for i, j in slots], alpha)
    new = [list(v.checks) for v in verdicts]
    for (i, j), rej, adj in zip(slots, rejected, adjusted):
        c = new[i][j]
        new[i][j] = replace(c, outcome="fail" if rej else "pass", adjusted_p=adj,
                            reason=c.reason + (f"; rejected at family-wise α = {alpha:g} (Holm p = {adj:.3g})"
                                               if rej else ""))
    return [replace(v, checks=tuple(cs)) for v, cs in zip(verdicts, new)]


def detectable_bias(v: CaseVerdict, alpha: float, family_size: int) -> float:
    """The bias the run could have caught: Holm's first step is Bonferroni's α/m."""
    return v.bias.detectable_bias(alpha / max(1, family_size))


def family_size(verdicts: list[CaseVerdict]) -> int:
    return sum(1 for v in verdicts for c in v.checks if c.p_value is not None)


def finite_or_none(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None
