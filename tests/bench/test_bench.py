import json

import pytest

from harness.bench import cref, main
from harness.bench.estimators import WORKLOADS


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    """One quick bench run (4-5 minutes: every workload against C, the transport and mesh benches
    against Mitsuba), shared by the tests below: its JSON and its page. Through the command line,
    as a user types it: exit 0 and both files written."""
    from harness.cli import main as cli_main
    d = tmp_path_factory.mktemp("bench")
    assert cli_main(["bench", "--quick", "--json", str(d / "b.json"), "--html", str(d / "b.html")]) == 0
    return json.loads((d / "b.json").read_text()), (d / "b.html").read_text()


def test_bench_command_delegates_its_arguments(tmp_path, monkeypatch):
    """The CLI hands bench its mode and paths and returns its exit code (the quick run itself,
    through the same command, is the slow fixture above)."""
    import harness.bench
    from harness.cli import main as cli_main
    seen = []
    monkeypatch.setattr(harness.bench, "main", lambda **k: seen.append(k) or 3)
    assert cli_main(["bench", "--quick", "--json", str(tmp_path / "b.json"), "--html", str(tmp_path / "b.html")]) == 3
    assert cli_main(["bench"]) == 3
    assert seen == [{"quick": True, "json_path": tmp_path / "b.json", "html_path": tmp_path / "b.html"},
                    {"quick": False, "json_path": None, "html_path": None}]


@pytest.mark.slow
def test_bench_quick_writes_ratios(quick_bench):
    """A smoke run: numbers are written and positive, and the page shows them; speed itself
    is not asserted."""
    bench, page = quick_bench
    rows = bench["results"]
    assert all(name in page for name in WORKLOADS) and "<svg" in page and "http" not in page.replace("http://www.w3.org", "")
    assert {"trials", "samples", "walk_length", "cases"} <= set(bench["scaling"]) and bench["math"]
    # the machine is named, on the page too
    assert bench["host"]["logical_cpus"] >= 1 and bench["host"]["cpu"] and f"Host: {bench['host']['cpu']}" in page
    expected = {"numpy", "mc-harness"} | ({"c"} if cref.compiler() else set())
    assert {r["implementation"] for r in rows} == expected
    assert all(r["throughput"] > 0 and r["ratio_vs_numpy"] > 0 for r in rows)
    # walks say how they took their moments
    ours = [r for r in rows if r["implementation"] == "mc-harness"]
    assert all(r.get("walk_moments") in ("compressed", "compressed in lane order", "accumulated") for r in ours if r["case"].startswith("walk"))
    # transport: every built-in scene, specialised against generic
    from harness.transport.scene_files import builtin_scenes
    tr = bench["transport"]
    assert {r["scene"] for r in tr["specialisation"]} == set(builtin_scenes())
    assert all(r["ratio"] > 0 for r in tr["specialisation"]) and "Light transport" in page
    # meshes: the no-mesh box and each quick icosphere, ours at least, and their section
    assert [r["triangles"] for r in bench["meshes"]["rows"]] == [0, 320, 5120] and "Triangle meshes" in page
    assert all(r["paths_per_second"] > 0 for r in bench["meshes"]["rows"])


@pytest.mark.slow
def test_bench_measures_the_c_ceiling(quick_bench):
    """The C ceiling is measured for every workload, and our ratio against it reported."""
    if cref.compiler() is None:
        pytest.skip("no C compiler on this machine: the bench has no C ceiling")
    ours = [r for r in quick_bench[0]["results"] if r["implementation"] == "mc-harness"]
    assert len(ours) == len(WORKLOADS) and all(r["ratio_vs_c"] is not None and r["ratio_vs_c"] > 0 for r in ours)


@pytest.mark.slow
def test_bench_against_mitsuba(quick_bench):
    """cornell-box, caustic and fog-box against Mitsuba's integrators, on the page too."""
    bench, page = quick_bench
    mitsuba = bench["transport"]["mitsuba"]
    if mitsuba is None:
        pytest.skip("Mitsuba 3 (optional) is not installed: the bench has no Mitsuba comparison")
    assert set(mitsuba) == {"cornell-box", "caustic", "fog-box"} and "fog-box" in page
    for name, mb in mitsuba.items():
        want = {("path", "volpath"), ("path_nee", "volpath"), ("bdpt", "volpath")} if name == "fog-box" else \
            {("path", "path"), ("path_nee", "path"), ("light", "ptracer"), ("bdpt", "path")}
        assert {(r["ours"], r["integrator"]) for r in mb["ratios"] if r["mitsuba"] == "scalar_rgb"} == want
        assert all(r["time_to_equal_rmse"] > 0 for r in mb["ratios"])


@pytest.fixture(scope="module")
def bench_cases():
    from harness.pipeline import prepare
    return {p.case.id: p for p in prepare(["integrals", "walks"])}


@pytest.mark.parametrize("workload", list(WORKLOADS))
def test_c_reference_draws_the_same_stream(device, bench_cases, workload):
    """The C ceiling is the same estimator on the same Philox stream: its mean over the same
    trials equals the kernel's to float rounding of the maths (libmvec against mathf.h). A walk's
    uniforms decide the same walks in both, so their lengths agree exactly."""
    from harness.estimators.run import run_case
    if cref.compiler() is None:
        pytest.skip("no C compiler on this machine")
    p = bench_cases[WORKLOADS[workload]]
    assert cref.supported(p.case)
    trials = 1 << 20
    got = cref.measure(p.case, trials, 2, p.truth.mean, reps=1)
    assert got is not None, "the C reference failed to build or run"
    run = run_case(device, p.case, p.truth, trials, 2)
    ours = float(run.chunks.total().mean[0])
    assert got["n"] == trials and got["bad"] == 0
    assert abs(got["mean"] - ours) < 1e-6 * abs(ours)
    if p.case.estimator == "walk":
        assert got["steps"] == run.extra[:, 0].sum()
        assert got["max_steps"] == run.extra[:, 1].max()


@pytest.mark.parametrize("flags", [("-mno-avx512f",), ("-mno-avx512f", "-mno-avx2"), ("-DNO_MVEC",)],
                         ids=["no-avx512", "plain-c", "scalar-libm"])
@pytest.mark.parametrize("cid", ["mis-balance", "walk-separable-next-event"])
def test_c_reference_portable_paths(bench_cases, cid, flags):
    """The C frame's other paths (Philox and appends in AVX2 or plain C, scalar libm) draw the same stream."""
    if cref.compiler() is None:
        pytest.skip("no C compiler on this machine")
    p = bench_cases[cid]
    fast = cref.measure(p.case, 1 << 18, 3, p.truth.mean, reps=1)
    portable = cref.measure(p.case, 1 << 18, 3, p.truth.mean, reps=1, extra=flags)
    assert fast is not None and portable is not None
    assert abs(portable["mean"] - fast["mean"]) < 1e-6 * abs(fast["mean"])
    assert portable["steps"] == fast["steps"]
