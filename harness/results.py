"""The versioned JSON result of a run, written atomically. Reports read only this."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from . import __version__
from .estimators import series
from .core.verdicts import CaseVerdict, detectable_bias, family_size

SCHEMA = 1


def _num(x: float | None) -> float | str | None:
    """JSON has no infinities: they are written as the strings "inf" / "-inf"."""
    if x is None:
        return None
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def read_number(x: Any) -> float:
    """The inverse of _num for readers of the JSON: "inf"/"-inf" to infinities, null to nan."""
    if x is None:
        return math.nan
    if isinstance(x, str):
        return math.inf if x == "inf" else -math.inf if x == "-inf" else math.nan
    return float(x)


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
        "checks": [{"name": k.name, "outcome": k.outcome, "p_value": _num(k.p_value),
                    "adjusted_p_value": _num(k.adjusted_p), "reason": k.reason} for k in v.checks],
        "trials": r.trials,
        "samples": c.samples if c.estimator != "mis" else sum(x.samples for x in c.techniques),
        "draws_per_trial": c.draws_per_trial,
        "mean": _num(v.bias.estimate),
        "std_error": _num(v.bias.std_error),
        "mean_interval_99": [_num(ci[0]), _num(ci[1])],
        "expected_mean": _num(t.mean),
        "mean_source": t.mean_source,
        "variance": _num(v.variance.estimate),
        "expected_variance": _num(t.variance),
        "variance_source": t.variance_source,
        "variance_interval": [_num(lo), _num(hi)],
        "variance_outcome": v.variance.outcome,
        "skewness": _num(v.total.skewness),
        "kurtosis": _num(v.total.kurtosis),
        "expected_tail_exponent": _num(t.tail_exponent),
        "tail_index": _num(v.tail.xi),
        "tail_index_se": _num(v.tail.xi_se),
        "vov": _num(v.tail.vov),
        "min": _num(float(v.total.lo[0])),
        "max": _num(float(v.total.hi[0])),
        "non_finite": int(v.total.non_finite[0]),
        "detectable_bias": _num(detectable_bias(v, alpha, m)),
        "detectable_relative_bias": _num(detectable_bias(v, alpha, m) / abs(t.mean)) if t.mean else None,
        "seconds": r.seconds,
        "sequential": v.sequential.json() if v.sequential is not None else {"on": False},
        "trials_per_second": _num(r.trials_per_second),
        "kernel_path": r.spec.path,
        "lanes": r.spec.lanes,
        "expect": c.expect or None,
        "estimator_mean": _num(t.estimator_mean),
        **({"method": c.method, "at": c.at} if c.estimator == "walk" else {}),
        **({k: x if isinstance(x, dict) else _num(x) for k, x in v.walk.items()} if v.walk else {}),
        # for the report's plots (reports/ reads only this JSON)
        "integrand": _integrand_text(c),
        "efficiency": _num(_efficiency(v.variance.estimate, r.trials_per_second)),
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


def run_json(verdicts: list, *, seed: int, alpha: float, device: dict[str, str],
             command: list[str], targets: list[str], seconds: float, sequential: bool = False) -> dict[str, Any]:
    from .transport.results import case_json as transport_json
    from .transport.verdicts import TransportVerdict
    m = family_size(verdicts)
    cases = [transport_json(v, alpha, m) if isinstance(v, TransportVerdict) else
             v.json() if hasattr(v, "json") else case_json(v, alpha, m)      # json(): executors.LostCase
             for v in verdicts]
    for c in cases:
        c.setdefault("sequential", {"on": False, "reason": "fixed-n: renders are not run sequentially"}
                     if sequential else {"on": False})
    labels = {_target_label(t): t for t in targets}
    for v, c in zip(verdicts, cases):
        # which target (suite name or case file) the case came from: CI reports group by it
        label = v.run.case.where.rsplit(": case ", 1)[0]
        c.setdefault("target", labels.get(label, label))
    return {
        "schema": SCHEMA,
        "harness": {"version": __version__, "seed": seed, "alpha": alpha, "family_size": m,
                    "device": device.get("device"), "pocl": device.get("pocl"), "opencl": device,
                    "command": command, "targets": targets, "seconds": seconds,
                    "sequential": sequential},
        "summary": {"cases": len(cases), "passed": sum(c["verdict"] == "pass" for c in cases),
                    "failed": sum(c["verdict"] == "fail" for c in cases)},
        "cases": cases,
    }


def _target_label(target: str) -> str:
    """The file label cases.load gives the cases of a target (their `where` prefix)."""
    from .estimators.cases import builtin_suites
    suites = builtin_suites()
    return suites[target].name if target in suites else str(Path(target))


def dumps(result: dict[str, Any]) -> str:
    return json.dumps(result, indent=1, allow_nan=False) + "\n"


def load(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))
