"""Goodness of fit in statistics.py and the quadrature of grids.py, without a device: Pearson's
test holds its level and finds what it says it can; the adaptive quadrature integrates smooth,
peaked and discontinuous densities to what N samples need."""
import numpy as np
import pytest
from scipy import stats

from harness.core.statistics import binomial_two_sided, chi2_noncentrality, pearson_test
from harness.samplers import grids as G


def test_pearson_p_values_are_uniform_under_the_null():
    rng = np.random.default_rng(1)
    p = rng.dirichlet(np.ones(200))
    n = 20000
    ps = [pearson_test(rng.multinomial(n, p), n * p).p_value for _ in range(400)]
    # α = 0.001 for the KS test of uniformity; a test with the wrong dof or no pooling fails it
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    assert 0.005 < np.mean(np.array(ps) < 0.05) < 0.1


def test_pearson_pools_small_cells():
    e = np.array([1000.0, 1000.0, 2.0, 1.0, 0.5])
    t = pearson_test(np.array([1000, 1000, 2, 1, 1]), e)
    # three small cells pooled; the pool still expects under 5, so it joins the smallest cell
    assert t.pooled == 3 and t.dof == 1
    t = pearson_test(np.array([1000, 1000, 3, 2, 1]), np.array([1000.0, 1000.0, 3.0, 2.0, 1.0]))
    assert t.pooled == 3 and t.dof == 2            # a pool of 6 is a cell of its own
    # samples where the pdf has no mass hide in the pool: the density check is what sees them
    # (test_samplers.py), and a sizeable share still moves X²
    assert pearson_test(np.array([1000, 900, 100]), np.array([1000.0, 1000.0, 0.0])).p_value < 1e-4


def test_expected_error_joins_the_variance():
    rng = np.random.default_rng(2)
    p = np.full(100, 0.01)
    n = 100000
    # expected counts off by 3 standard deviations in every cell, but known to be that uncertain
    e = n * p + 3 * np.sqrt(n * p) * rng.choice([-1, 1], 100)
    o = rng.multinomial(n, p)
    assert pearson_test(o, e).p_value < 1e-10
    assert pearson_test(o, e, np.full(100, 3.5 * np.sqrt(n * 0.01))).p_value > 0.01


@pytest.mark.parametrize("dof", [1, 10, 1000])
def test_detectable_error_is_found_with_the_power_it_promises(dof):
    """A density too high by ε over a tenth of the mass (compensated on the rest), at the ε
    detectable_relative_error names: rejected in 80 % ± 4 % of 2000 runs at α = 0.01."""
    rng = np.random.default_rng(3)
    k, n, alpha = dof + 1, 200000, 0.01
    p = np.full(k, 1 / k)
    region = np.zeros(k, bool)
    if k >= 10:
        region[: k // 10] = True
        m = region.mean()
    else:       # two cells: the region is a tenth of the mass inside the first
        p = np.array([0.1, 0.9])
        region = np.array([True, False])
        m = 0.1
    eps = pearson_test(rng.multinomial(n, p), n * p).detectable_relative_error(alpha, n, mass=m)
    q = np.where(region, p * (1 + eps), p * (1 - eps * m / (1 - m)))
    rej = np.mean([pearson_test(rng.multinomial(n, q), n * p).p_value < alpha for _ in range(2000)])
    assert 0.76 < rej < 0.84


def test_noncentrality_and_binomial():
    lam = chi2_noncentrality(5, 0.01, 0.8)
    assert abs(stats.ncx2.sf(stats.chi2.isf(0.01, 5), 5, lam) - 0.8) < 1e-5
    assert binomial_two_sided(500, 1000, 0.5) == pytest.approx(1.0)
    assert binomial_two_sided(1000, 1000, 1.0) == 1.0
    assert binomial_two_sided(999, 1000, 1.0) == 0.0        # failures where the pdf admits none
    assert binomial_two_sided(440, 1000, 0.5) < 2e-4


def _numpy_integrator(f):
    """grids.adaptive's integrate(rects, order, whole) for a NumPy f(a, b), with the kernel's rules."""
    rules = {5: (np.array([0.0, 0.17267316464601143, 0.5, 0.8273268353539886, 1.0]),
                 np.array([0.05, 0.2722222222222222, 0.35555555555555557, 0.2722222222222222, 0.05])),
             3: (np.array([0.0, 0.5, 1.0]), np.array([1, 4, 1]) / 6)}

    def rule(r, order):
        x, w = rules[order]
        a = r[:, :1, None] + (r[:, 1:2, None] - r[:, :1, None]) * x[None, :, None]
        b = r[:, 2:3, None] + (r[:, 3:4, None] - r[:, 2:3, None]) * x[None, None, :]
        return (f(a, b) * w[:, None] * w[None, :]).sum(axis=(1, 2)) * (r[:, 1] - r[:, 0]) * (r[:, 3] - r[:, 2])

    def integrate(r, order, whole):
        am, bm = (r[:, 0] + r[:, 1]) / 2, (r[:, 2] + r[:, 3]) / 2
        quarters = [np.column_stack(q) for q in ((r[:, 0], am, r[:, 2], bm), (am, r[:, 1], r[:, 2], bm),
                                                  (r[:, 0], am, bm, r[:, 3]), (am, r[:, 1], bm, r[:, 3]))]
        return np.column_stack([rule(r, order) if whole else np.zeros(len(r))] + [rule(q, order) for q in quarters])
    return integrate


@pytest.mark.parametrize("name, f, exact", [
    ("smooth", lambda a, b: 4 * a * b, 1.0),
    ("peaked", lambda a, b: np.exp(-a / 1e-4) / 1e-4 + 0 * b, 1 - np.exp(-1e4)),
    ("disc", lambda a, b: np.where(a < 0.0223317745, 1 / 0.0223317745, 0.0) + 0 * b, 1.0),
    ("disc-curved", lambda a, b: np.where((a - 0.5) ** 2 + (b - 0.5) ** 2 < 0.09, 1 / (np.pi * 0.09), 0.0), 1.0),
])
def test_adaptive_quadrature_to_what_the_samples_need(name, f, exact):
    """Over the common rectangles of a uniform and an adapted grid: the total within its own error
    estimate (a discontinuity's is honest), and that estimate small against N = 10^8 samples."""
    rng = np.random.default_rng(4)
    pts = rng.random((200000, 2)) ** np.array([3.0, 1.0])
    grids = (G.uniform_grid(32, 64), G.adapted_grid(pts, 8, 16))
    fine, owners = G.common_refinement(grids)
    rects = G.rectangles(fine)
    q = G.adaptive(rects, _numpy_integrator(f), 10 ** 8)
    total_err = q.errors.sum() + q.unresolved
    assert abs(q.values.sum() - exact) <= max(2 * total_err, 1e-12), (q.values.sum(), total_err)
    assert total_err < 1e-4
    # every grid's cells are unions of the rectangles: the masses add up whichever grid
    for k, g in enumerate(grids):
        assert np.bincount(owners[:, k], weights=q.values[:, 0], minlength=g.cells).sum() == pytest.approx(q.values.sum())
