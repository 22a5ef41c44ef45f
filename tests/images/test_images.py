"""Statistics on images, without OpenCL: block tests hold their level under the null (p-values
uniform), find a bias of the size they promise, and size blocks by the samples' skewness."""
import math
import numpy as np
from scipy import stats

from harness.images.stats import (ImageMoments, block_side, block_sums, compare_renders,
                                      compare_to_truth)


def synthetic(rng, truth, spp, bias=0.0, skewed=False, shape=1.0):
    """Per-pixel sums of spp samples per pixel with the given mean per pixel; skewed: gamma
    samples of the given shape (skewness 2/√shape; 1: exponential, skewness 2)."""
    H, W, _ = truth.shape
    if skewed:
        size = (H, W, 3, spp)
        x = (rng.exponential(1.0, size) if shape == 1 else rng.gamma(shape, 1.0 / shape, size)) * (truth + bias)[..., None]
    else:
        x = rng.normal((truth + bias)[..., None], 0.5, size=(H, W, 3, spp))
    return ImageMoments.from_sums(x.sum(-1), (x ** 2).sum(-1), (x ** 3).sum(-1), np.full((H, W), spp))


def test_block_sums_cover_partial_blocks():
    a = np.arange(30.0).reshape(5, 6, 1)
    s, cnt = block_sums(a, 4)
    assert s.shape == (2, 2, 1) and cnt.tolist() == [[16, 8], [4, 2]] and s.sum() == a.sum()


def test_block_side_grows_with_skewness():
    """16×16 pixels at 1024 samples. Normal samples: MIN_BLOCK_SAMPLES (4096) alone needs 2×2.
    Gamma samples of shape 0.05 (skewness 2/√0.05 = 8.9): a block mean of N samples has skewness
    8.9/√N, and the t test's tail excess x²(x⁴ + 2x² − 3)γ²/18 at the Bonferroni quantile x over
    the blocks' 3·(16/side)² tests must stay below TAIL_EXCESS = 0.2: γ_m = 0.28, 0.14, 0.070,
    0.035 for sides 1, 2, 4, 8 against limits 0.022, 0.027, 0.036, 0.047, so 8×8. The power
    target left out (target = inf), as it would grow both."""
    rng = np.random.default_rng(1)
    truth = np.ones((16, 16, 3))
    normal, skewed = synthetic(rng, truth, 1024), synthetic(rng, truth, 1024, skewed=True, shape=0.05)
    assert block_side(normal, target=math.inf) == 2
    assert block_side(skewed, target=math.inf) == 8


def test_block_side_grows_until_blocks_see_the_target_bias():
    """Normal samples of mean 0.25 and standard deviation 0.5 (synthetic's) at 1024 spp: relative
    standard error 2/√N. 2×2 blocks (4096 samples, 192 tests, x = 4.04) find (4.04 + 0.84)·2/64 =
    15 %, 4×4 (48 tests, x = 3.69) 7.1 %, 8×8 (12 tests, x = 3.34) 3.3 % ≤ BLOCK_TARGET."""
    rng = np.random.default_rng(2)
    m = synthetic(rng, np.full((16, 16, 3), 0.25), 1024)
    assert block_side(m) == 8
    assert block_side(m, target=0.08) == 4
    assert block_side(m, target=0.2) == 2


def test_null_p_values_are_uniform_and_bias_is_found():
    rng = np.random.default_rng(7)
    truth = rng.uniform(0.5, 2.0, size=(16, 16, 3))
    ps, image_ps = [], []
    for _ in range(200):
        t = compare_to_truth(synthetic(rng, truth, 32, skewed=True), truth, np.zeros_like(truth), 0.0, side=4)
        ps.extend(t.p.ravel())
        image_ps.extend(t.image_p)
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    assert stats.kstest(image_ps, "uniform").pvalue > 1e-3
    t = compare_to_truth(synthetic(rng, truth, 32), truth, np.zeros_like(truth), 0.0, side=4)
    d_abs, _ = t.detectable_bias(0.01)
    # the promise: a bias over one block, in one channel, found with 80 % power at family-wise 1 %
    # (a bias over every block is found always); hits ~ Binomial(200, 0.8), bounded at its 0.05 % tails
    bias = np.zeros_like(truth)
    bias[4:8, 8:12, 1] = d_abs
    caught = [compare_to_truth(synthetic(rng, truth, 32, bias=bias), truth, np.zeros_like(truth), 0.0,
                                 side=4).p_value < 0.01 for _ in range(200)]
    assert 141 <= sum(caught) <= 178, sum(caught)


def test_welch_two_renders_null_and_difference():
    rng = np.random.default_rng(3)
    truth = rng.uniform(0.5, 2.0, size=(16, 16, 3))
    ps = [compare_renders(synthetic(rng, truth, 16), synthetic(rng, truth, 16), "b", 0.0, side=4).p_value
          for _ in range(100)]
    assert 0.002 <= np.mean(np.array(ps) < 0.05) <= 0.12      # Holm's min over 48 p-values: level 5 %
    shifted = truth.copy()
    shifted[:4, :4] *= 1.1
    t = compare_renders(synthetic(rng, truth, 64), synthetic(rng, shifted, 64), "b", 0.0, side=4)
    assert t.p_value < 1e-3 and t.adjusted[0, 0].min() < 1e-3 and t.adjusted[3, 3].min() > 0.01


def test_truth_error_and_resolution_are_not_tested():
    rng = np.random.default_rng(5)
    truth = np.ones((8, 8, 3))
    m = synthetic(rng, truth, 4096, bias=0.01)
    assert compare_to_truth(m, truth, np.zeros_like(truth), 0.0).image_p_value < 1e-6
    tolerant = compare_to_truth(m, truth, np.full_like(truth, 0.02), 0.0)
    assert tolerant.image_p_value == 1.0 and tolerant.p_value == 1.0
    assert compare_to_truth(m, truth, np.zeros_like(truth), 0.02).image_p_value == 1.0


def test_batch_variances_keep_the_level_where_pixels_are_correlated():
    """Splatting renders: one light path adds to many pixels, so pixels of a batch are
    correlated. Block variances from the batches' block means keep the level; the per-pixel
    sum (which assumes independent pixels) would reject far too often."""
    rng = np.random.default_rng(4)
    B, H, W = 64, 32, 32
    hits, naive = 0, 0
    for _ in range(40):
        batches = rng.normal(0.0, 1.0, (B, H, W, 3)) + rng.normal(0.0, 0.5, (B, 1, 1, 3))   # shared per batch
        m = ImageMoments.from_sums(batches.sum(0), (batches ** 2).sum(0), (batches ** 3).sum(0),
                                   np.full((H, W), B), batches)
        t = compare_to_truth(m, np.zeros((H, W, 3)), np.zeros((H, W, 3)), 0.0, side=8)
        hits += int(t.image_p_value <= 0.01)
        plain = ImageMoments(m.mean, m.sem2, m.skewness, m.n)
        naive += int(compare_to_truth(plain, np.zeros((H, W, 3)), np.zeros((H, W, 3)), 0.0, side=8).image_p_value <= 0.01)
    assert hits <= 3 and naive >= 30, (hits, naive)


def test_studentized_tail_excess_is_halls():
    """The rule's tail excess against simulation: studentized means of 200 exponential samples
    (γ = 2, so γ_m = 0.141), 10⁶ of them, beyond |t| = 3.5: Hall's skewness term predicts 3.3×
    the normal tail (the kurtosis and t terms nearly cancel here), measured ~3.7× (higher
    orders). Within 25 %; the rule of γ_m ≤ 0.1 it replaces assumed ~1×."""
    from harness.images.stats import tail_excess
    rng = np.random.default_rng(5)
    n, x, hits, total = 200, 3.5, 0, 0
    for _ in range(20):
        a = rng.exponential(size=(50_000, n))
        t = (a.mean(1) - 1) / (a.std(1, ddof=1) / math.sqrt(n))
        hits, total = hits + int((np.abs(t) > x).sum()), total + t.size
    ratio = hits / total / (2 * stats.norm.sf(x))
    assert 0.8 < ratio / (1 + tail_excess(x, 2 / math.sqrt(n))) < 1.25, ratio


def test_a_block_few_samples_hit_is_left_to_the_image_test(monkeypatch):
    """The edge of a small light that one path in 1024 found: a pixel whose truth is 0.8/1024
    (rare bright hits) saw one dim hit of 0.1, beside black pixels. Its 2×2 block's z is −7 (the
    variance estimate from one hit says nothing of the hits it missed), which without the rule
    fails the image at Holm p ~ 1e-9 (the twin: BLOCK_EXCESS = inf); its own skewness (~1, a
    tail excess in the hundreds) keeps it out, and a 5 % bias in the normal blocks is still found."""
    from harness.images import stats as image_stats
    rng = np.random.default_rng(3)
    truth = np.ones((16, 16, 3))
    truth[:4, :4] = 0.0
    truth[1, 1] = 0.8 / 1024
    spp = 1024

    def render(bias):
        x = rng.normal((truth * (1 + bias))[..., None], 0.5, size=(16, 16, 3, spp))
        x[:4, :4] = 0.0
        x[1, 1, :, 0] = 0.1
        return ImageMoments.from_sums(x.sum(-1), (x ** 2).sum(-1), (x ** 3).sum(-1), np.full((16, 16), spp))

    m = render(0.0)
    t = compare_to_truth(m, truth, np.zeros_like(truth), 0.0, side=2)
    assert t.skewed == 3 and t.untested == 0
    assert t.p_value > 0.01 and np.all(np.abs(t.z) < 5)
    assert "3 block channels too skewed to test" in t.summary()
    monkeypatch.setattr(image_stats, "BLOCK_EXCESS", math.inf)
    twin = compare_to_truth(m, truth, np.zeros_like(truth), 0.0, side=2)
    assert twin.skewed == 0 and twin.p_value < 1e-6 and twin.z[0, 0].min() < -6.5
    monkeypatch.undo()
    biased = compare_to_truth(render(0.05), truth, np.zeros_like(truth), 0.0, side=2)
    assert biased.skewed == 3 and biased.p_value < 1e-6
