"""What a user types (case ids, descriptions, file names) reaches the report, the JUnit file and
the images page escaped: `<`, `&` and non-ASCII shown as text, never as markup."""
import xml.dom.minidom

import numpy as np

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
