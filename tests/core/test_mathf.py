"""kernels/mathf.h against double precision: the error in ulps of the float result, over
ranges wide enough to reach the fallback, on the vector and the scalar path; special values
as the builtins give them. native_sin is measured by the same code and must fail the bound
far beyond 2^16, so the measurement can see a bad function."""
import numpy as np
import pytest

from harness.bench.mathcost import N_POINTS as N
from harness.bench.mathcost import evaluate, program as build, trig_points, ulps


# measured: sin and cos 1.5-2.2 ulp (PoCL's builtins the same), tan 3.5-3.9 (builtin 3.3-3.9)
BOUND = {"sin": 2.5, "cos": 2.5, "tan": 4.5}


@pytest.mark.parametrize("lanes", [16, 1])
@pytest.mark.parametrize("fn", ["sin", "cos", "tan"])
@pytest.mark.parametrize("hi", [4.0, 100.0, 65536.0, 1e7])
def test_trig_within_bound(device, lanes, fn, hi):
    prg = build(device, lanes)
    x = trig_points(np.random.default_rng(int(hi)), hi)
    exact = getattr(np, fn)(x.astype(np.float64))
    assert ulps(evaluate(device, prg, lanes, "mch_" + fn, x), exact) <= BOUND[fn]


def test_the_measurement_catches_a_sloppy_sin(device):
    prg = build(device, 16)
    x = trig_points(np.random.default_rng(0), 1e7)
    assert ulps(evaluate(device, prg, 16, "native_sin", x), np.sin(x.astype(np.float64))) > 100


@pytest.mark.parametrize("lanes", [16, 1])
def test_pow_within_half_an_ulp(device, lanes):
    prg = build(device, lanes)
    rng = np.random.default_rng(3)
    for (xl, xh), (yl, yh) in [((1e-3, 10), (-3, 3)), ((1e-30, 1e30), (-1, 1)), ((0, 2), (0.5, 2.5))]:
        x = rng.uniform(xl, xh, N).astype(np.float32)
        y = rng.uniform(yl, yh, N).astype(np.float32)
        exact = np.power(x.astype(np.float64), y.astype(np.float64))
        assert ulps(evaluate(device, prg, lanes, "mch_pow", x, y), exact) <= 0.51


def test_special_values(device):
    """Zeros, a denormal, the fallback range, infinities and NaN, as C99 defines them.
    (PoCL's own tan(1e-45) returns 0.0078 here; ours returns 1e-45.)"""
    prg = build(device, 16)
    x = np.tile(np.array([0, -1, 1e-45, 7e4, np.inf, -np.inf, np.nan, 3e38], np.float32), 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        for fn in ("sin", "cos", "tan"):
            got, exact = evaluate(device, prg, 16, "mch_" + fn, x), getattr(np, fn)(x.astype(np.float64))
            np.testing.assert_array_equal(np.isnan(got), np.isnan(exact), err_msg=fn)
            ok = ~np.isnan(exact)
            assert ulps(got[ok], exact[ok]) <= BOUND[fn], fn
        bx = np.tile(np.array([0, 0, -2, -2, 2, np.inf, 0, 1], np.float32), 2)
        by = np.tile(np.array([2, -1, 2, 0.5, np.inf, -1, 0, np.nan], np.float32), 2)
        np.testing.assert_array_equal(evaluate(device, prg, 16, "mch_pow", bx, by),
                                      np.power(bx.astype(np.float64), by.astype(np.float64)).astype(np.float32))
