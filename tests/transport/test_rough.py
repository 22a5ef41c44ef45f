"""Microfacet BSDFs in transport: the scene fields with Mitsuba 3's names, defaults and refusals,
their primitive words, kernels specialised on them, and renders of the rough scenes against
Mitsuba 3's own roughconductor (Mitsuba is optional: those tests skip without it)."""
import textwrap

import numpy as np
import pytest

from harness.core.errors import CaseError
from harness.transport.abi import BSDF, PRIM_AT
from harness.transport.encode import scene_arrays
from harness.transport.scene_files import load_scene, resolve_scene
from tests.helpers import MITSUBA_OPTIONAL

SCENE = """
[camera]
origin = [0, -4, 2]
target = [0, 0, 0]
up = [0, 0, 1]
fov = 40
width = 8
height = 8

[[shape]]
type = "rectangle"
bsdf = {bsdf}

[[shape]]
type = "sphere"
center = [0, 0, 3]
radius = 0.5
emitter = {{ type = "area", radiance = [1, 1, 1] }}
"""


def load(tmp_path, bsdf):
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(SCENE.format(bsdf=bsdf)))
    return load_scene(p)


def test_roughconductor_takes_mitsubas_defaults(tmp_path):
    b = load(tmp_path, '{ type = "roughconductor" }').shapes[0].bsdf
    # roughconductor.cpp: Beckmann, α = 0.1, material "none" (eta 0, k 1: F = 1), reflectance 1
    assert (b.distribution, b.alpha_u, b.alpha_v, b.eta, b.k, b.reflectance) == \
        ("beckmann", 0.1, 0.1, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    b = load(tmp_path, '{ type = "roughconductor", distribution = "GGX", alpha_u = 0.2, alpha_v = 0.00001, '
                       'eta = 1.5 }').shapes[0].bsdf
    assert (b.distribution, b.alpha_u, b.alpha_v, b.eta, b.k) == ("ggx", 0.2, 1e-4, (1.5,) * 3, (1.0,) * 3)


@pytest.mark.parametrize("bsdf, field, words", [
    ('{ type = "roughconductor", distribution = "ggxx" }', "bsdf.distribution", "did you mean 'ggx'"),
    ('{ type = "roughconductor", alpha = 0.1, alpha_u = 0.2, alpha_v = 0.2 }', "bsdf.alpha", "either alpha"),
    ('{ type = "roughconductor", alpha_u = 0.2 }', "bsdf.alpha_v", "both alpha_u and alpha_v"),
    ('{ type = "roughconductor", alpha = 0 }', "bsdf.alpha", "(0, 4]"),
    ('{ type = "roughconductor", material = "Cu" }', "bsdf.material", "eta = [r, g, b]"),
    ('{ type = "roughconductor", k = 2 }', "bsdf.k", "give eta"),
    ('{ type = "roughconductor", eta = [1, -1, 1] }', "bsdf.eta", ">= 0"),
    ('{ type = "roughconductor", specular_reflectance = 1.2 }', "bsdf.specular_reflectance", "[0, 1]"),
    ('{ type = "roughconductor", sample_visible = false }', "bsdf.sample_visible", "only true"),
    ('{ type = "roughconductor", two_sided = true }', "bsdf.two_sided", "fields of a roughconductor"),
])
def test_bad_roughconductors_are_refused_with_field_and_fix(tmp_path, bsdf, field, words):
    with pytest.raises(CaseError) as e:
        load(tmp_path, bsdf)
    msg = str(e.value)
    assert f"shape #1 (rectangle), field '{field}'" in msg and words in msg, msg


def test_roughdielectric_takes_mitsubas_defaults_and_names(tmp_path):
    b = load(tmp_path, '{ type = "roughdielectric" }').shapes[0].bsdf
    assert (b.distribution, b.alpha_u, b.ior, b.ext_ior) == ("beckmann", 0.1, 1.5046, 1.000277)   # "bk7", "air"
    b = load(tmp_path, '{ type = "roughdielectric", int_ior = "Water", ext_ior = 1 }').shapes[0].bsdf
    assert (b.ior, b.ext_ior) == (1.333, 1.0)
    s = load(tmp_path, '{ type = "roughdielectric" }')
    assert "rough_dielectric" in s.features() and s.methods() == ("path", "path_nee", "light", "bdpt")
    prims, _, _ = scene_arrays(s)
    assert prims[0][PRIM_AT["bsdf"]] == BSDF["roughdielectric"]
    assert prims[0][PRIM_AT["eta"]] == np.float32(1.5046 / 1.000277)


@pytest.mark.parametrize("bsdf, field, words", [
    ('{ type = "roughdielectric", int_ior = "glas" }', "bsdf.int_ior", "bk7"),
    ('{ type = "roughdielectric", int_ior = 1, ext_ior = 1 }', "bsdf.int_ior", "invisible"),
    ('{ type = "roughdielectric", ior = 1.5 }', "bsdf.ior", "fields of a roughdielectric"),
    ('{ type = "roughdielectric", alpha_v = 0.1 }', "bsdf.alpha_u", "both"),
])
def test_bad_roughdielectrics_are_refused_with_field_and_fix(tmp_path, bsdf, field, words):
    with pytest.raises(CaseError) as e:
        load(tmp_path, bsdf)
    msg = str(e.value)
    assert f"field '{field}'" in msg and words in msg, msg


def test_media_behind_a_roughdielectric_are_refused(tmp_path):
    text = textwrap.dedent(SCENE.format(bsdf='{ type = "diffuse" }')) + textwrap.dedent("""
        [[shape]]
        type = "sphere"
        radius = 0.3
        bsdf = { type = "roughdielectric" }
        medium = { sigma_a = 0.1, sigma_s = 0.1 }
        """)
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(CaseError, match="media behind a roughdielectric"):
        load_scene(p)
    p.write_text(text.replace("medium = { sigma_a = 0.1, sigma_s = 0.1 }", "") + "[medium]\nsigma_t = 0.1\nalbedo = 0.5\n")
    with pytest.raises(CaseError, match="filled with a medium"):
        load_scene(p)


def test_primitive_words_and_features(tmp_path):
    s = load(tmp_path, '{ type = "roughconductor", distribution = "ggx", alpha_u = 0.2, alpha_v = 0.3, '
                       'eta = [0.2, 0.9, 1.1], k = [3.9, 2.4, 2.1], specular_reflectance = 0.5 }')
    assert "rough_conductor" in s.features()
    prims, _, _ = scene_arrays(s)
    r = prims[0]
    assert r[PRIM_AT["bsdf"]] == BSDF["roughconductor"]
    np.testing.assert_allclose(r[PRIM_AT["alpha"]:PRIM_AT["alpha"] + 2], [0.2, 0.3], rtol=1e-7)
    assert r[PRIM_AT["ggx"]] == 1
    np.testing.assert_allclose(r[PRIM_AT["cond_eta"]:PRIM_AT["cond_eta"] + 3], [0.2, 0.9, 1.1], rtol=1e-7)
    np.testing.assert_allclose(r[PRIM_AT["cond_k"]:PRIM_AT["cond_k"] + 3], [3.9, 2.4, 2.1], rtol=1e-7)
    np.testing.assert_allclose(r[PRIM_AT["refl"]:PRIM_AT["refl"] + 3], 0.5)


def test_scenes_without_rough_surfaces_compile_without_them():
    from harness.transport.source import TransportSpec, kernel_spec
    for name in ("cornell-box", "glass", "fog-box"):
        d = dict(kernel_spec(resolve_scene(name), TransportSpec("path_nee")).defines)
        assert d["HAS_ROUGH_CONDUCTOR"] == d["HAS_ROUGH_DIELECTRIC"] == "0", name
    d = dict(kernel_spec(resolve_scene("rough-sphere"), TransportSpec("path_nee")).defines)
    assert d["HAS_ROUGH_CONDUCTOR"] == "1" and d["HAS_ROUGH_DIELECTRIC"] == "0"


def test_to_mitsuba_maps_roughconductor(tmp_path):
    from harness.transport.mitsuba_ref import _bsdf
    b = load(tmp_path, '{ type = "roughconductor", distribution = "ggx", alpha = 0.3, eta = 0.5, k = 2 }').shapes[0].bsdf
    d = _bsdf(b)
    assert d["type"] == "roughconductor" and d["distribution"] == "ggx" and d["alpha"] == 0.3
    assert d["eta"]["value"] == [0.5] * 3 and d["k"]["value"] == [2.0] * 3
    assert _bsdf(load(tmp_path, '{ type = "roughconductor" }').shapes[0].bsdf)["material"] == "none"
    with pytest.raises(ValueError, match="anisotropic"):
        _bsdf(load(tmp_path, '{ type = "roughconductor", alpha_u = 0.1, alpha_v = 0.2 }').shapes[0].bsdf)


def _mitsuba_reference(scene, spp, renders=8):
    from harness.transport import mitsuba_ref
    variant = mitsuba_ref.LLVM_VARIANT if mitsuba_ref.llvm_variant_available() else "scalar_rgb"
    return mitsuba_ref.reference(scene, spp=spp, renders=renders, seed0=300, variant=variant)


def _against(device, scene, reference, spec, spp):
    from harness.images.stats import ImageMoments, block_side, compare_renders
    from harness.transport.launch import render_sums
    mean, sem2 = reference
    ours = render_sums(device, scene, spec, spp, 7, 1).moments()
    theirs = ImageMoments(mean, sem2, np.full_like(mean, np.nan), np.full(mean.shape[:2], 8))
    return compare_renders(ours, theirs, "mitsuba", 1e-6, side=block_side(ours))


@pytest.fixture(scope="module")
def rough_reference():
    pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    scene = resolve_scene("rough-sphere")
    return scene, _mitsuba_reference(scene, 512)


@pytest.mark.slow
@pytest.mark.parametrize("method, spp", [("path_nee", 8192), ("path", 16384)])
def test_rough_sphere_agrees_with_mitsuba(device, rough_reference, method, spp):
    from harness.transport.source import TransportSpec
    scene, ref = rough_reference
    t = _against(device, scene, ref, TransportSpec(method, "power"), spp)
    assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()


@pytest.fixture(scope="module")
def rough_glass_reference():
    pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    scene = resolve_scene("rough-glass")
    return scene, _mitsuba_reference(scene, 512)


@pytest.mark.slow
@pytest.mark.parametrize("defect", ["", "rough_jacobian"], ids=["ours", "no-jacobian-must-fail"])
def test_rough_glass_agrees_with_mitsuba(device, rough_glass_reference, defect):
    """roughdielectric: reflection and refraction through rough interfaces (GGX and Beckmann),
    next-event estimation through them, radiance's η² on refraction; the twin without that η²
    must disagree with Mitsuba"""
    from harness.transport.source import TransportSpec
    scene, ref = rough_glass_reference
    t = _against(device, scene, ref, TransportSpec("path_nee", "power", defect=defect), 8192)
    if defect:
        assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()
    else:
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()


@pytest.mark.slow
def test_bdpt_through_rough_glass_agrees_with_mitsuba(device):
    """BDPT's connections to a rough glass ball's far side must be hidden by the ball (occluded()
    leaves the target's own primitive out): without behind_own_sphere it is 0.5 % bright. The
    twin, connections without their shadow ray, must disagree."""
    pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    from harness.transport import mitsuba_ref
    from harness.transport.source import TransportSpec
    scene = resolve_scene("rough-glass")
    variant = mitsuba_ref.LLVM_VARIANT if mitsuba_ref.llvm_variant_available() else "scalar_rgb"
    ref = mitsuba_ref.reference(scene, spp=512, renders=8, seed0=400, max_depth=4, variant=variant)
    t = _against(device, scene, ref, TransportSpec("bdpt", "power", 4), 2048)
    assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()
    t = _against(device, scene, ref, TransportSpec("bdpt", "power", 4, defect="bdpt_no_visibility"), 2048)
    assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()


@pytest.mark.slow          # two renders of 8 M paths, about 25 s
def test_bdpt_through_rough_glass_agrees_with_path_nee_on_long_paths(device):
    """Connections along a chord of the rough glass ball (both ends on it) must not be hidden
    by the ball: behind_own_sphere once took a vertex on the sphere for one outside it when
    |p − o|² − r² rounded up, and BDPT was 0.58 % dark at depth 8 (z = −4.6 here) and 1.25 %
    unbounded, where long paths bounce inside the ball; the depth-4 comparisons were too short
    to see it (calibrate found it: 14 of 20 seeds). At α = 1e-3."""
    from harness.images.stats import compare_renders
    from harness.transport.launch import render_sums
    from harness.transport.source import TransportSpec
    scene = resolve_scene("rough-glass")
    nee = render_sums(device, scene, TransportSpec("path_nee", "power", 8), 16384, 1, 11).moments()
    bdpt = render_sums(device, scene, TransportSpec("bdpt", "balance", 8), 8192, 2, 11).moments()
    t = compare_renders(bdpt, nee, "path_nee", 2.0 ** -22)
    assert t.image_p_value > 1e-3 and t.p_value > 1e-3, t.summary()


@pytest.mark.slow
def test_the_mitsuba_comparison_sees_a_wrong_conductor(device, rough_reference, tmp_path):
    """the same scene with a 5 % darker specular_reflectance on the sphere must fail against
    Mitsuba's render of the true one: the comparison has the power to see a wrong Fresnel term"""
    from harness.transport.scene_files import SCENES_DIR
    from harness.transport.source import TransportSpec
    text = (SCENES_DIR / "rough-sphere.toml").read_text()
    text = text.replace('alpha = 0.3, eta', 'alpha = 0.3, specular_reflectance = 0.95, eta')
    assert "0.95" in text
    p = tmp_path / "rough-sphere.toml"
    p.write_text(text)
    scene, ref = rough_reference
    t = _against(device, load_scene(p), ref, TransportSpec("path_nee", "power"), 8192)
    assert t.p_value < 1e-4 or t.image_p_value < 1e-4, t.summary()


@pytest.mark.slow
@pytest.mark.parametrize("mis", ["none", "power"])
def test_next_event_estimation_in_the_rough_furnace_meets_its_truth(device, mis):
    """Long glossy paths (copper, albedo 0.8 in red): next-event estimation evaluates the BSDF at
    points that rounding in unnormalised directions would move off the sphere (−0.3 %, z ≈ −10
    here, before rough_sample normalised its directions)"""
    from harness.transport.launch import render_sums
    from harness.transport.run import image_truth
    from harness.transport.source import TransportSpec
    scene = resolve_scene("rough-sphere-furnace")
    truth = image_truth(scene).mean.mean(axis=(0, 1))
    m = render_sums(device, scene, TransportSpec("path_nee", mis), 8192, 3, 1).moments()
    n = m.mean.shape[0] * m.mean.shape[1]
    z = (m.mean.mean(axis=(0, 1)) - truth) / (np.sqrt(m.sem2.sum(axis=(0, 1))) / n)
    assert np.all(np.abs(z) < 4.5), z
