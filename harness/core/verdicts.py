"""A run's checks and verdicts, for every family: a check, a verdict's pass/fail from its
checks, a case that never came back, and Holm's procedure holding the family-wise
false-alarm rate of the whole run at α. What a family's checks are is its own
(estimators/verdicts.py, transport/verdicts.py)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from .statistics import holm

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


class VerdictMixin:
    """A case's verdict from its checks (`self.checks`, `self.run.case.expect`): shared by
    every family's verdict."""

    @property
    def failed(self) -> bool:
        return any(c.outcome == "fail" for c in self.checks)

    @property
    def verdict(self) -> str:
        """A case that expects to fail passes when a check catches it, and fails when none does."""
        if self.run.case.expect == "fail":
            return "pass" if self.failed else "fail"
        return "fail" if self.failed else "pass"

    @property
    def failed_reasons(self) -> list[str]:
        if self.run.case.expect == "fail" and not self.failed:
            return ["expected to fail (expect = \"fail\"), but every check passed"]
        return [f"{c.name}: {c.reason}" for c in self.checks if c.outcome == "fail"]


@dataclass(frozen=True)
class LostCase:
    """A case whose work did not come back (timed out, or its workers kept dying): failed."""
    case: Any
    reason: str
    checks: tuple[Check, ...] = field(default=())

    @property
    def run(self) -> "LostCase":
        """Like a verdict's run, for readers of `v.run.case`."""
        return self

    @property
    def verdict(self) -> str:
        return "fail"

    @property
    def failed(self) -> bool:
        return True

    @property
    def failed_reasons(self) -> list[str]:
        return [self.reason]

    def json(self) -> dict[str, Any]:
        c = self.case
        return {
            "id": c.id, "estimator": c.estimator, "description": c.description, "defect": c.defect or None,
            "precision": getattr(c, "precision", None), "verdict": "fail", "reasons": [self.reason],
            "lost": self.reason,
            "checks": [{"name": k.name, "outcome": k.outcome, "p_value": None, "adjusted_p_value": None,
                        "reason": k.reason} for k in self.checks],
            "trials": 0, "samples": getattr(c, "samples", None), "draws_per_trial": getattr(c, "draws_per_trial", None),
            "mean": None, "std_error": None, "mean_interval_99": [None, None], "expected_mean": None,
            "mean_source": None, "variance": None, "expected_variance": None, "variance_source": None,
            "variance_interval": [None, None], "variance_outcome": None, "skewness": None, "kurtosis": None,
            "tail_index": None, "tail_index_se": None, "vov": None, "min": None, "max": None, "non_finite": 0,
            "detectable_bias": None, "detectable_relative_bias": None, "seconds": 0.0, "trials_per_second": 0.0,
            "kernel_path": None, "lanes": None, "expect": c.expect or None,
        }


def lost(case, reason: str, check: str = "timeout") -> LostCase:
    return LostCase(case, reason, (Check(check, "fail", None, reason),))


def decide(verdicts: list, alpha: float) -> list:
    """Holm over every p-valued check of the run. The `solution` check of a case that
    expects to be biased passes when the bias is found."""
    slots = [(i, j) for i, v in enumerate(verdicts) for j, c in enumerate(v.checks) if c.outcome == "pending"]
    rejected, adjusted = holm([verdicts[i].checks[j].p_value for i, j in slots], alpha)
    new = [list(v.checks) for v in verdicts]
    for (i, j), rej, adj in zip(slots, rejected, adjusted):
        c = new[i][j]
        note = f"; rejected at family-wise α = {alpha:g} (Holm p = {adj:.3g})" if rej else ""
        outcome = "fail" if rej else "pass"
        if c.name == "solution" and verdicts[i].run.case.expect == "biased":
            outcome = "pass" if rej else "fail"
            note = ("; biased, as the case expects: detected" + note) if rej else \
                "; the case expects a detectable bias, but none was found"
        new[i][j] = replace(c, outcome=outcome, adjusted_p=adj, reason=c.reason + note)
    return [replace(v, checks=tuple(cs)) for v, cs in zip(verdicts, new)]


def null_checks(v) -> list[Check]:
    """The verdict's p-valued checks whose raw p-values are uniform when the case is right: all
    but a `solution` check the case expects to reject (decide's one reversed outcome)."""
    return [c for c in v.checks if c.p_value is not None and not (c.name == "solution" and v.run.case.expect == "biased")]


def family_size(verdicts: list) -> int:
    return sum(1 for v in verdicts for c in v.checks if c.p_value is not None)
