import json

from harness.bench import main


def test_bench_quick_writes_ratios(tmp_path):
    """A smoke run: numbers are written and positive; speed itself is not asserted."""
    assert main(quick=True, json_path=tmp_path / "b.json") == 0
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    from harness import cref
    expected = {"numpy", "mc-harness"} | ({"c"} if cref.compiler() else set())
    assert {r["implementation"] for r in rows} == expected
    assert all(r["throughput"] > 0 and r["ratio_vs_numpy"] > 0 for r in rows)
    if cref.compiler():
        # the C ceiling is measured for the uniform workloads, and our ratio against it reported
        ours = [r for r in rows if r["implementation"] == "mc-harness" and r["ratio_vs_c"] is not None]
        assert len(ours) >= 2 and all(r["ratio_vs_c"] > 0 for r in ours)


def test_c_reference_draws_the_same_stream(device):
    """The C ceiling is the same estimator on the same Philox stream: its mean over the same
    trials equals the kernel's to float rounding."""
    import pytest
    from harness import cref
    from harness.run import run_case
    from harness.session import prepare
    if cref.compiler() is None:
        pytest.skip("no C compiler on this machine")
    p = next(p for p in prepare(["integrals"]) if p.case.id == "secondary-smooth-16")
    got = cref.run(p.case, 1 << 20, 2, p.truth.mean)
    assert got is not None, "the C reference failed to build or run"
    ours = float(run_case(device, p.case, p.truth, 1 << 20, 2).chunks.total().mean[0])
    assert abs(got[1] - ours) < 1e-6 * abs(ours)
