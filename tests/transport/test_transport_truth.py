"""Image truths of transport scenes: the closed forms on their built-in scenes, the one-bounce
pixel quadrature against independent integrations, and the scenes that must be refused."""
import math
import time
import tomllib

import numpy as np
import pytest
from scipy.integrate import dblquad, quad
from scipy.optimize import brentq

from harness.transport.geometry import primitives
from harness.transport.scene_files import builtin_scenes, parse_scene, resolve_scene
from harness.transport.truth import (derive_image_truth, one_bounce_radiance, polygon_irradiance,
                                     sphere_irradiance)

CAMERA = """
[camera]
origin = [0, -6, 4]
target = [0, 0, 0.5]
up = [0, 0, 1]
fov = 40
width = 8
height = 8
"""
PLANE = """
[[shape]]
type = "rectangle"
to_world = [{ scale = 4 }]
bsdf = { type = "diffuse", reflectance = [0.7, 0.5, 0.3] }
"""


def scene(text, name="test"):
    return parse_scene(tomllib.loads(text), "test.toml", name)


def assert_constant(truth, value):
    assert truth.source == "closed form"
    assert np.allclose(truth.mean, np.broadcast_to(value, truth.mean.shape), rtol=1e-14, atol=0)
    assert not truth.error.any()


@pytest.mark.parametrize("name", ["furnace", "mirror-furnace", "glass-furnace"])
def test_enclosure_is_le_over_one_minus_rho(name):
    s = resolve_scene(name)
    wall = s.shapes[0]
    truth = derive_image_truth(s)
    assert truth.mean.shape == (s.camera.height, s.camera.width, 3)
    assert_constant(truth, np.array(wall.radiance) / (1 - np.array(wall.bsdf.reflectance)))
    assert "Le/(1 − ρ)" in truth.formula


def test_furnace_numbers():
    assert_constant(derive_image_truth(resolve_scene("furnace")), [5, 2, 1.25])


def test_point_in_sphere():
    s = resolve_scene("point-in-sphere")
    rho, I, R = np.array(s.shapes[0].bsdf.reflectance), np.array(s.point_lights[0].intensity), s.shapes[0].radius
    assert_constant(derive_image_truth(s), rho * I / (math.pi * R ** 2 * (1 - rho)))


def test_cube_enclosure_with_glass_inside():
    s = scene(CAMERA.replace("[0, -6, 4]", "[0.2, 0.1, 0.3]") + """
[[shape]]
type = "cube"
flip_normals = true
to_world = [{ rotate = { axis = [1, 1, 0], angle = 30 } }, { scale = [2, 3, 1.5] }]
bsdf = { type = "diffuse", reflectance = [0.5, 0.25, 0] }
emitter = { type = "area", radiance = [1, 2, 3] }
[[shape]]
type = "sphere"
center = [-0.5, 0.5, -0.5]
radius = 0.3
bsdf = { type = "dielectric" }
""")
    assert_constant(derive_image_truth(s), [2, 8 / 3, 3])


def furnace_with(**changes):
    text = (builtin_scenes()["glass-furnace"]).read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    return scene(text)


def test_enclosure_refusals():
    with pytest.raises(ValueError, match="infinite"):
        derive_image_truth(furnace_with(**{"reflectance = [0.6, 0.6, 0.6]": "reflectance = [0.6, 1, 0.6]"}))
    # glass poking through the wall, the camera inside the glass, a diffuse ball, normals outward
    assert derive_image_truth(furnace_with(**{"radius = 0.5": "center = [0, 0, 2]\nradius = 1.2"})) is None
    assert derive_image_truth(furnace_with(**{"radius = 0.5": "center = [0, 0, 1.5]\nradius = 1.2"})) is not None
    assert derive_image_truth(furnace_with(**{"radius = 0.5": "radius = 1.6"})) is None
    assert derive_image_truth(furnace_with(**{'{ type = "dielectric", ior = 1.5 }': '{ type = "diffuse" }'})) is None
    assert derive_image_truth(furnace_with(**{"flip_normals = true": "flip_normals = false"})) is None


def test_zero_channel_with_unit_reflectance_is_dark_not_infinite():
    s = furnace_with(**{"reflectance = [0.6, 0.6, 0.6]": "reflectance = [0.6, 0.6, 1]",
                        "radiance = [0.5, 1, 1.5]": "radiance = [0.5, 1, 0]"})
    assert_constant(derive_image_truth(s), [1.25, 2.5, 0])


CORNELL = CAMERA + """
[[shape]]
type = "rectangle"
bsdf = { type = "diffuse", reflectance = 0.7 }
[[shape]]
type = "rectangle"
to_world = [{ translate = [0, 1, 1] }, { rotate = { axis = [1, 0, 0], angle = 90 } }]
[[shape]]
type = "rectangle"
to_world = [{ translate = [-1, 0, 1] }, { rotate = { axis = [0, 1, 0], angle = 90 } }]
bsdf = { type = "diffuse", reflectance = [0.6, 0.1, 0.1] }
[[shape]]
type = "rectangle"
to_world = [{ translate = [0, 0, 1.99] }, { rotate = { axis = [1, 0, 0], angle = 180 } }, { scale = 0.3 }]
bsdf = { type = "diffuse", reflectance = 0 }
emitter = { type = "area", radiance = 10 }
[[shape]]
type = "cube"
to_world = [{ translate = [0.3, 0.2, 0.3] }, { scale = 0.3 }]
"""


def test_scenes_without_closed_form():
    for name in ("glass", "mirror") + (("cornell-box",) if "cornell-box" in builtin_scenes() else ()):
        assert derive_image_truth(resolve_scene(name)) is None, name
    assert derive_image_truth(scene(CORNELL)) is None


def test_sphere_across_the_horizon_is_refused():
    text = builtin_scenes()["sphere-over-plane"].read_text()
    assert "center = [0.5, 0, 1.5]" in text
    assert derive_image_truth(scene(text.replace("center = [0.5, 0, 1.5]", "center = [0.5, 0, 0.3]"))) is None
    # and so are a disk light and a light that reflects
    disk = PLANE + '[[shape]]\ntype = "disk"\nto_world = [{ translate = [0, 0, 1] }]\n' \
                   'bsdf = { type = "diffuse", reflectance = 0 }\nemitter = { type = "area", radiance = 1 }\n'
    assert one_bounce_radiance(scene(CAMERA + disk)) is None
    assert one_bounce_radiance(scene(CAMERA + disk.replace("reflectance = 0 }", "reflectance = 0.2 }"))) is None


# --- the irradiance formulas against direct integration --------------------------------------

def frame(n):
    t = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    t /= np.linalg.norm(t)
    return t, np.cross(n, t)


@pytest.mark.parametrize("p", [(0.5, 0, 0), (2.0, 1.0, 0), (-1.5, -2.0, 0)])
def test_sphere_irradiance_against_its_solid_angle(p):
    c, r, n, p = np.array([0.5, 0, 1.5]), 0.5, np.array([0, 0, 1.0]), np.array(p)
    w = (c - p) / np.linalg.norm(c - p)
    t1, t2 = frame(w)
    cone = math.asin(r / np.linalg.norm(c - p))

    def cos_theta(a, phi):
        return n @ (math.cos(a) * w + math.sin(a) * (math.cos(phi) * t1 + math.sin(phi) * t2)) * math.sin(a)
    ref = dblquad(cos_theta, 0, 2 * math.pi, 0, cone, epsabs=1e-13, epsrel=1e-12)[0]
    assert sphere_irradiance(p[None], n[None], c, r)[0] == pytest.approx(ref, rel=1e-10)


def polygon_reference(p, n, o, e1, e2, triangle=False):
    """∫ max(cos θ, 0) cos θ' / r² dA over o + u e1 + v e2, the horizon cut exactly."""
    g = np.cross(e1, e2)

    def f(v, u):
        x = o + u * e1 + v * e2 - p
        d2 = x @ x
        return max(n @ x, 0) * abs(g @ x) / d2 ** 2
    alpha, beta, gamma = n @ (o - p), n @ e1, n @ e2       # height above the horizon: α + βu + γv

    def v_lo(u):
        lo = 0.0 if triangle else -1.0
        return max(lo, -(alpha + beta * u) / gamma) if gamma > 0 else lo

    def v_hi(u):
        hi = 1 - u if triangle else 1.0
        return min(hi, -(alpha + beta * u) / gamma) if gamma < 0 else hi
    u0 = 0.0 if triangle else -1.0
    return dblquad(lambda v, u: f(v, u) if v_hi(u) > v_lo(u) else 0.0, u0, 1, v_lo,
                   lambda u: max(v_hi(u), v_lo(u)), epsabs=1e-12, epsrel=1e-11)[0]


@pytest.mark.parametrize("p", [(0.0, 0.0, 0.0), (1.0, -0.5, 0.0), (-0.7, 0.4, 0.0)])
def test_lambert_polygon_formula_on_a_tilted_rectangle_across_the_horizon(p):
    p, n = np.array(p), np.array([0, 0, 1.0])
    c, angle = np.array([0.3, 0.8, 0.2]), math.radians(50)
    e1 = np.array([0.6, 0.1, 0.0])
    e2 = 0.5 * np.array([0, math.cos(angle), math.sin(angle)])    # dips 0.18 below z = 0
    V = np.array([c - e1 - e2, c + e1 - e2, c + e1 + e2, c - e1 + e2])
    normal = np.cross(e1, e2) / np.linalg.norm(np.cross(e1, e2))
    if normal @ (p - c) < 0:
        normal = -normal
    assert (V @ n).min() < 0 < (V @ n).max()
    E = polygon_irradiance(p[None], n[None], V, normal)[0]
    assert E == pytest.approx(polygon_reference(p, n, c, e1, e2), rel=1e-9)
    assert E > 0.01
    # its back does not emit
    assert polygon_irradiance(p[None], n[None], V, -normal)[0] == 0


def test_lambert_polygon_formula_on_a_triangle():
    p, n = np.array([0.2, -0.3, 0.0]), np.array([0, 0, 1.0])
    o, e1, e2 = np.array([-0.5, 0.2, 0.9]), np.array([1.0, 0.3, 0.4]), np.array([0.2, 0.9, -0.3])
    normal = np.cross(e1, e2) / np.linalg.norm(np.cross(e1, e2))
    normal *= np.sign(normal @ (p - o))
    E = polygon_irradiance(p[None], n[None], np.array([o, o + e1, o + e2]), normal)[0]
    assert E == pytest.approx(polygon_reference(p, n, o, e1, e2, triangle=True), rel=1e-9)


# --- sphere over plane: the pixel quadrature against independent integrations ----------------

@pytest.fixture(scope="module")
def sphere_over_plane():
    s = resolve_scene("sphere-over-plane")
    start = time.perf_counter()
    truth = derive_image_truth(s)
    return s, truth, time.perf_counter() - start


def test_sphere_over_plane_quadrature_is_fast_and_tight(sphere_over_plane):
    s, truth, seconds = sphere_over_plane
    assert truth.source == "quadrature" and truth.mean.shape == (48, 48, 3)
    assert seconds < 10
    lit = truth.mean > 0
    assert (truth.error[lit] / truth.mean[lit]).max() < 1e-5
    assert truth.mean.max() == pytest.approx(4)              # pixels wholly on the light see Le


def row_reference(s, boundary, j, i):
    """∫∫ over pixel (i, j) of the radiance's red channel, each row split where `boundary`
    changes sign (found by brentq, not by the quadrature's bisection on hits)."""
    shade = one_bounce_radiance(s)
    g, w = np.polynomial.legendre.leggauss(30)

    def roots(f, a, b):
        xs = np.linspace(a, b, 17)
        fs = [f(x) for x in xs]
        return [brentq(f, xs[k], xs[k + 1], xtol=1e-15) for k in range(16) if fs[k] * fs[k + 1] < 0]

    def row(y):
        cuts = np.array([i] + roots(lambda x: boundary(x, y), i, i + 1) + [i + 1])
        a, b = cuts[:-1, None], cuts[1:, None]
        x = (a + b) / 2 + (b - a) / 2 * g
        _, L = shade(x.ravel(), np.full(x.size, y))
        return (L.reshape(x.shape + (3,)) * w[:, None] * ((b - a) / 2)[..., None]).sum((0, 1))

    knees = sorted(roots(lambda y: boundary(i, y), j, j + 1) + roots(lambda y: boundary(i + 1, y), j, j + 1))
    return sum(quad(lambda y: row(y)[0], lo, hi, epsabs=1e-12, epsrel=1e-11, limit=200)[0]
               for lo, hi in zip([j] + knees, knees + [j + 1]))


def ray(s, x, y):
    o, d = s.camera.rays(np.array([x]), np.array([y]))
    return o[0], d[0]


def silhouette(s):
    light = primitives(s)[1]

    def f(x, y):                   # > 0 where the ray through (x, y) meets the light
        o, d = ray(s, x, y)
        oc = o - light.o
        return (oc @ d) ** 2 - (oc @ oc - light.radius ** 2)
    return f


def far_border(s):
    def f(x, y):                   # > 0 where the ray meets z = 0 beyond the plane's far edge y = 4
        o, d = ray(s, x, y)
        return o[1] - o[2] / d[2] * d[1] - 4
    return f


@pytest.mark.parametrize("j, i, boundary", [(30, 10, None), (16, 33, silhouette), (18, 24, silhouette),
                                            (9, 30, silhouette), (14, 5, far_border)])
def test_sphere_over_plane_pixels(sphere_over_plane, j, i, boundary):
    s, truth, _ = sphere_over_plane
    if boundary is None:           # wholly on the plane: smooth
        shade = one_bounce_radiance(s)
        ref = dblquad(lambda y, x: shade(np.array([x]), np.array([y]))[1][0, 0], i, i + 1, j, j + 1,
                      epsabs=1e-13, epsrel=1e-11)[0]
    else:
        ref = row_reference(s, boundary(s), j, i)
    assert 0 < ref < 4
    got, err = truth.mean[j, i, 0], truth.error[j, i, 0]
    assert abs(got - ref) <= 1e-7 * ref, (got, ref)
    assert abs(got - ref) <= err + 1e-13, (got - ref, err)


def test_rectangle_light_and_point_light_one_bounce():
    rect = """
[[shape]]
type = "rectangle"
to_world = [{ translate = [0.5, 0, 0.6] }, { rotate = { axis = [1, 0, 0], angle = 120 } }, { scale = 0.8 }]
bsdf = { type = "diffuse", reflectance = 0 }
emitter = { type = "area", radiance = [4, 4, 4] }
"""
    point = '[[emitter]]\ntype = "point"\nposition = [0.3, 0.2, 1]\nintensity = [5, 5, 5]\n'
    for light in (rect, point):
        s = scene(CAMERA + PLANE + light)
        truth = derive_image_truth(s)
        assert truth.source == "quadrature"
        shade = one_bounce_radiance(s)
        j, i = 7, 1                # wholly on the plane, on one side of the light's plane
        keys = shade(np.array([i, i + 1, i, i + 1.0]), np.array([j, j, j + 1, j + 1.0]), values=False)
        assert keys.min() == keys.max() >= 0
        ref = dblquad(lambda y, x: shade(np.array([x]), np.array([y]))[1][0, 0], i, i + 1, j, j + 1,
                      epsabs=1e-13, epsrel=1e-11)[0]
        assert truth.mean[j, i, 0] == pytest.approx(ref, rel=1e-7)
        lit = truth.mean > 0
        assert (truth.error[lit] / truth.mean[lit]).max() < 1e-4


# --- media ----------------------------------------------------------------------------------

def test_scattering_medium_leaves_the_furnace_unchanged():
    assert_constant(derive_image_truth(resolve_scene("medium-furnace")), [5, 2, 1.25])
    text = builtin_scenes()["medium-furnace"].read_text()
    assert "sigma_a = 0\n" in text
    # absorption has no closed form; a truncated path count scatterings as depth
    assert derive_image_truth(scene(text.replace("sigma_a = 0\n", "sigma_a = 0.01\n"))) is None
    assert derive_image_truth(resolve_scene("medium-furnace"), max_depth=4) is None


def test_glass_and_null_balls_of_scattering_medium_in_the_furnace():
    ball = 'medium = { sigma_a = 0, sigma_s = [2, 1, 0.5], phase = { hg = -0.3 } }\n'
    glass = furnace_with(**{"radius = 0.5": "radius = 0.5\n" + ball})
    assert_constant(derive_image_truth(glass), np.array([0.5, 1, 1.5]) / 0.4)
    null = furnace_with(**{'{ type = "dielectric", ior = 1.5 }': '{ type = "null" }', "radius = 0.5": "radius = 0.5\n" + ball})
    assert_constant(derive_image_truth(null), np.array([0.5, 1, 1.5]) / 0.4)
    assert derive_image_truth(furnace_with(**{"radius = 0.5": "radius = 0.5\n" + ball.replace("sigma_a = 0", "sigma_a = 1")})) is None


def _inside_cube(shape, x):
    M = shape.matrix
    return np.abs((x - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T).max(-1) - 1        # < 0 inside, convex


def _inside_sphere(shape, x):
    M = shape.matrix
    return np.linalg.norm((x - M[:3, 3]) @ np.linalg.inv(M[:3, :3]).T - shape.center, axis=-1) - shape.radius


def _chords_by_search(inside, shape, o, d, tmax=20.0):
    """Lengths of rays in a convex shape without ray-shape algebra: the deepest point by ternary
    search of the convex `inside` along each ray, then each crossing by bisection."""
    f = lambda t: inside(shape, o + t[:, None] * d)  # noqa: E731
    a, b = np.zeros(len(d)), np.full(len(d), tmax)
    for _ in range(200):
        m1, m2 = a + (b - a) / 3, b - (b - a) / 3
        lower = f(m1) < f(m2)
        a, b = np.where(lower, a, m1), np.where(lower, m2, b)
    deep = (a + b) / 2
    hit = f(deep) < 0

    def cross(lo, hi, rising):
        for _ in range(100):
            mid = (lo + hi) / 2
            out = f(mid) > 0
            lo, hi = np.where(out != rising, mid, lo), np.where(out != rising, hi, mid)
        return (lo + hi) / 2
    t_in = np.where(f(np.zeros(len(d))) < 0, 0.0, cross(np.zeros(len(d)), deep, rising=False))
    t_out = cross(deep, np.full(len(d), tmax), rising=True)
    return np.where(hit, t_out - t_in, 0.0)


@pytest.mark.parametrize("kind", ["cube", "sphere"])
def test_chords_are_exact(kind):
    from harness.transport.truth import chord_interval
    s = scene(CAMERA + f"""
[[shape]]
type = "{kind}"
to_world = [{{ translate = [0.2, -0.1, 0.4] }}, {{ rotate = {{ axis = [1, 2, 0], angle = 40 }} }}, {{ scale = {'[0.7, 1.1, 0.4]' if kind == 'cube' else '0.9'} }}]
bsdf = {{ type = "null" }}
medium = {{ sigma_a = 1 }}
[[shape]]
type = "rectangle"
to_world = [{{ translate = [0, 0, -3] }}, {{ scale = 9 }}]
bsdf = {{ type = "diffuse", reflectance = 0 }}
emitter = {{ type = "area", radiance = 1 }}
""")
    rng = np.random.default_rng(5)
    o = np.where(rng.random((4000, 1)) < 0.2, [0.2, -0.1, 0.4], [0, -6, 4]) + rng.normal(0, 0.3, (4000, 3))
    d = np.array([0.2, -0.1, 0.4]) - o + rng.normal(0, 0.8, (4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t0, t1, _, _ = chord_interval(s.shapes[0], o, d)
    exact = np.where(t1 > np.maximum(t0, 0), t1 - np.maximum(t0, 0), 0)
    searched = _chords_by_search(_inside_cube if kind == "cube" else _inside_sphere, s.shapes[0], o, d)
    assert (exact > 0).mean() > 0.5 and (exact > 0).mean() < 0.95          # hits, misses, and from inside
    assert np.abs(exact - searched).max() < 1e-9


def _slab_radiance(s, x, y):
    """Le·e^{−σt ℓ} through the slab, from the chord by search and the light's plane z = 2 by hand."""
    o, d = s.camera.rays(x, y)
    o = np.ascontiguousarray(o)
    slab, light = s.shapes
    t = (2 - o[:, 2]) / d[:, 2]
    p = o + t[:, None] * d
    on = (np.abs(p[:, 0]) <= 1.6) & (np.abs(p[:, 1]) <= 1.6) & (d[:, 2] > 0)
    ell = _chords_by_search(_inside_cube, slab, o, d, tmax=6.0)
    return np.where(on[:, None], np.array(light.radiance) * np.exp(-ell[:, None] * slab.medium.sigma_t), 0.0)


@pytest.fixture(scope="module")
def slab():
    s = resolve_scene("absorbing-slab")
    return s, derive_image_truth(s)


def test_absorbing_slab_truth_is_le_exp_minus_tau(slab):
    s, truth = slab
    assert truth.source == "quadrature" and "e^{−τ}" in truth.formula
    assert truth.mean.shape == (32, 32, 3) and (truth.error <= 1e-5 * truth.mean + 1e-12).all()
    # contrast: optical depths of order 1 across the slab, and pixels beside it that see Le
    assert truth.mean[..., 2].min() < 0.2 * 2 and truth.mean.max() == pytest.approx(2, rel=1e-9)
    # three rows by Monte Carlo with chords found by search: every pixel within its noise
    rng = np.random.default_rng(11)
    n = 1024
    for j in (5, 16, 27):
        x = np.arange(32)[:, None] + rng.random((32, n))
        L = _slab_radiance(s, x.ravel(), j + rng.random(32 * n)).reshape(32, n, 3)
        sem = L.std(axis=1, ddof=1) / math.sqrt(n)
        z = (L.mean(axis=1) - truth.mean[j]) / np.where(sem > 0, sem, np.inf)
        assert np.abs(z).max() < 4.5 and (z[sem > 0] ** 2).mean() < 2, (j, z)
        assert np.all((sem > 0) | (np.abs(L.mean(axis=1) - truth.mean[j]) < 1e-12))


def test_absorbing_slab_pixel_by_dblquad(slab):
    from harness.transport.truth import absorbing_radiance
    s, truth = slab
    key = absorbing_radiance(s)
    g = np.linspace(0, 1, 9)
    smooth = [(j, i) for j in range(8, 24, 3) for i in range(8, 24, 3)
              if len(np.unique(key(i + g[:, None] + 0 * g, j + g[None, :] + 0 * g[:, None], values=False))) == 1]
    assert smooth
    j, i = smooth[len(smooth) // 2]
    f = lambda y, x: _slab_radiance(s, np.array([x]), np.array([y]))[0, 2]  # noqa: E731
    ref = dblquad(f, i, i + 1, j, j + 1, epsabs=1e-10, epsrel=1e-9)[0]
    assert 0.05 < ref < 2 and truth.mean[j, i, 2] == pytest.approx(ref, rel=1e-7)


def test_absorbing_media_refusals():
    text = builtin_scenes()["absorbing-slab"].read_text()
    assert "sigma_s = 0 }" in text
    assert derive_image_truth(scene(text.replace("sigma_s = 0 }", "sigma_s = 0.1 }"))) is None     # scatters
    assert derive_image_truth(scene(text.replace("reflectance = 0 }", "reflectance = 0.5 }"))) is None  # reflects
