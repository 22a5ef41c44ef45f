"""Scene files: TOML, small and Mitsuba-like (conventions in scene.py), -> validated, immutable
Scene objects; the built-in scenes in scenes/.

Every message names the file, the shape (or camera, emitter) and field, and the fix.
"""
from __future__ import annotations

import difflib
import functools
import hashlib
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import CaseError
from .geometry import bounding_ball, rotation
from .scale import check_scale
from .scene import BSDFS, IORS, PHASES, SHAPES, Bsdf, Camera, Colour, Medium, PointLight, Scene, Shape, Spectral

SCENES_DIR = Path(__file__).parent / "scenes"

MAX_PIXELS = 4096
INLINE_BVH = 16                 # inline triangles beyond this many go through the BVH, as a mesh file's do
MIN_HG = 1e-3                   # |g| below this: HG sampling loses precision; say "isotropic"

_SCENE_KEYS = {"camera", "shape", "emitter", "description", "medium", "spectral"}
_SPECTRAL_KEYS = {"wavelengths", "upsampling"}
_CAMERA_KEYS = {"origin", "target", "up", "fov", "width", "height"}
_SHAPE_KEYS = {"type", "to_world", "flip_normals", "bsdf", "emitter", "center", "radius", "vertices", "indices", "id", "medium",
               "file"}
_BSDF_KEYS = {"diffuse": {"type", "reflectance", "two_sided"},
              "mirror": {"type", "reflectance"},
              "dielectric": {"type", "ior", "ext_ior"},
              "null": {"type"},
              "roughconductor": {"type", "distribution", "alpha", "alpha_u", "alpha_v", "material", "eta", "k",
                                 "specular_reflectance", "sample_visible"},
              "roughdielectric": {"type", "distribution", "alpha", "alpha_u", "alpha_v", "int_ior", "ext_ior",
                                  "sample_visible"}}
MICROFACETS = ("beckmann", "ggx")
MIN_ALPHA = 1e-4                # Mitsuba clamps roughness to this
_MEDIUM_KEYS = {"sigma_a", "sigma_s", "sigma_t", "albedo", "phase"}
_POINT_KEYS = {"type", "position", "intensity"}


def builtin_scenes() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENES_DIR.glob("*.toml"))}


def resolve_scene(target: str | Path, where: str = "") -> Scene:
    """A built-in scene name or a scene file path (relative paths from `base`)."""
    scenes = builtin_scenes()
    if str(target) in scenes:
        return load_scene(scenes[str(target)], name=str(target))
    path = Path(target)
    if not path.exists():
        hint = difflib.get_close_matches(str(target), scenes, n=1)
        raise CaseError(where or str(target), f"no such scene or scene file {str(target)!r}",
                        f"did you mean the built-in scene '{hint[0]}'?" if hint else
                        f"built-in scenes: {', '.join(scenes)}")
    return load_scene(path)


def load_scene(path: Path, name: str | None = None) -> Scene:
    if Path(path).suffix.lower() == ".xml":    # Mitsuba 3's XML: read into the same dict, validated here
        from .mitsuba_import import read_scene
        return read_scene(Path(path), name or Path(path).stem, parse_scene)[0]
    label = path.name if path.parent == SCENES_DIR else str(path)
    try:
        raw = path.read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise CaseError(label, f"not valid TOML ({e})", "fix the syntax at the line named") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaseError(label, f"cannot be read ({e})") from None
    return parse_scene(data, label, name or path.stem, path, hashlib.sha256(raw).hexdigest()[:24])


def parse_scene(data: dict[str, Any], label: str, name: str, path: Path | None = None,
                text_hash: str = "") -> Scene:
    _unknown(data, _SCENE_KEYS, label, "a scene holds [camera], [[shape]] and [[emitter]] tables and 'description'")
    if "camera" not in data or not isinstance(data["camera"], dict):
        raise CaseError(label, "no [camera] table", "add [camera] with origin, target, up, fov")
    camera = _camera(data["camera"], f"{label}: camera")
    shapes_raw = data.get("shape", [])
    if not isinstance(shapes_raw, list):
        raise CaseError(label, "'shape' must be a list of tables", "write each shape as [[shape]]")
    spectral = _spectral(data["spectral"], f"{label}: [spectral]") if "spectral" in data else None
    base = path.parent if path is not None else Path.cwd()
    shapes = tuple(_shape(t, label, i, spectral, base) for i, t in enumerate(shapes_raw))
    lights_raw = data.get("emitter", [])
    if not isinstance(lights_raw, list):
        raise CaseError(label, "'emitter' must be a list of tables", "write each emitter as [[emitter]]")
    lights = tuple(_point(t, f"{label}: emitter #{i + 1}", spectral) for i, t in enumerate(lights_raw))
    medium = None
    if "medium" in data:
        medium = _medium(data["medium"], f"{label}: [medium]")
    if spectral and (medium or any(s.medium for s in shapes)):
        raise CaseError(f"{label}: [spectral]", "spectral scenes cannot hold participating media yet",
                        "remove the media, or render the scene in RGB (remove [spectral])")
    _check_volumes(shapes, medium is not None)
    check_scale(camera, shapes, lights, label)      # lengths float32 holds (scale.py)
    if not lights and not any(s.radiance is not None for s in shapes):
        raise CaseError(label, "the scene has no emitter: every pixel would be black",
                        "add emitter = { type = \"area\", radiance = [...] } to a shape, or an [[emitter]] point light")
    if not any(max(s.radiance) > 0 for s in shapes if s.radiance is not None) and \
            not any(max(p.intensity) > 0 for p in lights):
        raise CaseError(label, "every emitter has zero radiance or intensity: every pixel would be black",
                        "give some emitter a positive radiance")
    return Scene(name, path, camera, shapes, lights, str(data.get("description", "")), text_hash, label, medium,
                 spectral)


def _unknown(t: dict, allowed: set[str], where: str, fix: str) -> None:
    for key in t:
        if key not in allowed:
            hint = difflib.get_close_matches(key, sorted(allowed), n=1)
            raise CaseError(f"{where}, field '{key}'" if ":" in where else f"{where}: field '{key}'",
                            "unknown field", f"did you mean {hint[0]!r}?" if hint else fix)


def _vec3(v: Any, where: str, what: str = "a list of 3 numbers") -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3 or not all(_is_num(x) for x in v):
        raise CaseError(where, f"must be {what}, got {v!r}", "write it as [x, y, z]")
    out = tuple(float(x) for x in v)
    if not all(math.isfinite(x) for x in out):
        raise CaseError(where, f"must be finite, got {v!r}")
    return out  # type: ignore[return-value]


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _rgb(v: Any, where: str) -> tuple[float, float, float]:
    if _is_num(v):
        v = [v, v, v]
    return _vec3(v, where, "an RGB triple [r, g, b] or one number")


def _spectral(t: Any, where: str) -> Spectral:
    from . import spectral as sp
    if not isinstance(t, dict):
        raise CaseError(where, f"must be a table, got {t!r}", 'e.g. [spectral] wavelengths = "hero"')
    _unknown(t, _SPECTRAL_KEYS, where, f"fields: {', '.join(sorted(_SPECTRAL_KEYS))}")
    wl = t.get("wavelengths", "hero")
    if wl not in sp.WAVELENGTHS:
        raise CaseError(f"{where}, field 'wavelengths'", f"unknown wavelength sampling {wl!r}",
                        f"use one of {', '.join(map(repr, sp.WAVELENGTHS))}")
    up = t.get("upsampling", sp.DEFAULT_UPSAMPLING)
    if up not in sp.UPSAMPLING:
        hint = difflib.get_close_matches(str(up), sp.UPSAMPLING, n=1)
        raise CaseError(f"{where}, field 'upsampling'", f"unknown RGB upsampling method {up!r}",
                        f"did you mean {hint[0]!r}?" if hint else f"colour-science's methods: {', '.join(sp.UPSAMPLING)}")
    return Spectral(wl, up)


def _colour(v: Any, where: str, kind: str, spectral: Spectral | None) -> Colour:
    """An RGB triple (or one number); in a spectral scene also { spectrum = [[nm, value], ...] },
    { rgb = [...], method = "..." } or, for emission, { illuminant = "D65", scale = s }; plain RGB
    there is upsampled by the scene's method. kind: "reflectance" or "emission"."""
    if not isinstance(v, dict):
        rgb = _rgb(v, where)
        if spectral is None:
            return rgb
        v = {"rgb": list(rgb)}
    if spectral is None:
        raise CaseError(where, "a spectrum in an RGB scene", "add a [spectral] table to the scene, or give [r, g, b]")
    from . import spectral as sp
    keys = {"spectrum"} if "spectrum" in v else {"rgb", "method"} if "rgb" in v else {"illuminant", "scale"}
    if kind == "reflectance":
        keys -= {"illuminant", "scale"}
    form = ('{ spectrum = [[nm, value], ...] }, { rgb = [r, g, b], method = "..." }'
            + (', { illuminant = "D65", scale = 1 }' if kind == "emission" else ""))
    if not keys or set(v) - keys:
        bad = sorted(set(v) - keys) or sorted(v)
        raise CaseError(f"{where[:-1]}.{bad[0]}'" if where.endswith("'") else where,
                        "not a field of a colour here", f"write {form}")
    if "spectrum" in v:
        pairs = v["spectrum"]
        ok = isinstance(pairs, list) and len(pairs) >= 2 and all(
            isinstance(x, list) and len(x) == 2 and all(_is_num(y) for y in x) for x in pairs)
        if not ok:
            raise CaseError(where, f"spectrum must be a list of at least two [wavelength in nm, value] pairs, "
                            f"got {pairs!r}", "e.g. spectrum = [[400, 0.2], [700, 0.8]]")
        lam = [float(x[0]) for x in pairs]
        if any(b <= a for a, b in zip(lam, lam[1:])):
            raise CaseError(where, f"spectrum wavelengths must increase, got {lam}", "sort the pairs by wavelength")
        out = sp.sampled([(float(a), float(b)) for a, b in pairs], f"sampled at {len(pairs)} wavelengths")
    elif "rgb" in v:
        rgb = _rgb(v["rgb"], where)
        method = v.get("method", spectral.upsampling)
        if method not in sp.UPSAMPLING:
            raise CaseError(where, f"unknown RGB upsampling method {method!r}",
                            f"colour-science's methods: {', '.join(sp.UPSAMPLING)}")
        if kind == "reflectance" and not all(0.0 <= x <= 1.0 for x in rgb):
            raise CaseError(where, f"must be in [0, 1] per channel, got {list(rgb)}",
                            "a reflectance above 1 creates energy; scale it down")
        try:
            out = (sp.upsample_reflectance if kind == "reflectance" else sp.upsample_emission)(rgb, method)
        except Exception as e:      # colour-science's optimisers can fail on a colour
            raise CaseError(where, f"colour-science's {method!r} could not upsample {list(rgb)} ({e})",
                            'try another method, e.g. method = "Jakob 2019"') from None
    else:
        name, scale = v.get("illuminant"), v.get("scale", 1.0)
        if name not in sp.illuminants():
            hint = difflib.get_close_matches(str(name), sp.illuminants(), n=1)
            raise CaseError(where, f"unknown illuminant {name!r}",
                            f"did you mean {hint[0]!r}?" if hint else "e.g. illuminant = \"D65\"")
        if not _is_num(scale) or scale < 0:
            raise CaseError(where, f"scale must be a number >= 0 (the luminance Y), got {scale!r}")
        out = sp.scaled_illuminant(name, float(scale))
    if min(out) < 0:
        raise CaseError(where, f"a spectrum must be >= 0 at every wavelength, got {min(out):.4g}", "")
    if kind == "reflectance" and max(out) > 1:
        raise CaseError(where, f"a reflectance must be <= 1 at every wavelength, got {max(out):.4g}",
                        "a reflectance above 1 creates energy; scale it down")
    return out


def _camera(t: dict, where: str) -> Camera:
    _unknown(t, _CAMERA_KEYS, where, f"camera fields: {', '.join(sorted(_CAMERA_KEYS))}")
    for k in ("origin", "target", "up", "fov"):
        if k not in t:
            raise CaseError(f"{where}, field '{k}'", "required but missing", f"add {k} = ...")
    origin = _vec3(t["origin"], f"{where}, field 'origin'")
    target = _vec3(t["target"], f"{where}, field 'target'")
    up = _vec3(t["up"], f"{where}, field 'up'")
    f = np.subtract(target, origin)
    if np.linalg.norm(f) == 0:
        raise CaseError(f"{where}, field 'target'", "equals the origin: the camera looks nowhere",
                        "put the target in front of the camera")
    if np.linalg.norm(up) == 0 or np.linalg.norm(np.cross(f / np.linalg.norm(f), np.asarray(up) / np.linalg.norm(up))) < 1e-6:
        raise CaseError(f"{where}, field 'up'", f"{list(up)} is parallel to the view direction {list(f)}",
                        "choose an up vector across the view, e.g. [0, 1, 0] for a camera looking along z")
    fov = t["fov"]
    if not _is_num(fov) or not 0 < fov < 180:
        raise CaseError(f"{where}, field 'fov'", f"must be a number of degrees in (0, 180), got {fov!r}")
    size = []
    for k in ("width", "height"):
        v = t.get(k, 256)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_PIXELS:
            raise CaseError(f"{where}, field '{k}'", f"must be a whole number of pixels in [1, {MAX_PIXELS}], got {v!r}")
        size.append(v)
    return Camera(origin, target, up, float(fov), size[0], size[1])


def to_world_matrix(v: Any, where: str, name: str = "to_world") -> np.ndarray:
    """A 4x4 row-major matrix, or a list of {translate}, {rotate = {axis, angle}}, {scale}
    composed left to right (Mitsuba's T().translate().rotate().scale(): the last acts first).
    Messages name `where`, field `name` (and its steps, name[i].kind)."""
    def at(sub: str = "") -> str:
        return f"{where}, field '{name}{sub}'"
    if isinstance(v, list) and len(v) == 4 and all(isinstance(r, list) for r in v):
        if not all(len(r) == 4 and all(_is_num(x) for x in r) for r in v):
            raise CaseError(at(), "a matrix must be 4 rows of 4 numbers", "write [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]")
        M = np.array(v, dtype=np.float64)
    elif isinstance(v, list) and all(isinstance(s, dict) for s in v):
        M = np.eye(4)
        for i, step in enumerate(v):
            w = f"[{i}]"
            if len(step) != 1 or next(iter(step)) not in ("translate", "rotate", "scale"):
                raise CaseError(at(w), f"must be one of {{translate = [...]}}, {{rotate = {{axis, angle}}}}, "
                                f"{{scale = ...}}, got {step!r}")
            kind, arg = next(iter(step.items()))
            S = np.eye(4)
            if kind == "translate":
                S[:3, 3] = _vec3(arg, at(f"{w}.translate"))
            elif kind == "scale":
                S[:3, :3] = np.diag(_rgb(arg, at(f"{w}.scale")))
            else:
                if not isinstance(arg, dict) or set(arg) != {"axis", "angle"} or not _is_num(arg["angle"]):
                    raise CaseError(at(f"{w}.rotate"), f"must be {{ axis = [x, y, z], angle = degrees }}, got {arg!r}")
                axis = np.array(_vec3(arg["axis"], at(f"{w}.rotate.axis")))
                if np.linalg.norm(axis) == 0:
                    raise CaseError(at(f"{w}.rotate.axis"), "is the zero vector", "give the axis a direction")
                S = rotation(axis, float(arg["angle"]))
            M = M @ S
    else:
        raise CaseError(at(), f"must be a 4x4 matrix or a list of transforms, got {v!r}",
                        "e.g. to_world = [{ translate = [0, 1, 0] }, { scale = 0.5 }]")
    if not np.all(np.isfinite(M)) or not np.allclose(M[3], [0, 0, 0, 1]):
        raise CaseError(at(), f"last row must be [0, 0, 0, 1] (an affine map), got {M[3].tolist()}")
    # flatness relative to the axes' lengths: a uniform scale of 1e-6 is no singular map (scale.py
    # says which sizes float32 holds)
    if abs(np.linalg.det(M[:3, :3])) <= 1e-12 * np.prod(np.linalg.norm(M[:3, :3], axis=0)):
        raise CaseError(at(), "is singular (its 3x3 part has determinant 0): it flattens the shape",
                        "use a transform with non-zero scale along every axis")
    return M


def _bsdf(v: Any, shape: str, spectral: Spectral | None = None) -> Bsdf:
    """shape: the shape's where; messages name fields 'bsdf.<key>'."""
    def at(key: str = "") -> str:
        return f"{shape}, field 'bsdf{'.' + key if key else ''}'"
    if v is None:
        return Bsdf("diffuse")
    if not isinstance(v, dict) or "type" not in v:
        raise CaseError(at(), f"must be a table with a type, got {v!r}", 'e.g. bsdf = { type = "diffuse", reflectance = 0.5 }')
    kind = v["type"]
    if kind not in BSDFS:
        hint = difflib.get_close_matches(str(kind), BSDFS, n=1)
        raise CaseError(at("type"), f"unknown BSDF {kind!r}",
                        f"did you mean {hint[0]!r}?" if hint else f"use one of {', '.join(BSDFS)}")
    for key in v:
        if key not in _BSDF_KEYS[kind]:
            raise CaseError(at(key), f"not a field of a {kind} BSDF",
                            f"fields of a {kind} BSDF: {', '.join(sorted(_BSDF_KEYS[kind]))}")
    if kind == "dielectric":
        iors, cauchy_b = [], 0.0
        if isinstance(v.get("ior"), dict):
            c = v["ior"]
            if set(c) != {"cauchy"} or not isinstance(c["cauchy"], list) or len(c["cauchy"]) != 2 \
                    or not all(_is_num(x) for x in c["cauchy"]):
                raise CaseError(at("ior"), f"a dispersive index is {{ cauchy = [A, B] }} (η(λ) = A + B/λ², λ in nm), "
                                f"got {c!r}", "e.g. ior = { cauchy = [1.5046, 4200] } (BK7)")
            if spectral is None:
                raise CaseError(at("ior"), "dispersion needs wavelengths", "add a [spectral] table to the scene, "
                                "or give one number")
            a_, b_ = (float(x) for x in c["cauchy"])
            if not b_ >= 0 or not (1.0 <= a_ and a_ + b_ / 360.0 ** 2 <= 4.0):
                raise CaseError(at("ior"), f"A >= 1, B >= 0 and A + B/λ² <= 4 over 360–830 nm are needed, got "
                                f"A = {a_:g}, B = {b_:g}", "BK7 is about A = 1.5046, B = 4200")
            v = {**v, "ior": a_}
            cauchy_b = b_
        for k, d in (("ior", 1.5), ("ext_ior", 1.0)):
            x = v.get(k, d)
            if not _is_num(x) or not 1.0 <= x <= 4.0:
                raise CaseError(at(k), f"must be a refractive index in [1, 4], got {x!r}")
            iors.append(float(x))
        if iors[0] == iors[1] and not cauchy_b:
            raise CaseError(at("ior"), "equals ext_ior: the interface would be invisible", "use a different ior")
        return Bsdf("dielectric", (1.0, 1.0, 1.0), False, iors[0], iors[1], cauchy_b)
    if kind == "null":
        return Bsdf("null", (1.0, 1.0, 1.0))
    if kind == "roughconductor":
        return _roughconductor(v, at, spectral)
    if kind == "roughdielectric":
        return _roughdielectric(v, at, spectral)
    refl = _colour(v.get("reflectance", 0.5 if kind == "diffuse" else 1.0), at("reflectance"), "reflectance", spectral)
    if not all(0.0 <= x <= 1.0 for x in refl):
        raise CaseError(at("reflectance"), f"must be in [0, 1] per channel, got {list(refl)}",
                        "a reflectance above 1 creates energy; scale it down")
    two = v.get("two_sided", False)
    if not isinstance(two, bool):
        raise CaseError(at("two_sided"), f"must be true or false, got {two!r}")
    return Bsdf(kind, refl, two)


def _microfacet(v: dict, at) -> dict:
    """distribution and roughness with Mitsuba's names, defaults (Beckmann, α = 0.1) and rules;
    visible-normal sampling is the only one the kernels have"""
    dist = v.get("distribution", "beckmann")
    if not isinstance(dist, str) or dist.lower() not in MICROFACETS:
        hint = difflib.get_close_matches(str(dist).lower(), MICROFACETS, n=1)
        raise CaseError(at("distribution"), f"unknown microfacet distribution {dist!r}",
                        f"did you mean {hint[0]!r}?" if hint else 'use "beckmann" or "ggx"')
    if "alpha" in v and ("alpha_u" in v or "alpha_v" in v):
        raise CaseError(at("alpha"), "given with alpha_u/alpha_v", "give either alpha, or both alpha_u and alpha_v")
    if ("alpha_u" in v) != ("alpha_v" in v):
        raise CaseError(at("alpha_v" if "alpha_u" in v else "alpha_u"), "required with the other",
                        "an anisotropic roughness needs both alpha_u and alpha_v")
    alphas = []
    for key in ("alpha_u", "alpha_v") if "alpha_u" in v else ("alpha",):
        a = v.get(key, 0.1)
        if not _is_num(a) or not 0 < a <= 4:
            raise CaseError(at(key), f"must be a roughness in (0, 4], got {a!r}",
                            "0.01 is nearly smooth, 0.3 rough, 1 very rough; a smooth surface is a mirror or dielectric")
        alphas.append(max(float(a), MIN_ALPHA))
    if v.get("sample_visible", True) is not True:
        raise CaseError(at("sample_visible"), f"only true is supported, got {v['sample_visible']!r}",
                        "remove it: the kernels sample visible normals (Mitsuba's default)")
    return {"distribution": dist.lower(), "alpha_u": alphas[0], "alpha_v": alphas[-1]}


def _roughconductor(v: dict, at, spectral: Spectral | None) -> Bsdf:
    """Mitsuba's roughconductor: eta and k per channel (eta alone: k = 1, as Mitsuba), or material
    "none" (its default, the perfect conductor F = 1), scaled by specular_reflectance"""
    if spectral is not None:
        raise CaseError(at("type"), "roughconductor is not in the spectral kernels", "render the scene in RGB")
    mf = _microfacet(v, at)
    material = v.get("material", "none")
    if material != "none":
        raise CaseError(at("material"), f"named materials are not tabulated here, got {material!r}",
                        'give eta = [r, g, b] and k = [r, g, b] (e.g. copper ≈ eta [0.2, 0.92, 1.1], '
                        'k [3.9, 2.45, 2.14]), or material = "none" (F = 1)')
    if "k" in v and "eta" not in v:
        raise CaseError(at("k"), "given without eta", "give eta = [r, g, b] too")
    eta, k = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    if "eta" in v:
        eta = _rgb(v["eta"], at("eta"))
        k = _rgb(v.get("k", 1.0), at("k"))
        for key, x in (("eta", eta), ("k", k)):
            if min(x) < 0:
                raise CaseError(at(key), f"must be >= 0 per channel, got {list(x)}")
    refl = _rgb(v.get("specular_reflectance", 1.0), at("specular_reflectance"))
    if not all(0.0 <= x <= 1.0 for x in refl):
        raise CaseError(at("specular_reflectance"), f"must be in [0, 1] per channel, got {list(refl)}",
                        "a reflectance above 1 creates energy; scale it down")
    return Bsdf("roughconductor", refl, eta=eta, k=k, **mf)


def _roughdielectric(v: dict, at, spectral: Spectral | None) -> Bsdf:
    """Mitsuba's roughdielectric: int_ior and ext_ior (numbers or a few of Mitsuba's names; its
    defaults "bk7" and "air"), two-sided, the normal pointing outside"""
    if spectral is not None:
        raise CaseError(at("type"), "roughdielectric is not in the spectral kernels", "render the scene in RGB")
    mf = _microfacet(v, at)
    iors = []
    for key, default in (("int_ior", "bk7"), ("ext_ior", "air")):
        x = v.get(key, default)
        if isinstance(x, str) and x.lower() in IORS:
            x = IORS[x.lower()]
        if not _is_num(x) or not 1.0 <= x <= 4.0:
            raise CaseError(at(key), f"must be a refractive index in [1, 4] or one of {', '.join(IORS)}, got {x!r}")
        iors.append(float(x))
    if iors[0] == iors[1]:
        raise CaseError(at("int_ior"), "equals ext_ior: the interface would be invisible", "use a different int_ior")
    return Bsdf("roughdielectric", (1.0, 1.0, 1.0), False, iors[0], iors[1], **mf)


def _shape(t: Any, label: str, i: int, spectral: Spectral | None = None, base: Path = Path(".")) -> Shape:
    if not isinstance(t, dict):
        raise CaseError(f"{label}: shape #{i + 1}", "is not a table", "write it as [[shape]]")
    kind = t.get("type")
    where = f"{label}: shape #{i + 1}" + (f" ({kind})" if isinstance(kind, str) else "")
    if kind not in SHAPES:
        hint = difflib.get_close_matches(str(kind), SHAPES, n=1)
        raise CaseError(f"{where}, field 'type'", f"unknown shape type {kind!r}",
                        f"did you mean {hint[0]!r}?" if hint else f"use one of {', '.join(SHAPES)}")
    allowed = _SHAPE_KEYS - ({"center", "radius"} if kind != "sphere" else set()) \
        - ({"vertices", "indices"} if kind != "triangles" else set()) - ({"file"} if kind != "mesh" else set())
    _unknown(t, allowed, where, f"fields of a {kind}: {', '.join(sorted(allowed))}")
    M = to_world_matrix(t["to_world"], where) if "to_world" in t else np.eye(4)
    flip = t.get("flip_normals", False)
    if not isinstance(flip, bool):
        raise CaseError(f"{where}, field 'flip_normals'", f"must be true or false, got {flip!r}")
    bsdf = _bsdf(t.get("bsdf"), where, spectral)
    radiance = None
    if "emitter" in t:
        e = t["emitter"]
        if not isinstance(e, dict) or e.get("type") != "area":
            raise CaseError(f"{where}, field 'emitter'", f"must be {{ type = \"area\", radiance = [...] }}, got {e!r}",
                            "point lights are [[emitter]] tables of their own")
        _unknown(e, {"type", "radiance"}, f"{where}, field 'emitter'", "an area emitter has type and radiance")
        if "radiance" not in e:
            raise CaseError(f"{where}, field 'emitter.radiance'", "required but missing", "add radiance = [r, g, b]")
        radiance = _colour(e["radiance"], f"{where}, field 'emitter.radiance'", "emission", spectral)
        if min(radiance) < 0:
            raise CaseError(f"{where}, field 'emitter.radiance'", f"must be >= 0 per channel, got {list(radiance)}",
                            "radiance is emitted power per area and solid angle: it cannot be negative")
    kw: dict[str, Any] = {}
    if "medium" in t:
        at = f"{where}, field 'medium'"
        if kind == "mesh":
            raise CaseError(at, "media inside meshes are not simulated yet",
                            "put the medium in a sphere or cube, or fill the scene with a top-level [medium]")
        if kind not in ("sphere", "cube"):
            raise CaseError(at, f"a {kind} is open: it bounds no volume to fill",
                            "put the medium in a sphere or cube, or fill the scene with a top-level [medium]")
        if bsdf.type == "roughdielectric":
            raise CaseError(at, "media behind a roughdielectric are not simulated",
                            'use a smooth dielectric or a null boundary for the medium, or remove it')
        if not bsdf.transmits:
            raise CaseError(at, f"is never reached: light cannot enter a {bsdf.type} shape",
                            'give the shape bsdf = { type = "null" } (an index-matched boundary) or a dielectric')
        if flip:
            raise CaseError(f"{where}, field 'flip_normals'", "would put the interior medium outside the shape "
                            "(Mitsuba's interior is the side against the normal)", "remove flip_normals")
        kw["medium"] = _medium(t["medium"], at)
    elif bsdf.type == "null":
        raise CaseError(f"{where}, field 'bsdf'", "a null BSDF is invisible: it only bounds a medium",
                        "add medium = { sigma_a = [...], sigma_s = [...] }, or give the shape another BSDF")
    if bsdf.type == "null" and radiance is not None:
        raise CaseError(f"{where}, field 'emitter'", "a null boundary cannot emit",
                        "put the emitter on a shape of its own")
    if kind == "sphere":
        kw["center"] = _vec3(t.get("center", [0, 0, 0]), f"{where}, field 'center'")
        r = t.get("radius", 1.0)
        if not _is_num(r) or not r > 0:
            raise CaseError(f"{where}, field 'radius'", f"must be a positive number, got {r!r}")
        kw["radius"] = float(r)
        A = M[:3, :3]
        G = A @ A.T
        if not np.allclose(G, G[0, 0] * np.eye(3), rtol=1e-9, atol=1e-12):
            raise CaseError(f"{where}, field 'to_world'", "scales a sphere unevenly (an ellipsoid)",
                            "use a uniform scale, rotations and translations only")
    if kind == "triangles":
        verts, idx = t.get("vertices"), t.get("indices")
        if not isinstance(verts, list) or not verts:
            raise CaseError(f"{where}, field 'vertices'", "required: a non-empty list of [x, y, z]")
        vs = tuple(_vec3(v, f"{where}, field 'vertices[{j}]'") for j, v in enumerate(verts))
        if not isinstance(idx, list) or not idx:
            raise CaseError(f"{where}, field 'indices'", "required: a non-empty list of [i, j, k]")
        ids = []
        for j, tri in enumerate(idx):
            if not isinstance(tri, list) or len(tri) != 3 or not all(isinstance(k, int) and not isinstance(k, bool)
                                                                     and 0 <= k < len(vs) for k in tri):
                raise CaseError(f"{where}, field 'indices[{j}]'", f"must be 3 vertex indices in [0, {len(vs) - 1}], got {tri!r}")
            a, b, c = (np.array(vs[k]) for k in tri)
            if np.linalg.norm(np.cross(b - a, c - a)) == 0:
                raise CaseError(f"{where}, field 'indices[{j}]'", f"triangle {tri} is degenerate (zero area)",
                                "remove it or fix its vertices")
            ids.append(tuple(tri))
        kw["vertices"], kw["indices"] = vs, tuple(ids)
        if len(ids) > INLINE_BVH:
            kw["mesh"] = _inline_mesh(vs, ids, label)
    if kind == "mesh":
        kw["mesh"] = _mesh(t, where, base)
    return Shape(kind, where, tuple(tuple(float(x) for x in r) for r in M), bsdf, radiance, flip, **kw)


def _mesh(t: dict, where: str, base: Path):
    """A mesh's file (PLY or OBJ, relative to the scene file), read once per run; what it holds
    that we ignore, and the degenerate triangles dropped, are said once on stderr."""
    f = t.get("file")
    if not isinstance(f, str) or not f:
        raise CaseError(f"{where}, field 'file'", "required: the path of a .ply or .obj file",
                        'e.g. file = "bunny.ply" (relative to the scene file)')
    path = (base / f).resolve()
    try:
        st = path.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = (0, 0)           # load_mesh says what is wrong
    mesh = _load_mesh(path, stamp, f"{where}, field 'file'")
    if mesh.ignored:
        _say_once(f"{where}: {f} has {', '.join(mesh.ignored)}: read and ignored (flat shading by face "
                  "normals, Mitsuba's face_normals = true)")
    if mesh.dropped:
        _say_once(f"{where}: {f}: {mesh.dropped} degenerate triangle(s) (zero area) dropped, "
                  f"{len(mesh.faces)} kept")
    return mesh


def _inline_mesh(vertices, indices, label: str):
    """An inline triangle set as mesh data, so that it goes through the BVH (keyed by its numbers)."""
    from .mesh_files import MeshData
    V, F = np.array(vertices, float), np.array(indices, np.int64)
    digest = hashlib.sha256(V.tobytes() + F.tobytes()).hexdigest()
    return MeshData(Path(label), digest, V, F, 0, ())


@functools.lru_cache(maxsize=8)
def _load_mesh(path: Path, stamp: tuple[int, int], where: str):
    from .mesh_files import load_mesh
    return load_mesh(path, where)


@functools.lru_cache(maxsize=None)
def _say_once(message: str) -> None:
    print(message, file=sys.stderr)


def _medium(v: Any, where: str) -> Medium:
    """where: names the table ("...: [medium]" or "..., field 'medium'"); fields are where.key."""
    def at(key: str) -> str:
        return f"{where[:-1]}.{key}'" if where.endswith("'") else f"{where}, field '{key}'"
    if not isinstance(v, dict):
        raise CaseError(where, f"must be a table, got {v!r}", 'e.g. medium = { sigma_a = 0.1, sigma_s = [1, 2, 3] }')
    for key in v:
        if key not in _MEDIUM_KEYS:
            hint = difflib.get_close_matches(key, sorted(_MEDIUM_KEYS), n=1)
            raise CaseError(at(key), "not a field of a homogeneous medium",
                            f"did you mean {hint[0]!r}?" if hint else f"fields: {', '.join(sorted(_MEDIUM_KEYS))}")
    pairs = ({"sigma_a", "sigma_s"} & set(v), {"sigma_t", "albedo"} & set(v))
    if all(pairs) or not any(pairs):
        raise CaseError(where, "give sigma_a and sigma_s, or sigma_t and albedo (Mitsuba's), not both or neither",
                        "e.g. sigma_a = 0.1, sigma_s = [1, 2, 3]")
    vals = {}
    for key in sorted(set(v) - {"phase"}):
        x = _rgb(v[key], at(key))
        if min(x) < 0:
            raise CaseError(at(key), f"must be >= 0 per channel, got {list(x)}",
                            "coefficients are probabilities per length: they cannot be negative")
        if key == "albedo" and max(x) > 1:
            raise CaseError(at(key), f"must be in [0, 1] per channel, got {list(x)}", "an albedo above 1 creates energy")
        vals[key] = np.array(x)
    if pairs[1]:
        if pairs[1] != {"sigma_t", "albedo"}:
            raise CaseError(where, f"{next(iter(pairs[1]))} needs its partner", "give both sigma_t and albedo")
        vals["sigma_s"] = vals["sigma_t"] * vals["albedo"]
        vals["sigma_a"] = vals["sigma_t"] - vals["sigma_s"]
    sa, ss = (tuple(float(x) for x in vals.get(k, np.zeros(3))) for k in ("sigma_a", "sigma_s"))
    phase = v.get("phase", "isotropic")
    if phase == "isotropic":
        return Medium(sa, ss)  # type: ignore[arg-type]
    if isinstance(phase, dict) and set(phase) == {"hg"}:
        g = phase["hg"]
        if not _is_num(g) or not abs(g) < 1:
            raise CaseError(at("phase.hg"), f"must be a number in (-1, 1), got {g!r}",
                            "|g| = 1 is a delta (no scattering at all, or straight back)")
        if abs(g) < MIN_HG:
            raise CaseError(at("phase.hg"), f"|g| = {abs(g):.3g} is below {MIN_HG}: its sampling is inexact",
                            'write phase = "isotropic"')
        return Medium(sa, ss, float(g), "hg")  # type: ignore[arg-type]
    hint = difflib.get_close_matches(str(phase), PHASES, n=1)
    raise CaseError(at("phase"), f"unknown phase function {phase!r}",
                    f"did you mean {hint[0]!r}?" if hint and hint[0] == "isotropic" else
                    'use phase = "isotropic" or phase = { hg = g } (g > 0 forward, Mitsuba\'s convention)')


def _check_volumes(shapes: tuple[Shape, ...], filled: bool) -> None:
    """A path leaving a medium's shape returns to the scene's medium: volumes with media (and, in
    a filled scene, glass) must be closed and must not nest or overlap (by bounding balls:
    conservative)."""
    if filled and (rough := next((s for s in shapes if s.bsdf.type == "roughdielectric"), None)):
        raise CaseError(f"{rough.where}, field 'bsdf'", "a roughdielectric in a scene filled with a medium is not "
                        "simulated", "remove the [medium], or use a smooth dielectric")
    vols = [s for s in shapes if s.medium or (filled and s.bsdf.type == "dielectric")]
    for i, a in enumerate(vols):
        if a.type not in ("sphere", "cube"):
            raise CaseError(f"{a.where}, field 'type'", "an open dielectric in a scene filled with a medium: "
                            "the medium behind it would be lost", "use a closed sphere or cube")
        for b in vols[i + 1:]:
            (ca, ra), (cb, rb) = bounding_ball(a), bounding_ball(b)
            if np.linalg.norm(ca - cb) < ra + rb:
                raise CaseError(f"{b.where}, field 'to_world'", f"its volume may meet that of {a.where} "
                                "(their bounding balls overlap): media and glass volumes cannot nest or overlap",
                                "move the shapes apart")


def _point(t: Any, where: str, spectral: Spectral | None = None) -> PointLight:
    if not isinstance(t, dict):
        raise CaseError(where, "is not a table", "write it as [[emitter]]")
    if t.get("type") != "point":
        raise CaseError(f"{where}, field 'type'", f"unknown emitter type {t.get('type')!r}",
                        "[[emitter]] tables are point lights (type = \"point\"); area emitters belong to shapes")
    _unknown(t, _POINT_KEYS, where, "a point light has type, position and intensity")
    for k in ("position", "intensity"):
        if k not in t:
            raise CaseError(f"{where}, field '{k}'", "required but missing", f"add {k} = [...]")
    inten = _colour(t["intensity"], f"{where}, field 'intensity'", "emission", spectral)
    if min(inten) < 0:
        raise CaseError(f"{where}, field 'intensity'", f"must be >= 0 per channel, got {list(inten)}")
    return PointLight(where, _vec3(t["position"], f"{where}, field 'position'"), inten)
