"""Sequential renders (`run --sequential`): a transport case renders in looks of growing spp,
each look adding the next range of samples to the ones before (launch.extend_part), and stops
as soon as its block and image tests against the truth decide.

Alpha-spending over K pre-set looks (1/8, 1/4, 1/2 and all of the case's spp; a splatting
render's rounded up to whole paths per batch, so some coincide and K may be smaller): each look is
the fixed-n test at α_c/K (K looks, α_c the case's share of the run's α), so the union bound
holds whatever the dependence between looks, and a check's p-value is min(1, K·min_k p_k).
Stopping rules at a look:
  - FAIL ("reject"): a block or image test rejects the truth at α_c/K, or a sample is not
    finite, or a path reached the safety depth;
  - PASS ("resolved"): the tests now have the power the suite promises for a case alone: a bias
    uniform over a block of BLOCK_TARGET of the image's mean, and of IMAGE_TARGET over the whole
    image, is found with probability POWER at DESIGN_ALPHA/K (the promise's 1 %, spent over the
    looks; at the run's α_c/K few renders could ever stop early, as the suite's spp are chosen
    for the promise). Stopping to pass spends no α: only the p-values decide a failure;
  - "budget": the case's spp is spent: a sequential render never traces more than a fixed one.
Not sequential (fixed-n, and the JSON says why): cases without a truth (their agreement checks
compare two whole renders) and truncated cases checked against the untruncated truth.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from ..core.statistics import POWER
from ..images.stats import BLOCK_TARGET, DESIGN_ALPHA
from .launch import RenderPart, extend_part, join_parts, render_part, render_paths, render_units, splat_batches
from .run import TransportRun, TransportTruth, case_pictures
from .source import SPLATTING
from .verdicts import TransportVerdict, examine_transport

LOOKS = (8, 4, 2, 1)            # the looks: the case's spp over these
IMAGE_TARGET = 0.005            # the whole image's resolved relative bias
STOP_TEXT = {"reject": "bias found", "resolved": "resolved the target bias", "budget": "spp spent",
             "non_finite": "non-finite sample", "capped": "a path cut at the safety depth"}
SPENT = ("blocks", "image")     # the checks whose p-values are spent over the looks


def why_not(case, truth: TransportTruth) -> str | None:
    if truth.image is None:
        return "fixed-n: no truth to stop against (agreement checks compare whole renders)"
    if truth.solution is not None:
        return "fixed-n: truncated, checked against the untruncated truth as well"
    return None


def look_spp(case) -> list[int]:
    """The spp at each look; a splatting render's in whole paths per batch (multiples of its
    batch count)."""
    spp = case.spp
    grain = splat_batches(case.scene.camera.width, case.scene.camera.height, spp) if case.method in SPLATTING else 1
    return sorted({min(spp, grain * math.ceil(spp / f / grain)) for f in LOOKS})


def run_sequential(device, case, truth: TransportTruth, seed: int, alpha: float, progress=None) -> TransportVerdict:
    looks = look_spp(case)
    K = len(looks)                      # pre-set from the case alone
    level = alpha / K
    parts: list[RenderPart] | None = None
    done, seen, history = 0, {}, []
    units = render_units(case.scene, case.spec, case.spp)
    for k, spp in enumerate(looks):
        new = [render_part(device, case.scene, case.spec, spp - done, seed, case.key, u, case.where,
                           sample0=done, case_spp=case.spp) for u in units]
        parts = new if parts is None else [extend_part(a, b) for a, b in zip(parts, new)]
        done = spp
        if progress:
            progress(done / case.spp)
        sums = join_parts(case.scene, case.spec, done, parts)
        v = examine_transport(TransportRun(case, sums, sums.moments(), truth, None))
        checks = {c.name: c for c in v.checks}
        for name in SPENT:
            seen[name] = min(seen.get(name, 1.0), checks[name].p_value)
        t = v.tests[0]
        block_bias, image_bias = t.detectable_bias(DESIGN_ALPHA / K)[1], t.image_detectable_bias(DESIGN_ALPHA / K)[1]
        history.append({"spp": done, "paths": sums.paths, "block_detectable": block_bias,
                        "image_detectable": image_bias, **{n: checks[n].p_value for n in SPENT}})
        if checks["finite"].outcome == "fail":
            stop = "non_finite"
        elif checks["path_cap"].outcome == "fail":
            stop = "capped"
        elif min(seen.values()) <= level:
            stop = "reject"
        elif block_bias <= BLOCK_TARGET and image_bias <= IMAGE_TARGET:
            stop = "resolved"
        elif done >= case.spp:
            stop = "budget"
        else:
            continue
        break
    fixed_paths = render_paths(case.scene, case.spec, case.spp)
    info: dict[str, Any] = {
        "on": True, "method": "alpha-spending", "stop": stop, "stop_text": STOP_TEXT[stop],
        "trials": sums.paths, "fixed_trials": fixed_paths, "budget": fixed_paths, "batches": len(history),
        "looks": [h["spp"] for h in history], "planned_looks": looks, "spending_looks": K, "case_alpha": alpha,
        "spp": done, "fixed_spp": case.spp, "target_bias": BLOCK_TARGET, "image_target_bias": IMAGE_TARGET,
        "power": POWER, "history": history,
        "p_values": {n: min(1.0, K * p) for n, p in seen.items()}}
    spent = tuple(c if c.name not in SPENT else
                  replace(c, p_value=info["p_values"][c.name],
                          reason=f"{c.reason}; always-valid p = {info['p_values'][c.name]:.3g} (alpha-spending over "
                                 f"{K} looks); {STOP_TEXT[stop]} after {len(history)} looks, {done} of {case.spp} spp")
                  for c in v.checks)
    run = TransportRun(case, sums, sums.moments(), truth, case_pictures(device, case, seed))
    return TransportVerdict(run, spent, v.tests, info)

