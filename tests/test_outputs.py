"""Every command's outputs checked before the work: a path that cannot be written is one line and
exit 2 at once, not a traceback after the render (nothing computed is lost to it)."""
import time

import pytest

from harness.cli import main


@pytest.mark.parametrize("argv", [
    ["render", "furnace", "--spp", "4", "--exr", "{file}/out.exr"],
    ["render", "furnace", "--spp", "4", "--png", "{dir}"],
    ["render", "furnace", "--spp", "4", "--json", "{file}/deeper/r.json"],
    ["run", "integrals", "--json", "{file}/r.json"],
    ["run", "integrals", "--html", "{dir}"],
    ["run", "integrals", "--junit", "{file}/j.xml"],
    ["images", "a.exr", "b.exr", "--out", "{file}"],
    ["calibrate", "integrals", "--json", "{file}/c.json"],
    ["bench", "--quick", "--html", "{file}/b.html"],
    ["check-samples", "v.npy", "--mean", "1", "--json", "{file}/c.json"],
    ["truth", "furnace", "--exr", "{file}/t.exr"],
    ["export", "furnace", "--mitsuba", "{file}/f.xml"],
    ["import-mitsuba", "s.xml", "-o", "{file}/s.toml"],
    ["report", "r.json", "-o", "{dir}"],
], ids=["render-exr", "render-png-dir", "render-json", "run-json", "run-html-dir", "run-junit", "images-out",
        "calibrate-json", "bench-html", "check-samples-json", "truth-exr", "export-mitsuba", "import-mitsuba-o",
        "report-o-dir"])
def test_an_unwritable_output_is_refused_before_the_work(tmp_path, capsys, argv):
    blocker = tmp_path / "afile"
    blocker.write_text("a file where a directory is needed")
    argv = [a.format(file=blocker, dir=tmp_path) for a in argv]
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 5            # refused up front: no suite, render or bench ran
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mc-harness: --")
    assert "cannot be written" in err[0] or "is a directory" in err[0] or "is a file" in err[0]


def test_a_writable_new_directory_is_accepted(tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "cb.png"
    assert main(["render", "furnace", "--spp", "2", "--png", str(out)]) == 0
    assert out.exists()


@pytest.mark.parametrize("argv, module, name", [
    (["run", "integrals", "--json", "{d}/r.json", "--html", "{d}/r.html"], "harness.session", "run"),
    (["render", "furnace", "--exr", "{d}/f.exr", "--json", "{d}/f.json"], "harness.transport.render", "render"),
    (["calibrate", "integrals", "--json", "{d}/c.json", "--html", "{d}/c.html"], "harness.calibrate", "calibrate"),
], ids=["run", "render", "calibrate"])
def test_ctrl_c_exits_130_and_writes_nothing(tmp_path, monkeypatch, capsys, argv, module, name):
    """An interrupt in the middle of the work: exit 130, one line, and no output file at all."""
    import importlib

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    assert main([a.format(d=tmp_path) for a in argv]) == 130
    assert "interrupted" in capsys.readouterr().err and not list(tmp_path.iterdir())


def test_calibrate_through_the_cli_writes_its_json_and_page(tmp_path):
    """`calibrate` end to end as a user types it (the calibration tests call the module): rates
    per check in the JSON, the page beside it, exit 0 without a significant excess."""
    import json
    js, page = tmp_path / "c.json", tmp_path / "c.html"
    assert main(["calibrate", "integrals", "--seeds", "2", "--trials", "20000", "--json", str(js),
                 "--html", str(page)]) == 0
    d = json.loads(js.read_text())
    assert d["seeds"] == 2 and {"bias", "variance"} <= {c["check"] for c in d["checks"]} and d["significant_excess"] is False
    assert page.read_text(encoding="utf-8").lstrip().lower().startswith("<!doctype html")


def test_a_disk_that_fills_during_the_write_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    """An OSError after the work (the disk full as the JSON is written): one line naming the
    file, exit 2 (bad output, not a failed case), no traceback, and no partial file."""
    import errno
    from harness.core import atomic
    case = tmp_path / "c.toml"
    case.write_text('[[case]]\nid = "tiny"\nestimator = "uniform"\nintegrand = "x"\ntrials = 65536\n')
    out = tmp_path / "r.json"

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))
    monkeypatch.setattr(atomic, "write_atomic", full)
    assert main(["run", str(case), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"mc-harness: {out}: No space left on device"] and not out.exists()
