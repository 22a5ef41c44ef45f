import tomllib

import pytest

import harness.bench.meshes as bench_meshes
from reports.bench import render_bench


def test_cornell_box_text_swaps_the_large_box_for_the_mesh():
    """The scene edit finds what it removes: no large box, the benchmark's size, the mesh last."""
    base = tomllib.loads(bench_meshes.builtin_scenes()["cornell-box"].read_text(encoding="utf-8"))
    with_mesh = tomllib.loads(bench_meshes.cornell_box_text("ico2.ply", 320))
    without = tomllib.loads(bench_meshes.cornell_box_text(None))
    assert with_mesh["camera"]["width"] == with_mesh["camera"]["height"] == bench_meshes.SIZE
    assert [s["type"] for s in without["shape"]] == [s["type"] for s in base["shape"]][:-1]
    assert with_mesh["shape"][:-1] == without["shape"] and with_mesh["shape"][-1]["file"] == "ico2.ply"
    assert base["shape"][-1]["to_world"] not in [s.get("to_world") for s in without["shape"]]


def _page(ms: dict) -> str:
    """The bench page with only the mesh section's data."""
    return render_bench({"device": {"device": "cpu", "compute_units": 2, "pocl": "-"}, "quick": True, "results": [],
                         "math": [], "scaling": {"samples": None, "walk_length": None, "cases": None}, "meshes": ms})


def test_mesh_scaling_quick(device, monkeypatch):
    """The smallest icosphere and the no-mesh box, ours and Mitsuba's (where installed): every
    rate positive, the BVH's build measured, and the page shows the table and the plot."""
    monkeypatch.setitem(bench_meshes.SUBDIVISIONS, True, (2,))
    monkeypatch.setitem(bench_meshes.PATHS, True, 1 << 16)
    ms = bench_meshes.mesh_scaling(device, True)
    rows = ms["rows"]
    assert [r["triangles"] for r in rows] == [0, 320]
    assert all(r["paths_per_second"] > 0 and r["segments_per_path"] > 1 for r in rows)
    assert rows[1]["build_seconds"] > 0 and rows[1]["sah_cost"] > 0 and rows[1]["cost_over_smallest"] == 1.0
    for v in ms["variants_tried"]:          # a scene file Mitsuba fails to load shows here as None
        assert all(r["mitsuba"][v] and r["mitsuba"][v]["paths_per_second"] > 0 for r in rows), v
    page = _page(ms)
    assert "Triangle meshes" in page and "mesh-cost" in page and "<svg" in page
    assert ">320<" in page and "no mesh" in page


def test_mesh_section_absent_without_meshes():
    """A result from before the mesh bench renders as before."""
    page = _page(None)
    assert "Triangle meshes" not in page
