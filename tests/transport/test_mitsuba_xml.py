"""Our truth scenes out to Mitsuba 3's XML, rendered there, and judged by `images` against `truth`:
the three-command workflow a user of another renderer follows."""
import re

import numpy as np
import pytest

from tests.helpers import MITSUBA_OPTIONAL

mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)

from harness.cli import main  # noqa: E402
from harness.transport import mitsuba_ref  # noqa: E402
from harness.transport.mitsuba_xml import scene_xml  # noqa: E402
from harness.transport.scene_files import builtin_scenes, resolve_scene  # noqa: E402


@pytest.mark.parametrize("name", ["furnace", "mesh-furnace", "cornell-box-mesh", "fog-box", "rough-sphere"])
def test_the_xml_renders_as_the_dict_does(tmp_path, name):
    mi.set_variant("scalar_rgb")
    assert main(["export", name, "--mitsuba", str(tmp_path / "s.xml"), "--spp", "4"]) == 0
    a = np.array(mi.render(mi.load_file(str(tmp_path / "s.xml")), spp=4, seed=3))
    b = np.array(mi.render(mi.load_dict(mitsuba_ref.to_mitsuba(resolve_scene(name), 4)), spp=4, seed=3))
    assert a.shape == b.shape and np.mean(np.isclose(a, b, rtol=1e-4, atol=1e-5)) > 0.999


def _mitsuba_renders(xml, folder, renders, spp):
    mi.set_variant("scalar_rgb")
    scene = mi.load_file(str(xml))
    folder.mkdir()
    for k in range(renders):
        mi.Bitmap(mi.render(scene, spp=spp, seed=k)).write(str(folder / f"r{k}.exr"))


def _three_commands(tmp_path, name, renders, spp, edit=None):
    """export, render in Mitsuba (independent seeds), truth, images: the exit code of images.
    edit: a change to the XML text before Mitsuba reads it."""
    xml, truth, folder = tmp_path / "s.xml", tmp_path / "truth.exr", tmp_path / "mitsuba"
    assert main(["export", name, "--mitsuba", str(xml)]) == 0
    if edit:
        xml.write_text(edit(xml.read_text()))
    _mitsuba_renders(xml, folder, renders, spp)
    assert main(["truth", name, "--exr", str(truth)]) == 0
    return main(["images", str(folder), str(truth), "--out", str(tmp_path / "page")])


@pytest.mark.parametrize("name, agrees", [("box-furnace", True), ("furnace", False)])
def test_export_render_elsewhere_and_judge_against_the_truth(tmp_path, name, agrees):
    """The README's worked example, small: Mitsuba 3.9.1 overestimates the light inside an
    emitting analytic sphere (NEE with MIS); the three commands catch it in `furnace` and pass
    the box furnace."""
    assert _three_commands(tmp_path, name, 4, 64) == (0 if agrees else 1)


# Every built-in scene with a derived truth that Mitsuba represents, rendered there (scalar_rgb,
# RENDERS seeds, spp per scene so that the block test's detectable bias is at most ~2 % of the
# mean) and judged by `images` at its alpha 0.01. Where Mitsuba 3.9.1 is known to differ the
# expected exit is 1: a release that fixes it makes this test fail, and the table must change.
RENDERS = 8
SAME, DIFFER = 0, 1
MITSUBA_SCENES = [
    # name, spp, expected exit of `images`
    ("box-furnace", 64, SAME),
    ("glass-furnace", 128, SAME),
    ("mirror-furnace", 64, SAME),
    ("point-in-sphere", 64, SAME),
    ("sphere-over-plane", 64, SAME),
    ("mesh-light", 64, SAME),
    ("medium-furnace", 64, SAME),
    ("medium-furnace-bubble", 64, SAME),
    ("absorbing-slab", 384, SAME),
    # an analytic emitting sphere seen from inside, NEE with MIS: 8 × 64 spp, the whole image
    # +1.23/+0.84/+0.35 % (R/G/B) over Le/(1 − ρ), z +14/+187/+146
    ("furnace", 64, DIFFER),
    # the same inside the rough conductor spheres, whole image R/G/B: +1.07/+0.98/+0.88 %, z +13/+27/+30
    # (8 × 64); beckmann +1.20/+0.90/+0.46 %, z +8/+40/+61 (8 × 64); off-centre +1.03/+1.02/+1.02 %,
    # z +32/+34/+33 (8 × 256)
    ("rough-sphere-furnace", 64, DIFFER),
    ("rough-sphere-furnace-beckmann", 64, DIFFER),
    ("rough-sphere-furnace-off-centre", 256, DIFFER),
    # the triangle icosphere furnace: Mitsuba low, whole image G/B −0.015/−0.007 %, z −9.6/−5.8
    # (R +0.018 ± 0.034 %) at 8 × 128. At max_depth 2 its first bounce is 0.035 % low in every
    # channel (z −12, scalar_rgb and llvm_ad_rgb alike), where ours is within 0.0001 % (z +0.1)
    # of the truth; the mesh is closed (no ray of 8 M escapes it) and consistently wound
    ("mesh-furnace", 128, DIFFER),
]
# built-in scenes with a truth that Mitsuba does not represent, and why
NOT_REPRESENTED = {
    "spectral-furnace": "spectral: export refuses (Mitsuba's spectral variants use their own CIE functions)",
    "spectral-glass-furnace": "spectral, with dispersion (Mitsuba's dielectric has one η)",
    "spectral-sphere-over-plane": "spectral: export refuses",
}


def test_the_table_names_every_builtin_truth_scene(tmp_path):
    """A new truth scene must be added to MITSUBA_SCENES or NOT_REPRESENTED."""
    from harness.transport.run import image_truth
    with_truth = {n for n in builtin_scenes() if image_truth(resolve_scene(n)) is not None}
    assert with_truth == {n for n, *_ in MITSUBA_SCENES} | set(NOT_REPRESENTED)
    for n in NOT_REPRESENTED:
        with pytest.raises(ValueError, match="spectral"):
            scene_xml(resolve_scene(n), tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name, spp, expected", MITSUBA_SCENES, ids=[n for n, *_ in MITSUBA_SCENES])
def test_mitsuba_renders_of_every_truth_scene_against_the_truth(tmp_path, name, spp, expected):
    assert _three_commands(tmp_path, name, RENDERS, spp) == expected


def _albedo_up_2_percent(xml: str) -> str:
    """The first diffuse reflectance in the file (the furnace's wall, the plane) times 1.02."""
    m = re.search(r'<rgb name="reflectance" value="([^"]+)"', xml)
    scaled = ", ".join(repr(1.02 * float(x)) for x in m.group(1).split(","))
    return xml[:m.start(1)] + scaled + xml[m.end(1):]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["box-furnace", "sphere-over-plane"])
def test_an_albedo_two_percent_off_is_caught(tmp_path, name):
    """The broken twin of the test above, at the same renders and spp: it has the power to see it."""
    spp = dict((n, s) for n, s, _ in MITSUBA_SCENES)[name]
    assert _three_commands(tmp_path, name, RENDERS, spp, edit=_albedo_up_2_percent) == DIFFER
