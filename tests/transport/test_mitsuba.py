"""Our scene conventions against Mitsuba 3's, and the Mitsuba reference renderer."""
import tomllib

import numpy as np
import pytest
from scipy import stats

from tests.helpers import MITSUBA_OPTIONAL

# Mitsuba is optional (the [mitsuba] extra); without it these skip, saying so, and
# test_mitsuba_missing.py checks the message a user gets
pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)

from harness.transport import mitsuba_ref  # noqa: E402
from harness.transport.scene_files import SCENES_DIR, parse_scene, resolve_scene  # noqa: E402


def _sphere_over_plane(width, height):
    data = tomllib.loads((SCENES_DIR / "sphere-over-plane.toml").read_text())
    data["camera"] |= {"width": width, "height": height}
    return parse_scene(data, "sphere-over-plane", "sphere-over-plane")


def _hits_sphere(origin, d, center, radius):
    oc = origin - center
    b = np.sum(oc * d, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - radius ** 2)
    return (disc >= 0) & (-b + np.sqrt(np.maximum(disc, 0)) > 0)


# non-square films check that fov spans the smaller axis, like Mitsuba's fov_axis = "smaller"
@pytest.mark.parametrize("size", [(48, 48), (64, 40), (40, 64)], ids=["square", "wide", "tall"])
def test_image_orientation_and_fov_match_mitsuba(size):
    scene = _sphere_over_plane(*size)
    cam = scene.camera
    light = next(s for s in scene.shapes if s.radiance is not None)
    # a pixel is inside the (convex) silhouette iff its 4 corners are, outside iff none is
    y, x = np.mgrid[0:cam.height + 1, 0:cam.width + 1].astype(float)
    o, d = cam.rays(x, y)
    hit = _hits_sphere(o, d, np.array(light.center), light.radius)
    corners = hit[:-1, :-1].astype(int) + hit[1:, :-1] + hit[:-1, 1:] + hit[1:, 1:]
    inside, outside = corners == 4, corners == 0
    assert inside.sum() > 20
    # the sphere sits off-centre, so a mirrored or flipped image would fail
    assert np.any(inside != inside[:, ::-1]) and np.any(inside != inside[::-1])

    img = mitsuba_ref.render(scene, spp=64, seed=1, max_depth=2).mean(axis=-1)
    assert img.shape == (cam.height, cam.width)
    assert np.allclose(img[inside], 4.0, rtol=1e-4)
    assert img[outside].max() < 1.0


def _stats_agree(mean, sem2, truth, z=5.0):
    """The image-average of a pixel-wise mean against its truth, per channel."""
    n = mean.shape[0] * mean.shape[1]
    err = mean.mean(axis=(0, 1)) - truth
    return np.all(np.abs(err) < z * np.sqrt(sem2.sum(axis=(0, 1))) / n + 1e-6 * np.abs(truth))


# closed-form scenes: they check the BSDF, emitter and point-light mappings of to_mitsuba
@pytest.mark.parametrize("name, truth", [
    # Mitsuba 3.9.1's NEE+MIS overestimates light reflected inside an emitting sphere of radius
    # <= 2 by ~1.9% per bounce (pure NEE or pure BSDF sampling, its 'direct' integrator, is exact)
    pytest.param("furnace", np.array([1, 1, 1]) / (1 - np.array([0.8, 0.5, 0.2])),
                 marks=pytest.mark.xfail(strict=True, reason="Mitsuba's MIS bias inside a small emitting sphere")),
    ("mirror-furnace", np.array([1, 2, 3]) / (1 - np.array([0.7, 0.5, 0.3]))),
    ("glass-furnace", np.array([0.5, 1, 1.5]) / 0.4),
    ("point-in-sphere", np.array([0.3, 0.6, 0.75]) * 10 / (np.pi * 4 * (1 - np.array([0.3, 0.6, 0.75])))),
])
def test_reference_matches_closed_form(name, truth):
    mean, sem2 = mitsuba_ref.reference(resolve_scene(name), spp=16, renders=4)
    assert mean.shape == sem2.shape == (32, 32, 3)
    # the squared standard errors, against a second mean of other seeds: the two differ by noise of
    # variance sem2 + sem2', so per channel Σ(mean − mean')² / Σ(sem2 + sem2') ~ F(1024, 6144)
    # (1024 pixels; 3 dof a pixel in each estimate), bounded at its 1e-4 tails
    mean2, sem2_2 = mitsuba_ref.reference(resolve_scene(name), spp=16, renders=4, seed0=4)
    ratio = ((mean - mean2) ** 2).sum(axis=(0, 1)) / (sem2 + sem2_2).sum(axis=(0, 1))
    lo, hi = stats.f.ppf([1e-4, 1 - 1e-4], 1024, 6144)
    assert np.all((lo < ratio) & (ratio < hi)), (ratio, lo, hi)
    assert _stats_agree(mean, sem2, truth)


def test_triangles_render_as_the_rectangle_they_tile():
    cam = {"origin": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 60, "width": 16, "height": 16}
    common = {"to_world": [{"translate": [0.2, 0, 0]}, {"rotate": {"axis": [0, 1, 0], "angle": 20}}, {"scale": 0.8}],
              "emitter": {"type": "area", "radiance": 2}}
    quad = {"vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], "indices": [[0, 1, 2], [0, 2, 3]]}
    for flip in (False, True):
        rect = parse_scene({"camera": cam, "shape": [{"type": "rectangle", "flip_normals": flip, **common}]}, "t", "t")
        tris = parse_scene({"camera": cam, "shape": [{"type": "triangles", "flip_normals": flip, **common, **quad}]},
                           "t", "t")
        a, b = mitsuba_ref.render(rect, 8), mitsuba_ref.render(tris, 8)
        assert (a.max() > 0) != flip   # one-sided emitter facing the camera unless flipped
        assert np.allclose(a, b, atol=1e-6)


@pytest.mark.slow
def test_cornell_box_toml_is_mitsubas_cornell_box():
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    theirs = mi.cornell_box()
    theirs["sensor"]["film"]["rfilter"] = {"type": "box"}
    theirs["integrator"]["max_depth"] = -1
    a = np.array(mi.render(mi.load_dict(theirs), spp=16, seed=3), dtype=np.float64)
    b = mitsuba_ref.render(resolve_scene("cornell-box"), spp=16, seed=3)
    assert a.shape == b.shape == (256, 256, 3)
    # the same sample streams: pixels differ only by rounding (the inverses of matrices vs of
    # composed transforms, cornell_box's near_clip moving ray origins), except where it sends a
    # path another way
    assert np.mean(np.isclose(a, b, rtol=1e-4, atol=1e-5)) > 0.99

    def blocks(img):
        v = img.reshape(16, 16, 16, 16, 3)
        return v.mean(axis=(1, 3)), v.var(axis=(1, 3), ddof=1) / 256
    (ma, va), (mb, vb) = blocks(a), blocks(b)
    assert np.all(np.abs(ma - mb) < 4 * np.sqrt(va + vb) + 1e-6)


@pytest.mark.slow
def test_llvm_variant_matches_closed_form():
    if not mitsuba_ref.llvm_variant_available():
        pytest.skip("Mitsuba's LLVM variant does not run here (no libLLVM; apt-get install libllvm19)")
    rho = np.array([0.3, 0.6, 0.75])
    truth = rho * 10 / (np.pi * 4 * (1 - rho))
    mean, sem2 = mitsuba_ref.reference(resolve_scene("point-in-sphere"), spp=16, renders=4, variant="llvm_ad_rgb")
    assert _stats_agree(mean, sem2, truth)


@pytest.fixture(scope="module")
def cornell_reference():
    """Mitsuba's path tracer on cornell-box: 8 independent renders of 32 spp, box filter,
    unbounded depth; per-pixel means and their squared standard errors."""
    scene = resolve_scene("cornell-box")
    mean, sem2 = mitsuba_ref.reference(scene, spp=32, renders=8, seed0=100)
    return scene, mean, sem2


@pytest.mark.slow
@pytest.mark.parametrize("method, spp, max_depth, agrees", [
    ("path", 256, -1, True), ("path_nee", 128, -1, True),
    ("path_nee", 128, 3, False),      # truncated at 3 segments: the test must see the missing light
], ids=["path", "path_nee", "path_nee-max-depth-3-must-fail"])
def test_our_renders_agree_with_mitsuba_block_by_block(device, cornell_reference, method, spp, max_depth, agrees):
    from harness.transport.source import TransportSpec
    _check_against_mitsuba(device, cornell_reference, TransportSpec(method, "power", max_depth), spp, agrees)


def _check_against_mitsuba(device, reference, spec, spp, agrees):
    """Welch's block test of our render against Mitsuba's renders (scene, mean, sem2)."""
    from harness.images.stats import ImageMoments, block_side, compare_renders
    from harness.transport.launch import render_sums
    scene, mean, sem2 = reference
    s = render_sums(device, scene, spec, spp, 7, 1)
    ours = s.moments()
    theirs = ImageMoments(mean, sem2, np.full_like(mean, np.nan), np.full(mean.shape[:2], 8))
    t = compare_renders(ours, theirs, "mitsuba", 1e-6, side=block_side(ours))
    if agrees:
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()
    else:
        assert t.p_value < 1e-6, t.summary()


@pytest.fixture(scope="module")
def cornell_ptracer_reference():
    """Mitsuba's light tracer (ptracer) on cornell-box, paths of at most 5 segments: 8
    independent renders of 16 spp, box filter."""
    scene = resolve_scene("cornell-box")
    mean, sem2 = mitsuba_ref.reference(scene, spp=16, renders=8, seed0=200, max_depth=5, integrator="ptracer")
    return scene, mean, sem2


@pytest.mark.slow
@pytest.mark.parametrize("method, spp, max_depth, agrees", [
    ("light", 128, 5, True), ("bdpt", 64, 5, True),
    ("light", 128, 3, False),         # 3 segments against Mitsuba's 5: the test must see the missing light
], ids=["light", "bdpt", "light-max-depth-3-must-fail"])
def test_light_tracing_and_bdpt_agree_with_mitsuba_ptracer(device, cornell_ptracer_reference, method, spp, max_depth,
                                                           agrees):
    """Mitsuba's ptracer as the independent reference for splatting renders: the camera's
    importance, the film's pixel footprint and max_depth's count of segments all as Mitsuba's."""
    from harness.transport.source import TransportSpec
    spec = TransportSpec(method, "power" if method == "bdpt" else "none", max_depth)
    _check_against_mitsuba(device, cornell_ptracer_reference, spec, spp, agrees)


def test_absorbing_slab_reference_matches_our_truth():
    """Media through to_mitsuba: a homogeneous interior behind a null boundary, Mitsuba's volpath,
    against our chord-and-quadrature truth of e^{−τ}."""
    s = resolve_scene("absorbing-slab")
    d = mitsuba_ref.to_mitsuba(s, 4)
    assert d["integrator"]["type"] == "volpath" and d["shape0"]["bsdf"]["type"] == "null"
    assert "interior" in d["shape0"] and "medium" not in d["sensor"]
    _mitsuba_meets_our_truth(s, spp=64)


def _mitsuba_meets_our_truth(scene, spp, renders=4):
    """Mitsuba's image average against our derived truth's, and not against one 2 % off."""
    from harness.transport.truth import derive_image_truth
    mean, sem2 = mitsuba_ref.reference(scene, spp=spp, renders=renders)
    truth = derive_image_truth(scene).mean.mean(axis=(0, 1))
    assert _stats_agree(mean, sem2, truth)
    assert not _stats_agree(mean, sem2, 1.02 * truth)


@pytest.fixture(scope="module")
def fog_reference():
    """Mitsuba's volpath on fog-box: 8 independent renders of 128 spp."""
    scene = resolve_scene("fog-box")
    mean, sem2 = mitsuba_ref.reference(scene, spp=128, renders=8, seed0=200)
    return scene, mean, sem2


# Mitsuba 3's ptracer does not support media (its plugin documentation says so), so our light
# tracer meets volpath: the same image by camera paths, an independent renderer all the same
@pytest.mark.slow      # Mitsuba's reference and five renders: about 45 s together
@pytest.mark.parametrize("method, spp, defect, agrees", [
    ("path", 8192, "", True), ("path_nee", 1024, "", True),
    ("path_nee", 1024, "free_flight_pdf", False),   # free-flight pdf and transmittance disagree: must fail
    ("light", 1024, "", True),
    ("light", 1024, "light_medium_no_transmittance", False),    # in-scattered light unattenuated: must fail
], ids=["path", "path_nee", "free-flight-pdf-must-fail", "light", "light-no-transmittance-must-fail"])
def test_fog_box_agrees_with_mitsuba_volpath_block_by_block(device, fog_reference, method, spp, defect, agrees):
    from harness.transport.source import TransportSpec
    _check_against_mitsuba(device, fog_reference, TransportSpec(method, "power", defect=defect), spp, agrees)


def test_mesh_files_go_to_mitsuba_as_the_same_file():
    """to_mitsuba hands Mitsuba the file itself (ply / obj, flat-shaded): Mitsuba's render of the
    closed icosphere furnace meets its closed form, and of the hexagon light (an OBJ polygon it
    fans as we do) our one-bounce quadrature; a truth 2 % off must not."""
    s = resolve_scene("mesh-furnace")
    d = mitsuba_ref.to_mitsuba(s, 4)
    assert d["shape0"]["type"] == "ply" and d["shape0"]["face_normals"] and d["shape0"]["flip_normals"]
    _mitsuba_meets_our_truth(s, spp=16)
    s = resolve_scene("mesh-light")
    assert mitsuba_ref.to_mitsuba(s, 4)["shape1"]["type"] == "obj"
    _mitsuba_meets_our_truth(s, spp=64)


@pytest.fixture(scope="module")
def cornell_mesh_reference():
    """Mitsuba's path tracer on cornell-box-mesh (a torus PLY through Mitsuba's own BVH): 8
    renders of 32 spp."""
    scene = resolve_scene("cornell-box-mesh")
    mean, sem2 = mitsuba_ref.reference(scene, spp=32, renders=8, seed0=300)
    return scene, mean, sem2


@pytest.mark.slow
@pytest.mark.parametrize("method, spp, defect, agrees", [
    ("path_nee", 256, "", True), ("light", 256, "", True),
    ("path_nee", 256, "bvh_skips_far_child", False),     # rays through the torus's far boxes lost: must fail
], ids=["path_nee", "light", "bvh-skips-far-child-must-fail"])
def test_a_mesh_in_the_cornell_box_agrees_with_mitsuba(device, cornell_mesh_reference, method, spp, defect, agrees):
    from harness.transport.source import TransportSpec
    _check_against_mitsuba(device, cornell_mesh_reference, TransportSpec(method, "power", defect=defect), spp, agrees)
