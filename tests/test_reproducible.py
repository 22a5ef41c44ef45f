"""Same seed, same numbers, whatever the work-group size or launch split; p-values of
the checks uniform under the null across seeds."""
import numpy as np
import pytest
from scipy import stats

from harness.case_files import resolve
from harness.estimators.run import run_case
from harness.pipeline import prepare
from harness.core.statistics import BATCHES
from harness.estimators.verdicts import examine


@pytest.fixture(scope="module")
def prepared():
    return {p.case.id: p for p in prepare(["integrals"])}


@pytest.mark.parametrize("cid", ["mis-balance", "nrooks-2d-16", "uniform-smooth-double", "kernel-product"])
def test_bitwise_identical_across_work_group_and_launch_sizes(device, prepared, cid):
    p = prepared[cid]
    runs = [run_case(device, p.case, p.truth, 1 << 19, 99, local_size=ls, launch_chunks=lc)
            for ls, lc in ((1, 8), (4, 24), (16, 128), (8, None))]
    ref = runs[0].chunks
    for r in runs[1:]:
        for k in ("n", "mean", "m2", "m3", "m4", "lo", "hi"):
            np.testing.assert_array_equal(getattr(r.chunks, k), getattr(ref, k), err_msg=f"{cid} {k}")
    other = run_case(device, p.case, p.truth, 1 << 19, 100)
    assert not np.array_equal(other.chunks.mean, ref.mean)


def test_p_values_uniform_under_the_null(device, prepared):
    """40 seeds × the correct estimators at small trial counts: the raw p-values of the bias
    and variance checks must look uniform (KS at 0.1 %), and false alarms at 1 % rare.
    Zero-variance cases are left out: their bias p-value is 1 by construction."""
    bias, var = [], []
    cases = [p for p in prepared.values() if p.truth.variance != 0]
    for seed in range(40):
        for p in cases:
            v = examine(run_case(device, p.case, p.truth, BATCHES * 4096 * 2, seed))
            bias.append(v.bias.p_value)
            if v.variance.p_value is not None:
                var.append(v.variance.p_value)
    assert len(bias) >= 800 and len(var) >= 700
    assert stats.kstest(bias, "uniform").pvalue > 1e-3
    assert stats.kstest(var, "uniform").pvalue > 1e-3
    assert np.mean(np.array(bias) < 0.01) < 0.025 and np.mean(np.array(var) < 0.01) < 0.025
