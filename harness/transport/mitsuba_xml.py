"""A scene as Mitsuba 3's XML scene file (what `mitsuba scene.xml` and `mi.load_file` read): the
file form of to_mitsuba, so that a user can render our truth scenes with their own Mitsuba build
and judge the image with `images` against `truth`. Inline triangles go beside it as PLY; mesh
files are referred to where they are. Needs no Mitsuba."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..core.atomic import write_atomic
from .mitsuba_ref import _bsdf, _medium
from .scene import Scene

NUMBER = {bool: "boolean", int: "integer", float: "float", str: "string"}


def _value(v) -> str:
    # repr: the shortest text that reads back as the same double, so import(export(scene)) is the scene
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, np.ndarray)):
        return ", ".join(repr(float(x)) for x in np.ravel(v))
    return repr(float(v)) if isinstance(v, float) else str(v)


def _plugin(parent: ET.Element, tag: str, d: dict, name: str | None = None) -> ET.Element:
    """A to_mitsuba-style dict ({"type": ..., key: value or nested dict}) as an XML element."""
    e = ET.SubElement(parent, tag, {"type": d["type"], **({"name": name} if name else {})})
    for k, v in d.items():
        if k == "type":
            continue
        if isinstance(v, dict) and v.get("type") == "rgb":
            ET.SubElement(e, "rgb", {"name": k, "value": _value(v["value"])})
        elif isinstance(v, dict):
            nested = k in ("bsdf", "phase")          # a twosided's bsdf, a medium's phase: unnamed children
            _plugin(e, k if nested else "bsdf", v, None if nested else k)
        else:
            ET.SubElement(e, NUMBER[type(v)], {"name": k, "value": _value(v)})
    return e


def _matrix(parent: ET.Element, M) -> None:
    t = ET.SubElement(parent, "transform", {"name": "to_world"})
    ET.SubElement(t, "matrix", {"value": " ".join(repr(float(x)) for x in np.ravel(M))})


def scene_xml(scene: Scene, out_dir: Path, spp: int = 64, max_depth: int = -1) -> str:
    """The XML text; inline triangle sets are written into out_dir as PLY files."""
    if scene.spectral:
        raise ValueError(f"{scene.where}: spectral scenes are not written for Mitsuba (its spectral variants use "
                         "their own matching functions)")
    root = ET.Element("scene", {"version": "3.0.0"})
    # `mitsuba scene.xml -D seed=1 -D spp=256` overrides these: independent renders need seeds
    ET.SubElement(root, "default", {"name": "spp", "value": str(spp)})
    ET.SubElement(root, "default", {"name": "seed", "value": "0"})
    integ = ET.SubElement(root, "integrator", {"type": "volpath" if scene.media else "path"})
    ET.SubElement(integ, "integer", {"name": "max_depth", "value": str(max_depth)})
    for i, m in enumerate(scene.media):
        med = _medium(m)
        e = ET.SubElement(root, "medium", {"type": "homogeneous", "id": f"medium{i}"})
        ET.SubElement(e, "rgb", {"name": "sigma_t", "value": _value(med["sigma_t"]["value"])})
        ET.SubElement(e, "float", {"name": "scale", "value": _value(float(med["scale"]))})
        ET.SubElement(e, "rgb", {"name": "albedo", "value": _value(med["albedo"]["value"])})
        _plugin(e, "phase", med["phase"])
    c = scene.camera
    sensor = ET.SubElement(root, "sensor", {"type": "perspective"})
    ET.SubElement(sensor, "float", {"name": "fov", "value": _value(float(c.fov))})
    ET.SubElement(sensor, "string", {"name": "fov_axis", "value": "smaller"})
    t = ET.SubElement(sensor, "transform", {"name": "to_world"})
    ET.SubElement(t, "lookat", {"origin": _value(c.origin), "target": _value(c.target), "up": _value(c.up)})
    sampler = ET.SubElement(sensor, "sampler", {"type": "independent"})
    ET.SubElement(sampler, "integer", {"name": "sample_count", "value": "$spp"})
    ET.SubElement(sampler, "integer", {"name": "seed", "value": "$seed"})
    film = ET.SubElement(sensor, "film", {"type": "hdrfilm"})
    ET.SubElement(film, "integer", {"name": "width", "value": str(c.width)})
    ET.SubElement(film, "integer", {"name": "height", "value": str(c.height)})
    ET.SubElement(film, "string", {"name": "pixel_format", "value": "rgb"})
    ET.SubElement(film, "rfilter", {"type": "box"})
    if scene.media and scene.medium_at(c.origin) >= 0:
        ET.SubElement(sensor, "ref", {"id": f"medium{scene.medium_at(c.origin)}"})
    sides = scene.boundary_media() if scene.media else [(-1, -1)] * len(scene.shapes)
    for i, s in enumerate(scene.shapes):
        kind = {"triangles": "ply", "mesh": s.mesh.path.suffix.lower().lstrip(".") if s.mesh else ""}.get(s.type, s.type)
        e = ET.SubElement(root, "shape", {"type": kind, "id": f"shape{i}"})
        if s.type == "triangles":
            import trimesh
            path = out_dir / f"shape{i}.ply"
            path.write_bytes(trimesh.exchange.ply.export_ply(
                trimesh.Trimesh(np.array(s.vertices), np.array(s.indices), process=False), encoding="binary",
                vertex_normal=False, include_attributes=False))
            ET.SubElement(e, "string", {"name": "filename", "value": path.name})
        elif s.type == "mesh":
            ET.SubElement(e, "string", {"name": "filename", "value": str(s.mesh.path)})
        if s.type in ("triangles", "mesh"):
            ET.SubElement(e, "boolean", {"name": "face_normals", "value": "true"})
        _matrix(e, s.to_world)
        if s.flip_normals:
            ET.SubElement(e, "boolean", {"name": "flip_normals", "value": "true"})
        if s.type == "sphere":
            ET.SubElement(e, "point", {"name": "center", "value": _value(s.center)})
            ET.SubElement(e, "float", {"name": "radius", "value": _value(float(s.radius))})
        _plugin(e, "bsdf", _bsdf(s.bsdf))
        if s.radiance is not None:
            em = ET.SubElement(e, "emitter", {"type": "area"})
            ET.SubElement(em, "rgb", {"name": "radiance", "value": _value(s.radiance)})
        for side, m in zip(("interior", "exterior"), sides[i]):
            if m >= 0:
                ET.SubElement(e, "ref", {"name": side, "id": f"medium{m}"})
    for p in scene.point_lights:
        em = ET.SubElement(root, "emitter", {"type": "point"})
        ET.SubElement(em, "point", {"name": "position", "value": _value(p.position)})
        ET.SubElement(em, "rgb", {"name": "intensity", "value": _value(p.intensity)})
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def export(scene: Scene, path: Path, spp: int = 64, max_depth: int = -1) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, scene_xml(scene, path.parent, spp, max_depth))
