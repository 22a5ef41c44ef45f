"""`python -m harness images`: renders nobody here made (Mitsuba 3) against each other and against
ours; exact references, sums, bad inputs; calibration of its p-values under the null; the BH map;
the page. Statistical tests use fixed seeds and state their levels."""
import copy
import json
import math
import tomllib

import numpy as np
import pytest
from scipy import stats

from harness.cli import main
from harness.images.compare import benjamini_hochberg
from harness.images.io import write_channels, write_exr
from harness.images.stats import ImageMoments, compare_renders, compare_to_truth
from tests.helpers import MITSUBA_OPTIONAL

RGB = ("R", "G", "B")


def images(capsys, *args):
    """Run the command: (exit code, stdout, stderr)."""
    code = main(["images", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def summary(out_dir):
    return json.loads((out_dir / "summary.json").read_text())


def gaussian_stack(folder, truth, renders, sigma, rng, shift=0.0):
    for k in range(renders):
        write_channels(folder / f"r{k:02d}.exr", truth + shift + rng.normal(0, sigma, truth.shape), RGB)
    return folder


# --- Mitsuba 3: an independent renderer ------------------------------------------------------

SIZE, SPP, RENDERS = 64, 128, 16    # 64×64 px, 16 independent renders of 128 spp a stack


def _cornell(size, albedo_wall=None, albedo=1.0):
    from harness.transport.scene_files import SCENES_DIR, parse_scene
    d = tomllib.loads((SCENES_DIR / "cornell-box.toml").read_text())
    d["camera"] |= {"width": size, "height": size}
    if albedo_wall is not None:
        d = copy.deepcopy(d)
        bsdf = d["shape"][albedo_wall]["bsdf"]
        bsdf["reflectance"] = [albedo * x for x in bsdf["reflectance"]]
    return parse_scene(d, "cornell-box-64", "cornell-box")


def _mitsuba_stack(folder, seed0, max_depth=-1, rfilter="box", size=SIZE, spp=SPP, renders=RENDERS, **scene):
    from harness.transport import mitsuba_ref
    s = _cornell(size, **scene)
    for k in range(renders):
        img = mitsuba_ref.render(s, spp=spp, seed=seed0 + k, max_depth=max_depth, rfilter=rfilter)
        write_channels(folder / f"mitsuba-{k:02d}.exr", img, RGB)
    return folder


@pytest.fixture(scope="module")
def mitsuba_reference(tmp_path_factory):
    pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    return _mitsuba_stack(tmp_path_factory.mktemp("mitsuba-ref"), 100)


# the back wall is the largest surface in view; 2 % of its albedo moves every channel
MITSUBA_CASES = {
    "other-seeds": ({}, 0),
    "back-wall-albedo-2%": ({"albedo_wall": 3, "albedo": 1.02}, 1),
    "max-depth-3": ({"max_depth": 3}, 1),
    "gaussian-filter": ({"rfilter": "gaussian"}, 1),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", MITSUBA_CASES)
def test_mitsuba_renders(capsys, tmp_path, mitsuba_reference, name):
    """Two Mitsuba stacks of cornell-box: the same scene with other seeds must pass (α = 0.01);
    each change must fail by a clear margin: p < 1e-4, 100× below α (the albedo's p is ~1e-6 at
    the default 4×4 blocks; with --block 16 its blocks see 16× the samples and p falls below 1e-12)."""
    kwargs, expect = MITSUBA_CASES[name]
    test = _mitsuba_stack(tmp_path / "test", 1000, **kwargs)
    code, out, err = images(capsys, test, mitsuba_reference, "--out", tmp_path / "report")
    s = summary(tmp_path / "report")
    print(name, s["summary"])
    assert code == expect, out + err
    assert s["block_side"] * s["blocks_x"] >= SIZE and s["distribution"].startswith("Student")
    if expect:
        assert s["p_value"] < 1e-4, s["summary"]
    else:
        assert s["p_value"] > 0.01 and s["detectable_relative_bias"] < 0.05, s["summary"]
    if "albedo" in name:
        images(capsys, test, mitsuba_reference, "--block", "16", "--out", tmp_path / "coarse")
        coarse = summary(tmp_path / "coarse")
        print(name, "--block 16:", coarse["summary"])
        assert coarse["p_value"] < 1e-12, coarse["summary"]


def test_mitsuba_small_and_quick(capsys, tmp_path):
    """32×32, 8 renders of 16 spp a stack (a second): other seeds pass, max_depth 3 fails (α = 0.01)."""
    pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    small = {"size": 32, "spp": 16, "renders": 8}
    ref, same, short = (_mitsuba_stack(tmp_path / k, s, **small, **kw) for k, s, kw in
                        (("ref", 1, {}), ("same", 100, {}), ("short", 200, {"max_depth": 3})))
    assert images(capsys, same, ref, "--out", tmp_path / "r1")[0] == 0
    assert images(capsys, short, ref, "--out", tmp_path / "r2")[0] == 1
    assert summary(tmp_path / "r2")["p_value"] < 1e-6


@pytest.mark.slow
def test_ours_agrees_with_mitsuba(capsys, tmp_path, mitsuba_reference):
    """Our path tracer (one EXR with variance channels and an spp attribute) against Mitsuba's
    stack: the same image at α = 0.01."""
    from harness.transport.render import render
    from harness.transport.scene_files import SCENES_DIR
    toml = (SCENES_DIR / "cornell-box.toml").read_text()
    toml = toml.replace("width = 256", f"width = {SIZE}").replace("height = 256", f"height = {SIZE}")
    (tmp_path / "cb.toml").write_text(toml)
    render(str(tmp_path / "cb.toml"), method="path_nee", mis="power", spp=RENDERS * SPP, seed=5, max_depth=-1,
           exr=tmp_path / "ours.exr", png=None, json_path=None)
    code, out, err = images(capsys, tmp_path / "ours.exr", mitsuba_reference, "--out", tmp_path / "report")
    s = summary(tmp_path / "report")
    print(s["summary"])
    assert code == 0, out + err
    assert s["test"]["kind"] == "mean+variance" and s["test"]["spp"] == RENDERS * SPP


# --- inputs, synthetic ----------------------------------------------------------------------

@pytest.fixture
def truth():
    return np.random.default_rng(11).uniform(0.2, 1.0, size=(48, 40, 3))


def test_one_sample_against_an_exact_reference(capsys, tmp_path, truth):
    """A mean with variances against an exact image (no variance channels): z tests, pass; 1 %
    too bright fails (the detectable bias is below 1 % here). Level 0.01."""
    rng = np.random.default_rng(2)
    write_channels(tmp_path / "truth.exr", truth, RGB)
    sem = 0.005
    write_exr(tmp_path / "m.exr", truth + rng.normal(0, sem, truth.shape), np.full(truth.shape, sem ** 2), {"spp": 64})
    write_exr(tmp_path / "b.exr", 1.01 * truth + rng.normal(0, sem, truth.shape), np.full(truth.shape, sem ** 2),
              {"spp": 64})
    code, _, err = images(capsys, tmp_path / "m.exr", tmp_path / "truth.exr", "--out", tmp_path / "r1")
    s = summary(tmp_path / "r1")
    assert code == 0, err
    assert s["one_sample"] and s["reference"]["kind"] == "exact" and s["distribution"] == "normal"
    # derived: 8×8 blocks (4096 samples at 64 spp) of standard error sem/8, 90 tests at α/2 (the
    # other half is the image's), power 0.8: (z(1 − 0.005/180) + z(0.8))·sem/8 = 0.51 % of the mean
    assert s["block_side"] == 8 and s["blocks"] == 30
    q = stats.norm.isf(0.005 / 180) + stats.norm.ppf(0.8)
    assert math.isclose(s["detectable_relative_bias"], q * sem / 8 / truth.mean(), rel_tol=1e-3)
    code, _, _ = images(capsys, tmp_path / "b.exr", tmp_path / "truth.exr", "--out", tmp_path / "r2")
    assert code == 1 and summary(tmp_path / "r2")["image_p"] < 1e-6


def test_variance_in_a_second_file(capsys, tmp_path, truth):
    rng = np.random.default_rng(3)
    write_channels(tmp_path / "mean.exr", truth + rng.normal(0, 0.01, truth.shape), RGB)
    write_channels(tmp_path / "var.exr", np.full(truth.shape, 1e-4), RGB)
    write_channels(tmp_path / "truth.exr", truth, RGB)
    code, _, err = images(capsys, tmp_path / "mean.exr", tmp_path / "truth.exr", "--test-variance",
                          tmp_path / "var.exr", "--out", tmp_path / "r")
    assert code == 0, err
    s = summary(tmp_path / "r")
    assert s["block_side"] == 8 and "no sample count" in s["side_reason"]


def test_sums_and_sums_of_squares(capsys, tmp_path, truth):
    """Per-pixel sums of 32 exponential samples (skewness 2): sum.*, sum2.*, sum3.* and a count
    channel; or sums with an spp attribute. Both pass against the truth; 3 % bias fails. Level 0.01."""
    rng = np.random.default_rng(4)
    H, W, _ = truth.shape

    def sums(path, mean, count_channel):
        x = rng.exponential(1.0, size=(H, W, 3, 32)) * mean[..., None]
        chans = [x.sum(-1), (x ** 2).sum(-1), (x ** 3).sum(-1)]
        names = [f"{k}.{c}" for k in ("sum", "sum2", "sum3") for c in RGB]
        if count_channel:
            write_channels(path, np.concatenate(chans + [np.full((H, W, 1), 32.0)], axis=-1), (*names, "count"))
        else:
            write_channels(path, np.concatenate(chans[:2], axis=-1), tuple(names[:6]), {"spp": 32})

    write_channels(tmp_path / "truth.exr", truth, RGB)
    sums(tmp_path / "count.exr", truth, True)
    sums(tmp_path / "spp.exr", truth, False)
    sums(tmp_path / "biased.exr", 1.03 * truth, True)
    for name, expect in (("count", 0), ("spp", 0), ("biased", 1)):
        code, _, err = images(capsys, tmp_path / f"{name}.exr", tmp_path / "truth.exr", "--out", tmp_path / name)
        s = summary(tmp_path / name)
        assert code == expect, (name, err, s["summary"])
        assert s["test"]["kind"] == "sums" and s["test"]["spp"] == 32
    # 4096 samples a block (128 px) first: side 16, 27 tests (x = 3.56), whose block means' skewness
    # (90 % quantile 0.037) is within the tail rule's 0.040; but they would find 5.2 % of the mean
    # (over BLOCK_TARGET; the exponential's variance grows with the pixel's mean), so side 32: 4.2 %
    assert summary(tmp_path / "count")["block_side"] == 32


def test_stack_by_glob_and_comma_list(capsys, tmp_path, truth):
    rng = np.random.default_rng(5)
    gaussian_stack(tmp_path / "a", truth, 6, 0.05, rng)
    gaussian_stack(tmp_path / "b", truth, 6, 0.05, rng)
    files = ",".join(str(p) for p in sorted((tmp_path / "b").iterdir()))
    code, _, err = images(capsys, str(tmp_path / "a" / "r*.exr"), files, "--out", tmp_path / "r")
    assert code == 0, err
    s = summary(tmp_path / "r")
    assert s["test"]["renders"] == 6 and s["reference"]["renders"] == 6 and s["test"]["kind"] == "stack"
    assert 5 <= s["median_dof"] <= 10      # Welch–Satterthwaite between 5 and 10 for two stacks of 6


def _write_bad(tmp_path, truth, kind):
    p = tmp_path / f"{kind}.exr"
    if kind == "size":
        write_exr(p, truth[:-1], np.full_like(truth[:-1], 1e-4), {})
    elif kind == "channels":
        write_channels(p, truth[..., :2], ("X", "Y"))
    elif kind == "nan":
        bad = truth.copy()
        bad[3, 5, 1] = np.nan
        write_exr(p, bad, np.full_like(truth, 1e-4), {})
    elif kind == "unreadable":
        p.write_bytes(b"this is not an image\n")
    elif kind == "no-variance":
        write_channels(p, truth, RGB)
    elif kind == "negative-variance":
        write_exr(p, truth, np.full_like(truth, -1e-4), {})
    elif kind == "missing":
        p = tmp_path / "missing.exr"
    return p


@pytest.mark.parametrize("kind, words", [
    ("size", "render both at the same resolution"), ("channels", "needs R, G, B"),
    ("nan", "NaN or infinite"), ("unreadable", "cannot read"), ("no-variance", "cannot be tested"),
    ("negative-variance", "negative variance"), ("missing", "no such file")])
def test_bad_inputs_exit_2_with_one_line(capsys, tmp_path, truth, kind, words):
    write_channels(tmp_path / "ref.exr", truth, RGB)
    bad = _write_bad(tmp_path, truth, kind)
    code, out, err = images(capsys, bad, tmp_path / "ref.exr", "--out", tmp_path / "r")
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("mc-harness: ") and str(bad) in err, err
    assert words in err, err
    assert not (tmp_path / "r").exists()


def test_bad_stack_member_and_empty_folder(capsys, tmp_path, truth):
    rng = np.random.default_rng(6)
    gaussian_stack(tmp_path / "a", truth, 3, 0.05, rng)
    write_channels(tmp_path / "a" / "r99.exr", truth[:10], RGB)
    write_channels(tmp_path / "ref.exr", truth, RGB)
    code, _, err = images(capsys, tmp_path / "a", tmp_path / "ref.exr")
    assert code == 2 and "r99.exr" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "empty").mkdir()
    code, _, err = images(capsys, tmp_path / "empty", tmp_path / "ref.exr")
    assert code == 2 and "no image files" in err


# --- calibration under the null -------------------------------------------------------------

def _stack_moments(x):
    n = x.shape[0]
    return ImageMoments(x.mean(0), x.var(0, ddof=1) / n, np.full(x.shape[1:], np.nan), np.full(x.shape[1:3], n),
                        batches=x)


@pytest.mark.parametrize("renders", [4, 16])
def test_stack_p_values_are_uniform_under_the_null(renders):
    """Two stacks of `renders` Gaussian renders of one truth, unequal noise (Welch's case), 150
    seeds: raw block p-values (t with Welch–Satterthwaite dof) and whole-image p-values are
    uniform by Kolmogorov–Smirnov at level 1e-3, and the verdict's false alarms at 5 % stay
    within a binomial 99.9 % range."""
    rng = np.random.default_rng(20 + renders)
    truth = rng.uniform(0.5, 2.0, size=(16, 16, 3))
    ps, image_ps, verdicts = [], [], []
    for _ in range(150):
        a = _stack_moments(truth + rng.normal(0, 0.3, (renders, 16, 16, 3)))
        b = _stack_moments(truth + rng.normal(0, 0.1, (renders, 16, 16, 3)))
        t = compare_renders(a, b, "b", 0.0, side=4, student=True)
        ps.extend(t.p.ravel())
        image_ps.extend(t.image_p)
        verdicts.append(t.p_value <= 0.05)
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    assert stats.kstest(image_ps, "uniform").pvalue > 1e-3
    assert sum(verdicts) <= stats.binom.ppf(0.999, 150, 0.05)


def test_normal_null_p_values_and_one_sample():
    """Means with known variances against an exact truth (z): uniform at KS level 1e-3."""
    rng = np.random.default_rng(8)
    truth = rng.uniform(0.5, 2.0, size=(16, 16, 3))
    ps = []
    for _ in range(100):
        m = ImageMoments(truth + rng.normal(0, 0.05, truth.shape), np.full(truth.shape, 0.05 ** 2),
                         np.full(truth.shape, np.nan), np.full((16, 16), 64))
        ps.extend(compare_to_truth(m, truth, np.zeros_like(truth), 0.0, side=2).p.ravel())
    assert stats.kstest(ps, "uniform").pvalue > 1e-3


def test_benjamini_hochberg_and_its_map(capsys, tmp_path):
    """BH q-values equal scipy's; a brighter square of 16×16 px in a 64×64 image is found by
    the FDR map (at q = 0.05: at least 12 of its 16 blocks) and little else is; over 40 seeds, the
    proportion of false discoveries averages at most 8 % (nominal 5 %)."""
    rng = np.random.default_rng(9)
    p = rng.uniform(size=(5, 7, 3)) ** 3
    assert np.allclose(benjamini_hochberg(p), stats.false_discovery_control(p.ravel()).reshape(p.shape))
    truth = np.full((64, 64, 3), 0.5)
    shifted = truth.copy()
    shifted[16:32, 32:48] *= 1.06
    gaussian_stack(tmp_path / "a", shifted, 16, 0.05, rng)
    gaussian_stack(tmp_path / "b", truth, 16, 0.05, rng)
    inside = np.zeros((16, 16, 3), bool)
    inside[4:8, 8:12] = True
    fdp = []
    for _ in range(40):
        a = _stack_moments(shifted + rng.normal(0, 0.05, (16, 64, 64, 3)))
        b = _stack_moments(truth + rng.normal(0, 0.05, (16, 64, 64, 3)))
        d = benjamini_hochberg(compare_renders(a, b, "b", 0.0, side=4, student=True).p) <= 0.05
        fdp.append(d[~inside].sum() / max(1, d.sum()))
    assert np.mean(fdp) <= 0.08
    code, _, err = images(capsys, tmp_path / "a", tmp_path / "b", "--fdr", "0.05", "--block", "4",
                          "--out", tmp_path / "r")
    assert code == 1, err
    s = summary(tmp_path / "r")
    import OpenImageIO as oiio
    q = oiio.ImageBuf(str(tmp_path / "r" / "pvalue.exr")).get_pixels(oiio.FLOAT)[..., 6:9].min(axis=-1)
    found = q[::4, ::4] <= 0.05
    inside = np.zeros_like(found)
    inside[4:8, 8:12] = True
    # ~48 true block-channels, so BH at 5 % expects ~2.4 false ones: 99 % of seeds have at most 6
    assert found[inside].sum() >= 12 and found[~inside].sum() <= 7, s["summary"]
    assert s["fdr_blocks"] == found.sum()


def test_page_and_files(capsys, tmp_path, truth):
    """The page is one file with its parts; every output is written, no temporary file is left."""
    rng = np.random.default_rng(10)
    gaussian_stack(tmp_path / "a", truth, 8, 0.05, rng)
    write_channels(tmp_path / "truth.exr", truth, RGB)
    code, out, err = images(capsys, tmp_path / "a", tmp_path / "truth.exr", "--out", tmp_path / "r")
    assert code == 0 and "same" in out and "index.html" in out, err
    from harness.images.command import FILES
    assert sorted(f.name for f in (tmp_path / "r").iterdir()) == sorted(FILES)
    html = (tmp_path / "r" / "index.html").read_text()
    for part in ("Same", "How to read this page", "Detectable bias per pixel", "Blocks (Holm over",
                 "Whole image", "CIEDE2000", "Where they differ", "Signed z", "p-values", "Difference",
                 'id="delta-e"', "one-sample test"):
        assert part in html, part
    assert html.count('src="data:image/png;base64,') == 7
    assert "http://" not in html and "https://" not in html
    s = summary(tmp_path / "r")
    de = s["delta_e"]
    assert list(de) == ["p50", "p90", "p99", "max"] and de["p50"] <= de["p90"] <= de["p99"] <= de["max"]
    # the stack's mean (σ = 0.05/√8 per channel) against the truth: its median ΔE00 is that of the
    # same noise drawn afresh, ≈ 1.05 (±2 % over seeds: a median of 1920 pixels); one render (√8×
    # the noise) or the truth against itself (0) is far outside ±15 %
    from harness.images.colour_diff import colour_difference
    fresh = truth + np.random.default_rng(0).normal(0, 0.05 / math.sqrt(8), truth.shape)
    expect = colour_difference(fresh, truth).percentiles()["p50"]
    assert abs(de["p50"] / expect - 1) < 0.15, (de, expect)


def test_colour_difference():
    from harness.images.colour_diff import colour_difference
    rng = np.random.default_rng(12)
    a = rng.uniform(0.05, 0.5, size=(8, 8, 3))
    assert colour_difference(a, a, 0.0).percentiles()["max"] == 0.0
    d = colour_difference(a * 1.05, a, 0.0).delta_e
    assert np.all(d > 0) and np.all(d < 5)
    assert math.isclose(colour_difference(a * 1.2, a, 0.0).percentiles()["p50"],
                        float(np.median(colour_difference(a * 1.2, a, 0.0).delta_e)))
