"""A sampler verdict's entry in the run's JSON (the report reads only that)."""
from __future__ import annotations

from typing import Any

from ..core.jsonio import number
from .verdicts import SamplerVerdict

MAP_CELLS = 1 << 14         # a failed grid's cells written whole up to this many


def case_json(v: SamplerVerdict, alpha: float, family_size: int) -> dict[str, Any]:
    r, c, t = v.run, v.run.case, v.run.truth
    s = r.stats
    n = r.samples
    grids = []
    for g, test, chk in zip(t.grids, v.tests, [k for k in v.checks if k.name.startswith("chi2")]):
        grids.append({"name": g.name, "kind": g.kind, "rows": g.rows, "cells": g.cells,
                      "chi2": number(test.statistic) if test else None, "dof": test.dof if test else None,
                      "p_value": number(test.p_value) if test else None, "outcome": chk.outcome,
                      "pooled_cells": test.pooled if test else None,
                      "detectable_density_error": number(test.detectable_relative_error(
                          alpha / max(1, family_size), v.counted)) if test else None})
    weight = None
    if c.has_eval:
        mean, se = r.weight_mean()
        weight = {"mean": number(mean), "std_error": number(se),
                  "albedo": number(t.eval_integral), "albedo_error": number(t.eval_error),
                  "mismatches": int(s["weight_mismatch"])}
    first = r.u_at.get("first_bad") or r.u_at.get("first_mismatch") or r.u_at.get("first_weight")
    return {
        "id": c.id, "estimator": c.estimator, "family": "samplers", "domain": c.domain, "description": c.description,
        "expect": c.expect or None, "fails": list(c.fails) or None, "defect": None, "precision": c.precision,
        "verdict": v.verdict, "reasons": v.failed_reasons,
        "checks": [{"name": k.name, "outcome": k.outcome, "p_value": number(k.p_value),
                    "adjusted_p_value": number(k.adjusted_p), "reason": k.reason} for k in v.checks],
        "samples": n, "successes": int(n - v.bad - s["failed"]), "seconds": number(r.seconds),
        "samples_per_second": number(n / r.seconds) if r.seconds > 0 else None,
        "pdf_integral": number(t.pdf_integral), "mean_point": [number(x) for x in r.moments()[0] / max(1, n - v.bad - s["failed"])],
        "expected_mean_point": [number(x) for x in t.mean], "quadrature_error": number(t.quadrature_error),
        "quadrature_evaluations": t.evaluations, "quadrature_seconds": number(t.seconds),
        "non_finite": int(s["non_finite"]), "outside": int(s["outside"]), "pdf_bad": int(s["pdf_bad"]),
        "density_mismatches": int(s["mismatch"]), "max_density_error": number(s["max_rel"]),
        "first_bad_u": list(first) if first else None,
        "weight": weight, "detectable_density_error": number(v.detectable_density_error(alpha, family_size)),
        "grids": grids, "map": _map(v),
    }


def _map(v: SamplerVerdict) -> dict[str, Any]:
    """The cells of the failed grid with the smallest p-value (when it fits), else of the
    uniform grid: what the report draws (O − E)/√E from."""
    t = v.run.truth
    chi = [k for k in v.checks if k.name.startswith("chi2")]
    pick = 0
    failed = [i for i, k in enumerate(chi) if k.outcome == "fail" and t.grids[i].cells <= MAP_CELLS]
    if failed:
        pick = min(failed, key=lambda i: chi[i].p_value)
    g = t.grids[pick]
    counts = v.run.grid_counts()[pick]
    e = v.counted * t.mass[pick]
    return {"grid": g.name, "row_edges": [float(x) for x in g.row_edges],
            "col_edges": [[float(x) for x in c] for c in g.col_edges],
            "observed": [[int(x) for x in row] for row in g.split(counts)],
            "expected": [[float(x) for x in row] for row in g.split(e)],
            "failed_observed": int(v.run.stats["failed"]),
            "failed_expected": float(v.counted * max(0.0, 1 - t.pdf_integral))}
