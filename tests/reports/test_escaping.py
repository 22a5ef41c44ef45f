"""What a user types (case ids, descriptions, file names) reaches the report, the JUnit file, the
images page and the calibration page escaped: `<`, `&` and non-ASCII shown as text, never as
markup, in the HTML and as headless Chromium shows it."""
import xml.dom.minidom

import markupsafe
import numpy as np
import pytest

from harness.cli import main
from harness.images.io import write_exr

NASTY = "x<b>&é"


def test_case_ids_and_descriptions_are_escaped_in_the_report_and_junit(tmp_path):
    cases = tmp_path / "c.toml"
    cases.write_text(f'[[case]]\nid = "{NASTY}"\nestimator = "uniform"\nintegrand = "x"\n'
                     'description = "a <script>alert(1)</script> & ü"\n', encoding="utf-8")
    html, junit = tmp_path / "r.html", tmp_path / "r.xml"
    assert main(["run", str(cases), "--trials", "100000", "--html", str(html), "--junit", str(junit)]) == 0
    page = html.read_text(encoding="utf-8")
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; ü" in page
    assert "x<b>" not in page and "x&lt;b&gt;&amp;é" in page.replace("<wbr>", "")
    doc = xml.dom.minidom.parse(str(junit))                     # well-formed, and the id intact
    assert NASTY in [t.getAttribute("name") for t in doc.getElementsByTagName("testcase")]


def test_file_names_are_escaped_in_the_images_page(tmp_path):
    rng = np.random.default_rng(1)
    a, b = tmp_path / "ours <1> & é.exr", tmp_path / "ref.exr"
    mean = rng.uniform(0.4, 0.6, (16, 16, 3))
    write_exr(a, mean, np.full_like(mean, 1e-4), {"spp": 16})
    write_exr(b, mean, np.full_like(mean, 1e-4), {"spp": 16})
    assert main(["images", str(a), str(b), "--out", str(tmp_path / "page")]) == 0
    page = (tmp_path / "page" / "index.html").read_text(encoding="utf-8")
    assert "ours <1>" not in page and "ours &lt;1&gt; &amp; é" in page


def _calibration_page(tmp_path):
    cases = tmp_path / "cal <1> & é.toml"
    cases.write_text(f'[[case]]\nid = "{NASTY}"\nestimator = "uniform"\nintegrand = "x"\n', encoding="utf-8")
    page = tmp_path / "cal.html"
    assert main(["calibrate", str(cases), "--seeds", "2", "--trials", "20000", "--html", str(page)]) == 0
    return page.read_text(encoding="utf-8")


def test_case_ids_and_file_names_are_escaped_in_the_calibration_page(tmp_path):
    page = _calibration_page(tmp_path)
    assert "x<b>" not in page and "x&lt;b&gt;&amp;é" in page            # the case id
    assert "cal <1>" not in page and "cal &lt;1&gt; &amp; é.toml" in page   # the case file, in title and text


def test_the_calibration_escaping_check_can_fail(tmp_path, monkeypatch):
    """The twin: the same page rendered with autoescape off shows the raw markup, and the
    assertions above would catch it."""
    import jinja2

    from reports import calibration
    real = jinja2.Environment
    monkeypatch.setattr(calibration.jinja2, "Environment", lambda **k: real(**{**k, "autoescape": False}))
    page = _calibration_page(tmp_path)
    assert "x<b>&é" in page and "x&lt;b&gt;" not in page


@pytest.fixture(scope="module")
def nasty_pages(tmp_path_factory):
    """The report (a case id, a description, and an agreement's reason naming the other case), the
    images page (a file name) and the calibration page (a case id, a case file's name), each with
    `<`, `&` and non-ASCII: what a reader's browser is given."""
    d = tmp_path_factory.mktemp("nasty")
    cases = d / "c.toml"
    cases.write_text(f'[[case]]\nid = "{NASTY}"\nestimator = "uniform"\nintegrand = "x"\n'
                     'description = "a <script>alert(1)</script> & ü"\n'
                     f'[[case]]\nid = "twin"\nestimator = "stratified"\nstrata = 16\nintegrand = "x"\n'
                     f'agrees_with = "{NASTY}"\n', encoding="utf-8")
    assert main(["run", str(cases), "--trials", "100000", "--html", str(d / "r.html")]) == 0
    # the agreement's reason names the other case
    assert str(markupsafe.escape(f"against {NASTY}'s")) in (d / "r.html").read_text(encoding="utf-8")
    rng = np.random.default_rng(1)
    a, b = d / "ours <1> & é.exr", d / "ref.exr"
    mean = rng.uniform(0.4, 0.6, (16, 16, 3))
    write_exr(a, mean, np.full_like(mean, 1e-4), {"spp": 16})
    write_exr(b, mean, np.full_like(mean, 1e-4), {"spp": 16})
    assert main(["images", str(a), str(b), "--out", str(d / "page")]) == 0
    _calibration_page(d)
    return {"report": (d / "r.html", [NASTY, "a <script>alert(1)</script> & ü", f"against {NASTY}'s"]),
            "images": (d / "page" / "index.html", ["ours <1> & é.exr"]),
            "calibration": (d / "cal.html", [NASTY, "cal <1> & é.toml"])}


@pytest.mark.parametrize("which", ["report", "images", "calibration"])
def test_user_text_reads_as_text_in_headless_chromium(nasty_pages, which):
    """In the browser the user's text is shown as typed: had `<b>` or `<script>` been markup, the
    reader would see neither them nor a script's text, and the page would run it."""
    import playwright.sync_api  # noqa: F401  (the test extra: a broken install fails, never skips)
    from reports import browser
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")
    path, texts = nasty_pages[which]
    page = browser.open_report(path)
    shown = page.text.replace("\u200b", "")
    missing = [t for t in texts if t not in shown]
    assert not missing, missing
    assert not page.blocked and not page.console_errors and not page.page_errors


def test_the_browser_check_can_fail(tmp_path, monkeypatch):
    """Its twin: the calibration page with autoescape off. The browser reads `<b>` as markup, so
    the id the reader sees is not the one typed."""
    import playwright.sync_api  # noqa: F401  (the test extra: a broken install fails, never skips)
    import jinja2

    from reports import browser, calibration
    if browser.find_chromium() is None:
        pytest.skip("no Chromium binary: install Debian's chromium (./setup.sh test does)")
    real = jinja2.Environment
    monkeypatch.setattr(calibration.jinja2, "Environment", lambda **k: real(**{**k, "autoescape": False}))
    _calibration_page(tmp_path)
    shown = browser.open_report(tmp_path / "cal.html").text
    assert NASTY not in shown and "x&é" in shown
