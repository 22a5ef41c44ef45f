"""Transport in the benchmark: each built-in scene with its specialised kernel against the
generic one (every feature on, the scene from a buffer), and cornell-box, caustic and fog-box
(a medium) by each of our methods against Mitsuba 3's integrator for it (path, ptracer for
light tracing, volpath for media) on the same machine in the same run: samples per second, and
the time each needs for equal RMSE. Rounds alternate between the contenders, each keeps its
best."""
from __future__ import annotations

import math

import numpy as np

from ..images.stats import ImageMoments
from ..transport.launch import render_sums
from ..transport.scene_files import builtin_scenes, resolve_scene
from ..transport.source import TransportSpec

ROUNDS = {True: 1, False: 3}


def _timed(device, scene, spec: TransportSpec, spp: int, seed: int, reference: ImageMoments | None = None) -> dict:
    s = render_sums(device, scene, spec, spp, seed, 1)
    m = s.moments()
    out = {"seconds": s.seconds, "paths_per_second": s.paths_per_second, "pixel_variance": s.variance_per_spp(m),
           "seconds_per_spp": s.seconds / s.spp_done, "segments_per_path": s.segments / max(1, s.paths)}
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
    """Per built-in scene and method (quick: its first method), the specialised kernel's speed over
    the generic one's."""
    rows = []
    for name in builtin_scenes():
        scene = resolve_scene(name)
        pixels = scene.camera.width * scene.camera.height
        spp = max(2, (1 << (18 if quick else 21)) // pixels)
        # a quick run (the test's smoke run) times every scene by its first method only: each
        # pair costs two builds, and all of them cost 4 minutes on two cores
        for method in scene.methods()[:1] if quick else scene.methods():
            runs: dict[bool, list[dict]] = {False: [], True: []}
            depth = 5 if method == "bdpt" else -1
            for r in range(ROUNDS[quick]):
                for generic in (False, True):
                    runs[generic].append(_timed(device, scene, TransportSpec(method, "power", depth, generic=generic),
                                                spp, r))
            s, g = _best(runs[False]), _best(runs[True])
            rows.append({"scene": name, "method": method, "spp": spp, "features": list(scene.features()),
                         "specialised": s["paths_per_second"], "generic": g["paths_per_second"],
                         "ratio": s["paths_per_second"] / g["paths_per_second"]})
            print(f"  {name:18s} {method:9s} specialised {s['paths_per_second'] / 1e6:6.2f} M paths/s, generic "
                  f"{g['paths_per_second'] / 1e6:6.2f}: {rows[-1]['ratio']:.2f}×", flush=True)
    return rows


# (our method, its max_depth, Mitsuba's integrator): Mitsuba 3 has no BDPT, so ours meets its path
# tracer at the same depth; a scene with media takes volpath for path (mitsuba_ref.to_mitsuba)
PAIRS = [("path", -1, "path"), ("path_nee", -1, "path"), ("light", -1, "ptracer"), ("bdpt", -1, "path")]
MEDIA_PAIRS = [("path", -1, "path"), ("path_nee", -1, "path"), ("bdpt", -1, "path")]   # Mitsuba's ptracer has no media
BENCH_SCENES = {"cornell-box": "path_nee", "caustic": "light", "fog-box": "path_nee"}   # and their references


def against_mitsuba(device, quick: bool, scene_name: str = "cornell-box") -> dict:
    """A scene rendered by each of our methods against Mitsuba 3's integrator for it (PAIRS),
    scalar_rgb and llvm_ad_rgb where each runs, at the same paths per render whatever the image
    size: samples per second, and the time each needs for equal RMSE two ways: from per-pixel
    variances, σ²·(seconds per spp); and measured, MSE · seconds at equal spp, the MSE against a
    high-spp reference (our most efficient unbounded method there) less the reference's own
    noise. A depth-limited method's measured MSE would include its truncation, so it has the
    first only."""
    import tempfile
    from pathlib import Path
    from ..transport import mitsuba_ref
    scene = resolve_scene(scene_name)
    pairs = MEDIA_PAIRS if scene.media else PAIRS
    pixels = scene.camera.width * scene.camera.height
    spp = max(2, (1 << (20 if quick else 22)) // pixels)
    ref_spp = spp * (16 if quick else 32)
    ref_method = BENCH_SCENES[scene_name]
    r = render_sums(device, scene, TransportSpec(ref_method, "power"), ref_spp, 999, 2)
    reference = r.moments()
    ours: dict[str, list[dict]] = {m: [] for m, _, _ in pairs}
    theirs: dict[tuple[str, str, int], list[dict]] = {}
    variants = ["scalar_rgb"] + ([mitsuba_ref.LLVM_VARIANT] if mitsuba_ref.llvm_variant_available() else [])
    wanted = sorted({(integ, depth) for _, depth, integ in pairs})
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(ROUNDS[quick]):
            for method, depth, _ in pairs:
                ours[method].append(_timed(device, scene, TransportSpec(method, "power", depth), spp, k,
                                           reference if depth < 0 else None))
            for v in variants:
                for integ, depth in wanted:
                    path = str(Path(tmp) / f"{v}-{integ}-{depth}-{k}.npy")
                    m = mitsuba_ref.throughput_in_subprocess(scene_name, spp, v, image_path=path, integrator=integ,
                                                             max_depth=depth)
                    if m is not None:
                        if depth < 0:
                            m["mse"] = mse_against(np.load(path), reference)
                        theirs.setdefault((v, integ, depth), []).append(m)
    best_theirs = {key: _best(v) for key, v in theirs.items()}
    out = {"scene": scene_name, "width": scene.camera.width, "height": scene.camera.height, "spp": spp,
           "reference_spp": ref_spp, "reference_method": ref_method,
           "ours": {k: _best(v) for k, v in ours.items()},
           "mitsuba": {f"{v} {integ}" + (f" max_depth {d}" if d >= 0 else ""): m for (v, integ, d), m in best_theirs.items()},
           "variants_tried": variants, "ratios": []}
    for method, depth, integ in pairs:
        o = out["ours"][method]
        for v in variants:
            m = best_theirs.get((v, integ, depth))
            if m is None:
                continue
            t_o = o["pixel_variance"] * o["seconds_per_spp"]
            t_m = m["pixel_variance"] * m["seconds_per_spp"]
            q = {"ours": method, "max_depth": depth, "mitsuba": v,
                 "integrator": "volpath" if scene.media and integ == "path" else integ,
                 "paths_per_second": o["paths_per_second"] / m["paths_per_second"],
                 "time_to_equal_rmse": t_m / t_o if t_o > 0 else math.inf,
                 "efficiency_ours": 1 / t_o if t_o > 0 else math.inf}
            if depth < 0:
                # measured: at equal spp the error falls as 1/√t, so equal RMSE costs MSE · seconds
                e_o, e_m = o["mse"] * o["seconds"], m["mse"] * m["seconds"]
                q |= {"time_to_equal_rmse_measured": e_m / e_o if e_o > 0 else math.inf,
                      "rmse_ours": math.sqrt(max(o["mse"], 0.0)), "rmse_mitsuba": math.sqrt(max(m["mse"], 0.0))}
            out["ratios"].append(q)
            print(f"  {scene_name} {method:8s}{'' if depth < 0 else f' (depth {depth})'} "
                  f"{o['paths_per_second'] / 1e6:5.2f} M samples/s against Mitsuba {v} {q['integrator']} "
                  f"{m['paths_per_second'] / 1e6:5.2f}: {q['paths_per_second']:.2f}× samples/s, "
                  f"{q['time_to_equal_rmse']:.2f}× faster to equal RMSE (variances)"
                  + (f", {q['time_to_equal_rmse_measured']:.2f}× (RMSE {q['rmse_ours']:.4g} against "
                     f"{q['rmse_mitsuba']:.4g} at {spp} spp, against {ref_spp} spp of {ref_method})" if depth < 0 else ""),
                  flush=True)
    return out


def transport_bench(device, quick: bool) -> dict:
    print("transport: specialised kernels against the generic one")
    out = {"specialisation": specialisation(device, quick)}
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        print("transport: Mitsuba 3 is not installed (pip install mitsuba): no comparison with it")
        out["mitsuba"] = None
        return out
    out["mitsuba"] = {}
    for name in BENCH_SCENES:
        print(f"transport: {name}, each method against Mitsuba 3's")
        out["mitsuba"][name] = against_mitsuba(device, quick, name)
    return out
