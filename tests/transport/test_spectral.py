"""Spectral rendering: the colour science is colour-science's (derived, not typed in), spectral
scene files are validated, truths integrate the spectra the kernel sees, and hero wavelength
sampling agrees with single wavelengths while removing most of their colour noise."""
import tomllib

import colour          # colour-science: a hard dependency, so absent this fails rather than skips
import numpy as np
import pytest

from harness.core.errors import CaseError
from harness.transport import spectral as sp
from harness.images.stats import compare_renders, compare_to_truth
from harness.transport.launch import render_sums
from harness.transport.scene_files import parse_scene, resolve_scene
from harness.transport.source import TransportSpec, kernel_spec
from harness.transport.truth import derive_image_truth


def test_white_points_and_matching_functions_come_from_colour_science():
    # D65 scaled to Y = 1 is sRGB white; an equal-energy radiance of 1 has Y = 1
    assert np.allclose(sp.scaled_illuminant("D65", 1.0).rgb, 1.0, atol=3e-4)
    flat = sp.Spectrum((1.0,) * sp.KNOTS, "E")
    xyz = np.linalg.solve(sp.xyz_to_srgb(), flat.rgb)
    assert xyz[1] == pytest.approx(1.0, rel=1e-12)
    # the kernel's table is colour-science's CIE 1931 2° functions through its sRGB matrix
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    assert np.allclose(sp.cmfs()[::10], cmfs.values[::10])
    M = colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB
    assert np.allclose(sp.rgb_matching() * sp.y_integral(), sp.cmfs() @ np.asarray(M).T)


@pytest.mark.parametrize("method", ["Jakob 2019", "Mallett 2019", "Otsu 2018"])
def test_upsampled_reflectances_reproduce_their_rgb_under_d65(method):
    rgb = np.array([0.63, 0.3, 0.08])
    refl = sp.upsample_reflectance(rgb, method)
    white = sp.illuminant("D65")
    seen = sp.rgb_of(lambda S: S(np.array(refl.knots)) * S(white))[0]
    assert np.allclose(seen, rgb, atol=2e-3), seen
    assert max(sp.upsample_reflectance([0, 0, 0], method)) == 0.0     # black stays black


def test_visible_pdf_is_normalised_and_its_inverse_cdf_is_right():
    v = sp.visible_pdf_constants()
    lam = np.linspace(sp.LAMBDA_MIN, sp.LAMBDA_MAX, 200001)
    pdf = v["c"] / np.cosh(v["a"] * (lam - v["centre"])) ** 2
    assert np.trapezoid(pdf, lam) == pytest.approx(1.0, abs=1e-9)
    u = np.array([0.1, 0.5, 0.9])
    x = v["centre"] + np.arctanh(v["t0"] + u * (v["t1"] - v["t0"])) / v["a"]
    cdf = np.array([np.trapezoid(pdf[lam <= xi], lam[lam <= xi]) for xi in x])
    assert np.allclose(cdf, u, atol=1e-4)


def _scene(text: str):
    return parse_scene(tomllib.loads(text), "s.toml", "s")


BASE = """
[camera]
origin = [0, 0, 0]
target = [0, 0, 1]
up = [0, 1, 0]
fov = 60
width = 8
height = 8
[[shape]]
type = "sphere"
flip_normals = true
"""


@pytest.mark.parametrize("extra, body, needle", [
    ("", 'bsdf = { type = "diffuse", reflectance = { spectrum = [[400, 0.2], [700, 0.5]] } }\n'
         'emitter = { type = "area", radiance = 1 }', "a spectrum in an RGB scene"),
    ("[spectral]\nwavelengths = \"heroic\"\n", 'emitter = { type = "area", radiance = 1 }', "field 'wavelengths'"),
    ("[spectral]\nupsampling = \"Jakob 2020\"\n", 'emitter = { type = "area", radiance = 1 }', "Jakob 2019"),
    ("[spectral]\n", 'bsdf = { type = "diffuse", reflectance = { spectrum = [[700, 0.2], [400, 0.5]] } }\n'
                     'emitter = { type = "area", radiance = 1 }', "must increase"),
    ("[spectral]\n", 'bsdf = { type = "diffuse", reflectance = { spectrum = [[400, 0.2], [700, 1.5]] } }\n'
                     'emitter = { type = "area", radiance = 1 }', "<= 1 at every wavelength"),
    ("[spectral]\n", 'emitter = { type = "area", radiance = { illuminant = "D66" } }', "D65"),
    ("[spectral]\n", 'emitter = { type = "area", radiance = { rgb = [1, 1, 1], scale = 2 } }', "not a field"),
])
def test_bad_spectral_scenes_get_one_clear_message(extra, body, needle):
    with pytest.raises(CaseError) as e:
        _scene(extra + BASE + body)
    assert needle in str(e.value) and "s.toml" in str(e.value)


def test_dispersion_needs_a_spectral_scene_and_a_sane_cauchy_law():
    glass = ('[[shape]]\ntype = "sphere"\nradius = 0.5\nbsdf = { type = "dielectric", ior = %s }\n')
    light = 'emitter = { type = "area", radiance = 1 }\n'
    with pytest.raises(CaseError, match="dispersion needs wavelengths"):
        _scene(BASE + light + glass % "{ cauchy = [1.5, 4200] }")
    with pytest.raises(CaseError, match="A >= 1"):
        _scene("[spectral]\n" + BASE + light + glass % "{ cauchy = [1.5, -10] }")
    s = _scene("[spectral]\n" + BASE + light + glass % "{ cauchy = [1.5046, 4200] }")
    assert "dispersion" in s.features() and s.shapes[1].bsdf.cauchy_b == 4200


def test_spectral_scenes_refuse_media_and_every_method_renders_them():
    with pytest.raises(CaseError, match="media"):
        _scene("[spectral]\n[medium]\nsigma_a = 0.1\nsigma_s = 0.1\n" + BASE +
               'emitter = { type = "area", radiance = 1 }')
    assert resolve_scene("spectral-cornell-box").methods() == ("path", "path_nee", "light", "bdpt")
    # light tracing is refused where the camera sees the glass, as in RGB; BDPT is not
    assert resolve_scene("spectral-glass-furnace").methods() == ("path", "path_nee", "bdpt")


def test_spectral_furnace_truth_is_the_quadrature_of_le_over_one_minus_rho():
    s = resolve_scene("spectral-furnace")
    t = derive_image_truth(s)
    lam = np.linspace(sp.LAMBDA_MIN, sp.LAMBDA_MAX, 470 * 64 + 1)        # an independent, fine rule
    Le = np.interp(lam, sp.GRID, s.shapes[0].radiance.knots)
    rho = np.interp(lam, sp.GRID, s.shapes[0].bsdf.reflectance.knots)
    cbar = np.stack([np.interp(lam, sp.GRID, sp.rgb_matching()[:, i]) for i in range(3)], -1)
    want = np.trapezoid((Le / (1 - rho))[:, None] * cbar, lam, axis=0)
    assert np.allclose(t.mean[0, 0], want, rtol=1e-6) and t.error.max() < 1e-9


def test_rgb_scenes_compile_no_spectral_code_and_spectral_ones_their_tables():
    d = dict(kernel_spec(resolve_scene("cornell-box"), TransportSpec()).defines)
    assert d["HAS_SPECTRAL"] == "0"
    spec = kernel_spec(resolve_scene("spectral-cornell-box"), TransportSpec())
    d = dict(spec.defines)
    assert d["HAS_SPECTRAL"] == "1" and d["NW"] == "4" and "__constant float SPECTRA[" in spec.source
    assert dict(kernel_spec(resolve_scene("spectral-cornell-box"), TransportSpec(wavelengths="single")).defines)["NW"] == "1"


def test_hero_and_single_wavelengths_agree_and_hero_removes_colour_noise(device):
    s = resolve_scene("spectral-cornell-box")
    hero = render_sums(device, s, TransportSpec("path_nee", wavelengths="hero"), 128, 3, 1)
    single = render_sums(device, s, TransportSpec("path_nee", wavelengths="single-uniform"), 512, 4, 1)
    t = compare_renders(hero.moments(), single.moments(), "single", 1e-6)
    assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()
    ratio = single.variance_per_spp(single.moments()) / hero.variance_per_spp(hero.moments())
    assert ratio > 4, ratio
    # the twin: hero wavelengths each weighted as if sampled alone (NW/Σp; at one wavelength, as
    # single's, that is the right 1/p, so only the hero side breaks)
    bad = render_sums(device, s, TransportSpec("path_nee", wavelengths="hero", defect="hero_pdf"), 128, 3, 1)
    t = compare_renders(bad.moments(), single.moments(), "single", 1e-6)
    assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()


@pytest.mark.parametrize("scene, defect", [("spectral-furnace", "cmf_no_normalisation"),
                                           ("spectral-furnace", "hero_pdf"),
                                           ("spectral-glass-furnace", "dispersion_keeps_secondaries")])
def test_spectral_twins_are_caught(device, scene, defect):
    s = resolve_scene(scene)
    truth = derive_image_truth(s)
    good = render_sums(device, s, TransportSpec("path_nee"), 64, 5, 2)
    bad = render_sums(device, s, TransportSpec("path_nee", defect=defect), 64, 5, 2)
    assert compare_to_truth(good.moments(), truth.mean, truth.error, 1e-6).p_value > 1e-3
    assert compare_to_truth(bad.moments(), truth.mean, truth.error, 1e-6).p_value < 1e-6
