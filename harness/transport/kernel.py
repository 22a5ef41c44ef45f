"""A scene as OpenCL: its primitives, lights and camera compiled in as constants, and the
features it has as -D knobs of kernels/transport/path.cl, so a kernel simulates only what its
scene calls for. `generic=True` builds the kernel a renderer would ship instead: every
feature on, the scene read from a buffer (the benchmark's baseline, and a test's twin)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..core.device import KernelSpec
from ..images.stats import ImageMoments
from .abi import (BSDF, DEFECTS, KIND, LANES, LIGHT_AT, LIGHT_WORDS, MEDIUM_AT, MEDIUM_WORDS, METHOD_CODE, MIS_CODE,
                  PIXEL_AT, PIXEL_WORDS, PRIM_AT, PRIM_MEDIUM_AT, PRIM_MEDIUM_WORDS, PRIM_WORDS, SCENE_HEAD_AT,
                  SCENE_HEAD_WORDS, STAT_AT, STAT_WORDS)
from .scene import Scene, primitives

FEATURES = ("rectangle", "disk", "triangle", "sphere", "diffuse", "mirror", "dielectric", "two_sided",
            "area_light", "sphere_light", "point_light", "null", "medium", "hg")
# "spectral" is a feature too, but a kernel's colour model rather than an effect to switch on:
# a generic kernel is spectral exactly when its scene is
SPLATTING = {"light": "transport/light.cl", "bdpt": "transport/bdpt.cl"}     # methods whose paths add to any pixel


def ordered_primitives(scene: Scene):
    """Planar primitives first, then the spheres: the kernel loops over each kind apart."""
    prims = primitives(scene)
    return [p for p in prims if p.kind != "sphere"] + [p for p in prims if p.kind == "sphere"]


def spectra(scene: Scene) -> list:
    """A spectral scene's distinct spectra in first-use order (the kernel's SPECTRA rows): the
    reflectances and emission, and constant spectra for the triples of glass and null BSDFs."""
    from .spectral import as_spectrum
    rows: list = []

    def add(c) -> None:
        c = as_spectrum(c)
        if c not in rows:
            rows.append(c)
    for s in scene.shapes:
        add(s.bsdf.reflectance)
        if s.radiance is not None:
            add(s.radiance)
    for p in scene.point_lights:
        add(p.intensity)
    return rows


def scene_arrays(scene: Scene) -> tuple[np.ndarray, np.ndarray, int]:
    """(primitive records, light records, planar count) in kernels/transport/scene.h's layout; in a spectral
    scene the colour words hold the row of the spectrum in `spectra` instead of a triple."""
    prims, lights = [], []
    order = ordered_primitives(scene)
    rows = spectra(scene) if scene.spectral else []

    def colour(c) -> list[float]:
        if not scene.spectral:
            return list(c)
        from .spectral import as_spectrum
        return [rows.index(as_spectrum(c)), 0.0, 0.0]
    for p in order:
        s = scene.shapes[p.shape]
        rec = np.zeros(PRIM_WORDS)
        v3 = lambda w: slice(PRIM_AT[w], PRIM_AT[w] + 3)
        rec[v3("o")] = p.o
        if p.kind == "sphere":
            rec[PRIM_AT["radius"]], rec[PRIM_AT["sign"]] = p.radius, p.sign
        else:
            N = np.cross(p.e1, p.e2)
            nn = N @ N
            rec[v3("e1")], rec[v3("e2")] = p.e1, p.e2
            rec[v3("a1")], rec[v3("a2")] = np.cross(p.e2, N) / nn, np.cross(N, p.e1) / nn   # dual basis in the plane
            rec[v3("n")] = p.n
        rec[PRIM_AT["kind"]], rec[PRIM_AT["bsdf"]] = KIND[p.kind], BSDF[s.bsdf.type]
        rec[v3("refl")] = colour(s.bsdf.reflectance)
        rec[PRIM_AT["eta"]] = s.bsdf.ior / s.bsdf.ext_ior
        if s.bsdf.cauchy_b:
            rec[PRIM_AT["cauchy_b"]] = s.bsdf.cauchy_b / s.bsdf.ext_ior     # spectral scenes only: a one-word reflectance
        rec[PRIM_AT["two"]] = 1.0 if s.bsdf.two_sided else 0.0
        rec[PRIM_AT["light"]] = -1
        if s.radiance is not None:
            rec[v3("le")] = colour(s.radiance)
            rec[PRIM_AT["light"]] = len(lights)
            light = np.zeros(LIGHT_WORDS)
            light[LIGHT_AT["prim"]] = len(prims)
            lights.append(light)
        rec[PRIM_AT["inv_area"]] = 1.0 / p.area
        prims.append(rec)
    for pl in scene.point_lights:
        light = np.zeros(LIGHT_WORDS)
        light[LIGHT_AT["prim"]] = -1
        light[LIGHT_AT["position"]:LIGHT_AT["position"] + 3] = pl.position
        light[LIGHT_AT["intensity"]:LIGHT_AT["intensity"] + 3] = colour(pl.intensity)
        light[LIGHT_AT["medium"]] = scene.medium_at(pl.position)                # light.cl starts there
        lights.append(light)
    return (np.array(prims, dtype=np.float32), np.array(lights, dtype=np.float32).reshape(-1, LIGHT_WORDS),
            sum(p.kind != "sphere" for p in order))


def medium_arrays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(per primitive in kernel order its media (interior, exterior), medium records σt, σs, g):
    -1 for no medium; one zero record where the scene has none, so that reads stay in bounds."""
    sides = scene.boundary_media()
    per_prim = np.zeros((len(ordered_primitives(scene)), PRIM_MEDIUM_WORDS))
    for i, p in enumerate(ordered_primitives(scene)):
        per_prim[i, PRIM_MEDIUM_AT["interior"]], per_prim[i, PRIM_MEDIUM_AT["exterior"]] = sides[p.shape]
    recs = np.zeros((max(1, len(scene.media)), MEDIUM_WORDS))
    for i, m in enumerate(scene.media):
        recs[i, MEDIUM_AT["sigma_t"]:MEDIUM_AT["sigma_t"] + 3], recs[i, MEDIUM_AT["sigma_s"]:MEDIUM_AT["sigma_s"] + 3] = m.sigma_t, m.sigma_s
        recs[i, MEDIUM_AT["g"]] = m.g
    return per_prim.astype(np.float32), recs.astype(np.float32)


def _float(x: float) -> str:
    r = f"{float(x):.9g}"
    return r + ("f" if "." in r or "e" in r else ".0f")


def _floats(a: np.ndarray) -> str:
    return ", ".join(_float(x) for x in a.ravel())


def _f3(v) -> str:
    return f"((float3)({_floats(np.asarray(v, dtype=np.float32))}))"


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


def compiled_features(scene: Scene, t: TransportSpec) -> tuple[str, ...]:
    """The features the kernel for (scene, t) simulates: the scene's own, or all of them (a
    spectral scene's generic kernel: all but media, which spectral kernels do not simulate)."""
    if not t.generic:
        return scene.features()
    if scene.spectral:
        return tuple(sorted({f for f in FEATURES if f not in ("medium", "hg")} | {"spectral", "dispersion"}))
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
    return [f"#define SPECTRUM_KNOTS {sp.KNOTS}", f"#define SPECTRUM_LAMBDA_MIN {_float(sp.LAMBDA_MIN)}",
            f"#define WL_VISIBLE {int(pdf == 'visible')}",
            f"#define WL_A {_float(v['a'])}", f"#define WL_CENTRE {_float(v['centre'] - sp.LAMBDA_MIN)}",
            f"#define WL_T0 {_float(v['t0'])}", f"#define WL_T1 {_float(v['t1'])}", f"#define WL_C {_float(v['c'])}",
            f"__constant float SPECTRA[{table.size}] = {{{_floats(table)}}};",
            f"__constant float CMF_RGB[{rgb.size}] = {{{_floats(rgb.astype(np.float32))}}};"]


def kernel_spec(scene: Scene, t: TransportSpec) -> KernelSpec:
    cam = scene.camera
    right, up, fwd = cam.frame()
    hx, hy = cam.half_extent()
    prims, lights, n_planar = scene_arrays(scene)
    feats = set(compiled_features(scene, t))
    lines = ['#include "rng.h"', '#include "moments.h"', '#include "mathf.h"',
             f"#define WIDTH {cam.width}u", f"#define HEIGHT {cam.height}u",
             f"#define CAM_ORIGIN {_f3(cam.origin)}", f"#define CAM_RIGHT {_f3(right)}",
             f"#define CAM_UP {_f3(up)}", f"#define CAM_FORWARD {_f3(fwd)}",
             f"#define CAM_HX {_float(hx)}", f"#define CAM_HY {_float(hy)}"]
    if "medium" in feats:
        lines.append(f"#define CAM_MEDIUM {scene.medium_at(cam.origin)}")
    if not t.generic:
        lines += [f"#define N_PRIMS {len(prims)}", f"#define N_LIGHTS {len(lights)}",
                  f"#define N_PLANAR {n_planar}",
                  f"__constant float PRIMS[{prims.size}] = {{{_floats(prims)}}};",
                  f"__constant float LIGHTS[{max(1, lights.size)}] = {{{_floats(lights) or '0.0f'}}};"]
        if "medium" in feats:
            pm, media = medium_arrays(scene)
            lines += [f"__constant float PRIM_MEDIA[{pm.size}] = {{{_floats(pm)}}};",
                      f"__constant float MEDIA[{media.size}] = {{{_floats(media)}}};"]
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
    entry = "splat_paths" if t.method in SPLATTING else "render"
    return KernelSpec("\n".join(lines) + "\n", tuple(d.items()), entry=entry, words=PIXEL_WORDS)


def scene_buffer(scene: Scene) -> np.ndarray:
    """The generic kernel's scene argument: primitives, lights, planar primitives, a pad word,
    then the records: primitives, lights, each primitive's media, media."""
    prims, lights, n_planar = scene_arrays(scene)
    pm, media = medium_arrays(scene)
    head = np.zeros(SCENE_HEAD_WORDS)
    head[SCENE_HEAD_AT["n_prims"]], head[SCENE_HEAD_AT["n_lights"]], head[SCENE_HEAD_AT["n_planar"]] = len(prims), len(lights), n_planar
    return np.concatenate([head, prims.ravel(), lights.ravel(), pm.ravel(), media.ravel()]).astype(np.float32)


@dataclass(frozen=True)
class RenderSums:
    """Per-pixel sums of one render: s1, s2, s3 (H, W, 3) over each pixel's finite samples."""
    s1: np.ndarray
    s2: np.ndarray
    s3: np.ndarray
    n: np.ndarray           # (H, W): finite samples per pixel (a splatting render: its batches)
    non_finite: int
    capped: int
    segments: int
    spp: int
    seconds: float          # rendering, builds excluded
    features: tuple[str, ...]
    paths: int              # samples: pixels × spp (a splatting render rounds spp up to whole batches)
    batches: np.ndarray | None = None    # (B, H, W, 3): a splatting render's batch images

    def moments(self) -> ImageMoments:
        return ImageMoments.from_sums(self.s1, self.s2, self.s3, self.n, self.batches)

    @property
    def spp_done(self) -> float:
        """Samples per pixel traced (a splatting render rounds spp up to whole batches)."""
        return self.paths / self.n.size

    def variance_per_spp(self, m: ImageMoments) -> float:
        """σ² of one sample per pixel, averaged over pixels: a pixel mean's variance times its
        samples (for a splatting render, the samples spread over the whole image)."""
        return float(np.mean(m.sem2)) * self.spp_done

    @property
    def paths_per_second(self) -> float:
        return self.paths / self.seconds if self.seconds > 0 else math.inf


LOCAL_SIZE = 8
PATHS_PER_LAUNCH = 1 << 19      # launches of ~0.1 s: progress, and no watchdog-length kernels


def render_sums(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int,
                label: str = "", progress=None, local_size: int = LOCAL_SIZE,
                paths_per_launch: int = PATHS_PER_LAUNCH) -> RenderSums:
    """Render `spp` samples per pixel. A work-item renders one pixel, each lane summing its own
    samples in order and the lanes summed in lane order, so the result does not depend on the
    work-group size or on how pixels are split into launches."""
    if t.method in SPLATTING:
        return render_splats(device, scene, t, spp, seed, key, label, progress, local_size)
    cl = device.cl
    spec = kernel_spec(scene, t)
    prg = device.build(spec, label or scene.where)
    kernel = cl.Kernel(prg, "render")
    W, H = scene.camera.width, scene.camera.height
    n_pix = W * H
    per_launch = max(local_size, (paths_per_launch // max(1, spp)) // local_size * local_size)
    per_launch = min(per_launch, math.ceil(n_pix / local_size) * local_size)
    out = np.empty((n_pix, PIXEL_WORDS), dtype=np.float64)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, per_launch * PIXEL_WORDS * 8)
    extra = []
    if t.generic:
        sb = scene_buffer(scene)
        extra = [cl.Buffer(device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=sb)]
    args = lambda first, count: (np.uint64(seed), np.uint32(key), np.uint32(first), np.uint32(count),
                                 np.uint32(spp), buf, *extra)
    kernel(device.queue, (local_size,), (local_size,), *args(0, 0))     # PoCL compiles lazily: not render time
    device.queue.finish()
    t0 = time.perf_counter()
    for first in range(0, n_pix, per_launch):
        count = min(per_launch, n_pix - first)
        kernel(device.queue, (math.ceil(count / local_size) * local_size,), (local_size,), *args(first, count))
        cl.enqueue_copy(device.queue, out[first:first + count], buf, is_blocking=True)
        if progress:
            progress((first + count) / n_pix)
    seconds = time.perf_counter() - t0
    img = out.reshape(H, W, PIXEL_WORDS)
    bad = img[..., PIXEL_AT["non_finite"]]
    sums = [img[..., PIXEL_AT[w]:PIXEL_AT[w] + 3].copy() for w in ("s1", "s2", "s3")]
    return RenderSums(*sums, spp - bad, int(bad.sum()), int(img[..., PIXEL_AT["capped"]].sum()),
                      int(img[..., PIXEL_AT["segments"]].sum()), spp, seconds, compiled_features(scene, t), n_pix * spp)


BATCHES = 64                    # independent images of a splatting render: per-pixel errors from 63 dof
SPLAT_CHUNK = 2048              # paths per batch per launch: fixed, so the bytes never depend on launches


def render_splats(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int, label: str = "",
                  progress=None, local_size: int = LOCAL_SIZE, batches: int = BATCHES) -> RenderSums:
    """A render whose paths add to any pixel (light tracing, BDPT): spp × pixels samples (spp
    rounded up to whole batches) in `batches` independent batch images. Work-item b alone adds
    to image b, in a fixed order, so the result depends on neither the work-group size nor the
    launches; the host sums the batches in order."""
    images, stats, seconds, per_batch = _splat(device, scene, t, spp, seed, key, label, progress, local_size,
                                               batches, 1)
    images = images[:, 0]
    H, W = images.shape[1:3]
    return RenderSums(images.sum(axis=0), (images ** 2).sum(axis=0), (images ** 3).sum(axis=0),
                      np.full((H, W), batches), int(stats[:, STAT_AT["non_finite"]].sum()), int(stats[:, STAT_AT["capped"]].sum()),
                      int(stats[:, STAT_AT["segments"]].sum()), spp, seconds, compiled_features(scene, t),
                      per_batch * batches, images)


def strategies_of(max_depth: int) -> list[tuple[int, int]]:
    """BDPT's strategies (s, t) of paths up to max_depth segments, in the kernel's image order."""
    return [(s, k + 1 - s) for k in range(1, max_depth + 1) for s in range(k + 1)]


def strategy_images(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int,
                    label: str = "") -> dict[tuple[int, int], np.ndarray]:
    """Each BDPT strategy's MIS-weighted image, (H, W, 3) per (s, t): what each carries, for the
    report. One batch: these are pictures, not tested."""
    strategies = strategies_of(t.max_depth)
    images, *_ = _splat(device, scene, replace(t, strategy_images=True), spp, seed, key, label, None, 1, 1,
                        1 + len(strategies))
    return {st: images[0, 1 + i] for i, st in enumerate(strategies)}


def _splat(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int, label: str, progress,
           local_size: int, batches: int, slots: int):
    """Launch a splatting kernel over `batches` work-items, each adding to its own `slots`
    images; returns the images (batches, slots, H, W, 3) divided by the samples of a batch,
    the per-batch counts, the seconds, and the samples per batch."""
    cl = device.cl
    prg = device.build(kernel_spec(scene, t), label or scene.where)
    kernel = cl.Kernel(prg, "splat_paths")
    W, H = scene.camera.width, scene.camera.height
    per_batch = W * H * math.ceil(spp / batches)     # every batch covers every pixel alike
    mf = cl.mem_flags
    images = np.zeros((batches, slots, H, W, 3))
    stats = np.zeros((batches, STAT_WORDS))
    ibuf = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=images)
    sbuf = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=stats)
    extra = []
    if t.generic:
        extra = [cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=scene_buffer(scene))]
    size = math.ceil(batches / local_size) * local_size
    args = lambda first, count: (np.uint64(seed), np.uint32(key), np.uint32(batches), np.uint32(first),
                                 np.uint32(count), ibuf, sbuf, *extra)
    kernel(device.queue, (size,), (local_size,), *args(0, 0))            # compile outside the timing
    device.queue.finish()
    t0 = time.perf_counter()
    for first in range(0, per_batch, SPLAT_CHUNK):
        kernel(device.queue, (size,), (local_size,), *args(first, min(SPLAT_CHUNK, per_batch - first)))
        device.queue.finish()
        if progress:
            progress(min(1.0, (first + SPLAT_CHUNK) / per_batch))
    cl.enqueue_copy(device.queue, images, ibuf)
    cl.enqueue_copy(device.queue, stats, sbuf, is_blocking=True)
    seconds = time.perf_counter() - t0
    images /= per_batch
    return images, stats, seconds, per_batch
