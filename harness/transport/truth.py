"""Per-pixel truths of transport images: closed forms where a scene has one, and a
deterministic pixel quadrature for one-bounce scenes in which nothing occludes the light.

Recognised, in this order (anything else gets None: it is checked by agreement between
methods):

1. Uniform enclosure. The camera inside a closed sphere, cube or closed convex mesh (any
   tessellation: every edge shared by two faces, every vertex behind every face) whose normals face inward,
   which emits Le and reflects with a diffuse or mirror reflectance ρ, holding nothing but
   closed dielectrics (spheres, cubes) that the camera is outside of. The field L = Le + ρL
   is uniform and isotropic; a lossless dielectric leaves such a field unchanged (every
   path that enters a closed interface leaves it again, so Mitsuba's η² factors cancel, and
   R + T = 1 at each crossing). Every pixel is Le/(1 − ρ). Media that only scatter (σa = 0,
   any phase function), filling the enclosure or inside closed null or glass boundaries in
   it, leave the field unchanged too: scattering redistributes an isotropic field's
   directions, and out-scattering equals in-scattering. With σa > 0 there is no closed form.
2. Point in sphere. A point light of intensity I at the centre of a diffuse sphere of
   radius R (normals inward), the camera inside. The direct irradiance of the wall is I/R².
   Inside a sphere the form factor from any element to any element dA is dA/(4πR²)
   (cos θ = cos θ' = d/(2R), so cos θ cos θ'/(πd²) = 1/(4πR²)): each element receives
   the same share of everything the wall reflects, so the radiosity stays uniform,
   B = ρ(I/R² + B), and every pixel is B/π = ρI/(πR²(1 − ρ)).
3. One bounce without occlusion. Exactly one emitter: a point light, or one black emitting
   shape that is a sphere (normals outward, wholly on one side of the receivers' plane), a
   rectangle or planar triangles (inline, or a mesh file's); every other shape a diffuse planar receiver
   (rectangle, disk, triangles), all coplanar with one oriented normal. Receivers cannot
   see each other and the emitter reflects nothing, so the radiance is Le on the emitter's
   front, ρ/π·E(p) on a receiver's reflecting side with E the exact irradiance (sphere:
   πLe r² cos θ/d²; point: I cos θ/d²; polygon: Lambert's formula, clipped to the horizon),
   and 0 elsewhere. Nothing can block light from the emitter to a receiver point: the
   segment between them lies above the receivers' plane, and a convex or planar emitter
   does not shadow itself. Each pixel is the average over its square, by `pixel_quadrature`.
   Refused: disk lights (no closed form here), spheres across the horizon (partly hidden),
   cube lights (correct in principle, but each face's plane puts a kink line in the image).
4. Back-lit absorbing media. Every medium absorbs only (σs = 0) and every surface is a black
   emitter or a null boundary: nothing scatters, so a camera ray carries Le·e^{−τ} from the
   front of the emitter it reaches, with τ = Σ σt·ℓ over the lengths ℓ it runs in each medium
   (exact chords through spheres and boxes), and 0 elsewhere. Pixels by `pixel_quadrature`,
   keyed by the emitter and by the faces each chord enters and leaves by (ℓ has a kink where
   they change).
5. Rough sphere furnace. The camera inside a closed sphere (normals inward), the only shape,
   which emits Le and reflects with an isotropic roughconductor. By symmetry the radiance
   leaving the wall depends only on its angle θ to the normal, and solves a Fredholm equation
   in θ (sphere_furnace.py, docs/theory.md §14); a camera ray meets the wall at angle θ, with
   sin θ ≤ d/R for a camera d off the centre, and sees L(θ) per channel. Pixels by
   `pixel_quadrature`, keyed by the side of each kink of the BSDF in θ (none with Beckmann's
   exact G1, which the kernels use; Mitsuba's fit has one). Refused: anisotropic
   roughness (the field then depends on the wall's tangents), a conductor with κ = 0 and
   η < 1 (its Fresnel term kinks at a critical angle), and solves that do not converge.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import sphere_furnace
from .geometry import Primitive, cast, primitives
from .meshes import convex_enclosure, scene_meshes, world_triangles
from .microfacet import Microfacet, RoughConductor, conductor
from .scene import Scene, Shape


@dataclass(frozen=True)
class ImageTruth:
    mean: np.ndarray        # (H, W, 3) per-pixel truth
    error: np.ndarray       # (H, W, 3) bound/estimate of its absolute error
    source: str             # "closed form" or "quadrature"
    formula: str            # one line a person reads


def derive_image_truth(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    """The per-pixel truth of paths of at most max_depth segments (-1: unbounded), or None.
    Truncated, the enclosures' series stop: D segments carry Le Σ_{k<D} ρ^k (the point light,
    one segment later); one bounce needs two segments, and D = 1 sees only emitters (None)."""
    for recognise in (_uniform_enclosure, _point_in_sphere, _one_bounce, _absorbing_media, _rough_sphere_furnace):
        truth = recognise(scene, max_depth)
        if truth is not None:
            return truth
    return None


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in np.atleast_1d(v)) + "]"


def _constant(scene: Scene, value: np.ndarray, formula: str, error: np.ndarray | None = None) -> ImageTruth:
    shape = (scene.camera.height, scene.camera.width, 3)
    err = np.zeros(shape) if error is None else np.broadcast_to(error, shape).copy()
    return ImageTruth(np.broadcast_to(value, shape).copy(), err, "closed form", formula)


def colour_of(scene: Scene, radiance) -> tuple[np.ndarray, np.ndarray]:
    """The linear sRGB (3,) of a radiance written per channel, and its error: radiance(S) with S
    mapping a scene colour to its channels. RGB: the channels themselves, exactly. Spectral: the
    spectrum at quadrature nodes, integrated against the matching functions (spectral.rgb_of)."""
    if not scene.spectral:
        rgb = np.asarray(radiance(lambda c: np.array(c, dtype=np.float64)), dtype=np.float64)
        return rgb, np.zeros(3)
    from . import spectral as sp
    return sp.rgb_of(lambda nodes: radiance(lambda c: nodes(np.array(sp.as_spectrum(c).knots))))


def _describe(scene: Scene, c) -> str:
    """A scene colour for a formula: its triple, or where its spectrum came from."""
    return getattr(c, "source", None) or _fmt(c)


def _geometric_series(Le: np.ndarray, rho: np.ndarray, where: str, terms: int = -1) -> np.ndarray:
    """Le Σ_{k<terms} ρ^k: Le/(1 − ρ) for terms = -1 (infinitely many)."""
    if terms >= 0:
        return Le * np.where(rho < 1, (1 - rho ** terms) / np.where(rho < 1, 1 - rho, 1), terms)
    if np.any((rho >= 1) & (Le > 0)):
        raise ValueError(f"{where}: reflectance 1 in a channel that emits: the radiance is infinite "
                         "(Le/(1 − ρ) diverges); lower the reflectance below 1")
    return np.where(Le > 0, Le / np.where(rho < 1, 1 - rho, 1), 0.0)


# --- 1 and 2: closed forms -------------------------------------------------------------------

def _cube_corners(shape: Shape) -> np.ndarray:
    M = shape.matrix
    return np.array(list(itertools.product((-1.0, 1.0), repeat=3))) @ M[:3, :3].T + M[:3, 3]


def _body(shape: Shape, prims: list[Primitive]) -> tuple[np.ndarray, float]:
    """A closed convex shape as points and a radius: the shape is their convex hull, dilated."""
    return (prims[0].o[None], prims[0].radius) if shape.type == "sphere" else (_cube_corners(shape), 0.0)


def _reach(wall: Shape, wall_prims: list[Primitive], points: np.ndarray, radius: float) -> float:
    """How far the balls (points, radius) reach out of the closed convex wall; < 0 strictly inside."""
    if wall.type == "sphere":
        c, R = wall_prims[0].o, wall_prims[0].radius
        return float(np.max(np.linalg.norm(points - c, axis=1)) + radius - R)
    if wall.mesh is not None:
        out, c, _ = convex_enclosure(wall)
        return float(np.max(points @ out.T - c) + radius)
    centre = wall.matrix[:3, 3]
    out = np.array([p.n * np.sign(p.n @ (p.o - centre)) for p in wall_prims])
    return float(np.max(points @ out.T - np.einsum("ij,ij->i", out, [p.o for p in wall_prims])) + radius)


def _faces_inward(wall: Shape, wall_prims: list[Primitive]) -> bool:
    """Whether a closed convex wall reflects and emits inward (a mesh: closed and convex, else False)."""
    if wall.type == "sphere":
        return wall_prims[0].sign < 0
    if wall.mesh is not None:
        enclosure = convex_enclosure(wall)
        return enclosure is not None and enclosure[2]
    centre = wall.matrix[:3, 3]
    return all(p.n @ (centre - p.o) > 0 for p in wall_prims)


def _uniform_enclosure(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    if scene.point_lights or len(scene.area_lights) != 1:
        return None
    if scene.media and (max_depth >= 0 or any(max(m.sigma_a) > 0 for m in scene.media)):
        return None                 # absorption has no closed form; scattering counts towards the depth
    prims = primitives(scene)
    owned = [[p for p in prims if p.shape == i] for i in range(len(scene.shapes))]
    k = next(i for i, s in enumerate(scene.shapes) if s.radiance is not None)
    wall, eye = scene.shapes[k], np.array([scene.camera.origin])
    if (wall.type not in ("sphere", "cube") and wall.mesh is None) or wall.bsdf.type not in ("diffuse", "mirror") \
            or not _faces_inward(wall, owned[k]) or _reach(wall, owned[k], eye, 0.0) >= 0:
        return None
    for i, s in enumerate(scene.shapes):
        if i == k:
            continue
        # open dielectrics (sheets, meshes) are refused: a path may cross them once, and then
        # the η² factor of the crossing does not cancel
        if not s.bsdf.transmits or s.type not in ("sphere", "cube"):
            return None
        # the camera inside glass sees η²-scaled radiance; inside a null boundary, the field
        if _reach(wall, owned[k], *_body(s, owned[i])) >= 0 or \
                (s.bsdf.type == "dielectric" and _reach(s, owned[i], eye, 0.0) <= 0):
            return None
        if max_depth >= 0:
            return None             # segments through glass count towards the depth: no closed form
    L, err = colour_of(scene, lambda S: _geometric_series(S(wall.radiance), S(wall.bsdf.reflectance), wall.where,
                                                          max_depth))
    Le, rho = _describe(scene, wall.radiance), _describe(scene, wall.bsdf.reflectance)
    per = " per wavelength, in sRGB by ∫ · c̄(λ) dλ" if scene.spectral else ""
    if max_depth >= 0:
        return _constant(scene, L, f"Le(1 − ρ^D)/(1 − ρ){per}, D = {max_depth}: {_fmt(L)}", err)
    media = " (scattering media, σa = 0, change nothing)" if scene.media else ""
    return _constant(scene, L, f"Le/(1 − ρ){per} = {Le}/(1 − {rho}) = {_fmt(L)}{media}", err)


def _point_in_sphere(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    if len(scene.shapes) != 1 or len(scene.point_lights) != 1 or scene.area_lights or scene.shapes[0].type != "sphere":
        return None
    wall, (prim,), light = scene.shapes[0], primitives(scene), scene.point_lights[0]
    if wall.type != "sphere" or wall.bsdf.type != "diffuse" or prim.sign > 0:
        return None
    R = prim.radius
    if np.linalg.norm(np.subtract(light.position, prim.o)) > 1e-9 * R \
            or np.linalg.norm(np.subtract(scene.camera.origin, prim.o)) >= R:
        return None
    terms = max(max_depth - 1, 0) if max_depth >= 0 else -1
    L, err = colour_of(scene, lambda S: _geometric_series(S(wall.bsdf.reflectance) * S(light.intensity) / (math.pi * R * R),
                                                          S(wall.bsdf.reflectance), wall.where, terms))
    I, rho = _describe(scene, light.intensity), _describe(scene, wall.bsdf.reflectance)
    if max_depth >= 0:
        return _constant(scene, L, f"ρI/(πR²)·(1 − ρ^(D−1))/(1 − ρ), D = {max_depth}: {_fmt(L)}", err)
    return _constant(scene, L, f"ρI/(πR²(1 − ρ)) = {rho}·{I}/(π·{R:.6g}²·(1 − {rho})) = {_fmt(L)}", err)


# --- 3: one bounce ---------------------------------------------------------------------------

def clip_polygon(V: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of each convex polygon V (N, k, dim) clipped to where the signed distance s
    (N, k, linear along edges) is >= 0, as k + 1 segments from A to B (N, k + 1, dim); segments
    of clipped-away edges have zero length, the last one closes the polygon along the cut."""
    Vn, sn = np.roll(V, -1, axis=1), np.roll(s, -1, axis=1)
    inside, inside_next = s >= 0, sn >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(inside != inside_next, s / (s - sn), 0.0)
    X = V + w[..., None] * (Vn - V)
    A = np.where(inside[..., None], V, X)
    B = np.where(inside_next[..., None], Vn, X)
    leaves = (inside & ~inside_next)[..., None]
    enters = (~inside & inside_next)[..., None]
    out, back = (X * leaves).sum(1), (X * enters).sum(1)   # a convex polygon leaves and enters once
    return np.concatenate([A, out[:, None]], 1), np.concatenate([B, back[:, None]], 1)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _lambert(A: np.ndarray, B: np.ndarray, n: np.ndarray) -> np.ndarray:
    """½ |Σ θ_i n·ĝ_i| over the segments A -> B (N, m, 3) of polygons above the points' tangent
    planes, given relative to the points (normals n (N, 3))."""
    a, b = _unit(A), _unit(B)
    c = np.cross(a, b)
    sin = np.linalg.norm(c, axis=-1)
    theta = np.arctan2(sin, np.einsum("nkd,nkd->nk", a, b))
    return 0.5 * np.abs((theta * np.einsum("nkd,nd->nk", c, n) / np.where(sin > 0, sin, 1)).sum(1))


def polygon_irradiance(p: np.ndarray, n: np.ndarray, vertices: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Irradiance at points p (N, 3) with unit normals n (N, 3) from a convex planar polygon
    (vertices (k, 3) in order) of unit radiance emitting on its `normal` side, by Lambert's
    formula E = ½ Σ θ_i n·ĝ_i over the polygon's edges seen from p, after clipping it to the
    half-space above p's tangent plane."""
    V = vertices[None] - p[:, None]
    facing = (p - vertices[0]) @ normal > 0
    return np.where(facing, _lambert(*clip_polygon(V, np.einsum("nkd,nd->nk", V, n)), n), 0.0)


def sphere_irradiance(p: np.ndarray, n: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Irradiance from a sphere of unit radiance wholly above (or wholly below) each tangent plane."""
    w = centre - p
    d2 = np.einsum("ij,ij->i", w, w)
    return math.pi * radius ** 2 * np.maximum(np.einsum("ij,ij->i", w, n), 0) / d2 ** 1.5


def point_irradiance(p: np.ndarray, n: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Irradiance from a point light of unit intensity."""
    w = position - p
    d2 = np.einsum("ij,ij->i", w, w)
    return np.maximum(np.einsum("ij,ij->i", w, n), 0) / d2 ** 1.5


def _polygon(prim: Primitive) -> np.ndarray:
    if prim.kind == "triangle":
        return np.array([prim.o, prim.o + prim.e1, prim.o + prim.e2])
    return np.array([prim.o + a * prim.e1 + b * prim.e2 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


Shader = Callable[..., "np.ndarray | tuple[np.ndarray, np.ndarray]"]


def one_bounce_radiance(scene: Scene) -> Shader | None:
    """The radiance along camera rays of a one-bounce scene (recogniser 3), or None.

    Returns shade(x, y, values=True) over film positions (pixels) -> (key, rgb) (key alone if not
    values): key -1 where the radiance is 0 (nothing, a back side), else the index of the shape
    seen (the emitter's front, a receiver's reflecting side), for receivers also by the side of
    a planar emitter's plane p is on; the radiance is smooth wherever the key is constant."""
    shapes = scene.shapes
    if len(scene.area_lights) + len(scene.point_lights) != 1:
        return None
    prims = primitives(scene)
    receivers = [p for p in prims if shapes[p.shape].radiance is None]
    if any(s.radiance is None and (s.bsdf.type != "diffuse" or s.type not in ("rectangle", "disk", "triangles")
                                   or s.mesh is not None) for s in shapes):
        return None
    scale = max([1.0] + [float(np.abs(p.o).max() + np.linalg.norm(p.e1) + np.linalg.norm(p.e2) + p.radius)
                         for p in prims])
    if receivers:
        n0, o0 = receivers[0].n, receivers[0].o
        if any(np.abs(p.n - n0).max() > 1e-9 or abs(n0 @ (p.o - o0)) > 1e-9 * scale for p in receivers):
            return None

    emitter = -1
    sides = lambda p: 0  # noqa: E731
    if scene.point_lights:
        light = scene.point_lights[0]
        Le, position = light.intensity, np.array(light.position)
        irradiance = lambda p, n: point_irradiance(p, n, position)  # noqa: E731
    else:
        emitter = next(i for i, s in enumerate(shapes) if s.radiance is not None)
        s, own = shapes[emitter], [p for p in prims if p.shape == emitter]
        Le = s.radiance
        if not s.bsdf.black or s.type not in ("sphere", "rectangle", "triangles", "mesh"):
            return None
        if s.type == "sphere":
            c, r = own[0].o, own[0].radius
            # a sphere across the horizon is partly hidden: no closed form here
            if own[0].sign < 0 or (receivers and abs(n0 @ (c - o0)) < r):
                return None
            irradiance = lambda p, n: sphere_irradiance(p, n, c, r)  # noqa: E731
        else:
            # the emitter's polygons and their normals (a mesh's: its placed triangles, fronts by
            # their winding); a planar emitter cannot shadow itself
            if s.mesh is not None:
                polygons = list(world_triangles(s))
                normals = [np.cross(V[1] - V[0], V[2] - V[0]) for V in polygons]
                normals = [n / np.linalg.norm(n) * (-1 if s.flip_normals else 1) for n in normals]
            else:
                polygons, normals = [_polygon(p) for p in own], [p.n for p in own]
            m, V0 = normals[0], polygons[0][0]
            size = max(scale, float(np.abs(np.concatenate(polygons)).max()))
            if any(np.abs(n - m).max() > 1e-9 or np.abs((V - V0) @ m).max() > 1e-9 * size
                   for n, V in zip(normals, polygons)):
                return None
            # the receivers share one tangent plane, and the camera sees one side of it: clip once
            up = n0 * np.sign(n0 @ (np.array(scene.camera.origin) - o0)) if receivers else np.zeros(3)
            clipped = [clip_polygon((V - o0)[None], ((V - o0) @ up)[None]) for V in polygons]

            def irradiance(p, n):
                lit = (p - V0) @ m > 0
                return np.where(lit, sum(_lambert(A + (o0 - p)[:, None], B + (o0 - p)[:, None], n)
                                         for A, B in clipped), 0.0)

            # E has a kink where the receivers cross the emitter's plane: which side of it p is
            # on is part of the key, so the quadrature treats that line as a boundary
            sides = lambda p: ((p - V0) @ m > 0).astype(int)  # noqa: E731

    meshes = scene_meshes(scene)
    receives = np.array([s.radiance is None for s in shapes] + [False])
    two_sided = np.array([s.bsdf.two_sided for s in shapes] + [False])
    # the radiance leaving the emitter, and a receiver's per unit irradiance: ρ/π times the
    # emitter's colour (per wavelength, then in sRGB, for a spectral scene)
    glow = colour_of(scene, lambda S: S(Le))[0]
    bounce = np.array([colour_of(scene, lambda S, s=s: S(s.bsdf.reflectance) * S(Le))[0] for s in shapes]
                      + [np.zeros(3)]) / math.pi

    def shade(x, y, values=True):
        x, y = np.asarray(x, float), np.asarray(y, float)
        o, d = scene.camera.rays(x.ravel(), y.ravel())
        hit = cast(prims, np.ascontiguousarray(o), d, meshes)
        shape = hit.shape
        front = np.einsum("ij,ij->i", d, hit.n) < 0
        glows = (shape == emitter) & (emitter >= 0) & front
        reflects = receives[shape] & (front | two_sided[shape])
        key = np.where(glows | reflects, shape, -1)
        key[reflects] += (len(shapes) + 1) * sides(hit.p[reflects])
        key = key.reshape(x.shape)
        if not values:
            return key
        L = np.zeros((len(d), 3))
        L[glows] = glow
        n = np.where(front[:, None], hit.n, -hit.n)[reflects]
        L[reflects] = bounce[shape[reflects]] * irradiance(hit.p[reflects], n)[:, None]
        return key, L.reshape(x.shape + (3,))

    return shade


def _one_bounce(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    if max_depth == 1:
        return None
    shade = one_bounce_radiance(scene)
    if shade is None:
        return None
    mean, error = pixel_quadrature(shade, scene.camera.width, scene.camera.height)
    rel = float(np.max(error / np.maximum(np.abs(mean), 1e-300), initial=0, where=mean > 0))
    if scene.point_lights:
        what = "E = I cos θ/d² (point light)"
    elif scene.area_lights[0].type == "sphere":
        what = "E = πLe r² cos θ/d² (sphere light)"
    else:
        what = "E by Lambert's polygon formula, clipped to the horizon"
    return ImageTruth(mean, error, "quadrature",
                      f"Le on the emitter, ρ/π·E(p) on the receivers, {what}; adaptive pixel quadrature, "
                      f"relative error ≤ {rel:.1e}")


# --- 4: absorbing media ------------------------------------------------------------------------

def chord_interval(shape: Shape, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where rays o + t·d (N, 3) are inside a sphere or cube: (t_in, t_out, entry face, exit face),
    exactly (a cube by the slab test in its own frame, where to_world's affine map keeps t);
    t_in >= t_out where a ray misses. Faces 0..5 are (axis, sign) of the cube; a sphere's is 0."""
    M = shape.matrix
    n = len(d)
    with np.errstate(divide="ignore", invalid="ignore"):
        if shape.type == "sphere":
            A = M[:3, :3]
            c, r = A @ np.asarray(shape.center) + M[:3, 3], shape.radius * abs(np.linalg.det(A)) ** (1 / 3)
            oc = o - c
            a = np.einsum("ij,ij->i", d, d)
            b = np.einsum("ij,ij->i", oc, d) / a
            disc = b * b - (np.einsum("ij,ij->i", oc, oc) - r * r) / a
            root = np.sqrt(np.where(disc > 0, disc, np.nan))
            t0, t1 = -b - root, -b + root
            ok = disc > 0
            return np.where(ok, t0, np.inf), np.where(ok, t1, -np.inf), np.zeros(n, int), np.zeros(n, int)
        inv = np.linalg.inv(M[:3, :3])
        lo, ld = (o - M[:3, 3]) @ inv.T, d @ inv.T
        ta, tb = (-1 - lo) / ld, (1 - lo) / ld
        near, far = np.minimum(ta, tb), np.maximum(ta, tb)
        entry, exit_ = np.argmax(near, 1), np.argmin(far, 1)
        rows = np.arange(n)
        t0, t1 = near[rows, entry], far[rows, exit_]
        return t0, t1, 2 * entry + (ld[rows, entry] < 0), 2 * exit_ + (ld[rows, exit_] > 0)


def absorbing_radiance(scene: Scene) -> Shader | None:
    """The radiance along camera rays of a scene of black emitters and purely absorbing media
    (recogniser 4), as shade(x, y, values=True) -> (key, rgb) like one_bounce_radiance, or None."""
    if not scene.media or scene.point_lights or any(max(m.sigma_s) > 0 for m in scene.media):
        return None
    if any(s.bsdf.type != "null" and (s.radiance is None or not s.bsdf.black) or s.mesh is not None
           for s in scene.shapes):
        return None                         # (meshes are not among the chords' shapes)
    prims = primitives(scene)
    solid = [p for p in prims if scene.shapes[p.shape].bsdf.type != "null"]
    owner = np.array([p.shape for p in solid] + [-1])
    Le = np.array([s.radiance if s.radiance is not None else (0.0, 0.0, 0.0) for s in scene.shapes])
    vols = [s for s in scene.shapes if s.medium]
    outside = scene.medium.sigma_t if scene.medium else np.zeros(3)
    span = 7 * 7 * 4 + 1                    # chord codes: 0 none, else faces and clipping

    def shade(x, y, values=True):
        x, y = np.asarray(x, float), np.asarray(y, float)
        o, d = scene.camera.rays(x.ravel(), y.ravel())
        o = np.ascontiguousarray(o)
        hit = cast(solid, o, d)
        shape = owner[hit.prim]
        glows = (hit.prim >= 0) & (np.einsum("ij,ij->i", d, hit.n) < 0)
        key = np.where(glows, shape, -1)
        tau = np.zeros((len(d), 3))
        inside = np.zeros(len(d))
        for s in vols:
            t0, t1, f0, f1 = chord_interval(s, o, d)
            a, b = np.maximum(t0, 0.0), np.minimum(t1, hit.t)
            ell = np.where(b > a, b - a, 0.0)
            code = np.where(ell > 0, 1 + (f0 + 1) * (t0 > 0) + 7 * f1 + 49 * (hit.t < t1) + 98 * (t0 <= 0), 0)
            key = key * span + code
            tau += ell[:, None] * s.medium.sigma_t
            inside += ell
        key = key.reshape(x.shape)
        if not values:
            return key
        with np.errstate(invalid="ignore"):
            tau += np.where(np.isfinite(hit.t), hit.t - inside, 0.0)[:, None] * outside
        L = np.where(glows[:, None], Le[shape] * np.exp(-tau), 0.0)
        return key, L.reshape(x.shape + (3,))

    return shade


def _absorbing_media(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    # every path is one segment, from the camera to an emitter: any max_depth >= 1 sees it whole
    shade = absorbing_radiance(scene)
    if shade is None:
        return None
    mean, error = pixel_quadrature(shade, scene.camera.width, scene.camera.height)
    rel = float(np.max(error / np.maximum(np.abs(mean), 1e-300), initial=0, where=mean > 0))
    return ImageTruth(mean, error, "quadrature",
                      "Le·e^{−τ} on the emitters' fronts, τ = Σ σt·ℓ over exact chords through the media; "
                      f"adaptive pixel quadrature, relative error ≤ {rel:.1e}")


# --- 5: the rough sphere furnace --------------------------------------------------------------

def rough_furnace_radiance(scene: Scene, max_depth: int = -1) -> tuple[Shader, sphere_furnace.FurnaceSolution,
                                                                       Microfacet] | None:
    """The radiance along camera rays of a rough sphere furnace (recogniser 5) as
    shade(x, y, values=True) -> (key, rgb) like one_bounce_radiance, with the solution L(θ) and
    the wall's microfacet model; None if the scene is not one."""
    if scene.point_lights or scene.media or scene.spectral or len(scene.shapes) != 1 or max_depth == 0 \
            or scene.shapes[0].type != "sphere":
        return None
    wall, (prim,) = scene.shapes[0], primitives(scene)
    b = wall.bsdf
    if wall.type != "sphere" or wall.radiance is None or b.type != "roughconductor" or prim.sign > 0:
        return None
    centre, R = prim.o, prim.radius
    d = float(np.linalg.norm(np.subtract(scene.camera.origin, centre)))
    if d >= R or b.alpha_u != b.alpha_v or any(k == 0 and 0 < e < 1 for e, k in zip(b.eta, b.k)):
        return None
    # Beckmann's G1 exact, as the kernels have it (kernels/transport/microfacet.h), not Mitsuba's fit
    model = Microfacet(b.distribution, b.alpha_u, b.alpha_v, beckmann_g1="exact")
    # the scene model keeps roughconductor's specular_reflectance in `reflectance`
    f = RoughConductor(model, conductor(b.eta, b.k, b.reflectance)).eval
    try:
        sol = sphere_furnace.solve(f, np.asarray(wall.radiance, dtype=np.float64), width=model.alpha_u,
                                   kinks=model.kinks, upto=math.asin(d / R), terms=max_depth)
    except sphere_furnace.NotConverged:
        return None
    kinks = np.array(model.kinks)

    def shade(x, y, values=True):
        x, y = np.asarray(x, float), np.asarray(y, float)
        o, v = scene.camera.rays(x.ravel(), y.ravel())
        oc = o - centre
        b_ = np.einsum("ij,ij->i", oc, v)
        t = -b_ + np.sqrt(b_ * b_ - (np.einsum("ij,ij->i", oc, oc) - R * R))
        theta = np.arccos(np.clip((b_ + t) / R, -1.0, 1.0))       # cos θ = v·(p − centre)/R
        key = np.searchsorted(kinks, theta).reshape(x.shape)
        if not values:
            return key
        return key, sol(theta).reshape(x.shape + (3,))

    return shade, sol, model


def _rough_sphere_furnace(scene: Scene, max_depth: int = -1) -> ImageTruth | None:
    found = rough_furnace_radiance(scene, max_depth)
    if found is None:
        return None
    shade, sol, model = found
    mean, error = pixel_quadrature(shade, scene.camera.width, scene.camera.height)
    error = error + sol.error
    rel = float(np.max(error / np.maximum(np.abs(mean), 1e-300), initial=0, where=mean > 0))
    depth = f", paths of at most {max_depth} segments" if max_depth >= 0 else ""
    return ImageTruth(mean, error, "quadrature",
                      f"sphere furnace: L(θ) = Le + ∫ k(θ, θ') L(θ') dθ' by Nyström on {len(sol.theta)} nodes "
                      f"({model.distribution}, α = {model.alpha_u:.6g}, separable Smith G{depth}), L(0) = {_fmt(sol(0.0))}; "
                      f"adaptive pixel quadrature, relative error ≤ {rel:.1e}")


# --- the pixel quadrature --------------------------------------------------------------------

_CORNERS = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
_g2 = np.array([0.5 - 0.5 / math.sqrt(3), 0.5 + 0.5 / math.sqrt(3)])
_g3 = np.array([0.5 - 0.5 * math.sqrt(0.6), 0.5, 0.5 + 0.5 * math.sqrt(0.6)])
_W2 = np.full(4, 0.25)
_W3 = np.outer([5, 8, 5], [5, 8, 5]).ravel() / 324
_NODES = np.concatenate([_CORNERS, np.array(list(itertools.product(_g2, _g2))),
                         np.array(list(itertools.product(_g3, _g3)))])   # 4 corners, 2x2 and 3x3 Gauss
_NEIGHBOURS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]


def pixel_quadrature(shade: Shader, width: int, height: int, start_depth: int = 1, line_depth: int = 6,
                     max_depth: int = 12, rtol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel averages (H, W, 3) of a piecewise smooth radiance, and estimates of their error.

    Each pixel starts as 4^start_depth cells. A cell whose 17 samples (corners, 2x2 and 3x3
    Gauss points) all see the same key is smooth: it takes the 3x3 rule, with the difference
    from the 2x2 rule as its error, and is split while that exceeds rtol. Cells that see more
    than one key, and (below line_depth) their neighbours, since a silhouette can dip into a
    cell between its samples, are split down to line_depth. There a cell cut by one boundary is
    split along the chord between the boundary's crossings of its sides (found by bisection),
    and the area between chord and boundary is added by Simpson's rule on offsets measured
    (by bisection) at 1/4, 1/2, 3/4 of the chord, its error the difference from the rule on
    the middle offset alone; where that exceeds rtol of the cell's area times its values (a
    corner), and in cells cut otherwise (where boundaries meet), the cell splits on to
    max_depth, where it takes what it has, or the 3x3 rule with its area times the jump as the
    error."""
    s = 2 ** start_depth
    iy, ix = np.divmod(np.arange(width * height * s * s), width * s)
    total, error = np.zeros((height * width, 3)), np.zeros((height * width, 3))
    depth = start_depth
    while len(ix):
        h = 0.5 ** depth
        pixel = (iy >> depth) * width + (ix >> depth)
        keys, vals = shade((ix[:, None] + _NODES[:, 0]) * h, (iy[:, None] + _NODES[:, 1]) * h)
        q3 = h * h * np.einsum("k,nkc->nc", _W3, vals[:, 8:])
        gap = np.abs(q3 - h * h * np.einsum("k,nkc->nc", _W2, vals[:, 4:8]))
        mixed = ~(keys == keys[:, :1]).all(1)
        suspect = mixed | (_next_to(ix, iy, mixed, width << depth) if depth < line_depth else False)
        smooth = ~suspect & ((gap <= rtol * np.abs(q3)).all(1) | (depth >= max_depth))
        np.add.at(total, pixel[smooth], q3[smooth])
        np.add.at(error, pixel[smooth], gap[smooth])
        refine = ~smooth
        if depth >= line_depth:
            cut = np.flatnonzero(mixed & _one_boundary(keys))
            q, e, ok = _split_along_chord(shade, ix[cut], iy[cut], h, keys[cut], vals[cut], rtol)
            take = ok | (depth >= max_depth)
            cut, q, e = cut[take], q[take], e[take]
            np.add.at(total, pixel[cut], q)
            np.add.at(error, pixel[cut], e)
            stuck = mixed & (depth >= max_depth)
            stuck[cut] = False
            np.add.at(total, pixel[stuck], q3[stuck])
            np.add.at(error, pixel[stuck], h * h * (vals[stuck].max(1) - vals[stuck].min(1)))
            refine[cut] = refine[stuck] = False
        ix = (2 * ix[refine, None] + [0, 1, 0, 1]).ravel()
        iy = (2 * iy[refine, None] + [0, 0, 1, 1]).ravel()
        depth += 1
    return total.reshape(height, width, 3), error.reshape(height, width, 3)


def _next_to(ix: np.ndarray, iy: np.ndarray, flag: np.ndarray, stride: int) -> np.ndarray:
    ids = iy * stride + ix
    flagged = ids[flag]
    return np.isin(ids[:, None] + np.array([dy * stride + dx for dx, dy in _NEIGHBOURS]), flagged).any(1)


def _one_boundary(keys: np.ndarray) -> np.ndarray:
    """Cells whose corners form two runs of two keys, and whose other samples see only those."""
    c = keys[:, :4]
    in_a = c == c[:, :1]
    b = c[np.arange(len(c)), np.argmax(~in_a, 1)]
    two_runs = (in_a != np.roll(in_a, -1, 1)).sum(1) == 2
    return two_runs & ((keys == c[:, :1]) | (keys == b[:, None])).all(1)


def _boundary(shade: Shader, P0: np.ndarray, P1: np.ndarray, key0: np.ndarray, steps: int = 32) -> np.ndarray:
    """Points on segments P0 -> P1 (N, 2) where the key changes from key0, by bisection."""
    lo, hi = np.zeros(len(P0)), np.ones(len(P0))
    for _ in range(steps):
        mid = (lo + hi) / 2
        X = P0 + mid[:, None] * (P1 - P0)
        same = shade(X[:, 0], X[:, 1], values=False) == key0
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return P0 + ((lo + hi) / 2)[:, None] * (P1 - P0)


def _area_centroid(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cross = A[..., 0] * B[..., 1] - A[..., 1] * B[..., 0]
    area = cross.sum(1) / 2
    moment = ((A + B) * cross[..., None]).sum(1) / 6
    return np.abs(area), moment / np.where(area != 0, area, np.inf)[:, None]


def _split_along_chord(shade: Shader, ix, iy, h, keys, vals, rtol):
    """Integrals and errors of cells (ix, iy)·h cut by one boundary between key a (corner 0's)
    and key b, and whether the boundary was gentle enough for them to stand."""
    n = len(ix)
    rows = np.arange(n)
    origin = np.stack([ix, iy], 1) * h
    square = np.broadcast_to(_CORNERS * h, (n, 4, 2))
    a = keys[:, 0]
    in_a = keys[:, :4] == a[:, None]
    leave = np.argmax(in_a & ~np.roll(in_a, -1, 1), 1)          # the side from an a corner to a b one
    enter = np.argmax(~in_a & np.roll(in_a, -1, 1), 1)
    twice = np.concatenate([origin, origin])
    start = twice + np.concatenate([square[rows, leave], square[rows, (enter + 1) % 4]])
    end = twice + np.concatenate([square[rows, (leave + 1) % 4], square[rows, enter]])
    PQ = _boundary(shade, start, end, np.concatenate([a, a])) - twice
    P, Q = PQ[:n], PQ[n:]
    v = Q - P
    side = v[:, None, 0] * (square[..., 1] - P[:, None, 1]) - v[:, None, 1] * (square[..., 0] - P[:, None, 0])
    sigma = np.where((np.where(in_a, side, -side)).sum(1) >= 0, 1.0, -1.0)
    area_a, centre_a = _area_centroid(*clip_polygon(square, sigma[:, None] * side))
    area_b, centre_b = _area_centroid(*clip_polygon(square, -sigma[:, None] * side))
    X = origin[:, None] + np.stack([centre_a, centre_b], 1)
    _, f = shade(X[..., 0], X[..., 1])
    jump = f[:, 0] - f[:, 1]
    # the boundary's offsets from the chord at 1/4, 1/2, 3/4 of it, along the normal toward b:
    # the area between them is Simpson's rule on 4 intervals, its error the difference from 2
    length = np.linalg.norm(v, axis=1)
    u = -sigma[:, None] * np.stack([-v[:, 1], v[:, 0]], 1) / np.where(length > 0, length, 1)[:, None]
    M = np.concatenate([origin + P + t * v for t in (0.25, 0.5, 0.75)])
    reach = np.tile((length / 2)[:, None] * u, (3, 1))
    a3 = np.tile(a, 3)
    ends = shade(*np.concatenate([M - reach, M + reach]).T, values=False)
    bracketed = ((ends[:3 * n] == a3) & (ends[3 * n:] != a3)).reshape(3, n).all(0) & (length > 0)
    offset = np.einsum("ij,ij->i", _boundary(shade, M - reach, M + reach, a3) - M, np.tile(u, (3, 1))).reshape(3, n)
    fine = length / 12 * (4 * offset[0] + 2 * offset[1] + 4 * offset[2])
    coarse = 2 / 3 * offset[1] * length
    bulge = np.where(bracketed, fine, 0.0)[:, None] * jump
    q = area_a[:, None] * f[:, 0] + area_b[:, None] * f[:, 1] + bulge
    # the jump is taken at the centroids, not along the boundary: its variation over the cell
    # times the bulge bounds what that costs; each part's one-point rule is held to rtol
    on_a = (keys == a[:, None])[..., None]
    b_value = vals[rows, np.argmax(~in_a, 1)][:, None]
    spread = np.ptp(np.where(on_a, vals, vals[:, :1]), 1) + np.ptp(np.where(on_a, b_value, vals), 1)
    shape_error = np.abs(fine - coarse)[:, None] * np.abs(jump)
    e = np.where(bracketed[:, None], shape_error, h * h * np.abs(jump)) \
        + np.abs(np.where(bracketed, fine, 0.0))[:, None] * spread + rtol * np.abs(q)
    # a boundary that is no gentle curve here (a silhouette's corner) is split further
    ok = bracketed & (shape_error <= rtol * h * h * np.maximum(np.abs(f[:, 0]), np.abs(f[:, 1]))).all(1)
    return q, e, ok
