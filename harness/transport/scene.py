"""The scene model: immutable Scene objects (camera, shapes with their BSDFs, emitters and media,
point lights, an optional spectral table), read from TOML by scene_files.py, and what a scene
allows (its features, the methods that can render it).

Conventions are Mitsuba 3's, so that a scene means the same in both: BSDFs and area
emitters are one-sided (emission and reflection on the normal's side only, unless the
BSDF says two_sided = true; dielectrics have two sides by nature), RGB is linear, a
shape without a BSDF is diffuse with reflectance 0.5, `to_world` lists compose left to
right like T().translate().rotate().scale(), and the film's column grows along
cross(target - origin, up) while its row grows against up.

Media follow Mitsuba's too: a homogeneous medium (sigma_a and sigma_s, or sigma_t and albedo,
per RGB channel; phase "isotropic" or { hg = g } with g > 0 forward) is the interior of a
closed shape (sphere or cube) whose BSDF is `null` (an index-matched boundary) or a dielectric,
or a top-level [medium] fills the space outside them (the camera's medium, as a sensor's)."""
from __future__ import annotations

import difflib
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import CaseError
from .geometry import cast, contains, point_on, primitives
from .meshes import scene_meshes

if TYPE_CHECKING:
    from .mesh_files import MeshData
from .spectral import Spectrum

# refractive indices by name: Mitsuba 3's table (src/render/ior.h), for `ior = "bk7"` in TOML or XML
IORS = {"vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277, "carbon dioxide": 1.00045,
        "water": 1.3330, "acetone": 1.36, "ethanol": 1.361, "carbon tetrachloride": 1.461,
        "glycerol": 1.4729, "benzene": 1.501, "silicone oil": 1.52045, "bromine": 1.661,
        "water ice": 1.31, "fused quartz": 1.458, "pyrex": 1.470, "acrylic glass": 1.49,
        "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544, "amber": 1.55, "pet": 1.5750,
        "diamond": 2.419}

SHAPES = ("rectangle", "disk", "cube", "sphere", "triangles", "mesh")
BSDFS = ("diffuse", "mirror", "dielectric", "null", "roughconductor", "roughdielectric")
ROUGH = {"roughconductor": "rough_conductor", "roughdielectric": "rough_dielectric"}   # microfacet BSDFs, and
                                                                                      # their kernels' features
PHASES = ("isotropic", "hg")
METHODS = ("path", "path_nee", "light", "bdpt")
MIS = ("none", "balance", "power")


@dataclass(frozen=True)
class Spectral:
    """A spectral scene's [spectral] table: how the kernel samples wavelengths, and the
    colour-science method that upsamples RGB values given in the scene."""
    wavelengths: str = "hero"                   # a key of spectral.WAVELENGTHS
    upsampling: str = "Jakob 2019"


Colour = tuple[float, float, float] | Spectrum   # a Spectrum iterates over its knots: max() and min() work on both


@dataclass(frozen=True)
class Bsdf:
    type: str                                   # diffuse | mirror | dielectric | null | roughconductor | roughdielectric
    reflectance: Colour = (0.5, 0.5, 0.5)       # roughconductor: Mitsuba's specular_reflectance
    two_sided: bool = False
    ior: float = 1.5                            # dielectric: interior index (Cauchy's A); roughdielectric: int_ior
    ext_ior: float = 1.0                        # and exterior
    cauchy_b: float = 0.0                       # spectral scenes: ior(λ) = ior + cauchy_b/λ², λ in nm
    distribution: str = "beckmann"              # microfacet BSDFs, Mitsuba's names and defaults
    alpha_u: float = 0.1
    alpha_v: float = 0.1
    eta: tuple[float, float, float] = (0.0, 0.0, 0.0)   # roughconductor: complex index eta + i k per
    k: tuple[float, float, float] = (1.0, 1.0, 1.0)     # channel; (0, 1): the perfect conductor, F = 1

    @property
    def black(self) -> bool:
        return self.type not in ("dielectric", "null", "roughdielectric") and max(self.reflectance) == 0.0

    @property
    def transmits(self) -> bool:
        return self.type in ("dielectric", "null")

    @property
    def delta(self) -> bool:
        return self.type in ("mirror", "dielectric")


@dataclass(frozen=True)
class Medium:
    """Homogeneous, per RGB channel (1/length); g the Henyey–Greenstein asymmetry, 0 isotropic."""
    sigma_a: tuple[float, float, float]
    sigma_s: tuple[float, float, float]
    g: float = 0.0
    phase: str = "isotropic"                    # or "hg"

    @property
    def sigma_t(self) -> np.ndarray:
        return np.add(self.sigma_a, self.sigma_s)

    @property
    def albedo(self) -> np.ndarray:
        t = self.sigma_t
        return np.divide(self.sigma_s, t, out=np.zeros(3), where=t > 0)


@dataclass(frozen=True)
class Shape:
    type: str
    where: str                                  # "file.toml: shape #2 (rectangle)"
    to_world: tuple[tuple[float, ...], ...]     # 4x4, row-major, applied to points
    bsdf: Bsdf
    radiance: Colour | None = None              # area emitter, on the normal's side
    flip_normals: bool = False
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)   # sphere, before to_world
    radius: float = 1.0
    vertices: tuple[tuple[float, float, float], ...] = ()  # triangles
    indices: tuple[tuple[int, int, int], ...] = ()
    medium: Medium | None = None                # interior (sphere, cube with a null or dielectric BSDF)
    mesh: MeshData | None = None                # mesh (and triangles beyond INLINE_BVH): its triangles, before
                                                # to_world, which go through the BVH

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.to_world, dtype=np.float64)


@dataclass(frozen=True)
class PointLight:
    where: str
    position: tuple[float, float, float]
    intensity: Colour


@dataclass(frozen=True)
class Camera:
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float                                  # degrees, across the smaller image axis
    width: int
    height: int

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors: the film's column grows along right, its row
        against up."""
        f = np.subtract(self.target, self.origin, dtype=np.float64)
        f /= np.linalg.norm(f)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        return r, np.cross(r, f), f

    def half_extent(self) -> tuple[float, float]:
        """Half width and half height of the film at unit distance."""
        t = math.tan(math.radians(self.fov) / 2)
        s = min(self.width, self.height)
        return t * self.width / s, t * self.height / s

    def rays(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions through film positions x in [0, width), y in [0, height) (pixels)."""
        r, u, f = self.frame()
        hx, hy = self.half_extent()
        cx = (2 * np.asarray(x) / self.width - 1) * hx
        cy = (1 - 2 * np.asarray(y) / self.height) * hy
        d = cx[..., None] * r + cy[..., None] * u + f
        return np.broadcast_to(np.asarray(self.origin, float), d.shape), d / np.linalg.norm(d, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path | None
    camera: Camera
    shapes: tuple[Shape, ...]
    point_lights: tuple[PointLight, ...] = ()
    description: str = ""
    text_hash: str = ""                         # of the file's bytes: keys truths and caches
    where: str = ""
    medium: Medium | None = None                # fills the space outside the shapes' media
    spectral: Spectral | None = None            # None: RGB

    @property
    def media(self) -> tuple[Medium, ...]:
        """Every medium: the scene's first, then the shapes' in order (indices of medium_at)."""
        return ((self.medium,) if self.medium else ()) + tuple(s.medium for s in self.shapes if s.medium)

    def medium_at(self, point) -> int:
        """The index into media of the medium at a point outside every surface, -1 for none:
        inside a transmitting closed shape its interior (none for plain glass), else the scene's."""
        k = len(self.media)
        for s in reversed(self.shapes):
            if s.medium:
                k -= 1
            if s.bsdf.transmits and s.type in ("sphere", "cube") and contains(s, point):
                return k if s.medium else -1
        return 0 if self.medium else -1

    def boundary_media(self) -> list[tuple[int, int]]:
        """Per shape, the media (interior, exterior) as Mitsuba puts them: interior against the
        normal, exterior on its side; an opaque shape has the medium it sits in on both sides."""
        out, k = [], 1 if self.medium else 0
        outside = 0 if self.medium else -1
        for s in self.shapes:
            if s.medium:
                out.append((k, outside))
                k += 1
            elif s.bsdf.type == "dielectric":
                out.append((outside, -1) if s.flip_normals else (-1, outside))
            else:
                m = self.medium_at(point_on(s))
                out.append((m, m))
        return out

    @property
    def area_lights(self) -> tuple[Shape, ...]:
        return tuple(s for s in self.shapes if s.radiance is not None)

    def features(self) -> tuple[str, ...]:
        """What the kernel must simulate for this scene, and nothing else."""
        f = set()
        for s in self.shapes:
            f.add("mesh" if s.mesh is not None else {"rectangle": "rectangle", "cube": "rectangle", "disk": "disk",
                                                     "sphere": "sphere", "triangles": "triangle"}[s.type])
            f.add(ROUGH.get(s.bsdf.type, s.bsdf.type))
            if s.bsdf.two_sided:
                f.add("two_sided")
            if s.radiance is not None:
                f.add("sphere_light" if s.type == "sphere" else "area_light")
                if s.mesh is not None:
                    f.add("mesh_light")
        if self.point_lights:
            f.add("point_light")
        if self.media:
            f.add("medium")
        if any(m.phase == "hg" for m in self.media):
            f.add("hg")
        if self.spectral:
            f.add("spectral")
        if any(s.bsdf.cauchy_b for s in self.shapes):
            f.add("dispersion")
        return tuple(sorted(f))

    def methods(self) -> tuple[str, ...]:
        """The methods whose estimate is not identically zero where light is, nor missing light
        the camera gets: `path` finds emitters only by hitting them, so it cannot see point
        lights; `light` reaches the camera only from non-delta vertices, and with finite variance
        only from medium vertices that keep away from it."""
        return tuple(m for m in METHODS if not (m == "path" and not self.area_lights)
                     and not (m == "light" and (self.delta_seen() or self.camera_scatters())))

    def camera_scatters(self) -> bool:
        """Whether the camera sits in a medium that scatters. Light tracing connects every medium
        vertex to the pinhole with a weight ∝ 1/d²: vertices within d of it carry a share ∝ d of a
        pixel's mean and ∝ 1/d of its second moment, so the pixels' variance is infinite and no
        error bar (nor a z test) holds. A clear bubble (a null sphere of σ = 0) around it is enough."""
        m = self.medium_at(self.camera.origin)
        return m >= 0 and max(self.media[m].sigma_s) > 0

    def delta_seen(self) -> tuple[str, ...]:
        """The delta-BSDF shapes the camera sees directly (light tracing cannot render them)."""
        if not any(s.bsdf.delta for s in self.shapes):
            return ()                                 # no need to cast (a mesh of millions costs seconds)
        return tuple(sorted({self.shapes[i].where.split(": ")[-1] for i in seen_by_camera(self)
                             if self.shapes[i].bsdf.delta}))

    def check_method(self, method: str, where: str) -> None:
        if method not in METHODS:
            hint = difflib.get_close_matches(str(method), METHODS, n=1)
            raise CaseError(where, f"unknown method {method!r}",
                            f"did you mean {hint[0]!r}?" if hint else f"use one of {', '.join(METHODS)}")
        if method == "path" and not self.area_lights:
            raise CaseError(where, f"method {method!r} cannot see the lights of scene {self.name!r} (only point "
                            "lights: BSDF sampling never hits them, so it estimates zero)",
                            "use method = \"path_nee\", or give the scene an area emitter")
        if method == "light" and self.delta_seen():
            raise CaseError(where, f"method 'light' cannot render scene {self.name!r}: the camera sees "
                            f"the delta surface(s) {', '.join(self.delta_seen())} directly, and light paths "
                            "reach the camera only through non-delta vertices (Veach's t = 1)",
                            "use method = \"path_nee\" or \"bdpt\" (or move the camera)")
        if method == "light" and self.camera_scatters():
            raise CaseError(where, f"method 'light' cannot render scene {self.name!r} with finite variance: the "
                            "camera sits in a scattering medium, and the camera connections of medium vertices "
                            "a distance d from it weigh 1/d² (the pixels' variance diverges as the nearest "
                            "vertex's 1/d)", "use method = \"path_nee\", or put the camera in a clear bubble "
                            "(a null sphere with medium = { sigma_a = 0, sigma_s = 0 })")


@functools.lru_cache(maxsize=64)
def seen_by_camera(scene: Scene, per_side: int = 4) -> frozenset[int]:
    """Indices of the shapes the camera sees directly, by rays through a per_side² grid in
    every pixel (a shape thinner than a grid step can be missed)."""
    cam = scene.camera
    g = (np.arange(per_side) + 0.5) / per_side
    x = (np.arange(cam.width)[:, None] + g).ravel()
    y = (np.arange(cam.height)[:, None] + g).ravel()
    X, Y = np.meshgrid(x, y)
    o, d = cam.rays(X.ravel(), Y.ravel())
    hit = cast(primitives(scene), np.ascontiguousarray(o), d, scene_meshes(scene))
    return frozenset(int(i) for i in np.unique(hit.shape) if i >= 0)
