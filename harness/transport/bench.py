"""Transport in the benchmark: each built-in scene with its specialised kernel against the
generic one (every feature on, the scene from a buffer), and cornell-box against Mitsuba 3's
path tracer, fog-box (a medium) against its volpath, on the same machine in the same run:
camera paths per second, and the time each needs for equal RMSE. Rounds alternate between the
contenders, each keeps its best."""
from __future__ import annotations

import math

import numpy as np

from .images import ImageMoments
from .kernel import TransportSpec, render_sums
from .scene import builtin_scenes, resolve_scene

ROUNDS = {True: 1, False: 3}


def _timed(device, scene, spec: TransportSpec, spp: int, seed: int, reference: ImageMoments | None = None) -> dict:
    s = render_sums(device, scene, spec, spp, seed, 1)
    m = ImageMoments.from_sums(s.s1, s.s2, s.s3, s.n)
    out = {"seconds": s.seconds, "paths_per_second": s.paths_per_second, "pixel_variance": m.sample_variance,
           "seconds_per_spp": s.seconds / spp, "segments_per_path": s.segments / max(1, int(s.n.sum()))}
    if reference is not None:
        out["mse"] = mse_against(m.mean, reference)
    return out


def mse_against(image: np.ndarray, reference: ImageMoments) -> float:
    """The mean squared error of an image against a high-spp reference, less the reference's own
    noise (its mean squared standard error): what the image's error would be against the truth."""
    return float(np.mean((image - reference.mean) ** 2) - np.mean(reference.sem2))


def _best(runs: list[dict]) -> dict:
    return max(runs, key=lambda r: r["paths_per_second"])


def specialisation(device, quick: bool) -> list[dict]:
    """Per built-in scene and method, the specialised kernel's speed over the generic one's."""
    rows = []
    for name in builtin_scenes():
        scene = resolve_scene(name)
        pixels = scene.camera.width * scene.camera.height
        spp = max(2, (1 << (18 if quick else 21)) // pixels)
        for method in scene.methods():
            runs: dict[bool, list[dict]] = {False: [], True: []}
            for r in range(ROUNDS[quick]):
                for generic in (False, True):
                    runs[generic].append(_timed(device, scene, TransportSpec(method, "power", generic=generic), spp, r))
            s, g = _best(runs[False]), _best(runs[True])
            rows.append({"scene": name, "method": method, "spp": spp, "features": list(scene.features()),
                         "specialised": s["paths_per_second"], "generic": g["paths_per_second"],
                         "ratio": s["paths_per_second"] / g["paths_per_second"]})
            print(f"  {name:18s} {method:9s} specialised {s['paths_per_second'] / 1e6:6.2f} M paths/s, generic "
                  f"{g['paths_per_second'] / 1e6:6.2f}: {rows[-1]['ratio']:.2f}×", flush=True)
    return rows


def against_mitsuba(device, quick: bool, name: str = "cornell-box") -> dict:
    """A built-in scene (cornell-box: 256×256): our path and path_nee against Mitsuba's path
    integrator, or volpath for a scene with media (box filter, unbounded depth), scalar_rgb and
    llvm_ad_rgb where each runs, at the same paths per render whatever the image size. Time to
    equal RMSE two ways: from per-pixel variances, σ²·(seconds per spp); and measured, MSE ·
    seconds at equal spp, the MSE against a high-spp reference less the reference's own noise."""
    import tempfile
    from pathlib import Path
    from . import mitsuba_ref
    scene = resolve_scene(name)
    pixels = scene.camera.width * scene.camera.height
    spp = max(2, (1 << (20 if quick else 22)) // pixels)
    ref_spp = spp * (16 if quick else 32)
    # a high-spp reference (our path_nee; the agreement tests show it unbiased against Mitsuba's)
    r = render_sums(device, scene, TransportSpec("path_nee", "power"), ref_spp, 999, 2)
    reference = ImageMoments.from_sums(r.s1, r.s2, r.s3, r.n)
    ours: dict[str, list[dict]] = {"path": [], "path_nee": []}
    theirs: dict[str, list[dict]] = {}
    variants = ["scalar_rgb"] + ([mitsuba_ref.LLVM_VARIANT] if mitsuba_ref.llvm_variant_available() else [])
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(ROUNDS[quick]):
            for method in ours:
                ours[method].append(_timed(device, scene, TransportSpec(method, "power"), spp, k, reference))
            for v in variants:
                path = str(Path(tmp) / f"{v}-{k}.npy")
                m = mitsuba_ref.throughput_in_subprocess(name, spp, v, image_path=path)
                if m is not None:
                    m["mse"] = mse_against(np.load(path), reference)
                    theirs.setdefault(v, []).append(m)
    out = {"scene": name, "width": scene.camera.width, "height": scene.camera.height,
           "integrator": "volpath" if scene.media else "path", "spp": spp, "reference_spp": ref_spp,
           "ours": {k: _best(v) for k, v in ours.items()},
           "mitsuba": {k: _best(v) for k, v in theirs.items()}, "variants_tried": variants, "ratios": []}
    for method, o in out["ours"].items():
        for v, m in out["mitsuba"].items():
            t_o = o["pixel_variance"] * o["seconds_per_spp"]
            t_m = m["pixel_variance"] * m["seconds_per_spp"]
            # measured: at equal spp the error falls as 1/√t, so equal RMSE costs MSE · seconds
            e_o, e_m = o["mse"] * o["seconds"], m["mse"] * m["seconds"]
            out["ratios"].append({"ours": method, "mitsuba": v,
                                  "paths_per_second": o["paths_per_second"] / m["paths_per_second"],
                                  "time_to_equal_rmse": t_m / t_o if t_o > 0 else math.inf,
                                  "time_to_equal_rmse_measured": e_m / e_o if e_o > 0 else math.inf,
                                  "rmse_ours": math.sqrt(max(o["mse"], 0.0)), "rmse_mitsuba": math.sqrt(max(m["mse"], 0.0))})
            q = out["ratios"][-1]
            print(f"  {name} {method:9s} {o['paths_per_second'] / 1e6:5.2f} M paths/s against Mitsuba {v} "
                  f"{m['paths_per_second'] / 1e6:5.2f}: {q['paths_per_second']:.2f}× paths/s, "
                  f"{q['time_to_equal_rmse']:.2f}× faster to equal RMSE (variances), "
                  f"{q['time_to_equal_rmse_measured']:.2f}× (RMSE {q['rmse_ours']:.4g} against {q['rmse_mitsuba']:.4g} "
                  f"at {spp} spp, against {ref_spp} spp)", flush=True)
    return out


def transport_bench(device, quick: bool) -> dict:
    print("transport: specialised kernels against the generic one")
    out = {"specialisation": specialisation(device, quick)}
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        print("transport: Mitsuba 3 is not installed (pip install mitsuba): no comparison with it")
        out["mitsuba"] = out["mitsuba_media"] = None
        return out
    print("transport: cornell-box against Mitsuba 3")
    out["mitsuba"] = against_mitsuba(device, quick)
    print("transport: fog-box (a medium) against Mitsuba 3's volpath")
    out["mitsuba_media"] = against_mitsuba(device, quick, "fog-box")
    return out
