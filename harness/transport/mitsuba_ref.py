"""Reference renders of our scenes by Mitsuba 3, an independent implementation of the same
model (scene.py follows Mitsuba's conventions). Mitsuba is optional: it is imported only
inside these functions."""
from __future__ import annotations

import functools
import glob
import os
import subprocess
import sys

import numpy as np

from .scene import Bsdf, Medium, Scene, Shape

LLVM_VARIANT = "llvm_ad_rgb"


def _mitsuba(variant: str | None = None):
    try:
        import mitsuba as mi
    except ImportError as e:
        raise ImportError("Mitsuba 3 is needed for reference renders: pip install mitsuba "
                          "(or pip install 'mc-harness[mitsuba]')") from e
    if variant is not None:
        if variant.startswith("llvm"):
            _set_libllvm_path()
        mi.set_variant(variant)
    elif mi.variant() is None:
        mi.set_variant("scalar_rgb")
    return mi


def _rgb(v) -> dict:
    return {"type": "rgb", "value": [float(x) for x in v]}


def _bsdf(b: Bsdf) -> dict:
    if b.type == "diffuse":
        d = {"type": "diffuse", "reflectance": _rgb(b.reflectance)}
        return {"type": "twosided", "bsdf": d} if b.two_sided else d
    if b.type == "mirror":
        # material "none" is an ideal mirror of reflectance 1, scaled by specular_reflectance
        return {"type": "conductor", "material": "none", "specular_reflectance": _rgb(b.reflectance)}
    if b.type == "dielectric":
        return {"type": "dielectric", "int_ior": b.ior, "ext_ior": b.ext_ior}
    if b.type == "null":
        return {"type": "null"}
    if b.type == "roughconductor":
        if b.alpha_u != b.alpha_v:
            # our α_u runs along bsdf.h's frame(n), Mitsuba's along the shape's dp/du
            raise ValueError("an anisotropic roughconductor has no Mitsuba counterpart here: the roughness axes "
                             "differ (bsdf.h's frame(n) against Mitsuba's dp/du)")
        d = {"type": "roughconductor", "distribution": b.distribution, "alpha": b.alpha_u,
             "specular_reflectance": _rgb(b.reflectance)}
        if tuple(b.eta) == (0.0, 0.0, 0.0) and tuple(b.k) == (1.0, 1.0, 1.0):
            return d | {"material": "none"}
        return d | {"eta": _rgb(b.eta), "k": _rgb(b.k)}
    if b.type == "roughdielectric":
        if b.alpha_u != b.alpha_v:
            raise ValueError("an anisotropic roughdielectric has no Mitsuba counterpart here: the roughness axes "
                             "differ (bsdf.h's frame(n) against Mitsuba's dp/du)")
        return {"type": "roughdielectric", "distribution": b.distribution, "alpha": b.alpha_u,
                "int_ior": b.ior, "ext_ior": b.ext_ior}
    raise ValueError(f"no Mitsuba counterpart for BSDF {b.type!r}")


def _medium(m: Medium) -> dict:
    phase = {"type": "hg", "g": m.g} if m.phase == "hg" else {"type": "isotropic"}
    # RGB values are reflectances in [0, 1] to Mitsuba: σt goes as its colour times `scale`
    top = float(max(m.sigma_t)) or 1.0
    return {"type": "homogeneous", "sigma_t": _rgb(m.sigma_t / top), "scale": top, "albedo": _rgb(m.albedo),
            "phase": phase}


def _mesh(mi, s: Shape, name: str, props: dict):
    """Triangles as a mi.Mesh with to_world and flip_normals baked in: a mesh's face normal is
    the cross product of its world-space edges, as in scene.primitives."""
    M = s.matrix
    V = np.asarray(s.vertices, float) @ M[:3, :3].T + M[:3, 3]
    F = np.asarray(s.indices, np.uint32)
    if s.flip_normals:
        F = F[:, ::-1]
    p = mi.Properties()
    for k, v in props.items():
        p[k] = v if k in ("interior", "exterior") else mi.load_dict(v)
    mesh = mi.Mesh(name, len(V), len(F), props=p)
    params = mi.traverse(mesh)
    params["vertex_positions"] = V.astype(np.float32).ravel()
    params["faces"] = F.ravel()
    params.update()
    return mesh


def to_mitsuba(scene: Scene, spp: int, seed: int = 0, max_depth: int = -1, integrator: str = "path",
               rfilter: str = "box") -> dict:
    """Our Scene as a Mitsuba scene dict, for the current Mitsuba variant (scalar_rgb if unset).
    rfilter = "gaussian" is Mitsuba's default film filter, for tests that must see a mismatch.
    A scene with media takes `volpath` for `path`; its media are homogeneous media objects, each
    shape's interior and exterior where scene.boundary_media puts them, the camera's the sensor's."""
    if scene.spectral:
        raise ValueError(f"{scene.where}: spectral scenes are not translated to Mitsuba (its spectral variants "
                         "use their own matching functions)")
    mi = _mitsuba()
    T = mi.ScalarTransform4f
    c = scene.camera
    media = [mi.load_dict(_medium(m)) for m in scene.media]
    if media and integrator == "path":
        integrator = "volpath"
    d: dict = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": max_depth,
                       **({"hide_emitters": False} if integrator == "ptracer" else {})},
        "sensor": {
            "type": "perspective", "fov": c.fov, "fov_axis": "smaller",
            "to_world": T().look_at(origin=list(c.origin), target=list(c.target), up=list(c.up)),
            "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
            "film": {"type": "hdrfilm", "width": c.width, "height": c.height, "pixel_format": "rgb",
                     "rfilter": {"type": rfilter}},
        },
    }
    if media and scene.medium_at(c.origin) >= 0:
        d["sensor"]["medium"] = media[scene.medium_at(c.origin)]
    sides = scene.boundary_media() if media else [(-1, -1)] * len(scene.shapes)
    for i, s in enumerate(scene.shapes):
        props = {"bsdf": _bsdf(s.bsdf)}
        if s.radiance is not None:
            props["emitter"] = {"type": "area", "radiance": _rgb(s.radiance)}
        for side, m in zip(("interior", "exterior"), sides[i]):
            if m >= 0:
                props[side] = media[m]
        name = f"shape{i}"
        if s.type == "triangles":
            d[name] = _mesh(mi, s, name, props)
            continue
        if s.type == "mesh":        # Mitsuba reads the same file, flat-shaded as we shade it
            d[name] = {"type": s.mesh.path.suffix.lower().lstrip("."), "filename": str(s.mesh.path),
                       "face_normals": True, "to_world": T(s.to_world), "flip_normals": s.flip_normals, **props}
            continue
        shape = {"type": s.type, "to_world": T(s.to_world), "flip_normals": s.flip_normals, **props}
        if s.type == "sphere":
            shape |= {"center": list(s.center), "radius": s.radius}
        d[name] = shape
    for i, p in enumerate(scene.point_lights):
        d[f"point{i}"] = {"type": "point", "position": list(p.position), "intensity": _rgb(p.intensity)}
    return d


def _load(scene: Scene, spp: int, max_depth: int, variant: str, rfilter: str, integrator: str = "path"):
    mi = _mitsuba(variant)
    # the sampler's own seed is mixed with mi.render's: leave it 0, so that render(scene, seed=s)
    # draws the same samples as mi.render(an equal Mitsuba scene, seed=s)
    return mi, mi.load_dict(to_mitsuba(scene, spp, 0, max_depth, integrator, rfilter=rfilter))


def render(scene: Scene, spp: int, seed: int = 0, max_depth: int = -1, variant: str = "scalar_rgb",
           rfilter: str = "box", integrator: str = "path") -> np.ndarray:
    """Linear RGB radiance, (height, width, 3) float64."""
    mi, ms = _load(scene, spp, max_depth, variant, rfilter, integrator)
    return np.array(mi.render(ms, spp=spp, seed=seed), dtype=np.float64)


def reference(scene: Scene, spp: int, renders: int, seed0: int = 0, max_depth: int = -1,
              variant: str = "scalar_rgb", rfilter: str = "box", integrator: str = "path") -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel mean of `renders` independent renders (seeds seed0, seed0 + 1, ...) and the
    squared standard error of that mean, both (height, width, 3)."""
    if renders < 2:
        raise ValueError(f"renders must be >= 2 to estimate a standard error, got {renders}")
    mi, ms = _load(scene, spp, max_depth, variant, rfilter, integrator)
    imgs = np.stack([np.array(mi.render(ms, spp=spp, seed=seed0 + k), dtype=np.float64)
                     for k in range(renders)])
    return imgs.mean(axis=0), imgs.var(axis=0, ddof=1) / renders


def _find_libllvm() -> str | None:
    # a recursive glob of /usr/lib can loop for minutes through symlinks: look where Debian puts it
    for d in ("/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib/llvm-19/lib", "/usr/lib"):
        for pattern in ("libLLVM-19.so*", "libLLVM.so.19*"):
            if found := sorted(glob.glob(os.path.join(d, pattern))):
                return found[0]
    return None


def _set_libllvm_path() -> None:
    # Dr.Jit reads it when the LLVM backend starts, so setting it after `import mitsuba` is enough
    if "DRJIT_LIBLLVM_PATH" not in os.environ and (lib := _find_libllvm()):
        os.environ["DRJIT_LIBLLVM_PATH"] = lib


@functools.cache
def llvm_variant_available() -> bool:
    """Whether Mitsuba's LLVM variant runs here. Dr.Jit needs a libLLVM it can dlopen; Debian's
    libllvm19 is not on its search path, so DRJIT_LIBLLVM_PATH points at it. The trial runs in a
    subprocess because a bad libLLVM can crash the process rather than raise."""
    _set_libllvm_path()
    code = (f"import mitsuba as mi; mi.set_variant({LLVM_VARIANT!r}); "
            "s = mi.load_dict(mi.cornell_box()); mi.render(s, spp=1)")
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=300)
    except subprocess.TimeoutExpired:
        return False
    return r.returncode == 0


def throughput(scene_name: str, spp: int, variant: str, rounds: int = 2, image_path: str | None = None,
               integrator: str = "path", max_depth: int = -1) -> dict:
    """A Mitsuba integrator (path, or ptracer: light tracing) on a scene, as the benchmark times it: a warm-up render (the LLVM
    variant compiles its kernels then), then the best of `rounds` timed renders of `spp` samples;
    and the variance of one sample per pixel, from the difference of two independent renders.
    The first timed image is saved to image_path (.npy) if given."""
    import time
    from .scene_files import resolve_scene
    scene = resolve_scene(scene_name)
    mi, ms = _load(scene, spp, max_depth, variant, "box", integrator)
    mi.render(ms, spp=spp, seed=1000)
    best, imgs = float("inf"), []
    for k in range(max(2, rounds)):
        t0 = time.perf_counter()
        img = np.array(mi.render(ms, spp=spp, seed=k), dtype=np.float64)
        best = min(best, time.perf_counter() - t0)
        imgs.append(img)
    var = float(np.mean((imgs[0] - imgs[1]) ** 2) / 2 * spp)
    if image_path:
        np.save(image_path, imgs[0])
    n = scene.camera.width * scene.camera.height
    return {"variant": variant, "integrator": integrator, "max_depth": max_depth, "spp": spp, "seconds": best,
            "paths_per_second": n * spp / best,
            "pixel_variance": var, "seconds_per_spp": best / spp}


def throughput_in_subprocess(scene_name: str, spp: int, variant: str, timeout: float = 900,
                             image_path: str | None = None, integrator: str = "path",
                             max_depth: int = -1) -> dict | None:
    """throughput() in a fresh process: Mitsuba's LLVM and PoCL's are never loaded together,
    and a crash costs only that measurement. None if it did not run."""
    import json
    _set_libllvm_path()
    code = (f"import json; from harness.transport.mitsuba_ref import MARK, throughput; "
            f"print('\\n' + MARK + json.dumps(throughput({scene_name!r}, {spp}, {variant!r}, image_path={image_path!r}, "
            f"integrator={integrator!r}, max_depth={max_depth})))")
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0:
        return None
    # Mitsuba's progress bar shares stdout (with carriage returns, no newline): take our line
    lines = [x for x in r.stdout.splitlines() if x.startswith(MARK)]
    return json.loads(lines[-1][len(MARK):]) if lines else None


MARK = "mc-harness-throughput: "
