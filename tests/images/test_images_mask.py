"""A truth's `mask` channel (0: no truth there): `images` leaves those pixels out, says how many,
and judges the others exactly as before. Level 0.01 (the command's default); fixed seeds."""
import json

import numpy as np
import pytest

from harness.cli import main
from harness.images.io import write_channels, write_exr

H, W, SEM = 64, 64, 0.01


def _files(tmp_path, wrong: str, masked: bool = True, stack: bool = False):
    """A truth whose left half is masked out (its values there garbage: NaN), and a render, noisy
    about the truth, 5 % (5 standard errors a pixel) too bright in one half: one file with its
    variances, or a stack of 8 renders whose mean has that standard error."""
    rng = np.random.default_rng(7)
    truth = np.full((H, W, 3), 0.5)
    mask = np.ones((H, W, 1))
    if masked:
        mask[:, : W // 2] = 0
    values = np.where(mask > 0, truth, np.nan)
    write_channels(tmp_path / "truth.exr", np.concatenate([values, mask], axis=-1), ("R", "G", "B", "mask"))
    half = (slice(None), slice(0, W // 2)) if wrong == "left" else (slice(None), slice(W // 2, None))
    if stack:
        (tmp_path / "renders").mkdir()
        for k in range(8):
            r = truth + rng.normal(0, SEM * np.sqrt(8), truth.shape)
            r[half] *= 1.05
            write_channels(tmp_path / "renders" / f"r{k}.exr", r, ("R", "G", "B"))
        return str(tmp_path / "renders"), str(tmp_path / "truth.exr")
    render = truth + rng.normal(0, SEM, truth.shape)
    render[half] *= 1.05
    write_exr(tmp_path / "render.exr", render, np.full(truth.shape, SEM ** 2), {"spp": 64})
    return str(tmp_path / "render.exr"), str(tmp_path / "truth.exr")


@pytest.mark.parametrize("stack", [False, True], ids=["file", "stack"])
@pytest.mark.parametrize("wrong, verdict", [("left", 0), ("right", 1)])
def test_pixels_without_truth_are_left_out(tmp_path, capsys, wrong, verdict, stack):
    render, truth = _files(tmp_path, wrong, stack=stack)
    assert main(["images", render, truth, "--out", str(tmp_path / "page")]) == verdict
    out = capsys.readouterr().out
    assert f"{H * W // 2} of {H * W} pixels left out by the mask" in out
    assert json.loads((tmp_path / "page" / "summary.json").read_text())["masked_pixels"] == H * W // 2


def test_without_the_mask_the_same_render_fails(tmp_path, capsys):
    """The twin: the error in the left half is found when nothing masks it out."""
    render, truth = _files(tmp_path, "left", masked=False)
    assert main(["images", render, truth, "--out", str(tmp_path / "page")]) == 1
    assert "left out by the mask" not in capsys.readouterr().out


def test_a_mask_that_is_not_zero_or_one_is_refused(tmp_path, capsys):
    write_channels(tmp_path / "t.exr", np.concatenate([np.full((8, 8, 3), 0.5), np.full((8, 8, 1), 0.5)], -1),
                   ("R", "G", "B", "mask"))
    write_exr(tmp_path / "r.exr", np.full((8, 8, 3), 0.5), np.full((8, 8, 3), 1e-4), {"spp": 64})
    assert main(["images", str(tmp_path / "r.exr"), str(tmp_path / "t.exr"), "--out", str(tmp_path / "p")]) == 2
    assert "`mask` channel must be 0" in capsys.readouterr().err
