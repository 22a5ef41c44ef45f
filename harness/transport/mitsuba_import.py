"""Mitsuba 3's XML scene files read into our scene model: the subset we simulate (docs/scenes.md),
as the dict a scene TOML file parses to, so that scene_files.parse_scene validates both alike.

Conventions are Mitsuba's own (src/core/parser.cpp): every attribute has `$name` substituted,
longest names first, `-D` values beat `<default>`s and an unused one is refused; transform steps
compose as Mitsuba composes them (each new step acts after the ones above it; a rotation's axis
is not normalised); an include resolves against the including file, a mesh against the top
file's folder, then the working directory; `ref`s may point forward. Anything outside the
subset is refused with one line naming the element, its line and what we would need. Render
settings that are not the scene (integrator depth, reconstruction filter, clip planes) are read
and said once on stderr. Needs no Mitsuba, and imports no scene_files (which dispatches here)."""
from __future__ import annotations

import hashlib
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core.errors import CaseError
from .mitsuba_tree import _NUMBER, Element, _check_attrs, _Expander, _float, _floats, _read, _xyz, transform
from .scene import IORS

PROPERTIES = ("float", "integer", "boolean", "string", "rgb", "spectrum", "point", "vector", "transform")
OBJECTS = ("bsdf", "emitter", "medium", "phase", "shape", "sensor", "film", "sampler", "rfilter", "integrator",
           "texture", "volume")
SHAPES = ("rectangle", "disk", "cube", "sphere", "ply", "obj")
TRANSMITTING = ("null", "dielectric", "roughdielectric")
SUBSET = ("we read perspective sensors, hdrfilm, rectangle/disk/cube/sphere/ply/obj shapes, diffuse/conductor/"
          "roughconductor/dielectric/roughdielectric/twosided/null BSDFs, area and point emitters and "
          "homogeneous media (docs/scenes.md)")


class _Obj:
    """An object element's parameters (properties by name, nested objects and refs resolved), each
    taken once by what reads it; what is left is refused."""

    def __init__(self, e: Element, ids: dict[str, Element]):
        self.e, self.props, self.objects = e, {}, []
        for c in e.children:
            if c.tag in PROPERTIES:
                if "name" not in c.attrs:
                    raise c.refuse("a property needs a name")
                if c.attrs["name"] in self.props:
                    raise c.refuse(f"parameter {c.attrs['name']!r} given twice", "remove one")
                self.props[c.attrs["name"]] = c
            elif c.tag == "ref":
                _check_attrs(c, {"id", "name"})
                if c.attrs.get("id") not in ids:
                    raise c.refuse(f"no object has id {c.attrs.get('id')!r}", "define it, or fix the id")
                self.objects.append((c.attrs.get("name"), ids[c.attrs["id"]], c))
            elif c.tag in OBJECTS:
                if "type" not in c.attrs:
                    raise c.refuse("an object needs a type")
                self.objects.append((c.attrs.get("name"), c, c))
            else:
                raise c.refuse(f"<{c.tag}> is not read here (not in the subset)", SUBSET)

    @property
    def type(self) -> str:
        return self.e.attrs.get("type", "")

    def take(self, name: str, tags: tuple[str, ...]) -> Element | None:
        c = self.props.pop(name, None)
        if c is not None and c.tag not in tags:
            raise c.refuse(f"{name} must be {' or '.join(f'<{t}>' for t in tags)}")
        return c

    def number(self, name: str, default: float | None = None) -> float | None:
        c = self.take(name, ("float", "integer"))
        return default if c is None else _float(c)

    def integer(self, name: str, default: int) -> int:
        c = self.take(name, ("integer",))
        if c is None:
            return default
        if not re.fullmatch(r"\s*[+-]?\d+\s*", c.attrs.get("value", "")):
            raise c.refuse(f"could not parse the integer {c.attrs.get('value', '')!r}")
        return int(c.attrs["value"])

    def boolean(self, name: str, default: bool) -> bool:
        c = self.take(name, ("boolean",))
        if c is None:
            return default
        v = c.attrs.get("value", "").lower()
        if v not in ("true", "false"):
            raise c.refuse(f"must be true or false, got {c.attrs.get('value', '')!r}")
        return v == "true"

    def string(self, name: str, default: str | None = None) -> str | None:
        c = self.take(name, ("string",))
        return default if c is None else c.attrs.get("value", "")

    def colour(self, name: str, default: Any = None) -> Any:
        """A float, rgb or constant spectrum as one number or [r, g, b]; textures refused."""
        c = self.take(name, ("float", "rgb", "spectrum"))
        if c is None:
            for n, obj, via in self.objects:
                if n == name:
                    raise via.refuse(f"{name} as a <{obj.tag} type=\"{obj.attrs.get('type')}\"> (a texture) is not "
                                     "simulated", "give a constant: <rgb> or <float>")
            return default
        if c.tag == "spectrum":
            if "type" in c.attrs:
                raise c.refuse(f"a spectrum plugin ({c.attrs['type']}) is not read", "give <rgb> or one number")
            if "filename" in c.attrs or ":" in c.attrs.get("value", ""):
                raise c.refuse("a sampled spectrum is not read (our RGB scenes take RGB values)",
                               "give <rgb> (or one number: a constant spectrum)")
            return _float(c)
        if c.tag == "float":
            return _float(c)
        v = _floats(c.attrs.get("value", ""), c, "the colour")
        if len(v) not in (1, 3):
            raise c.refuse(f"<rgb> takes one or three numbers, got {len(v)}")
        return v[0] if len(v) == 1 else v

    def vector(self, name: str) -> list[float] | None:
        c = self.take(name, ("point", "vector"))
        return None if c is None else [float(x) for x in _xyz(c, 0.0)]

    def transform(self, name: str = "to_world") -> tuple[np.ndarray, tuple | None] | None:
        c = self.take(name, ("transform",))
        return None if c is None else transform(c)

    def object(self, tag: str, name: str | None = None) -> tuple[Element, Element] | None:
        """The one nested (or referenced) object of this tag (and name): (object, where it is given)."""
        found = [(i, o) for i, o in enumerate(self.objects) if o[1].tag == tag and (name is None or o[0] == name)]
        if len(found) > 1:
            raise found[1][1][2].refuse(f"a second <{tag}> here", "give one")
        if not found:
            return None
        i, (_, obj, via) = found[0]
        del self.objects[i]
        return obj, via

    def ignore(self, *names: str) -> None:
        for n in names:
            self.props.pop(n, None)

    def finish(self) -> None:
        for c in self.props.values():
            raise c.refuse(f"{self.e.tag} {self.type!r}: parameter {c.attrs['name']!r} is not simulated",
                           "remove it (" + SUBSET + ")")
        for n, obj, via in self.objects:
            raise via.refuse(f"a <{obj.tag} type=\"{obj.attrs.get('type')}\"> inside {self.e.tag} {self.type!r} is "
                             "not simulated", SUBSET)


@dataclass
class Imported:
    """What a file imports to: the scene dict, and what the checks after parse_scene need."""
    data: dict
    lines: dict[str, int]                       # "camera", "shape #k", "emitter #k", "[medium]" -> line
    sides: list[tuple]                          # per shape: the media (interior, exterior) it names, as dicts
    opaque_one_sided: list[bool]
    sensor_medium: dict | None
    shape_where: list[Element]
    notes: list[str]
    digest: str


class _Importer:
    def __init__(self, root: Element, top: Path):
        self.top = top
        self.notes: list[str] = []
        self.ids: dict[str, Element] = {}
        self._collect(root)

    def _collect(self, e: Element) -> None:
        for c in e.children:
            if c.tag in OBJECTS and "id" in c.attrs:
                if c.attrs["id"] in self.ids:
                    raise c.refuse(f"duplicate id {c.attrs['id']!r} (first at line {self.ids[c.attrs['id']].line})",
                                   "give each object its own id")
                self.ids[c.attrs["id"]] = c
            self._collect(c)

    def obj(self, e: Element) -> _Obj:
        return _Obj(e, self.ids)

    def note(self, e: Element, what: str) -> None:
        self.notes.append(f"line {e.line}: {what}")

    # ---- the sensor
    def sensor(self, e: Element) -> tuple[dict, Element | None]:
        o = self.obj(e)
        if o.type != "perspective":
            raise e.refuse(f"sensor {o.type!r} is not simulated", "we render a perspective (pinhole) sensor")
        film = o.object("film")
        width, height = 768, 576                                   # Mitsuba's hdrfilm defaults
        if film:
            f = self.obj(film[0])
            if f.type != "hdrfilm":
                raise film[0].refuse(f"film {f.type!r} is not read", "use an hdrfilm (RGB)")
            width, height = f.integer("width", 768), f.integer("height", 576)
            ox, oy = f.integer("crop_offset_x", 0), f.integer("crop_offset_y", 0)
            cw, ch = f.integer("crop_width", width), f.integer("crop_height", height)
            if (ox, oy, cw, ch) != (0, 0, width, height):
                raise film[0].refuse("a crop window is not simulated", "render the whole film and crop the image")
            f.ignore("pixel_format", "component_format", "file_format", "sample_border", "compensate", "banner")
            rf = f.object("rfilter")
            if rf and rf[0].attrs["type"] != "box":
                self.note(rf[1], f"rfilter {rf[0].attrs['type']!r}: our pixels are box-filtered")
            f.finish()
        o.object("sampler")                                        # render settings: --spp and --seed
        medium = o.object("medium")
        fov, axis, focal = o.number("fov"), o.string("fov_axis", "x").lower(), o.string("focal_length")
        if fov is not None and focal is not None:
            raise e.refuse("gives both fov and focal_length (Mitsuba refuses it too)", "give one")
        if fov is None:                                            # Mitsuba's 35 mm equivalent, diagonal
            mm = (focal or "50mm").removesuffix("mm")
            if not _NUMBER.fullmatch(mm) or float(mm) <= 0:
                raise e.refuse(f"could not parse the focal length {focal!r}", 'write e.g. "50mm"')
            fov, axis = 2 * math.degrees(math.atan(math.hypot(36, 24) / (2 * float(mm)))), "diagonal"
        if axis not in ("x", "y", "diagonal", "smaller", "larger"):
            raise e.refuse(f"unknown fov_axis {axis!r}", "use x, y, diagonal, smaller or larger")
        for k in ("principal_point_offset_x", "principal_point_offset_y"):
            if o.number(k, 0.0) != 0.0:
                raise o.e.refuse(f"{k} is not simulated", "remove it (our principal point is the film's centre)")
        for k in ("near_clip", "far_clip"):         # focus_distance: a pinhole has none (Mitsuba ignores it too)
            if (c := o.props.get(k)) is not None:
                self.note(c, f"{k} {c.attrs.get('value')}: our camera does not clip")
        o.ignore("near_clip", "far_clip", "focus_distance", "shutter_open", "shutter_close")
        tw = o.transform()
        o.finish()
        M, lookat = tw if tw else (np.eye(4), None)
        camera = {"fov": _fov_smaller(fov, axis, width, height, e), "width": width, "height": height}
        if lookat is not None:
            camera |= dict(zip(("origin", "target", "up"), (list(map(float, v)) for v in lookat)))
        else:
            A = M[:3, :3]
            if np.abs(A.T @ A - np.eye(3)).max() > 1e-3:
                raise e.refuse("its to_world scales (Mitsuba refuses scale factors in a camera's to_world too)",
                               "use a lookat, or rotations and translations only")
            if np.linalg.det(A) < 0:
                raise e.refuse("its to_world mirrors the image (determinant < 0, e.g. a scale by -1): our camera "
                               "has no mirrored film", "remove the mirroring step")
            camera |= {"origin": M[:3, 3].tolist(), "target": (M[:3, 3] + M[:3, 2]).tolist(), "up": M[:3, 1].tolist()}
        return camera, medium

    # ---- shapes and what they hold
    def shape(self, e: Element) -> tuple[dict, tuple, bool]:
        o = self.obj(e)
        kind = o.type
        if kind == "serialized":
            raise e.refuse("serialized meshes are not read (Mitsuba's own compressed format)",
                           'convert it to PLY (e.g. mitsuba\'s Python API: mi.load_dict(...).write_ply) and use '
                           '<shape type="ply">')
        if kind not in SHAPES:
            raise e.refuse(f"shape {kind!r} is not simulated", f"we read {', '.join(SHAPES)}")
        d: dict[str, Any] = {"type": "mesh" if kind in ("ply", "obj") else kind}
        if tw := o.transform():
            d["to_world"] = tw[0].tolist()
        if o.boolean("flip_normals", False):
            d["flip_normals"] = True
        if kind == "sphere":
            if (c := o.vector("center")) is not None:
                d["center"] = c
            if (r := o.number("radius")) is not None:
                d["radius"] = r
        if kind in ("ply", "obj"):
            name = o.string("filename")
            if not name:
                raise e.refuse("needs a filename")
            f = Path(name)
            found = next((p for p in (self.top.parent / f, Path.cwd() / f) if p.is_file()), None)
            if found is None:
                raise e.refuse(f"mesh file {name!r} not found (looked beside {self.top.name}, then in the working "
                               "directory, as Mitsuba does)", "check the filename")
            d["file"] = str(found.resolve())
            if not o.boolean("face_normals", False):
                raise e.refuse("face_normals is false (Mitsuba's default): Mitsuba shades it by interpolated vertex "
                               "normals, we shade flat", '<boolean name="face_normals" value="true"/>')
            o.ignore("flip_tex_coords")
        if b := o.object("bsdf"):
            d["bsdf"] = self.bsdf(b[0])
        if em := o.object("emitter"):
            d["emitter"] = self.area(em[0])
        sides = []
        for side in ("interior", "exterior"):
            m = o.object("medium", side)
            sides.append((m[0], self.medium(m[0])) if m else None)
        if m := o.object("medium"):
            raise m[1].refuse("a shape's medium needs a name", 'name it "interior" or "exterior"')
        o.finish()
        bsdf = d.get("bsdf", {"type": "diffuse"})
        opaque_one_sided = bsdf["type"] not in TRANSMITTING and not bsdf.get("two_sided")
        return d, tuple(sides), opaque_one_sided

    def bsdf(self, e: Element) -> dict:
        o = self.obj(e)
        t = o.type
        if t == "twosided":
            inner = [x for x in o.objects if x[1].tag == "bsdf"]
            if len(inner) != 1:
                raise e.refuse("a twosided with two different BSDFs is not simulated", "give one nested BSDF")
            b = self.bsdf(o.object("bsdf")[0])
            o.finish()
            if b["type"] != "diffuse":
                raise e.refuse(f"a two-sided {b['type']} is not simulated", "only diffuse BSDFs can be two-sided here")
            return b | {"two_sided": True}
        if t == "diffuse":
            d = {"type": "diffuse", "reflectance": o.colour("reflectance", 0.5)}
        elif t == "conductor":
            # Mitsuba: material "none" is eta = 0, k = 1 unless they are given; that alone is F = 1
            material, eta, k = o.string("material", "none"), o.colour("eta"), o.colour("k")
            if material != "none" or not (_is(eta, 0.0) and _is(k, 1.0)):
                raise e.refuse("a smooth Fresnel conductor (eta, k or a named material) is not simulated",
                               'we simulate the perfect one (material "none", a mirror) and roughconductor')
            d = {"type": "mirror", "reflectance": o.colour("specular_reflectance", 1.0)}
        elif t in ("roughconductor", "roughdielectric"):
            d = {"type": t}
            if (dist := o.string("distribution")) is not None:
                d["distribution"] = dist
            if (a := o.colour("alpha")) is not None:
                d["alpha"] = a
            au, av = o.colour("alpha_u"), o.colour("alpha_v")
            if au is not None or av is not None:
                if au != av:
                    raise e.refuse("an anisotropic roughness is not simulated as Mitsuba has it (our alpha_u runs "
                                   "along the kernels' own tangent frame, Mitsuba's along dp/du)", "give one alpha")
                d["alpha"] = au
            if not o.boolean("sample_visible", True):
                raise e.refuse("sample_visible = false is not simulated", "remove it (visible normals: the default)")
            if t == "roughconductor":
                material = o.string("material", "none")
                if material != "none":
                    raise e.refuse(f"named materials are not tabulated here, got {material!r}",
                                   "give eta and k as <rgb> (e.g. copper eta 0.2, 0.92, 1.1, k 3.9, 2.45, 2.14)")
                for key in ("eta", "k", "specular_reflectance"):
                    if (v := o.colour(key)) is not None:
                        d[key] = v
                if "k" in d and "eta" not in d:                    # Mitsuba's eta default with a k
                    d["eta"] = 0.0
            else:
                d |= self.iors(o, "int_ior", "ext_ior")
                self.unit_specular(o)
        elif t == "dielectric":
            i = self.iors(o, "int_ior", "ext_ior")
            self.unit_specular(o)
            d = {"type": "dielectric", "ior": i["int_ior"], "ext_ior": i["ext_ior"]}
        elif t == "null":
            d = {"type": "null"}
        else:
            raise e.refuse(f"BSDF {t!r} is not simulated", "we simulate diffuse, conductor (material \"none\": a "
                           "mirror), roughconductor, dielectric, roughdielectric, twosided (diffuse) and null")
        o.finish()
        return d

    def iors(self, o: _Obj, *keys: str) -> dict:
        out = {}
        for key, default in zip(keys, ("bk7", "air")):             # Mitsuba's defaults
            c = o.take(key, ("float", "string"))
            if c is None or c.tag == "string":
                name = (c.attrs.get("value", "") if c is not None else default).lower()
                if name not in IORS:
                    raise (c or o.e).refuse(f"unknown refractive index {name!r}", f"Mitsuba's names: "
                                            f"{', '.join(IORS)}; or a <float>")
                out[key] = IORS[name]
            else:
                out[key] = _float(c)
        return out

    def unit_specular(self, o: _Obj) -> None:
        for key in ("specular_reflectance", "specular_transmittance"):
            c = o.props.get(key)
            if c is not None and not _is(o.colour(key), 1.0):
                raise c.refuse(f"{key} other than 1 is not simulated for a dielectric", "remove it")

    def area(self, e: Element) -> dict:
        o = self.obj(e)
        if o.type != "area":
            raise e.refuse(f"emitter {o.type!r} on a shape is not simulated", "a shape's emitter is type=\"area\"")
        radiance = o.colour("radiance")
        if radiance is None:
            raise e.refuse("an area emitter needs a radiance (Mitsuba requires one)", '<rgb name="radiance" value="..."/>')
        o.finish()
        return {"type": "area", "radiance": radiance}

    def point(self, e: Element) -> dict:
        o = self.obj(e)
        if o.type != "point":
            raise e.refuse(f"emitter {o.type!r} is not simulated",
                           "we simulate area emitters (on shapes) and point emitters" +
                           (": an environment needs an enclosing emitting sphere" if o.type in ("constant", "envmap")
                            else ""))
        pos, tw = o.vector("position"), o.transform()
        if pos is not None and tw is not None:
            raise e.refuse("gives both position and to_world (Mitsuba refuses it too)", "give one")
        if tw is not None:
            pos = tw[0][:3, 3].tolist()
        intensity = o.colour("intensity", 1.0)
        o.finish()
        return {"type": "point", "position": pos if pos is not None else [0.0, 0.0, 0.0], "intensity": intensity}

    def medium(self, e: Element) -> dict:
        o = self.obj(e)
        if o.type != "homogeneous":
            raise e.refuse(f"medium {o.type!r} is not simulated", "we simulate homogeneous media")
        sigma_t, albedo, scale = o.colour("sigma_t", 1.0), o.colour("albedo", 0.75), o.number("scale", 1.0)
        o.ignore("sample_emitters", "has_spectral_extinction")
        phase = "isotropic"
        if p := o.object("phase"):
            q = self.obj(p[0])
            if q.type == "hg":
                g = q.number("g", 0.8)                             # Mitsuba's default
                phase = {"hg": g} if g != 0 else "isotropic"
            elif q.type != "isotropic":
                raise p[0].refuse(f"phase function {q.type!r} is not simulated", "use isotropic or hg")
            q.finish()
        o.finish()
        st = [x * scale for x in sigma_t] if isinstance(sigma_t, list) else sigma_t * scale
        return {"sigma_t": st, "albedo": albedo, "phase": phase}


def _is(v, x: float) -> bool:
    return v is None or (v == x if not isinstance(v, list) else all(c == x for c in v))


def _fov_smaller(fov: float, axis: str, w: int, h: int, e: Element) -> float:
    """Mitsuba's fov along `axis` as ours, across the smaller image axis (sensor.cpp's parse_fov)."""
    aspect = w / h
    axis = {"smaller": "y" if aspect > 1 else "x", "larger": "x" if aspect > 1 else "y"}.get(axis, axis)
    ours = "y" if aspect > 1 else "x"
    if axis == ours:
        return fov
    t = math.tan(math.radians(fov) / 2)
    if axis == "y":
        x = 2 * math.atan(t * aspect)
    elif axis == "diagonal":
        x = 2 * math.atan(t / math.sqrt(1 + 1 / aspect ** 2))
    else:
        x = math.radians(fov)
    if not 0 < x < math.pi:
        raise e.refuse(f"a horizontal field of view of {math.degrees(x):g} degrees (Mitsuba's limit is (0, 180))")
    return math.degrees(x) if ours == "x" else math.degrees(2 * math.atan(math.tan(x / 2) / aspect))


def import_xml(path: Path, defines: dict[str, str] | None = None) -> Imported:
    """The scene dict of a Mitsuba XML file (and its includes), before our validation."""
    path = Path(path)
    label = str(path)
    root = _read(path, label)
    if root.tag != "scene":
        raise root.refuse("the top element is not a <scene>", "import a scene file")
    ex = _Expander(dict(defines or {}), path.resolve())
    ex.files.append(path.read_bytes())
    root = ex.expand(root, (path.resolve(),))[0]
    if unused := sorted(ex.given - ex.used):
        raise CaseError(f"-D {unused[0]}={ex.values[unused[0]]}", f"is not used by {label} (Mitsuba refuses unused "
                        "parameters too)", "check the name against the file's $parameters")
    imp = _Importer(root, path.resolve())
    camera, sensor_medium, sensor_el, integrator = None, None, None, None
    shapes, points, sides, one_sided, shape_el, point_el = [], [], [], [], [], []
    for c in root.children:
        if c.tag == "sensor":
            if sensor_el is not None:
                raise c.refuse("a second sensor", "we render one sensor: remove the others")
            sensor_el = c
            camera, m = imp.sensor(c)
            sensor_medium = (m[0], imp.medium(m[0])) if m else None
        elif c.tag == "shape":
            d, s, one = imp.shape(c)
            shapes.append(d), sides.append(s), one_sided.append(one), shape_el.append(c)
        elif c.tag == "emitter":
            points.append(imp.point(c)), point_el.append(c)
        elif c.tag == "integrator":
            integrator = (c, _integrator(imp, c))
        elif c.tag in ("bsdf", "medium", "texture"):
            if "id" not in c.attrs:
                raise c.refuse(f"a top-level <{c.tag}> without an id is never used", "give it an id, or remove it")
        elif c.tag in PROPERTIES or c.tag in OBJECTS:
            raise c.refuse(f"<{c.tag}> at the top of a scene is not read", SUBSET)
        else:
            raise c.refuse(f"<{c.tag}> is not read (not in the subset)", SUBSET)
    if camera is None:
        raise root.refuse("has no <sensor>", "add a perspective sensor (our scenes have one camera)")
    data: dict[str, Any] = {"description": f"Imported from Mitsuba 3 XML {path.name}.", "camera": camera}
    lines = {"camera": sensor_el.line}
    # the medium outside the shapes: every exterior (and the sensor's) that is no transmitting shape's interior
    inner = {id(s[0][0]) for s, d in zip(sides, shapes) if s[0] and d.get("bsdf", {}).get("type") in TRANSMITTING}
    outside = [(m, el) for s, el in zip(sides, shape_el) for m in (s[1],) if m] + \
              ([(sensor_medium, sensor_el)] if sensor_medium else [])
    outside = [(m, el) for m, el in outside if id(m[0]) not in inner]
    if outside:
        if any(m[1] != outside[0][0][1] for m, _ in outside):
            el = next(el for m, el in outside if m[1] != outside[0][0][1])
            raise el.refuse("a second medium outside the shapes' volumes: our model has one medium filling the "
                            "space outside closed null or glass volumes", "give every exterior the same medium")
        data["medium"] = outside[0][0][1]
        lines["[medium]"] = outside[0][0][0].line
    for d, s in zip(shapes, sides):
        if s[0] and d.get("bsdf", {}).get("type") in TRANSMITTING:    # a null or glass shape's own interior
            d["medium"] = s[0][1]
    if integrator and integrator[1] == "path" and (outside or any("medium" in d for d in shapes)):
        imp.note(integrator[0], "integrator 'path': Mitsuba's path ignores media (volpath simulates them, as we do)")
    for k, el in enumerate(shape_el):
        lines[f"shape #{k + 1}"] = el.line
    for k, el in enumerate(point_el):
        lines[f"emitter #{k + 1}"] = el.line
    if shapes:
        data["shape"] = shapes
    if points:
        data["emitter"] = points
    digest = hashlib.sha256(b"".join(ex.files) + json.dumps(data, sort_keys=True).encode()).hexdigest()[:24]
    return Imported(data, lines, [tuple(m[1] if m else None for m in s) for s in sides], one_sided,
                    sensor_medium[1] if sensor_medium else None, shape_el, imp.notes, digest)


def _integrator(imp: _Importer, e: Element) -> str:
    """Render settings, not the scene: said, not simulated (render --max-depth, --method); its type."""
    o = imp.obj(e)
    if o.type not in ("path", "volpath"):
        imp.note(e, f"integrator {o.type!r}: we simulate full light transport (render --method)")
    if (d := o.props.get("max_depth")) is not None and d.attrs.get("value") != "-1":
        imp.note(d, f"max_depth {d.attrs.get('value')}: pass --max-depth {d.attrs.get('value')} to render")
    if (h := o.props.get("hide_emitters")) is not None and h.attrs.get("value", "").lower() == "true":
        imp.note(h, "hide_emitters: we show emitters seen directly")
    return o.type


_SAID: set[str] = set()


def read_scene(path: Path, name: str, parse: Callable, defines: dict[str, str] | None = None):
    """(Scene, Imported): the file imported and validated by `parse` (scene_files.parse_scene, which
    dispatches .xml files here); its messages name the XML line of the shape, emitter or sensor, and
    media that Mitsuba would place where our model does not are refused."""
    path = Path(path)
    imp = import_xml(path, defines)
    label = str(path)
    try:
        scene = parse(imp.data, label, name, path, imp.digest)
    except CaseError as e:
        where = e.where
        for key, line in imp.lines.items():
            head = f"{label}: {key}"
            if where == head or where.startswith(head + " ") or where.startswith(head + ","):
                rest = where[len(head):]
                if rest.startswith(" ("):                  # "shape #2 (rectangle)" -> "(rectangle, line 14)"
                    rest = rest.replace(")", f", line {line})", 1)
                else:
                    rest = f" (line {line})" + rest
                where = head + rest
                break
        raise CaseError(where, e.problem, e.fix) from None
    if scene.media:
        _check_media(scene, imp)
    notes = [n for n in imp.notes if (label, n) not in _SAID]
    if notes:
        _SAID.update((label, n) for n in notes)
        print(f"{label}: read and not simulated (render settings, not the scene): {'; '.join(notes)}", file=sys.stderr)
    return scene, imp


def _check_media(scene, imp: Imported) -> None:
    """Each shape's media where Mitsuba puts them (its interior and exterior refs, the sensor's)
    must be where our model puts them (Scene.boundary_media, medium_at), or the images differ."""
    dicts = ([imp.data["medium"]] if "medium" in imp.data else []) + \
            [d["medium"] for d in imp.data.get("shape", []) if "medium" in d]

    def name(m) -> str:
        return "none" if m is None else f"sigma_t {m['sigma_t']}, albedo {m['albedo']}"
    for i, ((a, b), (xa, xb)) in enumerate(zip(scene.boundary_media(), imp.sides)):
        want = (dicts[a] if a >= 0 else None, dicts[b] if b >= 0 else None)
        pairs = [("exterior", want[1], xb)] + ([] if imp.opaque_one_sided[i] else [("interior", want[0], xa)])
        for side, w, x in pairs:
            if w != x:
                raise imp.shape_where[i].refuse(
                    f"its {side} medium is {name(x)} where our model has {name(w)} (a shape sits in the medium "
                    "around it; a null or glass shape's interior is its own)",
                    f"give it <ref name=\"{side}\" id=...> of the medium it sits in" if w is not None else
                    f"remove its {side} medium")
    k = scene.medium_at(scene.camera.origin)
    want = dicts[k] if k >= 0 else None
    if want != imp.sensor_medium:
        raise CaseError(f"{scene.where}: camera (line {imp.lines['camera']})",
                        f"the sensor's medium is {name(imp.sensor_medium)} where the camera sits in {name(want)}",
                        "give the sensor a <ref id=...> of the medium around it" if want is not None else
                        "remove the sensor's medium")
