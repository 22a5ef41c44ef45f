"""Triangle meshes in the benchmark (issue 22): the Cornell box at 128×128 with its large box
replaced by an icosphere of radius 0.4 standing on the floor, 320 to 1,310,720 triangles read
from binary PLY files, rendered by path_nee and by Mitsuba 3 (path) from the same scene file in
the same run. Per triangle count: the BVH's build time (timed in this run) and SAH cost, paths per second (ours the
best of ROUNDS, Mitsuba's its best of two renders) and so the cost per path; the same box
without the sphere is the baseline. Targets (the issue's): 10⁴ triangles cost at most 3× what
10² cost; at 10⁶ we are still ahead of llvm_ad_rgb per path."""
from __future__ import annotations

import re
import tempfile
import time
from pathlib import Path

import numpy as np

from ..transport.bvh import build_bvh
from ..transport.meshes import scene_meshes, world_triangles
from ..transport.scene_files import builtin_scenes, load_scene
from ..transport.source import TransportSpec
from .transport import ROUNDS, _best, _timed

SUBDIVISIONS = {True: (2, 4), False: (2, 3, 4, 5, 6, 7, 8)}     # icospheres of 20·4^s triangles
PATHS = {True: 1 << 20, False: 1 << 22}                         # per render: a second or two of ours
SIZE = 128
METHOD = "path_nee"
SMALLEST = 20 * 4 ** 2                                          # the ratios' reference: the s = 2 icosphere
# the sphere's placement: radius 0.4 about (-0.33, -0.6, -0.25), so it rests on the floor at y = -1
SPHERE_TO_WORLD = "[{ translate = [-0.33, -0.6, -0.25] }, { scale = 0.4 }]"
SPHERE_BSDF = '{ type = "diffuse", reflectance = [0.885809, 0.698859, 0.666422] }'
_LARGE_BOX = re.compile(r"\[\[shape\]\][ \t]*# large-box\n(?:(?!\[\[).*\n?)*")


def cornell_box_text(mesh_file: str | None, triangles: int = 0) -> str:
    """The built-in cornell-box at SIZE×SIZE without its large box, and with mesh_file (a path
    relative to the scene file) in its place if given."""
    text = builtin_scenes()["cornell-box"].read_text(encoding="utf-8")
    text, boxes = _LARGE_BOX.subn("", text)
    text, sizes = re.subn(r"(?m)^(width|height) = \d+", lambda m: f"{m.group(1)} = {SIZE}", text)
    if boxes != 1 or sizes != 2:
        raise RuntimeError("harness/transport/scenes/cornell-box.toml no longer has one '[[shape]]  # large-box' "
                           "table and a width and height line: update harness/bench/meshes.py's scene edit")
    what = (f"an icosphere of {triangles:,} flat triangles ({mesh_file})" if mesh_file else "nothing (the no-mesh baseline)")
    text = re.sub(r'(?m)^description = ".*"$', lambda _m: f'description = "The benchmark\'s mesh scaling: cornell-box '
                  f'at {SIZE}x{SIZE} with its large box replaced by {what}."', text, count=1)
    if mesh_file:
        text = (text.rstrip("\n") + f'\n\n[[shape]]\ntype = "mesh"\nfile = "{mesh_file}"\n'
                f"to_world = {SPHERE_TO_WORLD}\nbsdf = {SPHERE_BSDF}\n")
    return text


def write_icosphere(path: Path, subdivisions: int) -> int:
    """A unit icosphere as binary PLY, positions and faces only (the same bytes every run, so
    the BVH cache knows it); its triangle count."""
    import trimesh
    from trimesh.exchange.ply import export_ply
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    path.write_bytes(export_ply(m, encoding="binary", vertex_normal=False, include_attributes=False))
    return len(m.faces)


def _row(device, path: Path, triangles: int, quick: bool, variants: list[str]) -> dict:
    from ..transport import mitsuba_ref
    scene = load_scene(path)
    spp = max(1, PATHS[quick] // (scene.camera.width * scene.camera.height))
    row: dict = {"triangles": triangles, "spp": spp}
    if triangles:
        t0 = time.perf_counter()
        m = scene_meshes(scene)
        setup = time.perf_counter() - t0
        if m.count != triangles:
            raise RuntimeError(f"{path}: {m.count} triangles reached the BVH, {triangles} were written")
        # the renders' tree may come from the disk cache, with the build time of whichever builder
        # made it: the build is timed again here, on the same triangles
        T = np.concatenate([world_triangles(s) for s in scene.shapes if s.type == "mesh"])
        tree = build_bvh(T.min(axis=1), T.max(axis=1))
        row |= {"build_seconds": tree.build_seconds, "sah_cost": tree.sah_cost, "nodes": len(tree.nodes),
                "depth": tree.depth, "cached_build_seconds": m.bvh.build_seconds, "scene_meshes_seconds": setup}
    ours = _best([_timed(device, scene, TransportSpec(METHOD), spp, k) for k in range(ROUNDS[quick])])
    row |= {"paths_per_second": ours["paths_per_second"], "segments_per_path": ours["segments_per_path"],
            "seconds": ours["seconds"], "mitsuba": {}}
    for v in variants:
        r = mitsuba_ref.throughput_in_subprocess(str(path), spp, v)
        row["mitsuba"][v] = None if r is None else {"paths_per_second": r["paths_per_second"], "seconds": r["seconds"]}
    return row


def _line(r: dict) -> str:
    us = lambda pps: f"{1e6 / pps:7.3f} µs" if pps else "      —   "
    what = f"{r['triangles']:>9,} triangles" if r["triangles"] else "  no mesh          "
    build = f"BVH {r['build_seconds']:6.2f} s (SAH {r['sah_cost']:5.1f})" if r["triangles"] else " " * 25
    s = (f"  {what} {build}  ours {r['paths_per_second'] / 1e6:5.2f} M paths/s = {us(r['paths_per_second'])}/path, "
         f"{r['segments_per_path']:.2f} segments/path")
    if "cost_over_smallest" in r:
        s += f", {r['cost_over_smallest']:.2f}× the cost at {SMALLEST:,}"
    for v, m in r["mitsuba"].items():
        s += f"; Mitsuba {v} {us(m and m['paths_per_second'])}"
    if r.get("ours_over_llvm") is not None:
        s += f": ours {r['ours_over_llvm']:.2f}× its paths/s"
    return s


def mesh_scaling(device, quick: bool) -> dict:
    from ..transport import mitsuba_ref
    try:
        import mitsuba  # noqa: F401
        variants = ["scalar_rgb"] + ([mitsuba_ref.LLVM_VARIANT] if mitsuba_ref.llvm_variant_available() else [])
    except ImportError:
        variants = []
    print(f"meshes: the Cornell box at {SIZE}×{SIZE} with an icosphere, {METHOD}, {PATHS[quick]:,} paths a render, "
          f"against Mitsuba 3 {', '.join(variants) or '(not installed)'}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="mc-harness-bench-meshes-") as tmp:
        d = Path(tmp)
        plan = [(None, 0)] + [(f"ico{s}.ply", s) for s in SUBDIVISIONS[quick]]
        for name, s in plan:
            triangles = write_icosphere(d / name, s) if name else 0
            path = d / (f"cornell-box-ico{s}.toml" if name else "cornell-box-no-mesh.toml")
            path.write_text(cornell_box_text(name, triangles), encoding="utf-8")
            r = _row(device, path, triangles, quick, variants)
            r["subdivisions"] = s if name else None
            smallest = next((q for q in rows if q["triangles"] == SMALLEST), None)
            if smallest:
                r["cost_over_smallest"] = smallest["paths_per_second"] / r["paths_per_second"]
            elif r["triangles"] == SMALLEST:
                r["cost_over_smallest"] = 1.0
            llvm = r["mitsuba"].get(mitsuba_ref.LLVM_VARIANT)
            r["ours_over_llvm"] = r["paths_per_second"] / llvm["paths_per_second"] if llvm else None
            rows.append(r)
            print(_line(r), flush=True)
    return {"scene": "cornell-box", "width": SIZE, "height": SIZE, "method": METHOD, "paths": PATHS[quick],
            "smallest": SMALLEST, "variants_tried": variants, "rows": rows}
