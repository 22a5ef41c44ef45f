"""Philox4x32-10 against Random123's known-answer vectors, on every lane width, and the
uniform conversions at their extremes."""
from pathlib import Path

import numpy as np
import pytest

from harness.core.device import KERNEL_DIR

KAT = KERNEL_DIR / "philox4x32-10-kat.txt"


def kat_rows():
    rows = [ln.split() for ln in KAT.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    ctr = np.array([[int(w, 16) for w in r[0:4]] for r in rows], np.uint32)
    key = np.array([[int(w, 16) for w in r[4:6]] for r in rows], np.uint32)
    out = np.array([[int(w, 16) for w in r[7:11]] for r in rows], np.uint32)
    return ctr, key, out


def build(device, lanes, blocks=4):
    import pyopencl as cl
    src = (KERNEL_DIR / "kat.cl").read_text()
    return cl.Program(device.context, src).build([f"-I{KERNEL_DIR}", f"-DLANES={lanes}", "-DREAL_IS_DOUBLE=1",
                                                  f"-DRNG_BLOCKS={blocks}"])


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
def test_known_answers(device, lanes):
    import pyopencl.array as ca
    ctr, key, expected = kat_rows()
    q = device.queue
    out = ca.zeros(q, len(ctr) * 8, np.uint32)
    build(device, lanes).philox_kat(q, (len(ctr),), (1,), ca.to_device(q, ctr.ravel()).data,
                                   ca.to_device(q, key.ravel()).data, out.data)
    got = out.get().reshape(-1, 2, 4)
    np.testing.assert_array_equal(got[:, 0], expected, err_msg="scalar Philox")
    np.testing.assert_array_equal(got[:, 1], expected, err_msg=f"{lanes}-lane Philox")


def test_streams_do_not_depend_on_lanes(device):
    """Word d of trial t is the same number whatever the vector width that drew it, and however
    many blocks a refill computes (37 draws cross refills of 1, 2 and 4 blocks)."""
    import pyopencl.array as ca
    q = device.queue
    n, draws, ref = 64, 37, None
    for lanes, blocks in ((1, 1), (4, 2), (8, 4), (16, 1), (16, 2), (16, 4)):
        out = ca.zeros(q, n * draws, np.uint32)
        build(device, lanes, blocks).stream_words(q, (n // lanes,), (1,), np.uint64(12345), np.uint32(7),
                                          np.uint64(4096), np.uint32(draws), out.data)
        got = out.get()
        if ref is None:
            ref = got
        np.testing.assert_array_equal(got, ref)
    assert len(np.unique(ref)) == ref.size  # distinct words: no stream overlap in this sample


def test_uniforms_strictly_inside_unit_interval(device):
    import pyopencl.array as ca
    q = device.queue
    x = np.array([0, 1, 255, 256, 0x7FFFFFFF, 0xFFFFFF00, 0xFFFFFFFF], np.uint32)
    f = ca.zeros(q, x.size, np.float32)
    d = ca.zeros(q, x.size, np.float64)
    build(device, 1).u01_edges(q, (x.size,), (1,), ca.to_device(q, x).data, f.data, d.data)
    f, d = f.get(), d.get()
    assert f.min() == np.float32(2.0 ** -24) and f.max() == np.float32(1 - 2.0 ** -24)
    assert d.min() == 2.0 ** -53 and d.max() == 1 - 2.0 ** -53
    for v in (f.astype(np.float64), d):
        assert np.all((v > 0) & (v < 1))
        assert np.all(np.isfinite(np.log(v))) and np.all(np.isfinite(np.log1p(-v)))
