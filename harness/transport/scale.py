"""Whether float32, the kernels' arithmetic, holds a scene's lengths: scene_files refuses, in
one line naming the shape and field, a scene it would render wrong (a sphere of radius 1e30
around the camera renders black: r² overflows).

The kernels intersect in float32 (kernels/transport/intersect.h) and offset no ray origin (a
ray leaving a surface skips that primitive by id), so the limits come from the arithmetic:

- the sphere test squares distances (|o − c|², r², b²), lights.h squares the distance to a
  light, and a sphere's area 4πr² goes to the kernel as a float32: all far below
  FLT_MAX ≈ 3.4e38. Every coordinate within MAX_LENGTH = 1e17: (2·1e17)² = 4e34, four orders
  of margin for the areas and the pdf products d²/(cos·A).
- inverse squares (a point light's 1/d², area sampling's pdfs) stay finite and squares stay
  above FLT_MIN ≈ 1.2e-38: every shape at least MIN_LENGTH = 1e-17 across ((1e-17)⁻² = 1e34).
- coordinates round to 2⁻²⁴ of their size: a shape smaller than MIN_RELATIVE = 6e-5 (1000
  ulps) of the scene's largest coordinate is placed to worse than 0.1 % of its size.
- the sphere test's b² − c cancels: its error, about 2·2⁻²⁴·D², misclassifies that fraction of
  r² (of the sphere's outline) seen from D away. A radius below MIN_SPHERE = 2e-3 of the
  scene's diameter loses over 3 % of its outline seen from across the scene.
- the kernels step NULL_EDGE_STEP = 1e-5, an absolute length (media.h), past an edge of null
  faces: a null boundary below MIN_NULL = 1e-3 across would be stepped out of.
A uniform scale of a whole scene without media changes no pixel (the furnace's Le/(1 − ρ) at
any size: tests/transport/test_scale.py renders it just inside the limits).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ..core.errors import CaseError
from .geometry import primitives

MAX_LENGTH = 1e17
MIN_LENGTH = 1e-17
MIN_RELATIVE = 6e-5
MIN_SPHERE = 2e-3
MIN_NULL = 1e-3


def _field(s, what: str) -> str:
    """The field a user changes: to_world where the shape has one, else its own geometry."""
    if not np.allclose(s.matrix, np.eye(4)):
        return "to_world"
    if s.type == "sphere":
        return "radius" if what == "size" or s.radius >= float(np.max(np.abs(s.center))) else "center"
    return {"triangles": "vertices", "mesh": "file"}.get(s.type, "to_world")


def _extents(shapes) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per shape: its world box (lo, hi) and its size (a sphere's radius, a planar patch's
    smallest half-side or a triangle's height, a mesh's box's largest side)."""
    lo = [np.full(3, np.inf) for _ in shapes]
    hi = [np.full(3, -np.inf) for _ in shapes]
    size = [math.inf for _ in shapes]
    for p in primitives(SimpleNamespace(shapes=shapes)):
        if p.kind == "sphere":
            a, b, s = p.o - p.radius, p.o + p.radius, p.radius
        else:
            reach = np.abs(p.e1) + np.abs(p.e2)
            a, b = p.o - reach, p.o + reach
            if p.kind == "triangle":
                edges = (p.e1, p.e2, p.e2 - p.e1)
                s = float(np.linalg.norm(np.cross(p.e1, p.e2)) / max(np.linalg.norm(e) for e in edges))
            else:
                s = float(min(np.linalg.norm(p.e1), np.linalg.norm(p.e2)))
        lo[p.shape], hi[p.shape] = np.minimum(lo[p.shape], a), np.maximum(hi[p.shape], b)
        size[p.shape] = min(size[p.shape], s)
    for i, s in enumerate(shapes):
        if s.mesh is not None:
            M = s.matrix
            V = np.asarray(s.mesh.vertices, float) @ M[:3, :3].T + M[:3, 3]
            lo[i], hi[i] = V.min(axis=0), V.max(axis=0)
            size[i] = float((hi[i] - lo[i]).max())
    return [(lo[i], hi[i], size[i]) for i in range(len(shapes))]


def check_scale(camera, shapes, lights, label: str) -> None:
    """Refuse (CaseError) a scene whose lengths float32 cannot hold; see the module's notes."""
    with np.errstate(over="ignore", invalid="ignore"):
        boxes = _extents(shapes)
    far = MAX_LENGTH
    fix_far = (f"scale the whole scene down so that every coordinate is within ±{MAX_LENGTH:g} (a uniform "
               "scale changes no pixel), or move it nearer the origin")
    reach = lambda v: float(np.max(np.abs(v)))
    if reach(camera.origin) > far:
        raise CaseError(f"{label}: camera, field 'origin'", f"lies {reach(camera.origin):.3g} from the origin: the "
                        f"kernels' float32 arithmetic squares lengths and overflows beyond {MAX_LENGTH:g}", fix_far)
    for p in lights:
        if reach(p.position) > far:
            raise CaseError(f"{p.where}, field 'position'", f"lies {reach(p.position):.3g} from the origin: the "
                            f"kernels' float32 arithmetic squares lengths and overflows beyond {MAX_LENGTH:g}", fix_far)
    for s, (lo, hi, _) in zip(shapes, boxes):
        r = max(reach(lo), reach(hi))
        if not r <= far:
            raise CaseError(f"{s.where}, field '{_field(s, 'reach')}'", f"reaches {r:.3g} from the origin: the "
                            f"kernels' float32 arithmetic squares lengths (r², |o − c|²) and overflows beyond "
                            f"{MAX_LENGTH:g} (FLT_MAX ≈ 3.4e38), which renders black", fix_far)
    points = [np.asarray(camera.origin, float), *(np.asarray(p.position, float) for p in lights)]
    lo = np.min([*(b[0] for b in boxes), *points], axis=0)
    hi = np.max([*(b[1] for b in boxes), *points], axis=0)
    largest = max(reach(lo), reach(hi))
    diameter = float(np.linalg.norm(hi - lo))
    for s, (_, _, size) in zip(shapes, boxes):
        at = f"{s.where}, field '{_field(s, 'size')}'"
        if size < MIN_LENGTH:
            raise CaseError(at, f"is {size:.3g} across: the kernels' float32 arithmetic cannot hold lengths below "
                            f"{MIN_LENGTH:g} (their squares fall under FLT_MIN ≈ 1.2e-38, inverse squares overflow)",
                            "scale the whole scene up (a uniform scale changes no pixel)")
        if s.bsdf.type == "null" and size < MIN_NULL:
            raise CaseError(at, f"a null boundary {size:.3g} across: the kernels step 1e-5 past an edge of null "
                            f"faces (NULL_EDGE_STEP, an absolute length), out of a boundary below {MIN_NULL:g}",
                            f"scale the scene so that medium boundaries are at least {MIN_NULL:g} across (and "
                            "the media's sigma values inversely)")
        if size < MIN_RELATIVE * largest:
            raise CaseError(at, f"is {size:.3g} across with coordinates up to {largest:.3g}: float32 (7 digits) "
                            "places it to worse than 0.1 % of its size",
                            "move the scene nearer the origin, or make the shape larger")
        if s.type == "sphere" and size < MIN_SPHERE * diameter:
            raise CaseError(at, f"a sphere of radius {size:.3g} in a scene {diameter:.3g} across: the kernels' "
                            "float32 sphere test (b² − c cancels) misses over 3 % of its outline seen from across "
                            f"the scene", f"make the sphere at least {MIN_SPHERE:g} of the scene's size, or the "
                            "scene smaller around it")
