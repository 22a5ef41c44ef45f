"""A transport kernel's launches: a render's per-pixel sums (path.cl), or a splatting
render's batch images (light.cl, bdpt.cl), each the same bytes whatever the work-group size
and the launch split."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..images.stats import ImageMoments
from .abi import PIXEL_AT, PIXEL_WORDS, STAT_AT, STAT_WORDS
from .encode import mesh_buffers, scene_buffer
from .scene import Scene
from .source import SPLATTING, TransportSpec, compiled_features, kernel_spec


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


def scene_args(device, scene: Scene, t: TransportSpec) -> list:
    """The kernel's scene arguments after its outputs (scene.h's SCENE_PARAM): the generic
    kernel's scene buffer, then a mesh kernel's triangles, BVH nodes and emitters' tables."""
    cl = device.cl
    make = lambda a: cl.Buffer(device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,  # noqa: E731
                               hostbuf=np.ascontiguousarray(a, dtype=np.float32))
    out = [make(scene_buffer(scene))] if t.generic else []
    if "mesh" in compiled_features(scene, t):
        out += [make(a) for a in mesh_buffers(scene, t.defect)[:3]]
    return out


LOCAL_SIZE = 8
PATHS_PER_LAUNCH = 1 << 19      # launches of ~0.1 s: progress, and no watchdog-length kernels
PATHS_PER_UNIT = 1 << 19        # a split render's units (pixel or batch ranges): ~0.1 s each


@dataclass(frozen=True)
class RenderPart:
    """One unit of a render: pixels [first, first + count) of a per-pixel render (`words`, its
    PIXEL_WORDS per pixel), or batch images [first, first + count) of a splatting render
    (`images`, `stats` and the paths of a batch)."""
    first: int
    count: int
    seconds: float
    words: np.ndarray | None = None      # (count, PIXEL_WORDS)
    images: np.ndarray | None = None     # (count, H, W, 3)
    stats: np.ndarray | None = None      # (count, STAT_WORDS)
    per_batch: int = 0


def render_units(scene: Scene, t: TransportSpec, spp: int) -> list[tuple[int, int]]:
    """A render's units, from the case alone: ranges of pixels, or of batches for a splatting
    method, of about PATHS_PER_UNIT paths (whole work-groups, so no unit pads its launch)."""
    W, H = scene.camera.width, scene.camera.height
    if t.method in SPLATTING:
        n = splat_batches(W, H, spp)
        per_batch = batch_paths(W, H, spp, n)
        step = max(LOCAL_SIZE, PATHS_PER_UNIT // per_batch // LOCAL_SIZE * LOCAL_SIZE)
    else:
        n = W * H
        step = max(LOCAL_SIZE, PATHS_PER_UNIT // max(1, spp) // LOCAL_SIZE * LOCAL_SIZE)
    return [(f, min(step, n - f)) for f in range(0, n, step)]


def render_sums(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int,
                label: str = "", progress=None, local_size: int = LOCAL_SIZE,
                paths_per_launch: int = PATHS_PER_LAUNCH) -> RenderSums:
    """Render `spp` samples per pixel, in this process: the join of one part that is the whole."""
    if t.method in SPLATTING:
        whole = (0, splat_batches(scene.camera.width, scene.camera.height, spp))
    else:
        whole = (0, scene.camera.width * scene.camera.height)
    part = render_part(device, scene, t, spp, seed, key, whole, label, progress, local_size, paths_per_launch)
    return join_parts(scene, t, spp, [part])


def render_part(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int, unit: tuple[int, int],
                label: str = "", progress=None, local_size: int = LOCAL_SIZE,
                paths_per_launch: int = PATHS_PER_LAUNCH, sample0: int = 0,
                case_spp: int | None = None) -> RenderPart:
    """One unit (render_units). A work-item renders one pixel, each lane summing its own samples
    in order and the lanes summed in lane order; a splatting work-item alone adds to its batch
    image, in a fixed order. So a pixel's or a batch's bytes depend on neither the work-group
    size, nor the launches, nor the unit it was rendered in. The samples are those of spp
    [sample0, sample0 + spp) of a case of `case_spp` (default spp) samples per pixel: a
    sequential run's next look (extend_part adds it to the looks before)."""
    if t.method in SPLATTING:
        W, H = scene.camera.width, scene.camera.height
        n = splat_batches(W, H, case_spp or spp)
        paths = (batch_paths(W, H, sample0, n), batch_paths(W, H, sample0 + spp, n))
        images, stats, seconds = _splat(device, scene, t, seed, key, label, progress, local_size, n, 1, unit, paths)
        return RenderPart(unit[0], unit[1], seconds, images=images[:, 0], stats=stats,
                          per_batch=paths[1] - paths[0])
    cl = device.cl
    spec = kernel_spec(scene, t)
    prg = device.build(spec, label or scene.where)
    kernel = cl.Kernel(prg, "render")
    p0, n_pix = unit
    per_launch = max(local_size, (paths_per_launch // max(1, spp)) // local_size * local_size)
    per_launch = min(per_launch, math.ceil(n_pix / local_size) * local_size)
    out = np.empty((n_pix, PIXEL_WORDS), dtype=np.float64)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, per_launch * PIXEL_WORDS * 8)
    extra = scene_args(device, scene, t)
    args = lambda first, count: (np.uint64(seed), np.uint32(key), np.uint32(first), np.uint32(count),  # noqa: E731
                                 np.uint32(sample0), np.uint32(spp), buf, *extra)
    kernel(device.queue, (local_size,), (local_size,), *args(0, 0))     # PoCL compiles lazily: not render time
    device.queue.finish()
    t0 = time.perf_counter()
    for first in range(0, n_pix, per_launch):
        count = min(per_launch, n_pix - first)
        kernel(device.queue, (math.ceil(count / local_size) * local_size,), (local_size,),
               *args(p0 + first, count))
        cl.enqueue_copy(device.queue, out[first:first + count], buf, is_blocking=True)
        if progress:
            progress((first + count) / n_pix)
    return RenderPart(p0, n_pix, time.perf_counter() - t0, words=out)


def extend_part(a: RenderPart, b: RenderPart) -> RenderPart:
    """A unit's samples a, then b (the next range of samples of the same pixels or batches)."""
    assert (a.first, a.count) == (b.first, b.count)
    if a.words is not None:
        return replace(a, seconds=a.seconds + b.seconds, words=a.words + b.words)
    n = a.per_batch + b.per_batch
    return replace(a, seconds=a.seconds + b.seconds, stats=a.stats + b.stats, per_batch=n,
                   images=(a.images * a.per_batch + b.images * b.per_batch) / n)


def join_parts(scene: Scene, t: TransportSpec, spp: int, parts: list[RenderPart]) -> RenderSums:
    """The render from its parts, in unit order (the same bytes as one part that is the whole)."""
    W, H = scene.camera.width, scene.camera.height
    seconds = sum(p.seconds for p in parts)
    features = compiled_features(scene, t)
    if t.method in SPLATTING:
        images = np.concatenate([p.images for p in parts])
        stats = np.concatenate([p.stats for p in parts])
        batches = images.shape[0]
        count = {w: int(stats[:, STAT_AT[w]].sum()) for w in ("non_finite", "capped", "segments")}
        return RenderSums(images.sum(axis=0), (images ** 2).sum(axis=0), (images ** 3).sum(axis=0),
                          np.full((H, W), batches), count["non_finite"], count["capped"], count["segments"], spp,
                          seconds, features, parts[0].per_batch * batches, images)
    img = np.concatenate([p.words for p in parts]).reshape(H, W, PIXEL_WORDS)
    bad = img[..., PIXEL_AT["non_finite"]]
    sums = [img[..., PIXEL_AT[w]:PIXEL_AT[w] + 3].copy() for w in ("s1", "s2", "s3")]
    return RenderSums(*sums, spp - bad, int(bad.sum()), int(img[..., PIXEL_AT["capped"]].sum()),
                      int(img[..., PIXEL_AT["segments"]].sum()), spp, seconds, features, W * H * spp)


BATCHES = (64, 256)             # independent images of a splatting render: at least 63 dof, at most 255
BATCH_BYTES = 128 << 20         # the batch images' memory beyond which fewer batches are taken


def batch_paths(width: int, height: int, spp: int, batches: int) -> int:
    """Paths a batch traces for the first `spp` samples per pixel: whole rounds of the pixels, so
    that every batch covers every pixel alike (spp rounds up to whole batches)."""
    return width * height * math.ceil(spp / batches)


def render_paths(scene: Scene, t: TransportSpec, spp: int) -> int:
    """The paths a render of spp traces (a splatting one's rounded up to whole batches)."""
    W, H = scene.camera.width, scene.camera.height
    if t.method in SPLATTING:
        n = splat_batches(W, H, spp)
        return batch_paths(W, H, spp, n) * n
    return W * H * spp


def splat_batches(width: int, height: int, spp: int) -> int:
    """Batches of a splatting render: as many as memory and spp allow (more dof for the block tests,
    and blocks down to 1 px: stats.block_side), a power of two in BATCHES, a function of the case
    alone so that a render's bytes are too."""
    fit = min(BATCH_BYTES // (width * height * 3 * 8), spp)
    b = BATCHES[0]
    while 2 * b <= min(fit, BATCHES[1]):
        b *= 2
    return b


SPLAT_CHUNK = 2048              # paths per batch per launch: fixed, so the bytes never depend on launches


def strategies_of(max_depth: int) -> list[tuple[int, int]]:
    """BDPT's strategies (s, t) of paths up to max_depth segments, in the kernel's image order."""
    return [(s, k + 1 - s) for k in range(1, max_depth + 1) for s in range(k + 1)]


def strategy_images(device, scene: Scene, t: TransportSpec, spp: int, seed: int, key: int,
                    label: str = "") -> dict[tuple[int, int], np.ndarray]:
    """Each BDPT strategy's MIS-weighted image, (H, W, 3) per (s, t): what each carries, for the
    report. One batch: these are pictures, not tested."""
    strategies = strategies_of(t.max_depth)
    W, H = scene.camera.width, scene.camera.height
    images, *_ = _splat(device, scene, replace(t, strategy_images=True), seed, key, label, None, 1, 1,
                        1 + len(strategies), None, (0, W * H * spp))
    return {st: images[0, 1 + i] for i, st in enumerate(strategies)}


def _splat(device, scene: Scene, t: TransportSpec, seed: int, key: int, label: str, progress,
           local_size: int, batches: int, slots: int, unit: tuple[int, int] | None, paths: tuple[int, int]):
    """Launch a splatting kernel over the work-items of batches [first, first + count) (`unit`;
    all of `batches` if None), each adding paths [paths[0], paths[1]) of its batch to its own
    `slots` images; returns those images (count, slots, H, W, 3) divided by the paths of a batch,
    their per-batch counts and the seconds. A batch's paths depend on `batches` and its index
    only, so a unit renders the same bytes as the whole render does for its batches."""
    cl = device.cl
    prg = device.build(kernel_spec(scene, t), label or scene.where)
    kernel = cl.Kernel(prg, "splat_paths")
    W, H = scene.camera.width, scene.camera.height
    b0, nb = unit or (0, batches)
    mf = cl.mem_flags
    # the kernel indexes images by its global id: a unit's buffer spans batches [0, b0 + nb)
    # and only its own are read back (units are whole work-groups: no padding work-items)
    local_size = math.gcd(local_size, nb) if b0 or nb < batches else local_size
    images = np.zeros((b0 + nb, slots, H, W, 3))
    stats = np.zeros((b0 + nb, STAT_WORDS))
    ibuf = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=images)
    sbuf = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=stats)
    extra = scene_args(device, scene, t)
    size = math.ceil(nb / local_size) * local_size
    args = lambda first, count: (np.uint64(seed), np.uint32(key), np.uint32(b0 + nb), np.uint32(first),  # noqa: E731
                                 np.uint32(count), ibuf, sbuf, *extra)
    launch = lambda first, count: kernel(device.queue, (size,), (local_size,), *args(first, count),  # noqa: E731
                                         global_offset=(b0,))
    launch(0, 0)                                                         # compile outside the timing
    device.queue.finish()
    t0 = time.perf_counter()
    p0, p1 = paths
    for first in range(p0, p1, SPLAT_CHUNK):
        launch(first, min(SPLAT_CHUNK, p1 - first))
        device.queue.finish()
        if progress:
            progress(min(1.0, (first + SPLAT_CHUNK - p0) / max(1, p1 - p0)))
    cl.enqueue_copy(device.queue, images, ibuf)
    cl.enqueue_copy(device.queue, stats, sbuf, is_blocking=True)
    seconds = time.perf_counter() - t0
    return images[b0:] / max(1, p1 - p0), stats[b0:], seconds
