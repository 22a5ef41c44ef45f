"""A transport case in the run's JSON: numbers, and its images as PNG data URIs at the
render's own resolution (the report reads only the JSON, and enlarges them crisply)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.jsonio import number as _num
from ..images.io import auto_exposure, data_uri, png_bytes, srgb, z_map
from ..images.stats import DESIGN_ALPHA
from .source import light_vertices
from .verdicts import TransportVerdict


def quantity(c: Any) -> str:
    """What a transport case estimates, as text: the image of its scene made of the paths it
    counts. The report compares efficiencies only between cases of one quantity; a strategy
    alone and unweighted counts every path of its length s + t − 1, MIS-weighted strategies
    every path of a length only when they are the whole row of that length."""
    if not c.strategies:
        return f"{c.scene.name}: " + ("paths of any length" if c.max_depth < 0 else
                                      "paths of 1 segment" if c.max_depth == 1 else
                                      f"paths of 1–{c.max_depth} segments")
    rows: dict[int, list[tuple[int, int]]] = {}
    for s, t in c.strategies:
        rows.setdefault(s + t - 1, []).append((s, t))
    weighted = c.mis != "none"
    if weighted and any(len(v) != k + 1 for k, v in rows.items()):
        return f"{c.scene.name}: strategies " + ", ".join(f"({s}, {t})" for s, t in c.strategies) + f", {c.mis} weights"
    ks = sorted(rows) if weighted else sorted(s + t - 1 for s, t in c.strategies)
    lengths = ", ".join(map(str, ks))
    return f"{c.scene.name}: paths of {lengths} segment{'' if ks == [1] else 's'}"


def case_json(v: TransportVerdict, alpha: float, m: int) -> dict[str, Any]:
    r, c = v.run, v.run.case
    s, mo = r.sums, r.moments
    # one exposure for render and truth, so they can be compared by eye
    ref = r.truth.mean if r.truth is not None else mo.mean
    exposure = auto_exposure(ref)
    images = {"render": data_uri(png_bytes(srgb(mo.mean, exposure)))}
    if r.truth is not None:
        images["truth"] = data_uri(png_bytes(srgb(r.truth.mean, exposure)))
    tests = []
    for t in v.tests:
        d_abs, d_rel = t.detectable_bias(alpha / max(1, m))
        i_abs, i_rel = t.image_detectable_bias(alpha / max(1, m))
        alone = (t.detectable_bias(DESIGN_ALPHA)[1], t.image_detectable_bias(DESIGN_ALPHA)[1])
        tests.append({"against": t.against, "block_side": t.side, "blocks": t.blocks,
                      "p_value": _num(t.p_value), "image_p_value": _num(t.image_p_value),
                      "image_z": [_num(x) for x in t.image_z],
                      "rejected_fraction": t.rejected_fraction(alpha),
                      "detectable_bias": _num(d_abs), "detectable_relative_bias": _num(d_rel),
                      "image_detectable_bias": _num(i_abs), "image_detectable_relative_bias": _num(i_rel),
                      # the same at 1 %, as if the case ran alone: what the suite's power promise is about
                      "detectable_relative_bias_alone": _num(alone[0]),
                      "image_detectable_relative_bias_alone": _num(alone[1]),
                      "max_abs_z": _num(float(np.max(np.abs(t.z)))),
                      # raw block p-values in 20 bins (blocks with zero variance equal their reference)
                      "p_histogram": np.histogram(t.p[t.block_se > 0], bins=20, range=(0, 1))[0].tolist(),
                      "z_map": data_uri(png_bytes(z_map(t.z, t.side)))})
    var = s.variance_per_spp(mo)
    rmse = float(np.sqrt(np.mean((mo.mean - r.truth.mean) ** 2))) if r.truth is not None else None
    sec_per_spp = s.seconds / s.spp_done
    strategies = []
    if r.strategy_images:
        total = sum(float(np.mean(im)) for im in r.strategy_images.values())
        for (a, b), im in r.strategy_images.items():
            strategies.append({"s": a, "t": b, "k": a + b - 1, "share": _num(float(np.mean(im)) / total if total else 0),
                               "image": data_uri(png_bytes(srgb(im, exposure)))})
    return {
        "id": c.id, "estimator": "transport", "family": "transport", "description": c.description,
        "defect": c.defect or None, "expect": c.expect or None, "precision": c.precision,
        "verdict": v.verdict, "reasons": v.failed_reasons,
        "checks": [{"name": k.name, "outcome": k.outcome, "p_value": _num(k.p_value),
                    "adjusted_p_value": _num(k.adjusted_p), "reason": k.reason} for k in v.checks],
        "scene": c.scene.name, "scene_description": c.scene.description,
        "method": c.method, "mis": c.spec.mis, "max_depth": c.max_depth, "kernel": c.kernel,
        **({"light_vertices": light_vertices(c.scene, c.spec)} if c.method == "bdpt" else {}),
        "wavelengths": (c.wavelengths or c.scene.spectral.wavelengths) if c.scene.spectral else None,
        "features": list(s.features), "width": mo.shape[1], "height": mo.shape[0], "spp": s.spp,
        "paths": r.trials, "seconds": s.seconds, "paths_per_second": _num(s.paths_per_second),
        "segments_per_path": s.segments / max(1, r.trials), "non_finite": s.non_finite, "capped": s.capped,
        "image_mean": [_num(x) for x in mo.mean.mean(axis=(0, 1))],
        "truth_mean": [_num(x) for x in r.truth.mean.mean(axis=(0, 1))] if r.truth is not None else None,
        "truth_source": r.truth.source if r.truth is not None else None,
        "truth_formula": r.truth.formula if r.truth is not None else None,
        "agrees_with": c.agrees_with or None,
        # accuracy against time: RMSE over pixels after t seconds is sqrt(σ² · (s per spp) / t)
        # as a 'trial' of the report's accuracy-against-time plots: one sample in every pixel
        "integrand": f"scene {c.scene.name}", "quantity": quantity(c), "variance": _num(var),
        "trials_per_second": _num(1.0 / sec_per_spp if sec_per_spp > 0 else math.inf),
        "expected_mean": _num(float(np.mean(ref))), "plot_min_trials": 1,
        "efficiency": _num(1.0 / (var * sec_per_spp) if var > 0 and sec_per_spp > 0 else math.inf),
        **({"convergence": {"blocks": {"trials": [s.spp], "rmse": [_num(rmse)]}}} if rmse is not None else {}),
        "tests": tests, "images": images, "strategies": strategies,
        **({"sequential": v.sequential} if v.sequential is not None else {}),
    }
