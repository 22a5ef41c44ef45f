"""Rendering a transport case on the device, and its truth (cached across runs)."""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.atomic import replace_atomic
from ..core.device import CACHE_DIR
from .cases import TransportCase
from ..images.stats import ImageMoments
from .launch import RenderSums, render_sums, strategy_images
from .scene import Scene
from .truth import ImageTruth


@dataclass(frozen=True)
class TransportTruth:
    image: ImageTruth | None        # the estimator's expectation (truncated at max_depth), or None:
                                    # the case is checked by agreement only
    solution: ImageTruth | None = None   # the untruncated truth, where max_depth truncates


@dataclass(frozen=True)
class TransportRun:
    case: TransportCase
    sums: RenderSums
    moments: ImageMoments
    truths: TransportTruth
    strategy_images: dict | None = None    # bdpt: each strategy's weighted image, (s, t) -> (H, W, 3)

    @property
    def truth(self) -> ImageTruth | None:
        return self.truths.image

    @property
    def solution(self) -> ImageTruth | None:
        return self.truths.solution

    @property
    def seconds(self) -> float:
        return self.sums.seconds

    @property
    def trials(self) -> int:
        return self.sums.paths


def case_truth(case: TransportCase) -> TransportTruth:
    """The case's expectation and, where max_depth truncates it, the untruncated solution.
    Strategies scored alone and unweighted estimate the paths of their lengths exactly:
    Σ over (s, t) of T(s + t − 1) − T(s + t − 2), T(k) the truth truncated at k segments."""
    scene = case.scene
    if case.strategies:
        lengths = [s + t - 1 for s, t in case.strategies]
        if case.spec.mis != "none":
            # weighted: only whole rows have a closed form, since a path's weights sum to 1 over
            # the k + 1 strategies of its length k
            if any(sum(1 for x in lengths if x == k) != k + 1 for k in set(lengths)):
                return TransportTruth(None)
            lengths = sorted(set(lengths))
        parts = [(image_truth(scene, k), image_truth(scene, k - 1) if k > 1 else None) for k in lengths]
        if any(a is None or (k > 1 and b is None) for (a, b), k in zip(parts, lengths)):
            return TransportTruth(None)
        mean = sum(a.mean - (b.mean if b is not None else 0.0) for a, b in parts)
        error = sum(a.error + (b.error if b is not None else 0.0) for a, b in parts)
        names = ", ".join(f"({s}, {t})" for s, t in case.strategies)
        how = "weighted, whole rows" if case.spec.mis != "none" else "alone"
        return TransportTruth(ImageTruth(mean, error, parts[0][0].source,
                                         f"paths of strategies {names} ({how}): Σ T(k) − T(k − 1) over their "
                                         "lengths k = s + t − 1"))
    if case.max_depth < 0:
        return TransportTruth(image_truth(scene))
    truncated, solution = image_truth(scene, case.max_depth), image_truth(scene)
    if truncated is not None and solution is not None and np.array_equal(truncated.mean, solution.mean):
        solution = None                           # no path longer than max_depth carries light
    return TransportTruth(truncated, solution)


def image_truth(scene: Scene, max_depth: int = -1, cache_dir: Path | None = CACHE_DIR):
    """The scene's per-pixel truth (transport/truth.py) for paths of at most max_depth segments,
    from cache_dir when this code and this scene file derived it before."""
    from . import truth as T
    here = Path(__file__).parent
    code = b"".join((here / f).read_bytes() for f in ("truth.py", "scene.py", "scene_files.py", "geometry.py",
                                                      "microfacet.py", "sphere_furnace.py", "meshes.py", "mesh_files.py", "bvh.py"))
    key = hashlib.sha256(code + json.dumps([_canonical(scene), max_depth], sort_keys=True).encode()).hexdigest()[:32]
    path = cache_dir / "truth" / f"image-{key}.npz" if cache_dir is not None else None
    if path is not None and path.exists():
        try:
            z = np.load(path, allow_pickle=False)
            if not bool(z["none"]):
                return T.ImageTruth(z["mean"], z["error"], str(z["source"]), str(z["formula"]))
            return None
        except (OSError, ValueError, KeyError):
            pass
    t = T.derive_image_truth(scene, max_depth)
    if path is not None:
        fields = {"none": True} if t is None else \
            {"none": False, "mean": t.mean, "error": t.error, "source": t.source, "formula": t.formula}
        try:
            replace_atomic(path, lambda tmp: np.savez(tmp, **fields))
        except OSError:
            pass                                  # a read-only cache only costs time
    return t


def _canonical(v):
    if hasattr(v, "sha256") and hasattr(v, "faces"):
        return v.sha256                           # a mesh file is its bytes
    if dataclasses.is_dataclass(v):
        return {f.name: _canonical(getattr(v, f.name)) for f in dataclasses.fields(v)
                if f.name not in ("where", "path", "description", "text_hash", "name")}
    if isinstance(v, (tuple, list)):
        return [_canonical(x) for x in v]
    return v


def run_transport_case(device, case: TransportCase, seed: int, spp: int | None = None, progress=None,
                       truth: TransportTruth | None = None) -> TransportRun:
    """Render the case; its truth derived (cached) unless given."""
    sums = render_sums(device, case.scene, case.spec, spp or case.spp, seed, case.key, case.where, progress)
    return TransportRun(case, sums, sums.moments(), truth or case_truth(case), case_pictures(device, case, seed))


def has_pictures(case: TransportCase) -> bool:
    """Whether the report shows the case's per-strategy pictures: bdpt of a bounded depth (the
    strategies are a triangle of (s, t) up to it), not restricted to chosen strategies."""
    return case.method == "bdpt" and not case.strategies and case.max_depth > 0


def case_pictures(device, case: TransportCase, seed: int) -> dict | None:
    """A bdpt case's per-strategy pictures (what each strategy carries, for the report), else None."""
    if not has_pictures(case):
        return None
    # one work-item renders these, so keep them to about a million samples
    n_pix = case.scene.camera.width * case.scene.camera.height
    return strategy_images(device, case.scene, case.spec, max(1, min(case.spp, STRATEGY_SAMPLES // n_pix)),
                           seed, case.key ^ 0x5EED, case.where)


STRATEGY_SAMPLES = 1 << 20      # per bdpt case's strategy pictures
