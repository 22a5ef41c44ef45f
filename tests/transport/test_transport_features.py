"""Kernel features the built-in scenes do not use, each checked against a derived truth or by
agreement: triangle meshes, disks, two-sided BSDFs, point lights beside area lights."""
import textwrap

import numpy as np
import pytest

from harness.case_files import SUITES_DIR
from harness.images.stats import compare_renders, compare_to_truth
from harness.transport.launch import render_sums
from harness.transport.scene_files import SCENES_DIR, load_scene
from harness.transport.source import TransportSpec
from harness.transport.truth import derive_image_truth

CAMERA = """
[camera]
origin = [0.3, -3, 2.5]
target = [0, 0, 0]
up = [0, 0, 1]
fov = 45
width = 24
height = 24
"""


def scene(tmp_path, body, name="s"):
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(CAMERA + body))
    return load_scene(p)


def moments(device, s, method, mis="power", spp=512, seed=1, defect=""):
    r = render_sums(device, s, TransportSpec(method, mis, defect=defect), spp, seed, 7)
    assert r.non_finite == 0 and r.capped == 0
    return r.moments()


TRIANGLES = """
[[shape]]
type = "triangles"
vertices = [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
indices = [[0, 1, 2], [0, 2, 3]]
bsdf = { type = "diffuse", reflectance = [0.7, 0.6, 0.5], two_sided = true }

[[shape]]
type = "triangles"
vertices = [[-0.5, -0.5, 1.5], [0.7, -0.3, 1.6], [0.1, 0.8, 1.4]]
indices = [[0, 2, 1]]
bsdf = { type = "diffuse", reflectance = 0 }
emitter = { type = "area", radiance = [5, 4, 3] }
"""

DISK_POINT = """
[[shape]]
type = "disk"
to_world = [{ scale = 2 }]
bsdf = { type = "diffuse", reflectance = [0.5, 0.7, 0.3] }

[[emitter]]
type = "point"
position = [0.4, -0.3, 1.2]
intensity = [3, 3, 3]
"""


@pytest.mark.parametrize("body, methods, twin", [(TRIANGLES, ("path", "path_nee"), "nee_no_light_cosine"),
                                                  (DISK_POINT, ("path_nee",), "pixel_offset")],
                         ids=["triangle-emitter-over-two-sided-triangles", "point-light-over-disk"])
def test_features_against_derived_truths(device, tmp_path, body, methods, twin):
    """Each method meets the quadrature truth; the twin (NEE without the light's cosine, or the
    film read a pixel off) fails the same comparison."""
    s = scene(tmp_path, body)
    truth = derive_image_truth(s)
    assert truth is not None and truth.source == "quadrature"
    for m in methods:
        t = compare_to_truth(moments(device, s, m), truth.mean, truth.error, 2.0 ** -22)
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, (m, t.summary())
    t = compare_to_truth(moments(device, s, "path_nee", defect=twin), truth.mean, truth.error, 2.0 ** -22)
    assert t.p_value < 1e-6, (twin, t.summary())


def test_two_sided_is_seen_from_below(device, tmp_path):
    # the same scene from under the floor: one-sided, the back is black; two-sided, it is lit
    below = CAMERA.replace("origin = [0.3, -3, 2.5]", "origin = [0.3, -3, -2.5]")
    one = TRIANGLES.replace(", two_sided = true", "")
    def light_below(body):   # mirrored under the floor, wound the other way so it faces up at it
        return body.replace("[[-0.5, -0.5, 1.5], [0.7, -0.3, 1.6], [0.1, 0.8, 1.4]]",
                            "[[-0.5, -0.5, -1.5], [0.7, -0.3, -1.6], [0.1, 0.8, -1.4]]").replace(
                            "indices = [[0, 2, 1]]", "indices = [[0, 1, 2]]")
    p1, p2 = tmp_path / "one.toml", tmp_path / "two.toml"
    p1.write_text(textwrap.dedent(below + light_below(one)))
    p2.write_text(textwrap.dedent(below + light_below(TRIANGLES)))
    one_sided = moments(device, load_scene(p1), "path_nee", spp=64)
    black = one_sided.mean
    lit = moments(device, load_scene(p2), "path_nee", spp=64)
    floor = black.sum(axis=-1) == 0
    assert floor.mean() > 0.5                                  # most of the view is the black back
    assert float(lit.mean[floor].mean()) > 0.01                # two-sided: the same pixels are lit
    truth = derive_image_truth(load_scene(p2))
    t = compare_to_truth(lit, truth.mean, truth.error, 2.0 ** -22)
    assert t.p_value > 1e-3, t.summary()
    # the twin: the one-sided floor, judged by the two-sided scene's truth, fails; its black
    # blocks have no variance, so the whole image's test is the one that sees it
    bad = compare_to_truth(one_sided, truth.mean, truth.error, 2.0 ** -22)
    assert bad.image_p_value < 1e-6 and bad.untested > 0, bad.summary()


def test_disk_emitter_and_mixed_lights_agree_between_strategies(device, tmp_path):
    s = scene(tmp_path, """
    [[shape]]
    type = "rectangle"
    to_world = [{ scale = 2 }]
    bsdf = { type = "diffuse", reflectance = [0.6, 0.6, 0.6] }

    [[shape]]
    type = "disk"
    to_world = [{ translate = [0, 0, 1.5] }, { rotate = { axis = [1, 0, 0], angle = 180 } }, { scale = 0.5 }]
    bsdf = { type = "diffuse", reflectance = 0 }
    emitter = { type = "area", radiance = [4, 4, 4] }

    [[shape]]
    type = "sphere"
    center = [0.8, 0.5, 0.4]
    radius = 0.3
    bsdf = { type = "diffuse", reflectance = [0.3, 0.5, 0.8] }

    [[emitter]]
    type = "point"
    position = [-0.8, -0.5, 1.0]
    intensity = [1, 2, 3]
    """)
    assert {"disk", "area_light", "point_light", "sphere"} <= set(s.features())
    ref = moments(device, s, "path_nee", "none", spp=1024, seed=1)
    for mis, seed in (("balance", 2), ("power", 3)):
        t = compare_renders(moments(device, s, "path_nee", mis, spp=1024, seed=seed), ref, "none", 2.0 ** -22)
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, (mis, t.summary())
    # the twin: MIS weights of BSDF-sampled hits with the disk's pdf per unit area (they no longer
    # sum to 1 with next-event estimation's); without MIS, the reference is untouched by it
    bad = moments(device, s, "path_nee", "balance", spp=1024, seed=2, defect="mis_area_measure")
    t = compare_renders(bad, ref, "none", 2.0 ** -22)
    assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()


def test_glass_ball_of_scattering_medium_in_the_furnace(device, tmp_path):
    """A dielectric with a medium inside: refraction switches the lane's medium. The furnace's
    field stays Le/(1 − ρ) (σa = 0); absorption inside must darken it."""
    text = (SCENES_DIR / "glass-furnace.toml").read_text()
    ball = "radius = 0.5\nmedium = { sigma_a = 0, sigma_s = [2, 1, 0.5], phase = { hg = -0.3 } }\n"
    p = tmp_path / "g.toml"
    p.write_text(text.replace("radius = 0.5\n", ball))
    s = load_scene(p)
    truth = derive_image_truth(s)
    assert {"dielectric", "medium", "hg"} <= set(s.features()) and truth is not None
    for m in ("path", "path_nee"):
        t = compare_to_truth(moments(device, s, m, spp=256), truth.mean, truth.error, 2.0 ** -22)
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, (m, t.summary())
    p.write_text(text.replace("radius = 0.5\n", ball.replace("sigma_a = 0", "sigma_a = 2")))
    dark = moments(device, load_scene(p), "path_nee", spp=256)
    t = compare_to_truth(dark, truth.mean, truth.error, 2.0 ** -22)
    assert t.image_p_value < 1e-6 and (dark.mean.mean(axis=(0, 1)) < truth.mean.mean(axis=(0, 1))).all()


def test_camera_inside_a_medium_in_a_filled_scene(device, tmp_path):
    """The camera inside a null sphere of one absorbing medium, the scene filled with another:
    the camera's medium, leaving a medium's shape for the scene's, both against the chord truth."""
    p = tmp_path / "inside.toml"
    p.write_text(textwrap.dedent("""
    [camera]
    origin = [0.1, 0, -0.2]
    target = [0, 0, 3]
    up = [0, 1, 0]
    fov = 50
    width = 24
    height = 24

    [medium]
    sigma_a = [0.05, 0.1, 0.2]

    [[shape]]
    type = "sphere"
    radius = 0.8
    bsdf = { type = "null" }
    medium = { sigma_t = [1.5, 1, 0.5], albedo = 0 }

    [[shape]]
    type = "rectangle"
    to_world = [{ translate = [0.3, 0, 3] }, { rotate = { axis = [0, 1, 0], angle = 170 } }]
    bsdf = { type = "diffuse", reflectance = 0 }
    emitter = { type = "area", radiance = [3, 3, 3] }
    """))
    s = load_scene(p)
    assert s.medium_at(s.camera.origin) == 1
    truth = derive_image_truth(s)
    assert truth is not None and truth.source == "quadrature" and 0 < truth.mean.max() < 3 * np.exp(-0.4)
    for m, kernel in (("path", False), ("path_nee", True)):
        r = render_sums(device, s, TransportSpec(m, "power", generic=kernel), 256, 3, 7)
        t = compare_to_truth(r.moments(), truth.mean, truth.error, 2.0 ** -22)
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, (m, t.summary())
    # the twin: free flights drawn with σt but weighted as if with 0.9·σt, by the same test
    r = render_sums(device, s, TransportSpec("path", "power", defect="free_flight_pdf"), 256, 3, 7)
    assert compare_to_truth(r.moments(), truth.mean, truth.error, 2.0 ** -22).p_value < 1e-6


def test_light_tracing_through_media_against_truths(device):
    """Light paths in media: scattering from the furnace wall's exterior medium, medium vertices
    connected through the bubble's null boundary (Le/(1 − ρ)); the emitter's own point through an
    absorbing box (e^{−τ}), by the generic kernel too. The twin without the transmittance on
    medium vertices' connections must fail."""
    from harness.transport.scene_files import resolve_scene
    for name, spec, spp in (("medium-furnace-bubble", TransportSpec("light", "none"), 512),
                            ("absorbing-slab", TransportSpec("light", "none"), 256),
                            ("absorbing-slab", TransportSpec("light", "none", generic=True), 256)):
        s = resolve_scene(name)
        truth = derive_image_truth(s)
        r = render_sums(device, s, spec, spp, 3, 7)
        assert r.non_finite == 0 and r.capped == 0
        t = compare_to_truth(r.moments(), truth.mean, truth.error, 2.0 ** -22)
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, (name, spec.generic, t.summary())
    s = resolve_scene("medium-furnace-bubble")
    truth = derive_image_truth(s)
    r = render_sums(device, s, TransportSpec("light", "none", defect="light_medium_no_transmittance"), 256, 3, 7)
    t = compare_to_truth(r.moments(), truth.mean, truth.error, 2.0 ** -22)
    assert t.image_p_value < 1e-6 and (r.moments().mean.mean(axis=(0, 1)) > truth.mean.mean(axis=(0, 1))).all()


POINT_IN_ABSORBER = SUITES_DIR / "scenes" / "point-in-absorber.toml"


def test_point_light_in_a_medium_light_tracing_agrees_with_path_nee(device):
    """A point light inside a null box of absorbing medium (the scene of transport-broken's twin):
    light paths start in the medium the light sits in (its light record's medium) and leave it
    through the null boundary. The medium only absorbs: a point light among scattering vertices
    gives next-event estimation infinite variance (I/d² at vertices near it), as a scattering
    medium around the camera does light tracing. The twin, next-event rays to the point light
    without the transmittance, must disagree."""
    s = load_scene(POINT_IN_ABSORBER)
    assert s.medium_at([0.2, -0.1, 0.8]) == 0 and "light" in s.methods()
    light = moments(device, s, "light", "none", spp=1024, seed=2)
    t = compare_renders(light, moments(device, s, "path_nee", spp=512, seed=3), "path_nee", 2.0 ** -22)
    assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()
    bad = moments(device, s, "path_nee", spp=512, seed=3, defect="point_light_no_transmittance")
    t = compare_renders(light, bad, "path_nee", 2.0 ** -22)
    assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()


def test_a_ray_on_an_edge_of_null_faces_steps_past_it(device):
    """Null crossings add no depth, so a ray that met two null faces at their shared edge took
    them in turn forever (this seed and case hung the calibration). It now steps past the edge,
    and null crossings have their own counted cap."""
    import zlib
    from harness.transport.launch import render_sums
    from harness.transport.scene_files import resolve_scene
    from harness.transport.source import TransportSpec
    s = render_sums(device, resolve_scene("absorbing-slab"), TransportSpec("path", "none"), 1024, 6,
                    zlib.crc32(b"absorbing-slab-path"))
    assert s.capped == 0 and s.non_finite == 0
