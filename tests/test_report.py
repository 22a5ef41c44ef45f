"""The HTML report of a real run (passing and broken cases together, at a small trial count):
its content, its determinism, re-rendering from the JSON, `compare`, and loading it in
headless Chromium with no network request and no console error."""
import copy
import json
import os
import re
import subprocess
import sys

import pytest

from reports import browser
from reports.compare import compare
from reports.render import render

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
    pytest.importorskip("playwright.sync_api", reason="playwright (the test extra) is not installed")
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")
    d, result, _ = run
    page = browser.open_report(d / "r.html", screenshot=tmp_path / "shot.png")
    assert page.requests == [page.url], page.requests       # the file itself, and nothing else
    assert not page.blocked and not page.console_errors and not page.page_errors
    assert page.summary_visible and page.summary_rows == result["summary"]["cases"]
    assert page.title.startswith("mc-harness:")
    assert (tmp_path / "shot.png").stat().st_size > 10_000
