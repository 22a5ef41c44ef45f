"""The report's data series (harness/estimators/series.py): running estimates, block RMSE, slopes and
the MIS transformation curves, against direct NumPy computations. No OpenCL here."""
import math

import numpy as np
import pytest

from harness.estimators import series
from harness.case_files import resolve
from harness.core.moments import Moments


def chunks_of(x, chunk):
    d = x.reshape(-1, chunk)
    rec = np.stack([np.full(d.shape[0], chunk, float), d.sum(1), (d ** 2).sum(1), (d ** 3).sum(1),
                    (d ** 4).sum(1), d.min(1), d.max(1), np.zeros(d.shape[0])], axis=1)
    return Moments.from_chunks(rec, 0.0)


def test_prefix_series_is_the_running_estimate():
    rng = np.random.default_rng(3)
    x = rng.exponential(size=100 * 64)          # 100 chunks: 1, 2, ..., 64, then all 100
    p = series.prefix_series(chunks_of(x, 64), 1.0)
    assert p["trials"] == [64, 128, 256, 512, 1024, 2048, 4096, 6400]
    for n, m, se, err in zip(p["trials"], p["mean"], p["std_error"], p["abs_error"]):
        assert m == pytest.approx(x[:n].mean(), rel=1e-6)
        assert se == pytest.approx(x[:n].std(ddof=1) / math.sqrt(n), rel=1e-6)
        assert err == pytest.approx(abs(x[:n].mean() - 1.0), rel=1e-5, abs=1e-12)


def test_block_rmse_against_direct_computation_and_it_sees_bias():
    rng = np.random.default_rng(4)
    x = rng.normal(size=256 * 32) + 0.01        # biased by 0.01 against a truth of 0
    b = series.block_rmse(chunks_of(x, 32), 0.0)
    assert b["blocks"][0] == 256 and b["blocks"][-1] == 8 and all(k >= series.MIN_BLOCKS for k in b["blocks"])
    for n, rmse in zip(b["trials"], b["rmse"]):
        direct = math.sqrt(np.mean(x.reshape(-1, n).mean(axis=1) ** 2))
        assert rmse == pytest.approx(direct, rel=1e-6)
    # the RMSE cannot fall below the bias
    assert b["rmse"][-1] > 0.01 * 0.9


def test_slopes():
    n = np.array([1.0, 10, 100, 1000])
    assert series.loglog_slope(n, 3 * n ** -0.5) == pytest.approx(-0.5)
    assert series.loglog_slope(n, [1, None, 0.1, float("nan")]) == pytest.approx(-0.5)
    assert series.loglog_slope([1.0], [1.0]) is None
    rng = np.random.default_rng(5)
    unbiased = series.convergence(chunks_of(rng.normal(size=4096 * 16), 16), 0.0, 16)
    assert unbiased["slope"] == pytest.approx(-0.5, abs=0.08)
    assert len(unbiased["prefix"]["trials"]) + len(unbiased["blocks"]["trials"]) <= 30
    biased = series.convergence(chunks_of(rng.normal(size=4096 * 16) + 0.1, 16), 0.0, 16)
    assert biased["slope"] > unbiased["slope"] + 0.15     # flattens at the bias


def _case(cid):
    return next(c for c in resolve("integrals").cases if c.id == cid)


@pytest.mark.parametrize("cid", ["mis-balance", "mis-power-2-unequal", "mis-maximum", "mis-power-3"])
def test_mis_contributions_add_up_to_the_integral_for_every_heuristic(cid):
    from harness.estimators.truth import derive
    case = _case(cid)
    truth = derive(case).mean
    m = series.mis_transform(case)
    assert len(m["t"]) == series.MIS_POINTS
    labels = [h["label"] for h in m["heuristics"]]
    assert labels[:4] == ["average", "maximum", "balance", "power β = 2"]
    assert sum(h["this_case"] for h in m["heuristics"]) == 1
    for h in m["heuristics"]:
        assert len(h["terms"]) == len(case.techniques)
        assert all(len(row) == series.MIS_POINTS for row in h["terms"])
        if h["heuristic"] == "average" and cid == "mis-maximum":
            continue   # a pdf that vanishes where f does not: f/p blows up at one end
        assert sum(h["contributions"]) == pytest.approx(truth, rel=2e-3), h["label"]


def test_mis_terms_by_hand():
    case = _case("mis-balance")     # techniques: p1 = 1 (x = u), p2 = 2x (x = sqrt(u)), one sample each
    t = np.array([0.25, 0.5])
    f = lambda x: np.exp(-x) * np.sin(3 * x) + x ** 2   # noqa: E731
    g = series.mis_terms(case, t, "average", None)
    np.testing.assert_allclose(g[0], 0.5 * f(t) / 1.0, rtol=1e-12)
    x2 = np.sqrt(t)
    np.testing.assert_allclose(g[1], 0.5 * f(x2) / (2 * x2), rtol=1e-12)
    g = series.mis_terms(case, t, "balance", None)
    np.testing.assert_allclose(g[1], (2 * x2 / (1 + 2 * x2)) * f(x2) / (2 * x2), rtol=1e-12)
