"""The rough sphere furnace's truth: the NumPy microfacet model (harness/transport/microfacet.py)
against closed forms and Mitsuba 3, the Nyström solver (sphere_furnace.py) against the
Lambertian closed form and THEORY §14's numbers, and the scene truth (truth.py, recogniser 5)."""
import math
import tomllib

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

from harness.transport import sphere_furnace as sf
from harness.transport.microfacet import (Microfacet, RoughConductor, RoughDielectric, conductor,
                                          conductor_fresnel, constant_fresnel, dielectric_fresnel)
from harness.transport.scene_files import parse_scene
from harness.transport.truth import derive_image_truth, rough_furnace_radiance
from tests.helpers import MITSUBA_OPTIONAL

COPPER = dict(eta=(0.2, 0.92, 1.1), k=(3.9, 2.45, 2.14))


def direction(theta, phi):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def lambertian(rho):
    return lambda wi, wo: np.where((wi[..., 2:3] > 0) & (wo[..., 2:3] > 0), rho / math.pi * wo[..., 2:3], 0.0)


def theory_bsdf(masking="separable"):
    """THEORY §14's example: GGX, α = 0.3, constant F = 0.8."""
    return RoughConductor(Microfacet("ggx", 0.3, 0.3, masking=masking), constant_fresnel(0.8))


# --- the microfacet model --------------------------------------------------------------------

@pytest.mark.parametrize("dist, au, av", [("ggx", 0.3, 0.3), ("beckmann", 0.3, 0.3), ("ggx", 0.1, 0.5),
                                          ("beckmann", 0.05, 0.05)])
def test_distribution_projects_to_one(dist, au, av):
    md = Microfacet(dist, au, av)
    # over tan θm = s with s = α·tan(πt/2): the peak's scale taken out
    a = math.sqrt(au * av)

    def integrand(t, phi):
        s = a * math.tan(math.pi / 2 * t)
        th = math.atan(s)
        m = direction(th, phi)[None]
        jac = a * math.pi / 2 / math.cos(math.pi / 2 * t) ** 2 / (1 + s * s)   # dθ/dt
        return float(md.D(m)[0]) * math.cos(th) * math.sin(th) * jac
    total, _ = dblquad(integrand, 0, 2 * math.pi, 0, 1, epsabs=1e-11, epsrel=1e-10)
    assert total == pytest.approx(1.0, abs=1e-8)


def test_smith_terms_follow_their_formulas():
    v = direction(1.1, 0.4)[None]
    up = np.array([[0.0, 0.0, 1.0]])
    ggx = Microfacet("ggx", 0.3, 0.3)
    tan2 = math.tan(1.1) ** 2
    lam = (-1 + math.sqrt(1 + 0.09 * tan2)) / 2
    assert ggx.G1(v, up)[0] == pytest.approx(1 / (1 + lam), rel=1e-14)
    assert ggx.G(v, v, up)[0] == pytest.approx(1 / (1 + lam) ** 2, rel=1e-14)
    hc = Microfacet("ggx", 0.3, 0.3, masking="height-correlated")
    assert hc.G(v, v, up)[0] == pytest.approx(1 / (1 + 2 * lam), rel=1e-14)
    assert ggx.G1(v, -up)[0] == 0.0                                   # a facet seen from behind
    assert ggx.G1(up, up)[0] == 1.0
    # Mitsuba's Beckmann fit against the exact Λ: within its stated 0.35 %, and 1 past a = 1.6
    th = np.linspace(0.01, 1.55, 400)
    w = np.stack([np.sin(th), 0 * th, np.cos(th)], -1)
    fit = Microfacet("beckmann", 0.3, 0.3).G1(w, up)
    exact = Microfacet("beckmann", 0.3, 0.3, beckmann_g1="exact").G1(w, up)
    assert np.max(np.abs(fit / exact - 1)) < 0.0035
    kink = Microfacet("beckmann", 0.3, 0.3).kinks[0]
    assert np.all(fit[th < kink] == 1.0) and np.all(fit[th > kink] != 1.0)   # (it rises to 1.00006 past it)


def test_fresnel_terms():
    c = np.linspace(0, 1, 101)
    # the real-arithmetic conductor term against the complex amplitudes
    n = np.array(COPPER["eta"]) + 1j * np.array(COPPER["k"])
    root = np.sqrt(n * n - (1 - c[:, None] ** 2))
    rs = (c[:, None] - root) / (c[:, None] + root)
    rp = (n * n * c[:, None] - root) / (n * n * c[:, None] + root)
    assert np.allclose(conductor_fresnel(c, **COPPER), (abs(rs) ** 2 + abs(rp) ** 2) / 2, rtol=1e-12, atol=0)
    eta, k = np.array(COPPER["eta"]), np.array(COPPER["k"])
    assert np.allclose(conductor_fresnel(1.0, **COPPER), ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2))
    assert np.all(conductor()(c) == 1.0)                              # Mitsuba's default: F = 1
    F, cos_t, _, _ = dielectric_fresnel(np.array([1.0, -1.0, -0.3]), 1.5)
    assert F[:2] == pytest.approx([0.04, 0.04]) and F[2] == 1.0       # total internal reflection
    assert cos_t[0] == pytest.approx(-1.0) and cos_t[1] == pytest.approx(1.0)


def test_eval_agrees_with_mitsuba():
    mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    mi.set_variant("scalar_rgb")
    rng = np.random.default_rng(5)
    wi, wo = rng.normal(size=(2, 300, 3))
    wi, wo = wi / np.linalg.norm(wi, axis=1, keepdims=True), wo / np.linalg.norm(wo, axis=1, keepdims=True)
    wi[:, 2] = np.abs(wi[:, 2])
    wo[:150, 2] = np.abs(wo[:150, 2])                                 # half reflection, half transmission
    ctx = mi.BSDFContext()
    for dist, alpha in (("ggx", 0.3), ("beckmann", 0.1)):
        md = Microfacet(dist, alpha, alpha)
        ours = [RoughConductor(md, conductor(**COPPER)).eval(wi, wo), RoughDielectric(md, 1.5).eval(wi, wo)]
        theirs = [mi.load_dict({"type": "roughconductor", "distribution": dist, "alpha": alpha,
                                "eta": {"type": "rgb", "value": list(COPPER["eta"])},
                                "k": {"type": "rgb", "value": list(COPPER["k"])}}),
                  mi.load_dict({"type": "roughdielectric", "distribution": dist, "alpha": alpha,
                                "int_ior": 1.5, "ext_ior": 1.0})]
        for o, b in zip(ours, theirs):
            for j in range(len(wi)):
                si = mi.SurfaceInteraction3f()
                si.wi, si.sh_frame = mi.Vector3f(*wi[j]), mi.Frame3f(mi.Normal3f(0, 0, 1))
                ref = np.array(b.eval(ctx, si, mi.Vector3f(*wo[j])))[:o.shape[1]]
                assert np.allclose(o[j], ref, rtol=2e-5, atol=1e-6), (dist, j)


# --- the solver --------------------------------------------------------------------------------

@pytest.mark.parametrize("dist, alpha", [("ggx", 0.05), ("ggx", 0.3), ("beckmann", 0.02), ("beckmann", 0.3)])
def test_azimuthal_rule_against_adaptive_quadrature(dist, alpha):
    b = RoughConductor(Microfacet(dist, alpha, alpha), conductor(COPPER["eta"][:1], COPPER["k"][:1]))
    for th, tp in ((0.1, 0.1), (0.7, 0.72), (1.3, 1.3), (1.5, 1.2), (0.4, 1.0), (1.55, 1.553)):
        g = lambda p: b.eval(direction(th, 0)[None], direction(tp, p)[None])[0, 0]
        # adaptive, with breakpoints toward the peak at Δφ = π
        ref = 2 * math.sin(tp) * quad(g, 0, math.pi, points=[math.pi - 1e-3, math.pi - 1e-2, math.pi - 0.1],
                                      epsabs=1e-15, epsrel=1e-13, limit=500)[0]
        assert sf.kernel(b.eval, th, tp, alpha)[0] == pytest.approx(ref, rel=1e-9, abs=1e-13), (th, tp)


def test_lambertian_gives_the_closed_form():
    rho, Le = np.array([0.8, 0.5, 0.2]), np.array([1.0, 2.0, 3.0])
    sol = sf.solve(lambertian(rho), Le)
    theta = np.array([0.0, 0.3, 1.0, 1.5])
    assert np.allclose(sol(theta), Le / (1 - rho), rtol=1e-12)
    assert sol.spectral_radius == pytest.approx(0.8, rel=1e-9)
    # truncated: Le Σ_{k<D} ρ^k
    assert np.allclose(sf.solve(lambertian(rho), Le, terms=3)(theta), Le * (1 + rho + rho ** 2), rtol=1e-12)
    assert np.allclose(sf.albedo(lambertian(rho), theta), rho, rtol=1e-12)
    # one Le for every channel of f
    assert np.allclose(sf.solve(lambertian(rho), 1.0)(theta), 1 / (1 - rho), rtol=1e-12)


def test_the_reciprocal_shortcut_changes_nothing():
    b = RoughConductor(Microfacet("beckmann", 0.3, 0.3), conductor(**COPPER))
    t, _ = sf._gauss(8)
    theta = np.concatenate([t * 0.8, 0.8 + t * 0.77])
    full = sf._operator(b.eval, theta, 0.3, reciprocal=False)
    assert np.allclose(sf._operator(b.eval, theta, 0.3, reciprocal=True), full, rtol=1e-13, atol=0)


def test_theory_example():
    """GGX α = 0.3, separable G, F = 0.8, Le = 1: L(0) = 3.18635 (THEORY §14, to its 6 digits),
    the albedo at normal incidence 0.877 F; the height-correlated G is 0.5–1 % brighter."""
    sol = sf.solve(theory_bsdf().eval, [1.0], width=0.3, upto=0.0)
    L0 = float(sol(0.0)[0])
    assert sol.error[0] < 1e-9
    assert abs(L0 - 3.18635) <= 0.5e-5 + sol.error[0]
    assert float(sf.albedo(theory_bsdf().eval, 0.0, width=0.3)[0]) / 0.8 == pytest.approx(0.877, abs=5e-4)
    hc = sf.solve(theory_bsdf("height-correlated").eval, [1.0], width=0.3, upto=0.0)
    assert hc.error[0] < 1e-7
    assert 1.005 < float(hc(0.0)[0]) / L0 < 1.01


def test_error_estimate_bounds_the_error_of_a_finer_solve():
    """The reported error against a finer solve, over the range asked for."""
    md = Microfacet("beckmann", 0.3, 0.3)
    b = RoughConductor(md, conductor(**COPPER))
    sol = sf.solve(b.eval, np.ones(3), width=0.3, kinks=md.kinks, upto=0.8)
    # panels half as wide, and cut at an angle where f is smooth (which changes nothing but them)
    fine = sf.solve(b.eval, np.ones(3), width=0.15, kinks=md.kinks + (0.7,), upto=0.8)
    theta = np.linspace(0, 0.8, 50)
    assert np.all(np.abs(sol(theta) - fine(theta)) <= sol.error + fine.error + 1e-13)
    assert np.all(sol.error < 1e-8)


@pytest.mark.slow
def test_a_narrow_lobe_converges():
    """α = 0.05: the panels follow the lobe, and the azimuthal rule its peak."""
    b = RoughConductor(Microfacet("ggx", 0.05, 0.05), conductor(**COPPER))
    sol = sf.solve(b.eval, np.ones(3), width=0.05, upto=0.5)
    assert np.all(sol.error < 1e-8)
    # T is positive, so 1/(1 − min ρ) ≤ L ≤ 1/(1 − max ρ) over the albedos ρ(θ)
    rho = sf.albedo(b.eval, np.linspace(0, 1.5, 31), width=0.05)
    assert np.all(1 / (1 - rho.min(0)) <= sol(0.0)) and np.all(sol(0.0) <= 1 / (1 - rho.max(0)))


def test_an_operator_that_loses_no_light_is_refused():
    with pytest.raises(sf.NotConverged, match="spectral radius"):
        sf.solve(lambertian(1.01), [1.0])


# --- the scene truth ---------------------------------------------------------------------------

def furnace_scene(origin=(0, 0, 0), bsdf='type = "roughconductor", distribution = "ggx", alpha = 0.3',
                  extra="", radius=1.0, width=8):
    return parse_scene(tomllib.loads(f"""
[camera]
origin = {list(origin)}
target = [{origin[0]}, {origin[1] + 0.3}, {origin[2] + 1}]
up = [0, 1, 0]
fov = 70
width = {width}
height = {width}

[[shape]]
type = "sphere"
radius = {radius}
flip_normals = true
bsdf = {{ {bsdf} }}
emitter = {{ type = "area", radiance = [1, 2, 3] }}
{extra}
"""), "test.toml", "test")


def test_camera_at_the_centre_sees_l_of_zero_everywhere():
    s = furnace_scene(bsdf='type = "roughconductor", distribution = "ggx", alpha = 0.3, '
                           'eta = [0.2, 0.92, 1.1], k = [3.9, 2.45, 2.14]')
    t = derive_image_truth(s)
    f = RoughConductor(Microfacet("ggx", 0.3, 0.3), conductor(**COPPER)).eval
    L0 = sf.solve(f, [1.0, 2.0, 3.0], width=0.3, upto=0.0)(0.0)
    assert np.allclose(t.mean, L0, rtol=1e-10)
    assert np.all(t.error < 1e-8 * t.mean)
    assert "sphere furnace" in t.formula
    # F = 1 (Mitsuba's default conductor) times specular_reflectance, and the truncated series
    s = furnace_scene(bsdf='type = "roughconductor", distribution = "ggx", alpha = 0.3, '
                           'specular_reflectance = 0.8')
    assert np.allclose(derive_image_truth(s).mean, 3.18634789 * np.array([1, 2, 3]), rtol=1e-8)
    assert np.allclose(derive_image_truth(s, 1).mean, [1, 2, 3], rtol=1e-12)


@pytest.mark.parametrize("dist, origin", [("ggx", (0.3, -0.4, 0.2)), ("beckmann", (0.0, -0.93, 0.0))])
def test_pixels_average_l_of_theta_over_their_footprint(dist, origin):
    """Off the centre, the Beckmann camera near the wall (θ up to 68°)."""
    s = furnace_scene(origin, f'type = "roughconductor", distribution = "{dist}", alpha = 0.3, '
                              'eta = [0.2, 0.92, 1.1], k = [3.9, 2.45, 2.14]', radius=1.0, width=6)
    t = derive_image_truth(s)
    shade, sol, model = rough_furnace_radiance(s)
    g = (np.arange(256) + 0.5) / 256
    for px, py in ((0, 0), (3, 2), (5, 5)):
        X, Y = np.meshgrid(px + g, py + g)
        keys, L = shade(X, Y)
        brute = L.reshape(-1, 3).mean(0)                               # midpoint rule, error ~ 1e-6
        assert np.allclose(t.mean[py, px], brute, rtol=2e-5), (px, py)
    spread = t.mean.max((0, 1)) / t.mean.min((0, 1))
    assert np.all(spread > 1.001)                                      # L(θ) varies across the image
    # Beckmann's G1 is the exact one, as in the kernels (Mitsuba's fit would kink at 64°)
    exact = dist == "ggx" or model.beckmann_g1 == "exact"
    assert exact and not model.kinks


def test_scenes_that_are_not_rough_furnaces_are_refused():
    aniso = 'type = "roughconductor", distribution = "ggx", alpha_u = 0.1, alpha_v = 0.3'
    assert derive_image_truth(furnace_scene(bsdf=aniso)) is None
    other = '[[shape]]\ntype = "sphere"\nradius = 0.1\ncenter = [0, 0, 0.5]\nbsdf = { type = "diffuse" }'
    assert derive_image_truth(furnace_scene(extra=other)) is None
    dielectric_like = 'type = "roughconductor", alpha = 0.3, eta = [0.5, 0.5, 0.5], k = [0, 0, 0]'
    assert derive_image_truth(furnace_scene(bsdf=dielectric_like)) is None
    # the diffuse furnace keeps its closed form; the solver gives it back
    diffuse = furnace_scene((0.2, 0.1, 0), 'type = "diffuse", reflectance = [0.8, 0.5, 0.2]')
    t = derive_image_truth(diffuse)
    assert t.source == "closed form"
    L = sf.solve(lambertian(np.array([0.8, 0.5, 0.2])), [1.0, 2.0, 3.0])(0.4)
    assert np.allclose(t.mean, L, rtol=1e-12)
