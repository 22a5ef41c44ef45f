"""`truth SCENE --exr`: a scene's derived truth as an exact reference that `images` reads, so that
any renderer's render of the scene can be judged against it."""
import numpy as np

from harness.cli import main
import OpenImageIO as oiio

from harness.images.inputs import read_picture
from harness.images.io import write_exr
from harness.transport.truth import derive_image_truth
from harness.transport.scene_files import resolve_scene


def test_truth_exr_is_an_exact_reference_that_catches_a_two_percent_error(tmp_path, capsys):
    truth, ours, bright = tmp_path / "truth.exr", tmp_path / "ours.exr", tmp_path / "bright.exr"
    assert main(["truth", "mesh-light", "--exr", str(truth), "--png", str(tmp_path / "t.png")]) == 0
    channels = read_picture(truth).channels
    inp = oiio.ImageInput.open(str(truth))
    attrs = {k: inp.spec().getattribute(k) for k in ("truth_source", "scene")}
    inp.close()
    assert set(channels) == {"R", "G", "B", "error.R", "error.G", "error.B", "mask"}
    assert np.all(channels["mask"] == 1)          # this truth covers every pixel
    expected = derive_image_truth(resolve_scene("mesh-light")).mean
    assert np.allclose(np.stack([channels[c] for c in "RGB"], axis=-1), expected, rtol=1e-6)
    assert attrs["truth_source"] == "quadrature" and attrs["scene"] == "mesh-light"
    assert main(["render", "mesh-light", "--spp", "256", "--exr", str(ours)]) == 0
    assert main(["images", str(ours), str(truth), "--out", str(tmp_path / "same")]) == 0
    # the same render 2 % too bright, with its variances: must be told apart from the truth
    c = read_picture(ours).channels
    mean = np.stack([c[k] for k in "RGB"], axis=-1)
    sem2 = np.stack([c[f"variance.{k}"] for k in "RGB"], axis=-1)
    write_exr(bright, 1.02 * mean, sem2, {"spp": 256})
    assert main(["images", str(bright), str(truth), "--out", str(tmp_path / "bright")]) == 1


def test_a_scene_without_a_truth_is_refused(tmp_path, capsys):
    assert main(["truth", "cornell-box", "--exr", str(tmp_path / "t.exr")]) == 2
    err = capsys.readouterr().err
    assert "has no derived truth" in err and not (tmp_path / "t.exr").exists()
