"""`python -m harness render`: one scene, one method, to EXR, PNG and JSON."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..core.errors import CaseError
from ..core.device import Device
from ..core.atomic import write_atomic
from .cases import COMBINING, MAX_SPP, TransportCase, check_options
from ..images.io import write_exr, write_png
from .launch import render_sums
from .scene_files import resolve_scene


def render(scene_name: str, *, method: str, mis: str, spp: int, seed: int, max_depth: int,
           exr: Path | None, png: Path | None, json_path: Path | None, device: Device | None = None,
           generic: bool = False, progress=None) -> dict[str, Any]:
    scene = resolve_scene(scene_name)
    scene.check_method(method, f"{scene.where}: --method")
    mis, _ = check_options(method, mis if method in COMBINING else None, max_depth, None,
                           lambda name: "--" + name.replace("_", "-"))
    if not 1 <= spp <= MAX_SPP:
        raise CaseError("--spp", f"must be in [1, {MAX_SPP}], got {spp}")
    case = TransportCase(f"render-{scene.name}", scene.where, scene, method, mis, spp, max_depth,
                         kernel="generic" if generic else "specialised")
    device = device or Device()
    sums = render_sums(device, scene, case.spec, spp, seed, case.key, scene.where, progress)
    m = sums.moments()
    out = {"scene": scene.name, "method": method, "mis": case.spec.mis, "spp": spp, "seed": seed,
           "max_depth": max_depth, "width": scene.camera.width, "height": scene.camera.height,
           "features": list(sums.features), "seconds": sums.seconds, "paths_per_second": sums.paths_per_second,
           "non_finite": sums.non_finite, "capped": sums.capped,
           "image_mean": [float(x) for x in m.mean.mean(axis=(0, 1))],
           "mean": m.mean.tolist()}
    if exr:
        write_exr(exr, m.mean, m.sem2, {"spp": spp, "seed": str(seed), "method": method, "mis": case.spec.mis,
                                       "max_depth": max_depth, "scene": scene.name,
                                       "features": ",".join(sums.features)})
    if png:
        write_png(png, m.mean)
    if json_path:
        write_atomic(json_path, json.dumps(out) + "\n")
    return out
