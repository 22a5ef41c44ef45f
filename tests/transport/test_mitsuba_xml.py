"""Our truth scenes out to Mitsuba 3's XML, rendered there, and judged by `images` against `truth`:
the three-command workflow a user of another renderer follows."""
import numpy as np
import pytest

from tests.helpers import MITSUBA_OPTIONAL

mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)

from harness.cli import main  # noqa: E402
from harness.transport import mitsuba_ref  # noqa: E402
from harness.transport.scene_files import resolve_scene  # noqa: E402


@pytest.mark.parametrize("name", ["furnace", "mesh-furnace", "cornell-box-mesh", "fog-box", "rough-sphere"])
def test_the_xml_renders_as_the_dict_does(tmp_path, name):
    mi.set_variant("scalar_rgb")
    assert main(["export", name, "--mitsuba", str(tmp_path / "s.xml"), "--spp", "4"]) == 0
    a = np.array(mi.render(mi.load_file(str(tmp_path / "s.xml")), spp=4, seed=3))
    b = np.array(mi.render(mi.load_dict(mitsuba_ref.to_mitsuba(resolve_scene(name), 4)), spp=4, seed=3))
    assert a.shape == b.shape and np.mean(np.isclose(a, b, rtol=1e-4, atol=1e-5)) > 0.999


def _mitsuba_renders(xml, folder, renders=4, spp=64):
    mi.set_variant("scalar_rgb")
    scene = mi.load_file(str(xml))
    folder.mkdir()
    for k in range(renders):
        mi.Bitmap(mi.render(scene, spp=spp, seed=k)).write(str(folder / f"r{k}.exr"))


@pytest.mark.parametrize("name, agrees", [("mesh-furnace", True), ("furnace", False)])
def test_export_render_elsewhere_and_judge_against_the_truth(tmp_path, name, agrees):
    """Mitsuba 3.9.1 overestimates the light inside an emitting analytic sphere (NEE with MIS,
    ~1.9 % a bounce): the three commands catch it in `furnace`, and pass its mesh twin."""
    xml, truth, renders = tmp_path / "s.xml", tmp_path / "truth.exr", tmp_path / "mitsuba"
    assert main(["export", name, "--mitsuba", str(xml)]) == 0
    _mitsuba_renders(xml, renders)
    assert main(["truth", name, "--exr", str(truth)]) == 0
    assert main(["images", str(renders), str(truth), "--out", str(tmp_path / "page")]) == (0 if agrees else 1)
