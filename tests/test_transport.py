"""Light transport end to end: the suite passes at the default seed, every broken twin is
caught, renders are reproducible to the byte whatever the work-group size or launch split,
the specialised kernel agrees with the generic one, and the EXR holds what the README says."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from harness.transport.cases import TransportCase
from harness.transport.images import ImageMoments, compare_renders
from harness.transport.kernel import TransportSpec, kernel_spec, render_sums
from harness.transport.scene import builtin_scenes, load_scene, resolve_scene


def cli(*args):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True,
                          env={**os.environ})


@pytest.mark.slow
def test_transport_suite_passes(tmp_path):
    r = cli("run", "transport", "--json", str(tmp_path / "t.json"), "--html", str(tmp_path / "t.html"))
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads((tmp_path / "t.json").read_text())
    cases = result["cases"]
    scenes = {c["scene"] for c in cases}
    assert set(builtin_scenes()) <= scenes
    references = {c["agrees_with"] for c in cases if c["agrees_with"]}
    for c in cases:
        assert c["verdict"] == "pass", c["reasons"]
        assert c["tests"] or c["id"] in references, f"{c['id']} has no statistical check"
    html = (tmp_path / "t.html").read_text()
    assert 'id="transport"' in html and "data:image/png;base64," in html and "https://" not in html


def test_broken_twins_are_caught(tmp_path):
    r = cli("run", "transport-broken", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    cases = json.loads((tmp_path / "b.json").read_text())["cases"]
    assert {c["defect"] for c in cases} == {"nee_no_light_cosine", "mis_double_count", "rr_no_division",
                                            "lossy_mirror", "pixel_offset", "free_flight_pdf", None}
    assert any(c["max_depth"] > 0 and c["expect"] is None for c in cases)     # a truncation not marked biased
    for c in cases:
        assert c["verdict"] == "fail", c["id"]


@pytest.fixture(scope="module")
def furnace():
    return resolve_scene("sphere-over-plane")


def test_same_seed_same_bytes_whatever_the_split(device, furnace):
    t = TransportSpec("path_nee", "power")
    a = render_sums(device, furnace, t, 16, 5, 11, local_size=8)
    b = render_sums(device, furnace, t, 16, 5, 11, local_size=1, paths_per_launch=16 * 37)
    c = render_sums(device, furnace, t, 16, 5, 11, local_size=16, paths_per_launch=16 * 512)
    for x in (b, c):
        assert np.array_equal(a.s1, x.s1) and np.array_equal(a.s2, x.s2) and a.segments == x.segments
    d = render_sums(device, furnace, t, 16, 6, 11)
    assert not np.array_equal(a.s1, d.s1)


def test_specialised_kernel_compiles_only_the_scene_features():
    s = resolve_scene("furnace")
    d = dict(kernel_spec(s, TransportSpec()).defines)
    assert d["HAS_SPHERE"] == "1" and d["HAS_SPHERE_LIGHT"] == "1" and d["HAS_DIFFUSE"] == "1"
    assert d["HAS_RECTANGLE"] == d["HAS_TRIANGLE"] == d["HAS_DIELECTRIC"] == d["HAS_POINT_LIGHT"] == "0"
    g = dict(kernel_spec(s, TransportSpec(generic=True)).defines)
    assert all(v == "1" for k, v in g.items() if k.startswith("HAS_")) and g["SCENE_IN_BUFFER"] == "1"


@pytest.mark.parametrize("name", ["mirror", "glass", "point-in-sphere"])
def test_specialised_and_generic_kernels_agree(device, name):
    s = resolve_scene(name)
    spec = TransportSpec("path_nee", "balance")
    a = render_sums(device, s, spec, 64, 1, 3)
    b = render_sums(device, s, TransportSpec("path_nee", "balance", generic=True), 64, 2, 3)
    t = compare_renders(ImageMoments.from_sums(a.s1, a.s2, a.s3, a.n), ImageMoments.from_sums(b.s1, b.s2, b.s3, b.n),
                        "generic", 1e-6)
    assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()


def test_render_writes_exr_png_json(tmp_path):
    oiio = pytest.importorskip("OpenImageIO")
    r = cli("render", "furnace", "--spp", "8", "--exr", str(tmp_path / "f.exr"), "--png", str(tmp_path / "f.png"),
            "--json", str(tmp_path / "f.json"))
    assert r.returncode == 0, r.stderr
    inp = oiio.ImageInput.open(str(tmp_path / "f.exr"))
    spec = inp.spec()
    px = inp.read_image(oiio.FLOAT)
    inp.close()
    assert tuple(spec.channelnames) == ("R", "G", "B", "variance.R", "variance.G", "variance.B")
    assert spec.getattribute("spp") == 8 and spec.getattribute("method") == "path_nee"
    assert "sphere_light" in spec.getattribute("features")
    j = json.loads((tmp_path / "f.json").read_text())
    assert j["paths_per_second"] > 0 and j["seconds"] > 0 and "sphere" in j["features"]
    assert np.allclose(px[..., :3], np.array(j["mean"]), rtol=1e-6)
    # every furnace pixel has the same truth, so the spread of pixel means across the image is
    # the variance of one pixel's mean: what the variance channels must hold (1024 pixels: ±10 %)
    ratio = np.var(px[..., :3], axis=(0, 1), ddof=1) / px[..., 3:].mean(axis=(0, 1))
    assert np.all((0.75 < ratio) & (ratio < 1.33)), ratio
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_block_tests_hold_their_level_over_seeds(tmp_path):
    """Under the null, raw block p-values over seeds are uniform (the block means are as normal
    as their sizes promise) and the family-wise rate stays at α."""
    from harness.calibrate import calibrate
    cases = tmp_path / "null.toml"
    cases.write_text("".join(
        f'[[case]]\nid = "{i}"\nestimator = "transport"\nscene = "{s}"\nmethod = "{m}"\nspp = 256\n'
        for i, s, m in [("bp", "box-furnace", "path"), ("bn", "box-furnace", "path_nee"),
                        ("sn", "sphere-over-plane", "path_nee")]))
    cal = calibrate([str(cases)], 20, alpha=0.01)
    b = cal["transport_blocks"]
    assert b["tests"] > 10000 and 0.005 < b["rate"] < 0.016 and 0.04 < b["rate_at_5_percent"] < 0.06, b
    assert b["uniformity_ks_p_value"] > 1e-3, b
    assert cal["family_wise"]["runs_with_a_false_alarm"] <= 2 and not cal["significant_excess"]


def test_agreement_checks_catch_a_broken_render(tmp_path):
    """The agreement checks' broken twin: on a scene with no truth, a render whose MIS weights
    double count must disagree with a correct render of the same scene."""
    cases = tmp_path / "agree.toml"
    cases.write_text('[[case]]\nid = "ref"\nestimator = "transport"\nscene = "mirror"\nmethod = "path"\nspp = 2048\n'
                     '[[case]]\nid = "twin"\nestimator = "transport"\nscene = "mirror"\nmethod = "path_nee"\n'
                     'mis = "balance"\nspp = 512\ndefect = "mis_double_count"\nagrees_with = "ref"\n')
    r = cli("run", str(cases), "--json", str(tmp_path / "a.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    twin = next(c for c in json.loads((tmp_path / "a.json").read_text())["cases"] if c["id"] == "twin")
    failed = {k["name"] for k in twin["checks"] if k["outcome"] == "fail"}
    assert {"agreement", "agreement_image"} <= failed, twin["checks"]
