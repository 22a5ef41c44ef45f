"""Sameness across versions, not only within one process: a few kernels' outputs must match, to the
bit, the fingerprints stored in fingerprints.toml (on the platform recorded there; see
fingerprints.py for why only there). After an intended change: python -m tests.golden.regenerate"""
import numpy as np
import pytest

from tests.golden import fingerprints as F


@pytest.fixture(scope="module")
def table():
    return F.load_table()


def test_the_table_names_every_golden(table):
    assert table
    for e in table:
        assert set(e["fingerprints"]) == set(F.goldens())
        assert set(e["platform"]) == {"opencl_platform", "opencl_device", "numpy", "numpy_cpu_features", "scipy"}


def test_outputs_match_their_golden_fingerprints(device, table):
    here = F.platform(device)
    mine = F.entry_for(table, here)
    if mine is None:
        nearest = min(table, key=lambda e: sum(e["platform"].get(k) != v for k, v in here.items()))["platform"]
        differs = [f"{k}: table {nearest.get(k)!r}, here {v!r}" for k, v in here.items() if nearest.get(k) != v]
        pytest.skip("golden fingerprints are per platform and none was made on this one (" + "; ".join(differs)
                    + "): add this one's with `python -m tests.golden.regenerate` to compare across versions")
    changed = F.changes(mine["fingerprints"], F.compute(device))
    assert not changed, ("outputs differ from their golden fingerprints on the same platform:\n  " + "\n  ".join(changed)
                         + "\nif the change is intended, run `python -m tests.golden.regenerate` and say why in the commit")


def test_a_changed_kernel_is_named(device, table):
    """The twin: the golden path_nee render with a broken kernel (the film read one pixel to the
    right) is reported as that golden's sums changing, and nothing else."""
    from harness.transport.source import TransportSpec
    name = "sphere-over-plane-path-nee"
    stored = F.entry_for(table, F.platform(device))
    if stored is None:
        pytest.skip("no golden fingerprints for this platform (see test_outputs_match_their_golden_fingerprints)")
    stored = stored["fingerprints"]
    broken = {k: F.digest(v) for k, v in F._render(device, "sphere-over-plane",
                                                     TransportSpec("path_nee", "power", defect="pixel_offset"), 8).items()}
    changed = F.changes(stored, {**stored, name: broken})
    assert len(changed) == 1 and changed[0].startswith(f"{name}: ") and "s1" in changed[0], changed


def test_digests_see_one_ulp_a_dtype_and_a_shape():
    a = np.linspace(0, 1, 12).reshape(3, 4)
    b = a.copy()
    b[2, 3] = np.nextafter(b[2, 3], 2)
    assert len({F.digest(a), F.digest(b), F.digest(a.astype(np.float32)), F.digest(a.reshape(4, 3)),
                F.digest(a.T)}) == 5
    assert F.digest(a) == F.digest(a.copy(order="F")) and F.digest(7) != F.digest(8)


def test_the_table_round_trips(tmp_path, device, table):
    """What regenerate writes reads back as the same table."""
    p = tmp_path / "t.toml"
    two = [table[0], {"platform": {**table[0]["platform"], "opencl_device": "another <CPU> & é"},
                      "fingerprints": table[0]["fingerprints"]}]
    p.write_text(F.table_text(two), encoding="utf-8")
    assert F.load_table(p) == two
