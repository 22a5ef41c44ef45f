"""Light transport end to end: the suite passes at the default seed, every broken twin is
caught, renders are reproducible to the byte whatever the work-group size or launch split,
the specialised kernel agrees with the generic one, and the EXR holds what the README says."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from harness.images.stats import compare_renders
from harness.transport.launch import render_sums
from harness.transport.scene_files import builtin_scenes, resolve_scene
from harness.transport.source import TransportSpec, kernel_spec
from tests.helpers import CAUGHT_BY, catching_check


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
    # the suite's power promise: each case alone (at 1 %), against its truth or the render it
    # agrees with, finds a 5 % bias uniform over a block and 0.5 % over the image, or its
    # description says why not ("resolves only")
    weak = [(c["id"], t["detectable_relative_bias_alone"], t["image_detectable_relative_bias_alone"])
            for c in cases for t in c["tests"] if "resolves only" not in c["description"]
            and not (t["detectable_relative_bias_alone"] <= 0.05 and t["image_detectable_relative_bias_alone"] <= 0.005)]
    assert not weak, weak
    html = (tmp_path / "t.html").read_text()
    assert 'id="transport"' in html and "data:image/png;base64," in html and "https://" not in html


@pytest.mark.slow      # the transport-broken suite: about 2 minutes
def test_broken_twins_are_caught(tmp_path):
    r = cli("run", "transport-broken", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    cases = json.loads((tmp_path / "b.json").read_text())["cases"]
    from harness.transport.abi import DEFECTS
    assert {c["defect"] for c in cases} == {d for d in DEFECTS if d} | {None}
    assert any(c["max_depth"] > 0 and c["expect"] is None and c["defect"] is None and
               not c["id"].startswith("reference-") for c in cases)     # a truncation not marked biased
    assert {d for d in DEFECTS if d} <= set(CAUGHT_BY), "name the check that catches a new defect in CAUGHT_BY"
    for c in cases:
        # reference-* are correct renders a twin is compared with; a twin fails the check its defect names
        if c["id"].startswith("reference-"):
            assert c["verdict"] == "pass", c["id"]
            continue
        outcomes = {k["name"]: k["outcome"] for k in c["checks"]}
        assert c["verdict"] == "fail" and outcomes[catching_check(c["id"], c["defect"])] == "fail", (c["id"], outcomes)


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


@pytest.mark.parametrize("method", ["light", "bdpt"])
def test_splatting_same_bytes_whatever_the_work_group(device, furnace, method):
    """Splatting is reproducible: each batch image has one writer, adding in a fixed order."""
    t = TransportSpec(method, "power" if method == "bdpt" else "none", 3 if method == "bdpt" else -1)
    a = render_sums(device, furnace, t, 8, 5, 11, local_size=8)
    for ls in (1, 16):
        b = render_sums(device, furnace, t, 8, 5, 11, local_size=ls)
        assert np.array_equal(a.batches, b.batches) and a.segments == b.segments
    assert a.batches.shape == (64, 48, 48, 3) and a.paths == 64 * 48 * 48      # spp rounds up to whole batches
    assert not np.array_equal(a.s1, render_sums(device, furnace, t, 8, 6, 11).s1)


@pytest.mark.parametrize("method, spp, split", [("path_nee", 64, 24), ("light", 512, 256)])
def test_a_render_in_two_sample_ranges_is_the_render_of_all(device, furnace, method, spp, split):
    """A sequential run's looks: samples [0, split) then [split, spp) hold the samples of the one
    render of spp (the same counts; sums equal to float64 rounding: partial sums added in another
    order). A splatting render's ranges are whole paths per batch: 256 batches here, so 256 spp."""
    from harness.transport.launch import extend_part, join_parts, render_part
    t = TransportSpec(method, "power" if method == "path_nee" else "none")
    whole = render_sums(device, furnace, t, spp, 5, 11)
    unit = (0, whole.batches.shape[0]) if whole.batches is not None else (0, whole.n.size)
    a = render_part(device, furnace, t, split, 5, 11, unit, case_spp=spp)
    b = render_part(device, furnace, t, spp - split, 5, 11, unit, sample0=split, case_spp=spp)
    both = join_parts(furnace, t, spp, [extend_part(a, b)])
    assert np.array_equal(both.n, whole.n) and both.paths == whole.paths and both.segments == whole.segments
    assert np.allclose(both.s1, whole.s1, rtol=1e-12, atol=0) and np.allclose(both.s2, whole.s2, rtol=1e-12, atol=0)
    assert not np.allclose(join_parts(furnace, t, split, [a]).s1, whole.s1, rtol=1e-6)


def test_splat_batches_as_memory_and_spp_allow():
    """256 batches where 128 MiB of float64 RGB images hold them and spp reaches them; never
    fewer than 64 (spp then rounds up), a power of two."""
    from harness.transport.launch import splat_batches
    assert splat_batches(32, 32, 1024) == 256 and splat_batches(32, 32, 128) == 128
    assert splat_batches(32, 32, 8) == 64 and splat_batches(48, 48, 100) == 64
    assert splat_batches(256, 256, 4096) == 64          # 1.5 MiB an image: 85 fit
    assert splat_batches(160, 160, 4096) == 128         # 0.59 MiB: 218 fit


def test_light_tracing_refuses_scenes_whose_camera_sees_a_delta_surface():
    from harness.core.errors import CaseError
    from harness.transport.cases import transport_case
    for name in ("glass-furnace", "mirror-furnace", "glass"):
        with pytest.raises(CaseError, match="method 'light' cannot render .*delta surface") as e:
            transport_case({"id": "x", "estimator": "transport", "scene": name, "method": "light"}, "c.toml: x",
                           None)
        assert "field 'method'" in str(e.value) and "path_nee" in str(e.value)
    transport_case({"id": "x", "estimator": "transport", "scene": "caustic", "method": "light"}, "c.toml: x", None)


def test_specialised_kernel_compiles_only_the_scene_features():
    s = resolve_scene("furnace")
    d = dict(kernel_spec(s, TransportSpec()).defines)
    assert d["HAS_SPHERE"] == "1" and d["HAS_SPHERE_LIGHT"] == "1" and d["HAS_DIFFUSE"] == "1"
    assert d["HAS_RECTANGLE"] == d["HAS_TRIANGLE"] == d["HAS_DIELECTRIC"] == d["HAS_POINT_LIGHT"] == "0"
    g = dict(kernel_spec(s, TransportSpec(generic=True)).defines)
    colour = ("HAS_SPECTRAL", "HAS_DISPERSION")     # the colour model is the scene's, generic or not
    assert all(v == "1" for k, v in g.items() if k.startswith("HAS_") and k not in colour)
    assert g["SCENE_IN_BUFFER"] == "1" and g["HAS_SPECTRAL"] == g["HAS_DISPERSION"] == "0"


@pytest.mark.parametrize("name, defect", [("mirror", ""), ("glass", ""), ("point-in-sphere", ""),
                                          ("mirror", "generic_light_count")],
                         ids=["mirror", "glass", "point-in-sphere", "broken-generic-mirror"])
def test_specialised_and_generic_kernels_agree(device, name, defect):
    """The generic kernel (every feature on, the scene from its buffer) renders what the
    specialised one does; its twin, a defect compiled into the generic kernel only (its light
    pick over the primitives: point-in-sphere's one primitive is its one light, so it is shown
    on the mirror), must disagree."""
    s = resolve_scene(name)
    spec = TransportSpec("path_nee", "balance", defect=defect)
    a = render_sums(device, s, spec, 64, 1, 3)
    b = render_sums(device, s, TransportSpec("path_nee", "balance", generic=True, defect=defect), 64, 2, 3)
    t = compare_renders(a.moments(), b.moments(),
                        "generic", 1e-6)
    if defect:
        assert t.p_value < 1e-6 and t.image_p_value < 1e-6, t.summary()
    else:
        assert t.p_value > 1e-3 and t.image_p_value > 1e-3, t.summary()


def test_bdpt_tails_found_once_give_the_per_connection_numbers(device):
    """Where every BSDF is diffuse or delta BDPT finds what a connection's MIS sum reads behind its
    ends once per vertex (bdpt_connect.h, REV_FIXED); the generic kernel, microfacets compiled in,
    finds it at every connection. The same seed must give the same image but for float rounding
    (measured: 1e-7 relative at most), so a tail read from the wrong vertex cannot hide."""
    s = resolve_scene("cornell-box")
    a = render_sums(device, s, TransportSpec("bdpt"), 2, 5, 1).moments().mean
    b = render_sums(device, s, TransportSpec("bdpt", generic=True), 2, 5, 1).moments().mean
    assert np.allclose(a, b, rtol=1e-5, atol=1e-9), float(np.max(np.abs(a - b)))


def test_render_writes_exr_png_json(tmp_path):
    import OpenImageIO as oiio          # a hard dependency: absent, this fails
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
    # the variance of one pixel's mean: what the variance channels must hold. For normal pixel
    # means the ratio is χ²(1023)/1023 (1024 pixels), sd 4.4 %: bounded at its 1e-4 quantiles,
    # 0.84..1.17. (R's means are heavier-tailed, but its variance channels move with them: over seeds
    # 1..8 the ratios lay in 0.94..1.05, sd 3 %, every channel.)
    n = px.shape[0] * px.shape[1]
    ratio = np.var(px[..., :3], axis=(0, 1), ddof=1) / px[..., 3:].mean(axis=(0, 1))
    lo, hi = stats.chi2.ppf(1e-4, n - 1) / (n - 1), stats.chi2.isf(1e-4, n - 1) / (n - 1)
    assert np.all((lo < ratio) & (ratio < hi)), (ratio, lo, hi)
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
    # ~8000 block tests (blocks sized by stats.block_side): a 1 % rate's sd is 0.11 %, so the band is
    # −4.5 to +5.5 sd, and 4–6 % at 5 % is ±4 sd
    assert b["tests"] > 6000 and 0.005 < b["rate"] < 0.016 and 0.04 < b["rate_at_5_percent"] < 0.06, b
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


def test_bdpt_strategy_images_partition_the_render(device):
    """Each strategy's weighted image, as the report shows them, adds up to the render itself:
    every contribution goes to exactly one strategy's picture."""
    from harness.transport.launch import _splat, strategies_of
    s = resolve_scene("box-furnace")
    t = TransportSpec("bdpt", "power", 3, strategy_images=True)
    images, *_ = _splat(device, s, t, 1, 2, "", None, 1, 1, 1 + len(strategies_of(3)), None,
                        (0, 8 * s.camera.width * s.camera.height))
    assert len(strategies_of(3)) == 9 and images.shape[1] == 10
    assert np.allclose(images[0, 0], images[0, 1:].sum(axis=0), rtol=1e-5, atol=1e-9)
    assert all(images[0, i].mean() > 0 for i in range(1, 10))       # every strategy carries light here


@pytest.mark.slow      # nine BDPT kernels, one per strategy compiled alone
def test_bdpt_strategy_images_carry_the_strategy_they_are_named_for(device):
    """The kernel writes strategy (s, t)'s picture at STRATEGY_INDEX(s, t) (bdpt.cl) and the host
    names picture i strategies_of(depth)[i] (launch.py): the two orders are written twice, so each
    picture must look like a render of its strategy alone (MIS-weighted, other seeds), and unlike
    every other picture, pixel by pixel."""
    from harness.transport.launch import strategy_images
    s = resolve_scene("box-furnace")
    pictures = strategy_images(device, s, TransportSpec("bdpt", "power", 3), 256, 1, 2)
    for st in pictures:
        alone = render_sums(device, s, TransportSpec("bdpt", "power", 3, strategies=(st,)), 256, 5, 3).moments().mean
        rel = {k: float(np.sqrt(np.mean((im - alone) ** 2) / np.mean(alone ** 2))) for k, im in pictures.items()}
        others = min(v for k, v in rel.items() if k != st)
        assert rel[st] < 0.5 * others, (st, rel)


def test_bdpt_weights_across_specular_chains_beat_each_strategy(device):
    """The caustic's light reaches the camera by 4-segment paths through the glass ball, which
    only (0, 5) (the camera path hits the light) and (4, 1) (light tracing) can sample. Weights
    from the proper density ratio, the geometry factors of delta-reached vertices kept, give a
    combination with less variance than either alone; dropping those factors (pbrt's remap of 0
    to 1) gave 106 per sample against (0, 5)'s 107 and (4, 1)'s 66."""
    s = resolve_scene("caustic")
    row = tuple((a, 5 - a) for a in range(5))

    def var(spec):
        r = render_sums(device, s, spec, 512, 3, 9)
        return r.variance_per_spp(r.moments())
    mis = var(TransportSpec("bdpt", "power", 4, strategies=row))
    alone = [var(TransportSpec("bdpt", "none", 4, strategies=(st,))) for st in ((0, 5), (4, 1))]
    assert mis < 0.8 * min(alone), (mis, alone)
