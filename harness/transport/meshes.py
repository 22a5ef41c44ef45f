"""A scene's triangle meshes as the kernels and the host's ray casts read them: every mesh's
triangles in world space, one BVH over all of them (their leaf order is the kernels' triangle
order), and each emitting mesh's CDF by area. Built once per scene and cached on disk, keyed
by the files' hashes, their placements and the builder (like kernels)."""
from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from ..core.atomic import replace_atomic
from ..core.device import CACHE_DIR
from . import bvh as bvh_
from .abi import BVH_HEAD_AT, BVH_HEAD_WORDS, NODE_AT, NODE_WORDS, TRI_AT, TRI_WORDS

BUILD_VERSION = "2"          # bump when the builder's output changes: old caches are then ignored


@dataclass(frozen=True, eq=False)
class SceneMeshes:
    shapes: tuple[int, ...]      # the scene's shape index of each mesh, in mesh order
    v0: np.ndarray               # (F, 3) world-space triangles in leaf order: v0, e1 = v1 − v0, e2 = v2 − v0
    e1: np.ndarray
    e2: np.ndarray
    mesh: np.ndarray             # (F,) the mesh of each triangle
    signs: tuple[float, ...]     # each mesh's normal sign: -1 where flip_normals
    bvh: bvh_.BVH
    areas: tuple[float, ...]     # each mesh's area

    @property
    def count(self) -> int:
        return len(self.mesh)

    def light_table(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mesh m's triangles (leaf-order indices), the float32 CDF of their areas (n + 1 values,
        0 to 1) the kernel bisects, and each one's area density: the probability its CDF step
        really gives it, over its area (exact for the float32 CDF, so no triangle is mis-weighted)."""
        ids = np.flatnonzero(self.mesh == m)
        a = triangle_areas(self.e1[ids], self.e2[ids])
        cdf = np.concatenate([[0.0], np.cumsum(a) / a.sum()]).astype(np.float32)
        cdf[-1] = 1.0
        step = np.diff(cdf.astype(np.float64))
        return ids, cdf, np.divide(step, a, out=np.zeros_like(a), where=a > 0)

    def buffers(self, emitting: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, tuple[int, int]]]:
        """(tris, nodes, mesh_lights) in abi.h's layouts, and per emitting mesh m (of `emitting`)
        where its table starts in mesh_lights and its triangle count."""
        tris = np.zeros((self.count, TRI_WORDS), np.float32)
        tris[:, TRI_AT["v0"]:TRI_AT["v0"] + 3] = self.v0
        tris[:, TRI_AT["e1"]:TRI_AT["e1"] + 3] = self.e1
        tris[:, TRI_AT["e2"]:TRI_AT["e2"] + 3] = self.e2
        tris.view(np.int32)[:, TRI_AT["mesh"]] = self.mesh
        lights, at, off = [], {}, 0
        for m in sorted(emitting):
            ids, cdf, pdf = self.light_table(m)
            tris[ids, TRI_AT["pdf"]] = pdf
            table = np.concatenate([cdf, ids.astype(np.int32).view(np.float32)])
            lights.append(table)
            at[m] = (off, len(ids))
            off += len(table)
        nodes = kernel_nodes(self.bvh.nodes)
        ml = np.concatenate(lights) if lights else np.zeros(1, np.float32)
        return tris.ravel(), nodes.ravel(), ml, at

    def cast(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t, leaf-order triangle, -1 for none) of each ray's nearest mesh hit."""
        return bvh_.cast_bvh(self.bvh, self.v0, self.e1, self.e2, o, d)

    def normals(self, k: np.ndarray) -> np.ndarray:
        """Unit face normals, cross(e1, e2) (Mitsuba's front), of leaf-order triangles k."""
        n = np.cross(self.e1[k], self.e2[k])
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def kernel_nodes(dfs: np.ndarray) -> np.ndarray:
    """bvh.py's binary tree (depth first: box, then a leaf's first and count or an interior
    node's second child and -(axis + 1)) as the kernel's: the whole box, then 4-wide nodes, each
    made by opening its largest interior children until it has four (half the depth, so half the
    dependent fetches a ray waits for), children as lanes (a fetch of 128 bytes tests all four)."""
    w = dfs.view(np.int32)
    interior = w[:, 7] < 0
    area = np.einsum("ij,ij->i", *(lambda e: (e[:, [0, 1, 2]], e[:, [1, 2, 0]]))(dfs[:, 3:6] - dfs[:, 0:3]))
    head = np.zeros(BVH_HEAD_WORDS, np.float32)
    head[BVH_HEAD_AT["lo"]:BVH_HEAD_AT["lo"] + 3], head[BVH_HEAD_AT["hi"]:BVH_HEAD_AT["hi"] + 3] = dfs[0, 0:3], dfs[0, 3:6]
    groups, queue, slot = [], [0], {0: 0}
    while len(groups) < len(queue):
        n = queue[len(groups)]
        kids = [n + 1, int(w[n, 6])] if interior[n] else [n]       # a root that is a leaf: one child
        while len(kids) < 4:
            open_ = [k for k in kids if interior[k]]
            if not open_:
                break
            k = max(open_, key=lambda k: area[k])
            i = kids.index(k)
            kids[i:i + 1] = [k + 1, int(w[k, 6])]
        for k in kids:
            if interior[k]:
                slot[k] = len(queue)
                queue.append(k)
        groups.append(kids)
    nodes = np.zeros((len(groups), NODE_WORDS), np.float32)
    ints = nodes.view(np.int32)
    for c in range(4):
        has = np.array([len(g) > c for g in groups])
        kid = np.array([g[c] if len(g) > c else 0 for g in groups])
        leaf = ~interior[kid]
        for j, axis in enumerate("xyz"):
            nodes[:, NODE_AT[f"lo_{axis}"] + c] = np.where(has, dfs[kid, j], np.inf)
            nodes[:, NODE_AT[f"hi_{axis}"] + c] = np.where(has, dfs[kid, 3 + j], -np.inf)
        ints[:, NODE_AT["ref"] + c] = np.where(leaf, w[kid, 6], [slot.get(k, 0) for k in kid])
        ints[:, NODE_AT["count"] + c] = np.where(has, np.where(leaf, w[kid, 7], 0), -1)
    return np.concatenate([head, nodes.ravel()])


def triangle_areas(e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=-1)


def world_triangles(shape) -> np.ndarray:
    """A mesh shape's triangles in world space, (F, 3, 3) float64."""
    M = shape.matrix
    V = shape.mesh.vertices @ M[:3, :3].T + M[:3, 3]
    return V[shape.mesh.faces]


@functools.lru_cache(maxsize=16)
def scene_meshes(scene, defect: str = "") -> SceneMeshes | None:
    """The scene's meshes, or None if it has none; defect "bvh_split_off_by_one" builds the
    broken twin's tree."""
    shapes = tuple(i for i, s in enumerate(scene.shapes) if s.mesh is not None)
    if not shapes:
        return None
    tri = [world_triangles(scene.shapes[i]) for i in shapes]
    T = np.concatenate(tri)
    mesh = np.concatenate([np.full(len(t), m, np.int32) for m, t in enumerate(tri)])
    tree = _cached_bvh(T, [scene.shapes[i] for i in shapes], "split_off_by_one" if defect == "bvh_split_off_by_one" else "")
    T, mesh = T[tree.order], mesh[tree.order]
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    areas = tuple(float(triangle_areas(e1[mesh == m], e2[mesh == m]).sum()) for m in range(len(shapes)))
    signs = tuple(-1.0 if scene.shapes[i].flip_normals else 1.0 for i in shapes)
    return SceneMeshes(shapes, T[:, 0], e1, e2, mesh, signs, tree, areas)


def _cached_bvh(T: np.ndarray, shapes, defect: str) -> bvh_.BVH:
    key = hashlib.sha256(json.dumps([BUILD_VERSION, defect, [(s.mesh.sha256, s.to_world) for s in shapes]])
                         .encode()).hexdigest()[:24]
    path = CACHE_DIR / "bvh" / f"{key}.npz"
    try:
        with np.load(path) as z:
            tree = bvh_.BVH(z["nodes"], z["order"], float(z["build_seconds"]), float(z["sah_cost"]))
        if len(tree.order) == len(T):
            return tree
    except (OSError, KeyError, ValueError):
        pass
    tree = bvh_.build_bvh(T.min(axis=1), T.max(axis=1), defect=defect)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, nodes=tree.nodes, order=tree.order, build_seconds=tree.build_seconds, sah_cost=tree.sah_cost)
    try:
        replace_atomic(path, write)
    except OSError:
        pass                     # an unwritable cache costs a rebuild, nothing else
    return tree


MAX_CONVEXITY_CHECK = 1 << 25    # vertex × face pairs the convexity test may take (a few seconds)


@functools.lru_cache(maxsize=16)        # the recogniser asks for it once per test it makes
def convex_enclosure(shape) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """A mesh shape that is closed (every edge shared by two faces, once each way round) and
    convex (every vertex behind every face's plane), as (outward unit normals (F, 3), offsets
    (F,): inside is n·x < c, and whether its front faces, flip_normals applied, point inward);
    None for any other mesh, or one too large to check."""
    F = shape.mesh.faces
    V = shape.mesh.vertices @ shape.matrix[:3, :3].T + shape.matrix[:3, 3]
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    directed = np.unique(edges, axis=0)
    if len(directed) != len(edges) or len(np.unique(np.sort(edges, axis=1), axis=0)) * 2 != len(edges):
        return None                              # an edge used twice the same way, or by one face only
    if len(F) * len(V) > MAX_CONVEXITY_CHECK:
        return None
    T = V[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    volume = np.einsum("ij,ij->i", T[:, 0], np.cross(T[:, 1], T[:, 2])).sum() / 6
    out = n if volume > 0 else -n                # the winding's side, turned outward
    c = np.einsum("ij,ij->i", out, T[:, 0])
    scale = float(np.abs(V).max())
    if (V @ out.T - c).max() > 1e-9 * scale:
        return None
    inward = (volume > 0) == shape.flip_normals
    return out, c, bool(inward)
