"""`python -m harness render`: one scene, one method, to EXR, PNG and JSON."""
from __future__ import annotations

import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import CaseError, HarnessError
from ..core.verdicts import LostCase
from ..core.device import Device
from ..core.atomic import write_atomic
from ..progress import fraction
from .cases import COMBINING, MAX_SPP, TransportCase, check_options
from ..images.io import write_exr, write_png
from .launch import RenderSums, render_sums
from .scene_files import builtin_scenes, resolve_scene
from .source import light_vertices


class RenderLost(HarnessError):
    """A split render whose range could not be computed (its workers died, or it timed out)."""
    exit_code = 1      # the work failed, as a failed case does; the input was fine


TRUTH_CHANNELS = ("R", "G", "B", "error.R", "error.G", "error.B", "mask")


def _render_on(executor, scene_name: str, case: TransportCase, seed: int, progress) -> RenderSums:
    """The render as a one-case run on `executor`: its workers read the case from a file in the
    working directory, which a cluster's workers share as they share the scene file."""
    from ..pipeline import load
    scene = Path(scene_name).resolve() if Path(scene_name).exists() and scene_name not in builtin_scenes() \
        else scene_name
    fields = {"id": case.id, "estimator": "transport", "scene": str(scene), "method": case.method,
              "spp": case.spp, "max_depth": case.max_depth, "kernel": case.kernel}
    if case.method in COMBINING:
        fields["mis"] = case.mis
    with tempfile.TemporaryDirectory(prefix=".mc-harness-render-", dir=".") as d:
        path = Path(d, "render.toml").resolve()
        path.write_text("[[case]]\n" + "".join(f"{k} = {json.dumps(v, ensure_ascii=False)}\n"
                                               for k, v in fields.items()))
        cb = (lambda done, total, label: progress(done / total)) if progress else None
        start = time.perf_counter()
        with executor:
            (run,) = executor.runs(load([str(path)]), [str(path)], seed, cb)
        wall = time.perf_counter() - start
    if isinstance(run, LostCase):
        raise RenderLost(f"render of {case.scene.where} on {executor.name}: {run.reason}")
    # the workers' launch times overlap: the rate a user sees is the wall clock's (builds included)
    return replace(run.sums, seconds=wall)


def write_truth(scene_name: str, exr: Path, png: Path | None = None, max_depth: int = -1):
    """The scene's derived per-pixel truth (truth.py, cached) as an EXR: R, G, B without variance
    channels, so that `images` takes it as exact, and error.R/G/B, the truth's own estimated
    absolute error (which `images` ignores), and mask: 1 where the truth covers the pixel, 0 where
    it does not (R, G, B 0 there; `images` leaves those pixels out); attributes say how it was
    derived. A scene without a derived truth is refused."""
    from .run import image_truth
    scene = resolve_scene(scene_name)
    if max_depth < -1 or max_depth == 0:
        raise CaseError("--max-depth", f"must be -1 (unbounded) or at least 1, got {max_depth}")
    t = image_truth(scene, max_depth)
    if t is None:
        raise CaseError(scene.where, "has no derived truth (no closed form or quadrature recognises it): its renders "
                        "are checked by agreement between methods", "`python -m harness scenes` and docs/scenes.md "
                        "list the scenes with truths")
    from ..images.io import write_channels
    # a truth may leave pixels without a value (NaN): marked, not written as numbers
    known = np.all(np.isfinite(t.mean) & np.isfinite(t.error), axis=-1, keepdims=True)
    write_channels(exr, np.concatenate([np.where(known, t.mean, 0.0), np.where(known, t.error, 0.0),
                                        known.astype(np.float64)], axis=-1), TRUTH_CHANNELS,
                   {"scene": scene.name, "truth_source": t.source, "truth_formula": t.formula,
                    "truth_error_max": f"{float(np.nanmax(t.error)):.6g}", "truth_pixels": int(known.sum()),
                    "max_depth": max_depth, "software": "mc-harness truth"})
    if png:
        write_png(png, np.where(known, t.mean, 0.0))
    return t


def render(scene_name: str, *, method: str, mis: str, spp: int, seed: int, max_depth: int,
           exr: Path | None, png: Path | None, json_path: Path | None, device: Device | None = None,
           generic: bool = False, progress=None, executor=None) -> dict[str, Any]:
    """`executor` (harness.executors: LocalPool, DaskPool) splits the render into the ranges a
    run splits a case into; the sums are the same bytes as in this process."""
    scene = resolve_scene(scene_name)
    scene.check_method(method, f"{scene.where}: --method")
    mis, _ = check_options(method, mis if method in COMBINING else None, max_depth, None,
                           lambda name: "--" + name.replace("_", "-"))
    if not 1 <= spp <= MAX_SPP:
        raise CaseError("--spp", f"must be in [1, {MAX_SPP}], got {spp}")
    case = TransportCase(f"render-{scene.name}", scene.where, scene, method, mis, spp, max_depth,
                         kernel="generic" if generic else "specialised")
    # progress (harness/progress.py) in paths: the launches report the fraction done
    paths = spp * scene.camera.width * scene.camera.height
    if executor is None:
        sums = render_sums(device or Device(), scene, case.spec, spp, seed, case.key, scene.where,
                           fraction(progress, paths))
    else:
        sums = _render_on(executor, scene_name, case, seed, fraction(progress, paths))
    m = sums.moments()
    out = {"scene": scene.name, "method": method, "mis": case.spec.mis, "spp": spp, "seed": seed,
           "max_depth": max_depth, **({"light_vertices": light_vertices(scene, case.spec)} if method == "bdpt" else {}),
           "width": scene.camera.width, "height": scene.camera.height,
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
