"""A scene as the transport kernels read it (kernels/transport/abi.h's layouts): its primitive,
light and medium records, the generic kernel's scene buffer, and C literals of them."""
from __future__ import annotations

import functools

import numpy as np

from ..core.abi import put
from .abi import (BSDF, BVH_HEAD_AT, HOST_DEFECTS, KIND, LIGHT_AT, LIGHT_WORDS, MEDIUM_AT, MEDIUM_WORDS, BVH_HEAD_WORDS, NODE_AT, NODE_WORDS, PRIM_AT,
                  PRIM_MEDIUM_AT, PRIM_MEDIUM_WORDS, PRIM_WORDS, SCENE_HEAD_AT, SCENE_HEAD_WORDS, TRI_WORDS)
from .geometry import primitives
from .meshes import scene_meshes
from .scene import ROUGH, Scene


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


def record_shapes(scene: Scene) -> list[int]:
    """The shape of each record, in the kernel's order: the primitives (planar, then spheres),
    then one record per mesh."""
    meshes = scene_meshes(scene)
    return [p.shape for p in ordered_primitives(scene)] + list(meshes.shapes if meshes else ())


def mesh_buffers(scene: Scene, defect: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(tris, nodes, mesh_lights, per emitting mesh its table's offset and count) for the kernel's
    HAS_MESH arguments: one empty leaf (a box nothing enters) for a scene without meshes."""
    return _mesh_buffers(scene, defect if defect in HOST_DEFECTS else "")


@functools.lru_cache(maxsize=8)
def _mesh_buffers(scene: Scene, defect: str):
    meshes = scene_meshes(scene, defect)
    if meshes is None:
        # a box far beyond any ray's reach, so the lanes' first test turns every ray away
        nodes = np.full(BVH_HEAD_WORDS + NODE_WORDS, 3e38, np.float32)
        nodes.view(np.int32)[BVH_HEAD_WORDS + NODE_AT["count"]:][:4] = -1
        return np.zeros(TRI_WORDS, np.float32), nodes, np.zeros(1, np.float32), {}
    return meshes.buffers([m for m, i in enumerate(meshes.shapes) if scene.shapes[i].radiance is not None])


def scene_arrays(scene: Scene) -> tuple[np.ndarray, np.ndarray, int]:
    """(records, light records, planar count) in kernels/transport/scene.h's layout: the primitives,
    then one record per mesh; in a spectral scene the colour words hold the row of the spectrum in
    `spectra` instead of a triple."""
    order = ordered_primitives(scene)
    meshes = scene_meshes(scene)
    rows = spectra(scene) if scene.spectral else []

    def colour(c) -> list[float]:
        if not scene.spectral:
            return list(c)
        from .spectral import as_spectrum
        return [rows.index(as_spectrum(c)), 0.0, 0.0]
    prims, lights = [], []
    recs = [(scene.shapes[p.shape], _primitive_record(p)) for p in order]
    if meshes:
        table = mesh_buffers(scene)[3]
        for m, i in enumerate(meshes.shapes):
            rec = np.zeros(PRIM_WORDS)
            put(rec, PRIM_AT, kind=KIND["mesh"], sign=meshes.signs[m], inv_area=1.0 / meshes.areas[m],
                tris=table.get(m, (0, 0)))
            recs.append((scene.shapes[i], rec))
    for s, rec in recs:
        put(rec, PRIM_AT, bsdf=BSDF[s.bsdf.type], refl=colour(s.bsdf.reflectance),
            eta=s.bsdf.ior / s.bsdf.ext_ior, two=1.0 if s.bsdf.two_sided else 0.0, light=-1)
        if s.bsdf.type in ROUGH:
            put(rec, PRIM_AT, alpha=(s.bsdf.alpha_u, s.bsdf.alpha_v), ggx=float(s.bsdf.distribution == "ggx"),
                cond_eta=s.bsdf.eta, cond_k=s.bsdf.k)
        if s.bsdf.cauchy_b:        # spectral scenes only, whose reflectance is one word
            put(rec, PRIM_AT, cauchy_b=s.bsdf.cauchy_b / s.bsdf.ext_ior)
        if s.radiance is not None:
            put(rec, PRIM_AT, le=colour(s.radiance), light=len(lights))
            light = np.zeros(LIGHT_WORDS)
            put(light, LIGHT_AT, prim=len(prims))
            lights.append(light)
        prims.append(rec)
    for i in hull_faces(scene):
        put(prims[i], PRIM_AT, hull=1.0)
    for pl in scene.point_lights:
        light = np.zeros(LIGHT_WORDS)
        put(light, LIGHT_AT, prim=-1, position=pl.position, intensity=colour(pl.intensity),
            medium=scene.medium_at(pl.position))                 # light.cl starts there
        lights.append(light)
    return (np.array(prims, dtype=np.float32), np.array(lights, dtype=np.float32).reshape(-1, LIGHT_WORDS),
            sum(p.kind != "sphere" for p in order))


def hull_faces(scene: Scene) -> list[int]:
    """The planar records (kernel order) whose plane has every primitive, mesh, point light and the
    camera on one side: a shadow ray runs between points of those, so it can only touch such a
    plane, never cross it, and occluded() skips them (a closed room's walls). None in a scene with
    media, whose vertices may lie anywhere in a medium, beyond every surface."""
    if scene.media:
        return []
    order = ordered_primitives(scene)
    pts = [np.asarray(scene.camera.origin, float)]
    for p in order:
        if p.kind != "sphere":   # o ± e1 ± e2 bound a rectangle, a disk and a triangle alike
            o, e1, e2 = (np.asarray(v, float) for v in (p.o, p.e1, p.e2))
            pts += [o + a * e1 + b * e2 for a in (-1, 1) for b in (-1, 1)]
    C = np.array([p.o for p in order if p.kind == "sphere"], float).reshape(-1, 3)
    R = np.array([p.radius for p in order if p.kind == "sphere"], float)
    pts += [np.asarray(pl.position, float) for pl in scene.point_lights]
    meshes = scene_meshes(scene)
    if meshes:
        nodes = mesh_buffers(scene)[1]
        lo = nodes[BVH_HEAD_AT["lo"]:BVH_HEAD_AT["lo"] + 3].astype(float)
        hi = nodes[BVH_HEAD_AT["hi"]:BVH_HEAD_AT["hi"] + 3].astype(float)
        pts += [np.where([a, b, c], hi, lo) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    P = np.array(pts)
    tol = 1e-6 * max(1.0, float(np.abs(P).max()), float((np.abs(C).max(axis=1) + R).max(initial=0.0)))
    out = []
    for i, p in enumerate(order):
        if p.kind == "sphere":
            continue
        n = np.asarray(p.n, float) / np.linalg.norm(p.n)
        d, ds = (P - np.asarray(p.o, float)) @ n, (C - np.asarray(p.o, float)) @ n    # a sphere spans ds ± R
        if np.concatenate([d, ds - R]).min() >= -tol or np.concatenate([d, ds + R]).max() <= tol:
            out.append(i)
    return out


def _primitive_record(p) -> np.ndarray:
    """A primitive's geometry words: a sphere's centre, radius and sign, or a planar patch's
    origin, edges, their dual basis in its plane, and its normal."""
    rec = np.zeros(PRIM_WORDS)
    put(rec, PRIM_AT, o=p.o, kind=KIND[p.kind], inv_area=1.0 / p.area)
    if p.kind == "sphere":
        put(rec, PRIM_AT, radius=p.radius, sign=p.sign)
    else:
        N = np.cross(p.e1, p.e2)
        nn = N @ N
        put(rec, PRIM_AT, e1=p.e1, e2=p.e2, a1=np.cross(p.e2, N) / nn, a2=np.cross(N, p.e1) / nn, n=p.n)
    return rec


def medium_arrays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(per primitive in kernel order its media (interior, exterior), medium records σt, σs, g):
    -1 for no medium; one zero record where the scene has none, so that reads stay in bounds."""
    sides = scene.boundary_media()
    shapes = record_shapes(scene)
    per_prim = np.zeros((len(shapes), PRIM_MEDIUM_WORDS))
    for rec, i in zip(per_prim, shapes):
        interior, exterior = sides[i]
        put(rec, PRIM_MEDIUM_AT, interior=interior, exterior=exterior)
    recs = np.zeros((max(1, len(scene.media)), MEDIUM_WORDS))
    for rec, m in zip(recs, scene.media):
        put(rec, MEDIUM_AT, sigma_t=m.sigma_t, sigma_s=m.sigma_s, g=m.g)
    return per_prim.astype(np.float32), recs.astype(np.float32)


def c_float(x: float) -> str:
    """x as a C float literal that reads back as x's float32."""
    r = f"{float(x):.9g}"
    return r + ("f" if "." in r or "e" in r else ".0f")


def c_floats(a: np.ndarray) -> str:
    return ", ".join(c_float(x) for x in a.ravel())


def c_float3(v) -> str:
    return f"((float3)({c_floats(np.asarray(v, dtype=np.float32))}))"


def mesh_count(scene: Scene) -> int:
    meshes = scene_meshes(scene)
    return len(meshes.shapes) if meshes else 0


def scene_buffer(scene: Scene) -> np.ndarray:
    """The generic kernel's scene argument: the counts of primitives, lights, planar primitives
    and meshes, then the records: primitives and meshes, lights, each record's media, media."""
    prims, lights, n_planar = scene_arrays(scene)
    pm, media = medium_arrays(scene)
    head = np.zeros(SCENE_HEAD_WORDS)
    n_meshes = mesh_count(scene)
    put(head, SCENE_HEAD_AT, n_prims=len(prims) - n_meshes, n_lights=len(lights), n_planar=n_planar,
        n_meshes=n_meshes)
    return np.concatenate([head, prims.ravel(), lights.ravel(), pm.ravel(), media.ravel()]).astype(np.float32)
