"""An integral or walk case in the run's JSON: its checks, moments against the theory, and
what the report's plots need (reports/ reads only this JSON)."""
from __future__ import annotations

import math
from typing import Any

from ..core.jsonio import number
from . import series
from .verdicts import CaseVerdict, detectable_bias


def case_json(v: CaseVerdict, alpha: float, m: int) -> dict[str, Any]:
    r, c, t = v.run, v.run.case, v.run.truth
    lo, hi = v.variance.confidence_interval(0.99)
    ci = v.bias.confidence_interval(0.99)
    return {
        "id": c.id,
        "estimator": c.estimator,
        "description": c.description,
        "defect": c.defect or None,
        "precision": c.precision,
        "verdict": v.verdict,
        "reasons": v.failed_reasons,
        "checks": [{"name": k.name, "outcome": k.outcome, "p_value": number(k.p_value),
                    "adjusted_p_value": number(k.adjusted_p), "reason": k.reason} for k in v.checks],
        "trials": r.trials,
        "samples": c.samples if c.estimator != "mis" else sum(x.samples for x in c.techniques),
        "draws_per_trial": c.draws_per_trial,
        "mean": number(v.bias.estimate),
        "std_error": number(v.bias.std_error),
        "mean_interval_99": [number(ci[0]), number(ci[1])],
        "expected_mean": number(t.mean),
        "mean_source": t.mean_source,
        "variance": number(v.variance.estimate),
        "expected_variance": number(t.variance),
        "variance_source": t.variance_source,
        "variance_interval": [number(lo), number(hi)],
        "variance_outcome": v.variance.outcome,
        "skewness": number(v.total.skewness),
        "kurtosis": number(v.total.kurtosis),
        "expected_tail_exponent": number(t.tail_exponent),
        "tail_index": number(v.tail.xi),
        "tail_index_se": number(v.tail.xi_se),
        "vov": number(v.tail.vov),
        "min": number(float(v.total.lo[0])),
        "max": number(float(v.total.hi[0])),
        "non_finite": int(v.total.non_finite[0]),
        "detectable_bias": number(detectable_bias(v, alpha, m)),
        "detectable_relative_bias": number(detectable_bias(v, alpha, m) / abs(t.mean)) if t.mean else None,
        "seconds": r.seconds,
        "sequential": v.sequential.json() if v.sequential is not None else {"on": False},
        "trials_per_second": number(r.trials_per_second),
        "kernel_path": r.spec.path,
        "lanes": r.spec.lanes,
        "expect": c.expect or None,
        "estimator_mean": number(t.estimator_mean),
        **({"method": c.method, "at": c.at} if c.estimator == "walk" else {}),
        **({k: x if isinstance(x, dict) else number(x) for k, x in v.walk.items()} if v.walk else {}),
        # for the report's plots (reports/ reads only this JSON)
        "integrand": _integrand_text(c),
        "efficiency": number(_efficiency(v.variance.estimate, r.trials_per_second)),
        "convergence": series.convergence(r.chunks, t.mean, r.trials // max(1, len(r.chunks))),
        **({"mis": series.mis_transform(c)} if c.estimator == "mis" and c.dims == 1 else {}),
    }


def _integrand_text(c: Any) -> str | None:
    """What the case estimates, as text: the report groups the estimators of one integrand
    (or of one integral equation, for walks) so they can be compared at equal time."""
    if c.integrand is not None:
        return c.integrand.text
    g, k = getattr(c, "walk_source", None), getattr(c, "walk_kernel", None)
    if g is not None and k is not None:
        return f"f(x) = {g.text} + ∫ {k.text} f(y) dy at x = {c.at:g}"
    return None


def _efficiency(variance: float | None, trials_per_second: float) -> float | None:
    """1/(σ²·t) with t the seconds per trial: the inverse of the time to reach unit variance."""
    if variance is None or not math.isfinite(variance) or not math.isfinite(trials_per_second):
        return None
    return trials_per_second / variance if variance > 0 else math.inf
