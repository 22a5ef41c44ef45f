"""The HTML report of a real run (passing and broken cases together, at a small trial count):
its content, its determinism, re-rendering from the JSON, `compare`, and loading it in
headless Chromium with no network request and no console error; of a small transport run:
its size, its images beside it, its tables at 1280 px, and efficiencies compared only
between estimators of one quantity."""
import base64
import copy
import io
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from reports import browser
from reports.compare import compare
from reports.render import images_folder, render, write_report

TRIALS = "262144"


def cli(*args):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True,
                          env={**os.environ})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    r = cli("run", "integrals", "integrals-broken", "--trials", TRIALS,
            "--json", str(d / "r.json"), "--html", str(d / "r.html"))
    assert r.returncode == 1, r.stdout + r.stderr          # the broken twins fail
    return d, json.loads((d / "r.json").read_text()), (d / "r.html").read_text(encoding="utf-8")


def test_json_holds_what_the_plots_need(run):
    _, result, _ = run
    for c in result["cases"]:
        cv = c["convergence"]
        assert len(cv["prefix"]["trials"]) + len(cv["blocks"]["trials"]) <= 30
        assert cv["prefix"]["trials"][-1] == c["trials"]
        assert "integrand" in c and "efficiency" in c
        if c["estimator"] == "mis":
            assert {h["label"] for h in c["mis"]["heuristics"]} >= {"average", "maximum", "balance", "power β = 2"}
        else:
            assert "mis" not in c
    smooth = [c for c in result["cases"] if c["integrand"] == "exp(-x)*sin(3*x) + x**2"]
    assert len(smooth) >= 8


def test_summary_puts_failures_first_with_reasons(run):
    _, result, html = run
    s = result["summary"]
    assert s["failed"] >= 5 and s["passed"] >= 20
    assert f"✘ {s['failed']} of {s['cases']} cases failed" in html
    h = result["harness"]
    for text in (str(h["seed"]), f"Holm over {h['family_size']} checks", h["device"], h["pocl"],
                 "python -m harness run integrals integrals-broken --trials 262144"):
        assert text in html, text
    failures = html[html.index('id="failures"'):html.index('id="summary"')]
    failed = [c for c in result["cases"] if c["verdict"] == "fail"]
    assert failures.count("<li>") == len(failed)
    for c in failed:
        assert c["id"] in failures and c["reasons"][0].split(";")[0] in failures
    # in the summary table every failure comes before every pass, each with its verdict in words
    table = html[html.index('id="summary-table"'):]
    table = table[:table.index("</table>")]
    verdicts = re.findall(r"<td class=\"verdict\"><span class=\"(pass|fail)\">", table)
    assert len(verdicts) == s["cases"] and verdicts == sorted(verdicts, key=lambda v: v != "fail")
    assert "✘ fail" in table and "✔ pass" in table


def test_every_plot_is_a_captioned_inline_svg(run):
    _, result, html = run
    assert "<script" not in html and "http://" not in html and "https://" not in html
    assert "<img" not in html and "<dc:date>" not in html
    figures = re.findall(r"<figure>(.*?)</figure>", html, flags=re.S)
    n_cases = len(result["cases"])
    n_mis = sum(c["estimator"] == "mis" for c in result["cases"])
    # convergence per case, MIS per MIS case, calibration, and time + efficiency per shared integrand
    assert len(figures) >= n_cases + n_mis + 1 + 2
    for f in figures:
        assert f.count("<svg") == 1 and "<figcaption><strong>" in f and 'role="img" aria-label="' in f
    for title in ("Calibration: the run's raw p-values against uniform", "Accuracy against time for exp(-x)*sin(3*x) + x**2",
                  "Efficiency for exp(-x)*sin(3*x) + x**2", "MIS transformation for mis-balance", "Convergence of uniform-smooth"):
        assert f"<strong>{title}.</strong>" in html.replace("&#39;", "'"), title
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids)), "ids must be unique across inline SVGs"
    # numbers are in tables too
    assert "Time to 0.1 % s.e." in html and "Convergence data" in html and "contribution" in html


def test_report_subcommand_rerenders_the_same_bytes(run, tmp_path):
    d, result, html = run
    r = cli("report", str(d / "r.json"), "-o", str(tmp_path / "again.html"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "again.html").read_text(encoding="utf-8") == html


def test_report_of_bad_input_exits_2(tmp_path):
    (tmp_path / "x.json").write_text("{not json")
    for args in (["report", str(tmp_path / "x.json")], ["report", str(tmp_path / "missing.json")],
                 ["compare", str(tmp_path / "x.json"), str(tmp_path / "x.json")]):
        r = cli(*args)
        assert r.returncode == 2 and r.stderr.startswith("mc-harness: "), (args, r.stderr)


def test_compare_flags_flips_and_shifts(run, tmp_path):
    d, result, _ = run
    same = cli("compare", str(d / "r.json"), str(d / "r.json"))
    assert same.returncode == 0 and "0 flipped to fail" in same.stdout
    b = copy.deepcopy(result)
    case = next(c for c in b["cases"] if c["verdict"] == "pass")
    fixed = next(c for c in b["cases"] if c["verdict"] == "fail")
    case["verdict"], case["reasons"] = "fail", ["bias: planted for the test"]
    fixed["verdict"] = "pass"
    other = next(c for c in b["cases"] if c["verdict"] == "pass" and c["id"] != case["id"])
    other["variance"] *= 2
    other["variance_interval"] = [v * 2 for v in other["variance_interval"]]
    other["trials_per_second"] *= 0.5
    (tmp_path / "b.json").write_text(json.dumps(b))
    r = cli("compare", str(d / "r.json"), str(tmp_path / "b.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert f"✘ pass → fail  {case['id']}: bias: planted for the test" in r.stdout
    assert f"✔ fail → pass  {fixed['id']}" in r.stdout
    assert f"~ variance     {other['id']}" in r.stdout and f"~ speed        {other['id']}" in r.stdout
    # a fix alone is not a regression
    case["verdict"] = "pass"
    assert compare(result, b).exit_code == 0


def test_older_json_and_walk_cases_render(run):
    _, result, _ = run
    old = copy.deepcopy(result)
    for c in old["cases"]:
        for k in ("convergence", "mis", "integrand", "efficiency"):
            c.pop(k, None)
    html = render(old)
    assert 'id="summary-table"' in html and "Convergence of" not in html
    walk = copy.deepcopy(old)            # without the other plots, to keep the test quick
    c = walk["cases"][0]
    c.update({"estimator": "walk", "method": "roulette", "at": 0.3, "mean_walk_length": 3.3, "walk_length_sd": 2.1,
              "max_walk_length": 40, "capped": 0, "expected_walk_length": 3.33, "seconds_per_walk": 2e-8,
              "steps_per_second": 1.6e8, "walk_length_histogram": {"edges": [0, 1, 2, 4, 8, 16, 32, 64],
                                                                   "counts": [10, 30, 25, 20, 10, 4, 1]}})
    html = render(walk)
    assert "Walks: length and cost (roulette, at x = 0.3)" in html and "Walk lengths of" in html and "20 ns" in html


def test_report_loads_in_headless_chromium_offline(run, tmp_path):
    import playwright.sync_api  # noqa: F401  (the test extra: a broken install fails, never skips)
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")
    d, result, _ = run
    page = browser.open_report(d / "r.html", screenshot=tmp_path / "shot.png")
    assert page.requests == [page.url], page.requests       # the file itself, and nothing else
    assert not page.blocked and not page.console_errors and not page.page_errors
    assert page.summary_visible and page.summary_rows == result["summary"]["cases"]
    assert page.title.startswith("mc-harness:")
    assert (tmp_path / "shot.png").stat().st_size > 10_000


def _chromium():
    import playwright.sync_api  # noqa: F401  (the test extra: a broken install fails, never skips)
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")


def test_report_tables_fit_1280_px_without_splitting_words(run, tmp_path):
    _chromium()
    d, _, _ = run
    page = browser.open_report(d / "r.html", width=1280, check_layout=True)
    assert not page.overflowing, page.overflowing
    assert not page.broken_words, sorted(set(page.broken_words))
    # the check itself can fail: squeeze the page until names must split
    squeezed = tmp_path / "narrow.html"
    squeezed.write_text((d / "r.html").read_text(encoding="utf-8").replace(
        "</style>", "body { max-width: 30rem; } th, td { overflow-wrap: anywhere; }</style>"), encoding="utf-8")
    page = browser.open_report(squeezed, width=1280, check_layout=True)
    assert page.broken_words


def test_transport_cases_are_grouped_by_the_quantity_they_estimate():
    """Efficiencies compare between estimators of one image only: same scene, same paths."""
    from harness.transport.cases import transport_case
    from harness.transport.results import quantity
    suite = Path(__file__).resolve().parents[2] / "harness" / "suites" / "transport.toml"
    cases = {c["id"]: transport_case(c, "t", None) for c in tomllib.loads(suite.read_text())["case"]}
    q = {i: quantity(c) for i, c in cases.items()}
    assert q["furnace-path"] == q["furnace-nee"] == q["furnace-light"] == "furnace: paths of any length"
    assert q["furnace-bdpt"] == "furnace: paths of 1–5 segments"          # bounded: not beside the unbounded
    assert q["cornell-box-bdpt"] == q["cornell-box-nee-depth-5"] != q["cornell-box-path"]
    # a strategy alone counts every path of its length; a whole MIS-weighted row too
    assert q["furnace-bdpt-1-3"] == q["furnace-bdpt-2-2"] == "furnace: paths of 3 segments" != q["furnace-bdpt-1-2"]
    assert q["box-furnace-bdpt-0-4"] == q["box-furnace-bdpt-3-1"] == q["box-furnace-bdpt-row-3"]
    part = transport_case({"id": "p", "estimator": "transport", "scene": "box-furnace", "method": "bdpt",
                           "max_depth": 3, "mis": "power", "strategies": [[0, 4], [1, 3]]}, "t", None)
    assert quantity(part) == "box-furnace: strategies (0, 4), (1, 3), power weights"


BIG = 160       # a render larger than the report's inline previews


@pytest.fixture(scope="module")
def transport_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("transport-report")
    scenes = Path(__file__).resolve().parents[2] / "harness" / "transport" / "scenes"
    big = (scenes / "furnace.toml").read_text().replace("width = 32", f"width = {BIG}").replace(
        "height = 32", f"height = {BIG}")
    (d / "big-furnace.toml").write_text(big)
    case = '[[case]]\nid = "{}"\nestimator = "transport"\nscene = "{}"\nmethod = "{}"\nspp = {}\n'
    (d / "cases.toml").write_text(
        case.format("furnace-path", "furnace", "path", 64) + case.format("furnace-nee", "furnace", "path_nee", 64)
        + case.format("big-bdpt", "big-furnace.toml", "bdpt", 4) + 'max_depth = 2\nmis = "balance"\nexpect = "biased"\n')
    r = cli("run", str(d / "cases.toml"), "--json", str(d / "t.json"), "--html", str(d / "cli.html"))
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads((d / "t.json").read_text())
    write_report(d / "t.html", result)
    return d, result


def _png_size(uri):
    from PIL import Image
    with Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))) as im:
        return im.size


def test_transport_report_is_small_with_full_images_beside_it(transport_run):
    d, result = transport_run
    by = {c["id"]: c for c in result["cases"]}
    # the JSON keeps images at the render's resolution (the report enlarges them)
    assert _png_size(by["furnace-path"]["images"]["render"]) == (32, 32)
    assert _png_size(by["big-bdpt"]["images"]["render"]) == (BIG, BIG)
    html = (d / "t.html").read_text(encoding="utf-8")
    # what BDPT stored is said beside its depth (bdpt.cl's NL: the bounded depth of 2)
    assert by["big-bdpt"]["light_vertices"] == 2 and "light_vertices" not in by["furnace-nee"]
    assert "max depth 2, up to 2 light vertices a sample" in html
    # the default run's report (123 cases) is 1.8 MB, 15 kB a case; this one is 50 kB (the
    # page's style, 3 renders, their z maps and plots, 5 strategy pictures); it was 7.4 MB, 60 kB a case
    assert len(html.encode()) < 30_000 * len(result["cases"]) + 60_000, len(html.encode())
    uris = re.findall(r'(?:<img src="|url\()(data:[^")]+)', html)
    assert len(uris) == len(set(uris)) >= 3 + 1 + 3 + 5     # renders, truths (2 alike), z maps, strategies
    previews = [_png_size(u) if u.startswith("data:image/png") else None for u in uris]
    assert all(p is None or max(p) <= 128 for p in previews), previews
    # an image shown twice (a z map in the table and in its case) is written once, as a class
    shared = re.findall(r"\.(pic\d+)\{background-image", html)
    assert shared and all(html.count(f" {k}\"") >= 2 for k in shared), shared
    folder = images_folder(d / "t.html")
    files = sorted(f.name for f in folder.iterdir())
    # the render and its 5 strategies; its flat truth and blocky z map fit a preview losslessly
    assert "big-bdpt-render.png" in files and "big-bdpt-s1-t1.png" in files and len(files) == 1 + 5, files
    assert f'href="{folder.name}/big-bdpt-render.png"' in html and "furnace-path-render.png" not in html
    from PIL import Image
    assert Image.open(folder / "big-bdpt-render.png").size == (BIG, BIG)
    # identical JSON, identical page and images; files no longer linked are removed
    (folder / "stale.png").write_bytes(b"x")
    write_report(d / "t.html", result)
    assert (d / "t.html").read_text(encoding="utf-8") == html and not (folder / "stale.png").exists()
    # the page alone (what `run --html` writes today) links no folder and stays small
    alone = render(result)
    assert folder.name not in alone and len(alone.encode()) <= len(html.encode()) + 1000


def test_efficiencies_rank_only_estimators_of_one_quantity(transport_run):
    d, result = transport_run
    html = (d / "t.html").read_text(encoding="utf-8")
    costs = html[html.index('id="transport-time"'):]
    costs = costs[:costs.index('<section class="case')]
    ranked, alone = costs.split('<p class="note">Alone in estimating their image')
    assert "furnace: paths of any length" in ranked and "furnace-nee" in ranked
    # paths of 1–2 segments: nothing to compare with, so named and not ranked
    assert "big-bdpt" not in ranked and "big-bdpt</a> (" in alone and "paths of 1–2 segments" in alone


def test_transport_report_fits_1280_px(transport_run, tmp_path):
    _chromium()
    d, _ = transport_run
    for width in (1280, 1400):
        page = browser.open_report(d / "t.html", width=width, check_layout=True,
                                   screenshot=tmp_path / f"transport-{width}.png", full_page=True)
        assert page.requests == [page.url], page.requests     # full images only on a click
        assert not page.overflowing and not page.broken_words, (width, page.overflowing, page.broken_words)
