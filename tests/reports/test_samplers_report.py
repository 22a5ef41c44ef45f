"""The report of sampler cases, from a synthetic run JSON (no device): their own section with
Mitsuba's χ² pictures, the failure's map drawn cell by cell with its furthest-off cell where
the excess was planted, their lines in the terminal summary, JUnit, the step summary, compare
and the pytest plugin; and the other families' output untouched by them."""
import base64
import copy
import io
import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from harness.ci import pytest_plugin
from harness.ci.samples import examine_values, values_result
from reports import samplers, step_summary
from reports.compare import compare
from reports.junit import junit_xml
from reports.render import render
from reports.summary import summary_text

N = 10_000_000
HOT_THETA, HOT_PHI = 1.0, 4.0          # where the broken sphere sampler's excess is planted
HOT_X, HOT_Y = 0.8, 0.2                # and the square twin's


def _map(name, row_edges, col_edges, mass, rng, excess=None):
    """A grid's counts: Poisson about N × each cell's mass, plus `extra` samples in the cell at
    (a, b) of excess = (a, b, extra)."""
    observed, expected = [], []
    for r in range(len(row_edges) - 1):
        ce = col_edges[r]
        e = np.array([N * mass(row_edges[r], row_edges[r + 1], ce[k], ce[k + 1]) for k in range(len(ce) - 1)])
        o = rng.poisson(e)
        if excess and row_edges[r] <= excess[0] < row_edges[r + 1]:
            o[np.searchsorted(ce, excess[1], side="right") - 1] += excess[2]
        observed.append(o.tolist())
        expected.append(e.tolist())
    return {"grid": name, "row_edges": [float(x) for x in row_edges], "col_edges": [[float(x) for x in c] for c in col_edges],
            "observed": observed, "expected": expected, "failed_observed": 0, "failed_expected": 0.0}


def _check(name, outcome, p=None, reason="fine"):
    return {"name": name, "outcome": outcome, "p_value": p, "adjusted_p_value": None if p is None else min(1.0, 3 * p),
            "reason": reason}


def _case(cid, domain, verdict, m, chi2, expect=None, seconds=0.5):
    checks = [_check("domain", "pass", reason="every sample finite and in the domain"),
              _check("density", "pass", reason="the density of every sample equals pdf there"),
              _check("pdf_integral", "pass", 0.6), *chi2]
    cells = sum(len(row) for row in m["observed"])
    return {"family": "samplers", "id": cid, "estimator": "sampler", "domain": domain, "description": f"{cid}, made up",
            "expect": expect, "fails": ["chi2"] if expect else None, "defect": None, "precision": "float",
            "verdict": verdict, "reasons": [f"{k['name']}: {k['reason']}" for k in checks if k["outcome"] == "fail"],
            "checks": checks, "samples": N, "successes": N, "seconds": seconds, "samples_per_second": N / seconds,
            "pdf_integral": 1.0, "quadrature_error": 1e-12, "non_finite": 0, "outside": 0, "pdf_bad": 0,
            "density_mismatches": 0, "max_density_error": 1e-7, "first_bad_u": None, "weight": None,
            "detectable_density_error": 0.004,
            "grids": [{"name": m["grid"], "kind": "adapted" if "adapted" in m["grid"] else "uniform",
                       "rows": len(m["row_edges"]) - 1, "cells": cells, "chi2": 2050.0, "dof": cells - 1,
                       "p_value": chi2[0]["p_value"], "outcome": chi2[0]["outcome"], "pooled_cells": 0,
                       "detectable_density_error": 0.004}],
            "map": m, "sequential": {"on": False}, "target": "samplers"}


def _harness(cases):
    failed = sum(c["verdict"] == "fail" for c in cases)
    return {"harness": {"version": "0.1.0", "seed": 7, "alpha": 0.01, "family_size": 12, "device": "cpu", "pocl": "3.1",
                        "opencl": "3.0", "command": ["python", "-m", "harness", "run", "samplers"],
                        "targets": ["samplers"], "seconds": 2.0, "sequential": False},
            "summary": {"cases": len(cases), "passed": len(cases) - failed, "failed": failed}, "cases": cases}


def sampler_result():
    """A passing uniform sphere sampler, a failing one with an excess at (HOT_THETA, HOT_PHI)
    on an adapted grid (rows of unequal height, each with its own columns), and a 4xy square
    sampler's broken twin, caught, with an excess at (HOT_X, HOT_Y)."""
    rng = np.random.default_rng(5)
    area = lambda a0, a1, b0, b1: (a1 - a0) * (b1 - b0)
    ok = _map("uniform 32×64", np.linspace(0, 1, 33), [np.linspace(0, 1, 65)] * 32, area, rng)
    rows = np.unique(np.concatenate([[0, 1], rng.uniform(0, 1, 15)]))
    cols = [np.unique(np.concatenate([[0, 1], rng.uniform(0, 1, 11 + r)])) for r in range(len(rows) - 1)]
    bad = _map("adapted 16×12", rows, cols, area, rng,
               excess=((1 - math.cos(HOT_THETA)) / 2, HOT_PHI / (2 * math.pi), 9000))
    square = _map("uniform 16×16", np.linspace(0, 1, 17), [np.linspace(0, 1, 17)] * 16,
                  lambda x0, x1, y0, y1: (x1 ** 2 - x0 ** 2) * (y1 ** 2 - y0 ** 2), rng, excess=(HOT_X, HOT_Y, 3000))
    reject = "X² = 9876 on 311 dof, p = 1e-40; rejected at family-wise α = 0.01"
    return _harness([
        _case("uniform-sphere", "sphere", "pass", ok, [_check("chi2 uniform 32×64", "pass", 0.48, "X² = 2050 on 2047 dof")]),
        _case("broken-bump", "sphere", "fail", bad, [_check("chi2 adapted 16×12", "fail", 1e-40, reject)]),
        _case("broken-square-shift", "square", "pass", square, [_check("chi2 uniform 16×16", "fail", 1e-30, reject)],
              expect="fail")])


@pytest.fixture(scope="module")
def result():
    return sampler_result()


@pytest.fixture(scope="module")
def html(result):
    return render(result)


def _section(html, start, end="</section>"):
    s = html[html.index(start):]
    return s[:s.index(end)]


def test_samplers_get_their_own_section_failures_first(result, html):
    assert '<a href="#samplers">Sampling routines</a>' in html and 'id="samplers"' in html
    # not mistaken for integrals: no integral summary, calibration or cases section
    assert 'id="summary-table"' not in html and 'id="calibration"' not in html and 'id="cases"' not in html
    table = _section(html, 'id="samplers-table"', "</table>")
    rows = re.findall(r'<th scope="row"><a href="#case-([^"]+)">', table)
    assert rows == ["broken-bump", "broken-square-shift", "uniform-sphere"]      # failed, caught twin, passing
    assert table.count("<tr class=") == 3 and '<th scope="col" class="num">chi2' not in table   # χ² in one column
    assert "✘ 1e-40" in table and "✔ 0.48" in table and "10 000 000" in table and "0.4 %" in table
    # failures and caught twins expanded with their maps; the passing case collapsed, its maps small
    for cid in ("broken-bump", "broken-square-shift"):
        case = _section(html, f'<section class="case', "</section>") if cid == "broken-bump" else \
            _section(html, f'id="case-{cid}"')
        assert f"Where {cid} is off." in case and case.count("<svg") == 1, cid
    passing = _section(html, '<details class="sampler" id="case-uniform-sphere">', "</details>")
    assert "Maps of uniform-sphere." in passing and passing.count("<svg") == 1
    assert html.count("<details class=\"sampler\"") == 1
    assert "<script" not in html and "http://" not in html and "https://" not in html
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids))
    assert render(copy.deepcopy(result)) == html       # identical JSON, identical bytes


def _z_map_pixels(svg):
    """The (O − E)/√E panel's cells as drawn, top row first: the third panel's image (the colour
    bars' are narrow), as RGB."""
    from PIL import Image
    tags = re.findall(r"<image\b[^>]*>", svg)
    wide = [t for t in tags if float(re.search(r'\bwidth="([\d.]+)"', t).group(1)) > 50]
    assert len(wide) == 3, len(wide)
    data = re.search(r'href="data:image/png;base64,([^"]+)"', wide[2]).group(1)
    with Image.open(io.BytesIO(base64.b64decode(data))) as im:
        pixels = np.asarray(im.convert("RGB")).astype(int)
    # matplotlib writes the image upside down and turns it with a transform: top row first here
    return pixels[::-1] if "scale(1 -1)" in wide[2] else pixels


def _reddest(pixels):
    """The centre of the pixels coloured like the top of the diverging colour map."""
    from matplotlib import colormaps
    top = np.array(colormaps["RdBu_r"](1.0)[:3]) * 255
    near = np.abs(pixels - top).sum(axis=2) < 12
    assert near.any()
    i, j = np.nonzero(near)
    return (i.mean() + 0.5) / pixels.shape[0], (j.mean() + 0.5) / pixels.shape[1]


def test_the_failure_map_puts_its_furthest_cell_where_the_excess_is(result, html):
    from reports import plots
    bump = result["cases"][1]
    c = samplers.cells(bump)
    h = samplers.furthest_off(c)
    assert h.y[0] <= HOT_THETA < h.y[1] and h.x[0] <= HOT_PHI < h.x[1]           # θ down, φ across
    assert h.z > 15 and h.observed > h.expected
    # the text under the maps names it, in θ and φ
    text = samplers.explanation(bump)
    assert f"θ {h.y[0]:.3g}–{h.y[1]:.3g} rad" in text and f"φ {h.x[0]:.3g}–{h.x[1]:.3g} rad" in text
    assert text.replace("'", "&#39;") in html and "adapted 16×12 (16 rows" in text
    # and the picture draws each cell as its own quad: the reddest pixels are in that cell, whose
    # height in θ is not its height in a = (1 − cos θ)/2 (a drawing by rows of a would miss it)
    fy, fx = _reddest(_z_map_pixels(plots.sampler_maps(bump, "t")))
    assert h.y[0] <= fy * math.pi <= h.y[1] and h.x[0] <= fx * 2 * math.pi <= h.x[1], (fy * math.pi, fx * 2 * math.pi)
    a_row = (1 - math.cos(HOT_THETA)) / 2
    assert not (h.y[0] <= a_row * math.pi <= h.y[1])


def test_the_square_map_is_x_across_and_y_up(result):
    from reports import plots
    twin = result["cases"][2]
    h = samplers.furthest_off(samplers.cells(twin))
    assert h.x[0] <= HOT_X < h.x[1] and h.y[0] <= HOT_Y < h.y[1]
    assert samplers.where(twin).startswith(f"furthest off at x {h.x[0]:.3g}–{h.x[1]:.3g}, y {h.y[0]:.3g}–{h.y[1]:.3g}")
    fy, fx = _reddest(_z_map_pixels(plots.sampler_maps(twin, "q")))
    assert h.x[0] <= fx <= h.x[1] and h.y[0] <= 1 - fy <= h.y[1]                  # image rows run down, y up
    # a passing map is noise: no line about where it is off
    assert samplers.where(result["cases"][0]) is None


def test_terminal_junit_step_summary_and_plugin(result):
    text = summary_text(result)
    line = next(x for x in text.splitlines() if "broken-bump" in x)
    assert line.startswith("✘ FAIL  broken-bump") and "sampler/sphere" in line and "10000000 samples" in line
    assert "detects 0.4 % density error" in line and "chi2 adapted 16×12 ✘ p 1e-40" in line and "20 M samples/s" in line
    assert samplers.where(result["cases"][1]) in text
    root = ET.fromstring(junit_xml(result))
    tc = next(t for t in root.iter("testcase") if t.get("name") == "broken-bump")
    props = {p.get("name"): p.get("value") for p in tc.find("properties")}
    assert props["samples"] == str(N) and props["detectable_density_error"] == "0.004" and props["domain"] == "sphere"
    assert props["failed_checks"] == "chi2 adapted 16×12" and props["grid.adapted 16×12.p_value"] == "1e-40"
    assert props["map"].startswith("furthest off at θ") and "trials" not in props and "mean" not in props
    assert tc.find("failure").get("type") == "chi2 adapted 16×12" and "furthest off at θ" in tc.find("failure").text
    md = step_summary.markdown(result)
    assert md.count("| `broken-bump` | samplers | chi2 adapted 16×12 |") == 1 and "furthest off at θ" in md
    msg = pytest_plugin._message(result["cases"][1], [result["cases"][1]["checks"][-1]], 0.01, "suite case")
    assert msg.startswith(f"suite case 'broken-bump' failed at α = 0.01 ({N} samples):")
    assert "\n  chi2 adapted 16×12: X² = 9876" in msg and "\n  map: furthest off at θ" in msg


def test_compare_reads_a_samplers_checks_and_power(result):
    b = copy.deepcopy(result)
    ok = b["cases"][0]
    ok["checks"][3]["p_value"] = 1e-3                      # χ² p 0.48 → 0.001: still passing, drifting
    ok["detectable_density_error"] = 0.008                 # half the power
    ok["samples_per_second"] /= 2
    text = compare(result, b).text()
    assert "~ p-value      uniform-sphere: chi2 uniform 32×64 p 0.48 → 0.001" in text
    assert "~ power        uniform-sphere: detectable density error 0.4 % → 0.8 % (×2)" in text
    assert "~ speed        uniform-sphere: 20 → 10 M samples/s (×0.5)" in text
    assert compare(result, b).exit_code == 0
    assert "no case flipped" in compare(result, copy.deepcopy(result)).text()


def _integrals():
    rng = np.random.default_rng(3)
    out = []
    for i, shift in enumerate((0.0, 0.02)):
        v = examine_values(rng.random(1 << 14) + shift, 0.5, 1 / 12, case_id=f"values-{i}")
        out += values_result(v, alpha=0.01, command=["x"], target="values.npy")["cases"]
    return out


TRANSPORT = {"id": "cb-nee", "estimator": "transport", "family": "transport", "target": "transport", "verdict": "fail",
             "reasons": ["blocks: 12 of 256 blocks differ"], "seconds": 1.5, "scene": "cornell-box", "method": "path_nee",
             "checks": [{"name": "blocks", "outcome": "fail", "p_value": 1e-9, "adjusted_p_value": 2e-8, "reason": "12"}],
             "spp": 64, "paths": 4194304, "image_mean": [0.1, 0.2, 0.3], "truth_mean": None, "paths_per_second": 3e6,
             "tests": [{"against": "truth", "p_value": 1e-9, "image_p_value": 1e-6, "max_abs_z": 7.1, "blocks": 256,
                        "detectable_bias": 0.01, "detectable_relative_bias": 0.02}]}


def test_other_families_read_as_before_beside_samplers(result):
    """Sampler cases in a run change nothing of its integral and transport cases' lines, JUnit
    test cases, step-summary rows or plugin messages, and of the integral cases' page."""
    others = _integrals()
    alone = _harness(others + [TRANSPORT])
    mixed = _harness(others + [TRANSPORT] + copy.deepcopy(result["cases"]))
    lines = set(summary_text(mixed).splitlines())
    assert all(x in lines for x in summary_text(alone).splitlines()[1:-1])
    def testcases(r):
        return {t.get("name"): ET.tostring(t) for t in ET.fromstring(junit_xml(r)).iter("testcase")}
    before, after = testcases(alone), testcases(mixed)
    assert all(after[k] == v for k, v in before.items())
    rows = [x for x in step_summary.markdown(alone).splitlines() if x.startswith("| `")]
    assert rows and all(x in step_summary.markdown(mixed) for x in rows)
    for c in others + [TRANSPORT]:
        failed = [k for k in c["checks"] if k["outcome"] == "fail"] or c["checks"][:1]
        unit = "paths" if c is TRANSPORT else "values"
        assert f"({c.get('trials', c.get('paths'))} {unit}):" in pytest_plugin._message(c, failed, 0.01, "case")
    # the page: the integrals' summary, calibration and cases as they were
    page_alone, page_mixed = render(_harness(copy.deepcopy(others))), render(_harness(others + copy.deepcopy(result["cases"])))
    for start in ('<section aria-labelledby="summary">', '<section aria-labelledby="calibration">',
                  '<section aria-labelledby="cases">'):
        a = page_alone[page_alone.index(start):]
        m = page_mixed[page_mixed.index(start):]
        assert a[:a.index("</section>\n</main>") if "cases" in start else a.index("</section>")] == \
            m[:m.index("</section>\n</main>") if "cases" in start else m.index("</section>")], start
    assert "samplers.css" not in page_alone and "details.sampler" not in page_alone and "details.sampler" in page_mixed


def test_a_peaked_lobe_is_drawn_by_mass_and_in_log_colours(result):
    """A forward lobe: most rows of a uniform grid are all but empty, so colours go logarithmic
    and θ is spaced by the samples each row expects; a flat density is drawn plainly."""
    from reports import plots
    rng = np.random.default_rng(8)
    lobe = lambda a0, a1, b0, b1: ((1 - a0) ** 400 - (1 - a1) ** 400) * (b1 - b0)     # density ∝ (1 − a)^399
    m = _map("uniform 32×64", np.linspace(0, 1, 33), [np.linspace(0, 1, 65)] * 32, lobe, rng)
    case = _case("lobe", "sphere", "fail", m, [_check("chi2 uniform 32×64", "fail", 1e-9, "X²")])
    c = samplers.cells(case)
    assert c.peaked() and not samplers.cells(result["cases"][0]).peaked()
    edges, heights = c.theta_by_mass()
    assert np.all(np.diff(heights) > 0) and heights[0] == 0 and heights[-1] == pytest.approx(1)
    assert heights[1] > 0.5                       # the first row holds most samples, and most of the height
    svg = plots.sampler_maps(case, "lobe")
    assert "θ (rad), by mass" in svg
    assert "by mass" not in plots.sampler_maps(result["cases"][0], "flat")
    assert "The density is peaked" in samplers.explanation(case)


def test_a_case_no_chi2_rejects_points_nowhere(result):
    """A twin caught by another check (its weights, say): its map is noise, and the report says
    so rather than circle a cell; a run that counted nothing has no power, written ∞."""
    twin = copy.deepcopy(result["cases"][1])
    twin["verdict"] = "pass"
    twin["checks"][3].update(outcome="pass", p_value=0.3)
    twin["checks"][1].update(outcome="fail", reason="12 samples carry a density unlike pdf")
    twin["detectable_density_error"] = "inf"
    assert samplers.caught(twin) and not samplers.chi2_failed(twin) and samplers.where(twin) is None
    text = samplers.explanation(twin)
    assert "no χ² test rejects" in text and "what failed is density" in text and "circled" not in text
    r = _harness([twin])
    assert "Maps of broken-bump." in render(r) and "Where broken-bump" not in render(r)
    props = {p.get("name") for p in ET.fromstring(junit_xml(r)).iter("property")}
    assert "detects ∞ density error" in summary_text(r) and "failed_checks" in props and "map" not in props


def test_the_plugin_passes_a_caught_twin_and_fails_an_uncaught_one(result):
    """A broken twin (expect = "fail") caught by its checks is a pass for run_suite, as for
    `run`; one nothing caught fails, saying so."""
    caught = result["cases"][2]
    assert caught["verdict"] == "pass" and pytest_plugin._record_and_decide(caught, 0.01, "suite case") is caught
    missed = copy.deepcopy(caught)
    for k in missed["checks"]:
        k["outcome"] = "pass"
    missed.update(verdict="fail", reasons=['expected to fail by chi2 (expect = "fail"), but it was not caught'])
    with pytest.raises(pytest_plugin.HarnessCheckFailed, match=r"\(10000000 samples\):\n  expect: expected to fail"):
        pytest_plugin._record_and_decide(missed, 0.01, "suite case")
    with pytest.raises(pytest_plugin.HarnessCheckFailed, match="chi2 adapted 16×12"):
        pytest_plugin._record_and_decide(result["cases"][1], 0.01, "suite case")


def test_the_samplers_page_fits_1280_px_offline(html, tmp_path):
    from reports import browser
    import playwright.sync_api  # noqa: F401  (the test extra: a broken install fails, never skips)
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")
    (tmp_path / "s.html").write_text(html, encoding="utf-8")
    page = browser.open_report(tmp_path / "s.html", width=1280, check_layout=True)
    assert page.requests == [page.url] and not page.console_errors and not page.page_errors
    assert not page.overflowing and not page.broken_words, (page.overflowing, page.broken_words)
