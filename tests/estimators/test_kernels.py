"""Kernel specialisation: which path each case takes, and that paths agree on the numbers."""
import numpy as np
import pytest

from harness.estimators.kernel import spec_for
from harness.estimators.run import run_case
from harness.pipeline import prepare


@pytest.fixture(scope="module")
def prepared():
    return prepare(["integrals"])


def by_id(prepared, cid):
    return next(p for p in prepared if p.case.id == cid)


def test_user_kernels_take_vector_lanes_where_the_source_allows(device, prepared):
    c = by_id(prepared, "kernel-product").case
    spec, _ = device.program(spec_for(c), c.where)
    assert (spec.path, spec.lanes) == ("vector", 16)
    c = by_id(prepared, "kernel-branching").case
    spec, _ = device.program(spec_for(c), c.where)
    assert (spec.path, spec.lanes) == ("scalar", 1)


@pytest.mark.parametrize("cid", ["kernel-product", "uniform-smooth", "mis-balance"])
def test_vector_and_scalar_paths_draw_the_same_trials(device, prepared, cid):
    """Lanes change only the order in which a chunk's trials are summed, and the last bit of
    some scalar maths; different streams would differ by the standard error, ~1e-3 here."""
    p = by_id(prepared, cid)
    vector = spec_for(p.case)
    scalar = vector.fallback or vector.__class__(vector.source, tuple((k, "1" if k == "LANES" else v)
                                                                      for k, v in vector.defines))
    runs = [run_case(device, p.case, p.truth, 1 << 18, 5, spec=s).chunks.total() for s in (vector, scalar)]
    np.testing.assert_allclose(runs[0].mean, runs[1].mean, rtol=1e-8)
    np.testing.assert_allclose(runs[0].m2, runs[1].m2, rtol=1e-6)


def test_left_pack_table_is_its_definition():
    """moments.h's AVX2 compress table, a literal (the preprocessor took half a second a build
    to compute it): entry k lists the lanes of k's set bits, lowest first, 3 bits each."""
    import re
    from harness.core.device import KERNEL_DIR
    text = (KERNEL_DIR / "moments.h").read_text()
    body = re.search(r"mch_left_pack\[256\] = \{(.*?)\};", text, re.S).group(1)
    table = [int(v, 16) for v in re.findall(r"0x[0-9a-f]+", body)]
    want = []
    for k in range(256):
        lanes = [b for b in range(8) if k >> b & 1]
        want.append(sum(b << (3 * i) for i, b in enumerate(lanes)))
    assert table == want
