"""The checks themselves, on simulated data (no OpenCL): calibrated under the null,
powerful under alternatives, and honest about heavy tails."""
import math

import numpy as np
import pytest
from scipy import stats

from harness.moments import Moments
from harness.statistics import BATCHES, bias_test, holm, tail_diagnostic, variance_test

from test_moments import chunk_records


def simulate(draw, chunks=BATCHES * 4, chunk=256, shift=0.0):
    x = draw(chunks * chunk)
    return Moments.from_chunks(chunk_records(x, chunk, shift), shift)


@pytest.mark.parametrize("dist", ["normal", "lognormal"])
def test_bias_p_values_uniform_under_null(dist):
    rng = np.random.default_rng(11)
    draw = {"normal": lambda n: rng.normal(1.0, 2.0, n),
            "lognormal": lambda n: rng.lognormal(0.0, 1.0, n)}[dist]
    mean = {"normal": 1.0, "lognormal": math.exp(0.5)}[dist]
    p = [bias_test(simulate(draw).batches(BATCHES), mean).p_value for _ in range(400)]
    assert stats.kstest(p, "uniform").pvalue > 1e-3
    assert 0.0 <= np.mean(np.array(p) < 0.01) < 0.03


def test_bias_detects_what_it_says_it_can():
    rng = np.random.default_rng(12)
    ch = simulate(lambda n: rng.normal(0.0, 1.0, n))
    t = bias_test(ch.batches(BATCHES), 0.0)
    delta = t.detectable_bias(0.01)
    hits = [bias_test(simulate(lambda n: rng.normal(delta, 1.0, n)).batches(BATCHES), 0.0).p_value < 0.01
            for _ in range(200)]
    assert 0.7 < np.mean(hits) < 0.9   # POWER = 0.8
    lo, hi = t.confidence_interval(0.99)
    assert lo < t.estimate < hi


def test_resolution_leaves_rounding_untested():
    ch = simulate(lambda n: np.full(n, 1.0 + 1e-7))
    assert bias_test(ch.batches(BATCHES), 1.0).p_value < 1e-10
    assert bias_test(ch.batches(BATCHES), 1.0, resolution=1e-6).p_value == 1.0


def test_variance_interval_holds_for_skewed_trials():
    """Coverage of the 4th-moment interval for exponential trials, where the chi-square
    interval (normal theory) undercovers badly."""
    rng = np.random.default_rng(13)
    cover, cover_chi2 = 0, 0
    for _ in range(300):
        ch = simulate(lambda n: rng.exponential(1.0, n), chunks=64, chunk=64)
        tot = ch.total()
        v = variance_test(tot, 1.0, tail_diagnostic(ch, tot), 0.0)
        lo, hi = v.confidence_interval(0.95)
        cover += lo <= 1.0 <= hi
        n = tot.count
        s2 = tot.variance
        cover_chi2 += (n - 1) * s2 / stats.chi2.ppf(0.975, n - 1) <= 1.0 <= (n - 1) * s2 / stats.chi2.ppf(0.025, n - 1)
    assert 0.92 <= cover / 300 <= 0.98
    assert cover_chi2 / 300 < 0.75


def test_variance_test_rejects_wrong_variance():
    rng = np.random.default_rng(14)
    ch = simulate(lambda n: rng.normal(0, 1.1, n))
    tot = ch.total()
    assert variance_test(tot, 1.0, tail_diagnostic(ch, tot), 0.0).p_value < 1e-6


def pareto(rng, xi, n):
    return rng.pareto(1 / xi, n) + 1.0   # tail index ξ = 1/shape


def test_tail_index_finds_infinite_variance():
    rng = np.random.default_rng(15)
    ch = simulate(lambda n: pareto(rng, 0.5, n), chunks=4096, chunk=256)
    tot = ch.total()
    t = tail_diagnostic(ch, tot)
    assert abs(t.xi - 0.5) < 4 * t.xi_se
    v = variance_test(tot, math.inf, t, 0.0)
    assert v.outcome == "infinite" and v.p_value > 1e-3
    # the same data claimed to have a finite variance cannot pass by accident
    assert variance_test(tot, 3.0, t, 0.0).outcome == "unverifiable"


def test_light_tails_are_not_flagged_and_infinite_claims_fail():
    rng = np.random.default_rng(16)
    ch = simulate(lambda n: rng.exponential(1.0, n), chunks=4096, chunk=256)
    tot = ch.total()
    t = tail_diagnostic(ch, tot)
    assert not t.fourth_moment_unreliable
    assert variance_test(tot, math.inf, t, 0.0).p_value < 1e-6


def test_holm_matches_hand_computation():
    rejected, adj = holm([0.01, 0.04, 0.03, 0.005], 0.05)
    np.testing.assert_allclose(adj, [0.03, 0.06, 0.06, 0.02])
    assert rejected == [True, False, False, True]
