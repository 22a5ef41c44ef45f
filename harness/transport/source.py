"""A scene as OpenCL: its primitives, lights and camera compiled in as constants, and the
features it has as -D knobs of kernels/transport/path.cl (light.cl, bdpt.cl), so a kernel
simulates only what its scene calls for. `generic=True` builds the kernel a renderer would
ship instead: every feature on, the scene read from a buffer (the benchmark's baseline, and a
test's twin)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.device import KernelSpec
from .abi import BDPT_LIGHT_CAP, DEFECTS, LANES, METHOD_CODE, MIS_CODE, PIXEL_WORDS
from .encode import c_float, c_float3, c_floats, medium_arrays, mesh_count, scene_arrays, spectra
from .scene import Scene

FEATURES = ("rectangle", "disk", "triangle", "sphere", "diffuse", "mirror", "dielectric", "two_sided",
            "area_light", "sphere_light", "point_light", "null", "medium", "hg", "rough_conductor",
            "rough_dielectric", "mesh", "mesh_light")
# "spectral" is a feature too, but a kernel's colour model rather than an effect to switch on:
# a generic kernel is spectral exactly when its scene is
SPLATTING = {"light": "transport/light.cl", "bdpt": "transport/bdpt.cl"}     # methods whose paths add to any pixel


@dataclass(frozen=True)
class TransportSpec:
    """What decides a transport kernel: the scene, the method and its options."""
    method: str = "path_nee"
    mis: str = "power"
    max_depth: int = -1
    defect: str = ""
    generic: bool = False
    strategies: tuple[tuple[int, int], ...] = ()     # bdpt: score only these (s, t); () for all
    strategy_images: bool = False                    # bdpt: each strategy's weighted image too
    wavelengths: str = ""                            # spectral scenes: a key of spectral.WAVELENGTHS ("": the scene's)
    light_cap: int = 0                               # bdpt: light vertices stored at unbounded depth (0: abi.h's)


def compiled_features(scene: Scene, t: TransportSpec) -> tuple[str, ...]:
    """The features the kernel for (scene, t) simulates: the scene's own, or all of them (a
    spectral scene's generic kernel: all but media and microfacet BSDFs, which spectral kernels
    do not simulate)."""
    if not t.generic:
        return scene.features()
    if scene.spectral:
        return tuple(sorted({f for f in FEATURES if f not in ("medium", "hg", "rough_conductor", "rough_dielectric")}
                            | {"spectral", "dispersion"}))
    return FEATURES


def wavelength_sampling(scene: Scene, t: TransportSpec) -> tuple[int, str]:
    """(NW, the first wavelength's pdf): NW = 4 for hero sampling, 1 for a single wavelength
    (and for RGB scenes); the pdf "visible" or "uniform"."""
    if not scene.spectral:
        return 1, "uniform"
    from .spectral import WAVELENGTHS
    return WAVELENGTHS[t.wavelengths or scene.spectral.wavelengths]


def spectral_lines(scene: Scene, t: TransportSpec) -> list[str]:
    """The spectral kernel's tables: the scene's spectra on the grid, and the sRGB matching
    functions (transport/spectral.py)."""
    from . import spectral as sp
    rgb = sp.rgb_matching()
    if t.defect == "cmf_no_normalisation":
        rgb = rgb * sp.y_integral()
    table = np.array([r.knots for r in spectra(scene)], dtype=np.float32)
    nw, pdf = wavelength_sampling(scene, t)
    v = sp.visible_pdf_constants()
    return [f"#define SPECTRUM_KNOTS {sp.KNOTS}", f"#define SPECTRUM_LAMBDA_MIN {c_float(sp.LAMBDA_MIN)}",
            f"#define WL_VISIBLE {int(pdf == 'visible')}",
            f"#define WL_A {c_float(v['a'])}", f"#define WL_CENTRE {c_float(v['centre'] - sp.LAMBDA_MIN)}",
            f"#define WL_T0 {c_float(v['t0'])}", f"#define WL_T1 {c_float(v['t1'])}", f"#define WL_C {c_float(v['c'])}",
            f"__constant float SPECTRA[{table.size}] = {{{c_floats(table)}}};",
            f"__constant float CMF_RGB[{rgb.size}] = {{{c_floats(rgb.astype(np.float32))}}};"]


# what a scene may hold for BDPT's light subpath to stop at DIFFUSE_LIGHT_CAP vertices: diffuse
# surfaces, any shape, any emitter, no medium
DIFFUSE_ONLY = frozenset({"rectangle", "disk", "triangle", "sphere", "mesh", "diffuse", "two_sided", "area_light",
                          "sphere_light", "point_light", "mesh_light", "spectral"})
DIFFUSE_LIGHT_CAP = 2


def light_cap(scene: Scene, t: TransportSpec) -> int:
    """BDPT's light vertices per sample at unbounded depth (0: abi.h's BDPT_LIGHT_CAP): t's own,
    else DIFFUSE_LIGHT_CAP where every surface is diffuse and there is no medium. There the
    camera subpath carries the long paths about as well, and a light vertex past y1 costs more
    (a longer lockstep light loop, a connection from every camera vertex) than the variance it
    takes away (docs/results.md: 1.5x the efficiency on the Cornell box). The weights still sum
    to 1 over the strategies that remain, and s = 0 or s = 1 samples every path there, so the
    estimate stays unbiased; specular chains, glossy transmission and media keep the long light
    subpaths that their caustics need. Bounded depths keep every light vertex (their strategy images)."""
    if t.light_cap or t.method != "bdpt" or t.max_depth >= 0:
        return t.light_cap
    return DIFFUSE_LIGHT_CAP if set(scene.features()) <= DIFFUSE_ONLY else 0


def light_vertices(scene: Scene, t: TransportSpec) -> int:
    """The light vertices BDPT's kernel stores a sample (bdpt.cl's NL): the cap, or a bounded depth below it."""
    cap = light_cap(scene, t) or BDPT_LIGHT_CAP
    return min(t.max_depth, cap) if t.max_depth >= 1 else cap


def kernel_spec(scene: Scene, t: TransportSpec) -> KernelSpec:
    cam = scene.camera
    right, up, fwd = cam.frame()
    hx, hy = cam.half_extent()
    prims, lights, n_planar = scene_arrays(scene)
    feats = set(compiled_features(scene, t))
    lines = ['#include "rng.h"', '#include "moments.h"', '#include "mathf.h"',
             f"#define WIDTH {cam.width}u", f"#define HEIGHT {cam.height}u",
             f"#define CAM_ORIGIN {c_float3(cam.origin)}", f"#define CAM_RIGHT {c_float3(right)}",
             f"#define CAM_UP {c_float3(up)}", f"#define CAM_FORWARD {c_float3(fwd)}",
             f"#define CAM_HX {c_float(hx)}", f"#define CAM_HY {c_float(hy)}"]
    if "medium" in feats:
        lines.append(f"#define CAM_MEDIUM {scene.medium_at(cam.origin)}")
    if not t.generic:
        n_meshes = mesh_count(scene)
        lines += [f"#define N_PRIMS {len(prims) - n_meshes}", f"#define N_MESHES {n_meshes}",
                  f"#define N_LIGHTS {len(lights)}", f"#define N_PLANAR {n_planar}",
                  f"__constant float PRIMS[{prims.size}] = {{{c_floats(prims)}}};",
                  f"__constant float LIGHTS[{max(1, lights.size)}] = {{{c_floats(lights) or '0.0f'}}};"]
        if "medium" in feats:
            pm, media = medium_arrays(scene)
            lines += [f"__constant float PRIM_MEDIA[{pm.size}] = {{{c_floats(pm)}}};",
                      f"__constant float MEDIA[{media.size}] = {{{c_floats(media)}}};"]
    if scene.spectral:
        lines += spectral_lines(scene, t)
    if t.strategies:
        on = " || ".join(f"((s) == {a} && (t) == {b})" for a, b in t.strategies)
        lines.append(f"#define STRATEGY_ON(s, t) ({on})")
    lines.append(f'#include "{SPLATTING.get(t.method, "transport/path.cl")}"')
    d = {"LANES": str(LANES), "REAL_IS_DOUBLE": "0",
         "METHOD": str(METHOD_CODE[t.method]), "MIS": str(MIS_CODE[t.mis]), "MAX_DEPTH": str(t.max_depth),
         "DEFECT": str(DEFECTS[t.defect]), "SCENE_IN_BUFFER": "1" if t.generic else "0",
         "STRATEGY_IMAGES": "1" if t.strategy_images else "0",
         "NW": str(wavelength_sampling(scene, t)[0]), "HAS_SPECTRAL": "1" if "spectral" in feats else "0",
         "HAS_DISPERSION": "1" if "dispersion" in feats else "0",
         **{f"HAS_{f.upper()}": "1" if f in feats else "0" for f in FEATURES}}
    cap = light_cap(scene, t)
    if cap:
        d["BDPT_LIGHT_CAP"] = str(cap)
    entry = "splat_paths" if t.method in SPLATTING else "render"
    return KernelSpec("\n".join(lines) + "\n", tuple(d.items()), entry=entry, words=PIXEL_WORDS)

