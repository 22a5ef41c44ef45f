"""The checks themselves, on simulated data (no OpenCL): calibrated under the null,
powerful under alternatives, and honest about heavy tails."""
import math

import numpy as np
import pytest
from scipy import stats

from harness.core.moments import Moments
from harness.core.statistics import (BATCHES, STABLE_DRAWS, BiasTest, bias_test, holm, stable_draws, stable_t, t_sf,
                                tail_diagnostic, variance_test)

from tests.helpers import chunk_records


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
    # alarms at 5 % ~ Binomial(400, 0.05): 7..36 holds with probability 1 - 5e-4
    assert 7 <= np.sum(np.array(p) < 0.05) <= 36


def test_bias_detects_what_it_says_it_can():
    rng = np.random.default_rng(12)
    ch = simulate(lambda n: rng.normal(0.0, 1.0, n))
    t = bias_test(ch.batches(BATCHES), 0.0)
    delta = t.detectable_bias(0.01)
    runs = [bias_test(simulate(lambda n: rng.normal(delta, 1.0, n)).batches(BATCHES), 0.0) for _ in range(200)]
    hits = [r.p_value < 0.01 for r in runs]
    assert 0.7 < np.mean(hits) < 0.9   # POWER = 0.8: 200 runs, ±3.5 standard errors
    # the same runs' intervals cover the true mean delta: misses ~ Binomial(200, 1 - level);
    # bounds at its 0.05 % tails (false alarm < 1e-3 together)
    misses = {level: sum(not (lo <= delta <= hi) for lo, hi in (r.confidence_interval(level) for r in runs))
              for level in (0.8, 0.99)}
    assert 22 <= misses[0.8] <= 59 and misses[0.99] <= 8, misses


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


def pareto_trials(rng, alpha):
    """Pareto trials with tail index alpha (infinite variance for alpha < 2) and their mean."""
    return (lambda n: rng.random(n) ** (-1 / alpha)), alpha / (alpha - 1)


@pytest.mark.parametrize("sign", [1, -1])
def test_infinite_variance_bias_test_holds_its_level_where_student_does_not(sign):
    """Pareto trials, α = 1.5, heavy above (and mirrored, heavy below): Student's t on the batch
    means alarms ~10 % of the time at 1 % (runs that miss the large values have their mean and
    spread both too small); referred to stable batch means, on the side the tail diagnostic
    finds, it stays near the level."""
    rng = np.random.default_rng(5)
    draw, mean = pareto_trials(rng, 1.5)
    runs = [simulate(lambda n: sign * draw(n), chunks=BATCHES * 4, chunk=1024) for _ in range(400)]
    sides = {tail_diagnostic(m, m.total()).side for m in runs}
    assert sides == {sign}
    batches = [m.batches(BATCHES) for m in runs]
    student = np.array([bias_test(b, sign * mean).p_value for b in batches])
    stable = np.array([bias_test(b, sign * mean, stable_alpha=1.5, heavy_side=sign).p_value for b in batches])
    # measured 10.5 % for Student's t and 1.25 % / 2.75 % for stable at 1 % / 5 %; bounds on both
    # sides (Binomial(400, ·) spreads ±1.5 % at 10 %), so a check that never rejects fails too
    assert 0.06 < np.mean(student < 0.01) < 0.15
    assert np.mean(stable < 0.01) <= 0.025 and 0.015 <= np.mean(stable < 0.05) <= 0.075


@pytest.mark.parametrize("off", [-0.05, 0.15])
def test_infinite_variance_bias_test_still_finds_a_bias(off):
    """The broken twin: the same trials against a wrong mean. Trials running 5 % high are found;
    running low takes more, 15 % here: a run 5 % short is what missing the rare large values
    looks like, and the test does not alarm on it (p ≈ 0.09 at these trials)."""
    rng = np.random.default_rng(6)
    draw, mean = pareto_trials(rng, 1.5)
    b = simulate(draw, chunks=BATCHES * 16, chunk=1024).batches(BATCHES)
    assert bias_test(b, mean * (1 + off), stable_alpha=1.5, heavy_side=1).p_value < 1e-3


def test_stable_draws_match_scipy_and_the_t_law_tails_order_with_alpha():
    """Chambers–Mallows–Stuck against scipy's levy_stable (S1, β = 1); and the t statistic's
    law under stable batch means: its short (lower) side heavier the smaller α, its other side
    never heavier than Student's, which bias_test therefore uses there."""
    rng = np.random.default_rng(7)
    q = [0.05, 0.25, 0.5, 0.75, 0.95]
    for a in (1.3, 1.75):
        ours = np.quantile(stable_draws(a, (200_000,), rng), q)
        ref = np.quantile(stats.levy_stable.rvs(a, 1.0, size=200_000, random_state=rng), q)
        np.testing.assert_allclose(ours, ref, rtol=0.03, atol=0.02)
    alphas = (1.1, 1.3, 1.5, 1.75, 1.95)
    laws = [stable_t(a, BATCHES) for a in alphas]
    assert all(law.size == STABLE_DRAWS for law in laws)
    lows = [np.quantile(law, 0.01) for law in laws]
    assert lows == sorted(lows)
    for law in laws:
        for x in (1.0, 2.0, 3.0):
            assert np.mean(law >= x) <= t_sf(x, BATCHES - 1)


def test_detectable_bias_is_larger_on_the_short_side_of_an_infinite_variance():
    """A run can miss the large values, so a low mean must be further off to be found: the
    reported detectable bias is the short side's, and never below Student's."""
    student = BiasTest(2.0, 2.0, 0.005, BATCHES - 1, 0.5)
    for a, at_least in ((1.75, 1.15), (1.3, 2.0)):
        stable = BiasTest(2.0, 2.0, 0.005, BATCHES - 1, 0.5, 0.0, a)
        assert stable.detectable_bias(2e-4) > at_least * student.detectable_bias(2e-4)
