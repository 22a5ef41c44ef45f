"""An integral or walk case's checks, from its moments: finite trials, bias against the
truth (batch means), variance against the theory, the solution of a truncated walk, the
walk cap; and the agreement of two cases' means."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.moments import Moments
from ..core.statistics import (BATCHES, STABLE_ALPHA_MIN, BiasTest, TailDiagnostic, VarianceTest, bias_test, norm_sf,
                               tail_diagnostic, variance_test)
from ..core.verdicts import RESOLUTION, Check, VerdictMixin
from .abi import QUEUES, WALK_EXTRA_AT
from .records import CaseRun


@dataclass(frozen=True)
class CaseVerdict(VerdictMixin):
    run: CaseRun
    total: Moments
    bias: BiasTest
    variance: VarianceTest
    tail: TailDiagnostic
    checks: tuple[Check, ...] = field(default_factory=tuple)
    walk: dict | None = None
    sequential: Any = None          # sequential.SequentialResult under run --sequential


def _infinite(v: float | None) -> bool:
    return v is not None and math.isinf(v)


def examine(run: CaseRun) -> CaseVerdict:
    """The checks of one case, before multiple-testing control (outcomes of p-valued
    checks are decided by `decide`)."""
    chunks = run.chunks
    total = chunks.total()
    batches = chunks.batches(BATCHES)
    truth = run.truth
    # biases below the arithmetic's resolution or the truth's own error are not tested
    res = max(RESOLUTION[run.case.precision] * abs(truth.mean), 2 * truth.mean_error)
    expected = truth.estimator_mean if truth.estimator_mean is not None else truth.mean
    tail = tail_diagnostic(chunks, total)
    # no central limit with an infinite variance: bias_test then allows for stable batch means,
    # with the theory's tail index, or the heaviest tail it allows where the theory gives none
    heavy = {"stable_alpha": truth.tail_exponent or STABLE_ALPHA_MIN, "heavy_side": tail.side} \
        if _infinite(truth.variance) else {}
    bias = bias_test(batches, expected, res, **heavy)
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
    if truth.estimator_mean is not None:
        # biased by design (a truncated walk): its mean is checked against its own expectation
        # above, and here against the solution, where the bias should show
        sol = bias_test(batches, truth.mean, res, **heavy)
        checks.append(Check("solution", "pending", sol.p_value,
                            f"against the solution f = {truth.mean:.9g}: {sol.summary()}; theory's bias "
                            f"{expected - truth.mean:+.3g}"))
    walk = walk_stats(run)
    if walk is not None:
        capped, cap = int(walk["capped"]), dict(run.spec.defines)["MAX_STEPS"].rstrip("u")
        checks.append(Check("walk_cap", "fail" if capped else "pass", None,
                            f"{capped} walks hit the safety cap of {cap} steps and were cut short"
                            if capped else f"no walk reached the safety cap of {cap} steps"))
    return CaseVerdict(run, total, bias, var, tail, tuple(checks), walk)


def walk_stats(run: CaseRun) -> dict | None:
    """Walk lengths from the per-chunk words after the moments: Σ steps, max, capped, Σ steps²."""
    if run.extra is None:
        return None
    col = {w: run.extra[:, at] for w, at in WALK_EXTRA_AT.items()}
    n = run.trials
    mean = float(col["steps_sum"].sum() / n)
    sd = float(np.sqrt(max(col["steps_sq"].sum() / n - mean * mean, 0.0)))
    steps = float(col["steps_sum"].sum())
    at = WALK_EXTRA_AT["first_lengths"]
    first = run.extra[:, at:at + QUEUES].ravel()
    first = first[first >= 0]                 # one walk per lane per chunk: a sample of the lengths
    top = max(1, int(first.max()) if first.size else 1)
    edges = [0] + [2 ** i for i in range(int(math.log2(top)) + 2)]
    counts, _ = np.histogram(first, bins=edges)
    return {"walk_length_histogram": {"edges": edges, "counts": [int(c) for c in counts],
                                      "sampled_walks": int(first.size)},
            "mean_walk_length": mean, "walk_length_sd": sd, "max_walk_length": int(col["steps_max"].max()),
            "capped": int(col["capped"].sum()), "expected_walk_length": run.truth.mean_steps,
            "seconds_per_walk": run.seconds / n, "steps_per_second": steps / run.seconds if run.seconds else None}


def agree(v: CaseVerdict, o: CaseVerdict) -> CaseVerdict:
    """A two-sample test of v's mean against o's (float against double, say); each mean's
    error includes its bias resolution."""
    a, b = v.bias, o.bias
    se = math.hypot(a.std_error, b.std_error)
    diff = abs(a.estimate - b.estimate)
    excess = max(0.0, diff - a.resolution - b.resolution)
    p = 2 * norm_sf(excess / se) if se > 0 else (1.0 if excess == 0 else 0.0)
    return replace(v, checks=v.checks + (Check(
        "agreement", "pending", p,
        f"mean {a.estimate:.9g} ± {a.std_error:.2g} against {o.run.case.id}'s {b.estimate:.9g} ± {b.std_error:.2g} "
        f"(z = {excess / se if se > 0 else 0:.2f}, p = {p:.3g})"),))


def detectable_bias(v: CaseVerdict, alpha: float, family_size: int) -> float:
    """The bias the run could have caught: Holm's first step is Bonferroni's α/m."""
    if v.sequential is not None and v.sequential.on:
        return v.sequential.detectable_bias(alpha / max(1, family_size), v.bias)
    return v.bias.detectable_bias(alpha / max(1, family_size))


