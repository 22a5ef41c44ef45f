import json

from harness.bench import main


def test_bench_quick_writes_ratios(tmp_path):
    """A smoke run: numbers are written and positive; speed itself is not asserted."""
    assert main(quick=True, json_path=tmp_path / "b.json") == 0
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert {r["implementation"] for r in rows} == {"numpy", "mc-harness"}
    assert all(r["throughput"] > 0 and r["ratio_vs_numpy"] > 0 for r in rows)
