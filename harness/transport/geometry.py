"""Geometry of a scene's shapes, shared by the kernel's tables (kernel.py), the quadrature
(truth.py), the scene's own queries (scene.py) and its validation (scene_files.py): each shape
as planar patches or spheres in world space (Primitive), rays cast against them, points inside
and bounds of closed shapes, rotations for `to_world`.

It reads shapes structurally (Placed: what it needs of a scene.Shape), so that the model can
ask it questions without the two modules importing each other.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np


class Placed(Protocol):
    """What the geometry reads of a shape (scene.Shape): its kind, placement and own geometry."""
    @property
    def type(self) -> str: ...
    @property
    def matrix(self) -> np.ndarray: ...               # 4x4 to_world, applied to points
    @property
    def flip_normals(self) -> bool: ...
    @property
    def center(self) -> tuple[float, float, float]: ...   # sphere
    @property
    def radius(self) -> float: ...
    @property
    def vertices(self) -> tuple[tuple[float, float, float], ...]: ...   # triangles
    @property
    def indices(self) -> tuple[tuple[int, int, int], ...]: ...
    @property
    def mesh(self): ...                                 # mesh: mesh_files.MeshData


class HasShapes(Protocol):
    """A scene, as far as primitives() reads it."""
    @property
    def shapes(self) -> Sequence[Placed]: ...


# --- primitives: what the kernel and the quadrature intersect ----------------------------------

@dataclass(frozen=True)
class Primitive:
    """A planar patch o + u·e1 + v·e2 (kind "rectangle": u, v in [-1, 1]; "disk": u² + v² <= 1;
    "triangle": u, v >= 0, u + v <= 1) or a sphere (o = centre, radius), with its unit normal
    on the side that reflects and emits (sign: +1 outward for spheres, -1 flipped)."""
    kind: str
    shape: int
    o: np.ndarray
    e1: np.ndarray = field(default_factory=lambda: np.zeros(3))
    e2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0
    sign: float = 1.0

    @property
    def area(self) -> float:
        if self.kind == "sphere":
            return 4 * math.pi * self.radius ** 2
        c = float(np.linalg.norm(np.cross(self.e1, self.e2)))
        return {"rectangle": 4 * c, "disk": math.pi * c, "triangle": 0.5 * c}[self.kind]


_CUBE_FACES = [  # (centre, e1, e2) with e1 x e2 outward
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)), ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    ((0, 1, 0), (0, 0, 1), (1, 0, 0)), ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)), ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
]


def primitives(scene: HasShapes) -> list[Primitive]:
    """The scene's shapes as primitives in world space, in shape order (Primitive.shape: the index);
    meshes (and large inline triangle sets) are not among them (meshes.py holds their triangles,
    `cast` takes them apart)."""
    out: list[Primitive] = []
    for i, s in enumerate(scene.shapes):
        if s.mesh is not None:
            continue
        M = s.matrix
        A, t = M[:3, :3], M[:3, 3]

        def planar(kind: str, o, e1, e2) -> Primitive:
            o_w = A @ np.asarray(o, float) + t
            a, b = A @ np.asarray(e1, float), A @ np.asarray(e2, float)
            # as Mitsuba: rectangle and disk normals transform by the inverse transpose, a mesh's
            # face normal is the cross product of its transformed edges (they differ for a mirroring
            # to_world)
            n = np.linalg.inv(A).T @ np.cross(e1, e2) if kind in ("rectangle", "disk") and s.type != "cube" \
                else np.cross(a, b)
            n = n / np.linalg.norm(n) * (-1 if s.flip_normals else 1)
            return Primitive(kind, i, o_w, a, b, n)

        if s.type in ("rectangle", "disk"):
            out.append(planar(s.type, (0, 0, 0), (1, 0, 0), (0, 1, 0)))
        elif s.type == "cube":
            out += [planar("rectangle", c, a, b) for c, a, b in _CUBE_FACES]
        elif s.type == "triangles":
            V = [np.asarray(v) for v in s.vertices]
            for a, b, c in s.indices:
                out.append(planar("triangle", V[a], V[b] - V[a], V[c] - V[a]))
        else:
            scale = abs(np.linalg.det(A)) ** (1 / 3)
            out.append(Primitive("sphere", i, A @ np.asarray(s.center) + t, radius=s.radius * scale,
                                 sign=-1.0 if s.flip_normals else 1.0))
    return out


# --- ray casting: the quadrature's (truth.py) and the camera's view of delta surfaces ----------

@dataclass(frozen=True)
class Hit:
    t: np.ndarray       # (N,) distance along the unit direction, inf where the ray escapes
    prim: np.ndarray    # (N,) index into primitives(scene), len(prims) + k for mesh triangle k, -1 where the ray escapes
    p: np.ndarray       # (N, 3) hit point
    n: np.ndarray       # (N, 3) the primitive's oriented normal (its reflecting, emitting side)
    shape: np.ndarray   # (N,) the shape hit, -1 where the ray escapes


class Meshes(Protocol):
    """What cast reads of a scene's meshes (meshes.SceneMeshes)."""
    shapes: tuple[int, ...]
    mesh: np.ndarray
    signs: tuple[float, ...]
    def cast(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
    def normals(self, k: np.ndarray) -> np.ndarray: ...


def intersect(prim: Primitive, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance to the nearest intersection ahead of each ray (o, d: (N, 3)), inf for none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if prim.kind == "sphere":
            oc = o - prim.o
            b = np.einsum("ij,ij->i", oc, d)
            disc = b * b - (np.einsum("ij,ij->i", oc, oc) - prim.radius ** 2)
            root = np.sqrt(np.maximum(disc, 0))
            t = np.where(-b - root > 0, -b - root, -b + root)
            return np.where((disc >= 0) & (t > 0), t, np.inf)
        g = np.cross(prim.e1, prim.e2)
        t = ((prim.o - o) @ g) / (d @ g)
        x = o + t[:, None] * d - prim.o
        u, v = x @ np.cross(prim.e2, g) / (g @ g), x @ np.cross(g, prim.e1) / (g @ g)
        inside = {"rectangle": (np.abs(u) <= 1) & (np.abs(v) <= 1), "disk": u * u + v * v <= 1,
                  "triangle": (u >= 0) & (v >= 0) & (u + v <= 1)}[prim.kind]
        return np.where(inside & (t > 0), t, np.inf)


def cast(prims: list[Primitive], o: np.ndarray, d: np.ndarray, meshes: Meshes | None = None) -> Hit:
    """Nearest hit of each ray (o, d: (N, 3), d unit) among the primitives and the meshes."""
    t = np.full(len(d), np.inf)
    which = np.full(len(d), -1)
    for i, prim in enumerate(prims):
        ti = intersect(prim, o, d)
        nearer = ti < t
        t[nearer], which[nearer] = ti[nearer], i
    if meshes is not None:
        tm, k = meshes.cast(o, d)
        nearer = tm < t
        t[nearer], which[nearer] = tm[nearer], len(prims) + k[nearer]
    p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
    n = np.zeros_like(p)
    shape = np.full(len(d), -1)
    for i, prim in enumerate(prims):
        at = which == i
        n[at] = prim.sign * (p[at] - prim.o) / prim.radius if prim.kind == "sphere" else prim.n
        shape[at] = prim.shape
    tri = which >= len(prims)
    if tri.any():
        k = which[tri] - len(prims)
        m = meshes.mesh[k]
        n[tri] = meshes.normals(k) * np.asarray(meshes.signs)[m, None]
        shape[tri] = np.asarray(meshes.shapes)[m]
    return Hit(t, which, p, n, shape)


# --- closed shapes and transforms: media, volumes, to_world --------------------------------------

def point_on(s: Placed) -> np.ndarray:
    """A point of the shape, on it or inside it (a sphere's or cube's centre): where to ask which
    medium an opaque shape sits in."""
    M = s.matrix
    local = s.center if s.type == "sphere" else (s.vertices[0] if s.type == "triangles" else
                                                 s.mesh.vertices[s.mesh.faces[0, 0]] if s.type == "mesh" else (0, 0, 0))
    return M[:3, :3] @ np.asarray(local, float) + M[:3, 3]


def contains(s: Placed, point) -> bool:
    """Whether a point lies strictly inside a sphere or cube."""
    M = s.matrix
    local = np.linalg.solve(M[:3, :3], np.asarray(point, float) - M[:3, 3])
    if s.type == "sphere":
        return bool(np.linalg.norm(local - s.center) < s.radius)
    return bool(np.max(np.abs(local)) < 1)


def bounding_ball(s: Placed) -> tuple[np.ndarray, float]:
    """Centre and radius of a ball holding a sphere or cube."""
    M = s.matrix
    A = M[:3, :3]
    if s.type == "sphere":
        return A @ np.asarray(s.center) + M[:3, 3], s.radius * abs(np.linalg.det(A)) ** (1 / 3)
    corners = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return M[:3, 3], float(np.linalg.norm(corners @ A.T, axis=1).max())


def rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """The 4x4 rotation by degrees about axis (right-handed, Rodrigues)."""
    a = axis / np.linalg.norm(axis)
    th = math.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(4)
    R[:3, :3] = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K
    return R
