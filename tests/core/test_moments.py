import numpy as np
import pytest
from scipy import stats

from harness.core.moments import Moments
from tests.helpers import chunk_records


def test_chunks_merge_to_the_moments_of_all_values():
    rng = np.random.default_rng(1)
    x = rng.gamma(0.5, 2.0, size=64 * 1024) + 100.0   # skewed, with an offset that tests cancellation
    total = Moments.from_chunks(chunk_records(x, 1024, 100.5), 100.5).total()
    ref = Moments.of_values(x)
    for k in ("n", "mean", "m2", "m3", "m4", "lo", "hi"):
        np.testing.assert_allclose(getattr(total, k), getattr(ref, k), rtol=1e-11, err_msg=k)


def test_batches_are_contiguous_and_partition():
    rng = np.random.default_rng(2)
    x = rng.normal(size=96 * 256)
    ch = Moments.from_chunks(chunk_records(x, 256, 0.0), 0.0)
    b = ch.batches(7)
    assert b.n.sum() == x.size and len(b) == 7
    edges = np.linspace(0, 96, 8).round().astype(int)
    for i in range(7):
        np.testing.assert_allclose(b.mean[i], x[edges[i] * 256:edges[i + 1] * 256].mean(), rtol=1e-12)
    np.testing.assert_allclose(Moments.merge(b.take(slice(0, 3)).total(), b.take(slice(3, 7)).total()).m4,
                               Moments.of_values(x).m4, rtol=1e-10)


def test_sample_statistics():
    rng = np.random.default_rng(3)
    x = rng.exponential(size=200_000)
    m = Moments.of_values(x)
    assert abs(m.variance - x.var(ddof=1)) < 1e-12
    # the same sample's moment ratios as scipy computes them (biased: m3/m2^1.5, m4/m2²), to rounding
    assert m.skewness == pytest.approx(stats.skew(x, bias=True), rel=1e-10)
    assert m.kurtosis == pytest.approx(stats.kurtosis(x, fisher=False, bias=True), rel=1e-10)
