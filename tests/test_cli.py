"""The command line end to end: the built-in suites, the broken twins, and every kind of
bad input with its one-line message and exit code."""
import json
import os
import textwrap

import pytest

from harness.core.errors import EXIT_BAD_INPUT, EXIT_BUILD, EXIT_DEVICE
from tests.helpers import CAUGHT_BY, catching_check, cli


@pytest.fixture(scope="module")
def integrals(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    r = cli("run", "integrals", "--json", str(d / "r.json"), "--html", str(d / "r.html"))
    return r, json.loads((d / "r.json").read_text()), (d / "r.html").read_text()


def test_integrals_suite_passes(integrals):
    r, result, _ = integrals
    assert r.returncode == 0, r.stdout + r.stderr
    h = result["harness"]
    assert h["pocl"] and h["device"] and h["seed"] == 20261214 and h["alpha"] == 0.01
    estimators = {c["estimator"] for c in result["cases"]}
    assert estimators == {"uniform", "stratified", "importance", "mis", "control_variate", "roulette", "kernel"}
    for c in result["cases"]:
        assert c["verdict"] == "pass", c
        for key in ("id", "checks", "trials", "samples", "mean", "std_error", "expected_mean", "variance",
                    "expected_variance", "variance_interval", "non_finite", "detectable_bias", "seconds",
                    "trials_per_second"):
            assert key in c
        # default trial counts resolve a bias of 0.5 % of the mean, after Holm over the run
        assert c["detectable_relative_bias"] <= 0.005, c["id"]
        assert {k["name"] for k in c["checks"]} == {"finite", "bias", "variance"}
    infinite = next(c for c in result["cases"] if c["id"] == "uniform-inverse-sqrt")
    assert infinite["expected_variance"] == "inf" and infinite["variance_outcome"] == "infinite"


def test_html_report_is_self_contained(integrals):
    _, result, html = integrals
    assert html.startswith("<!DOCTYPE html>") and 'id="summary"' in html
    assert "http://" not in html and "https://" not in html and "<script" not in html
    for c in result["cases"]:
        assert c["id"] in html
    assert "✔ pass" in html


def test_broken_twins_fail(tmp_path):
    r = cli("run", "integrals-broken", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    cases = json.loads((tmp_path / "b.json").read_text())["cases"]
    families = {c["estimator"] for c in cases}
    assert families == {"uniform", "stratified", "importance", "mis", "control_variate", "roulette", "kernel"}
    for c in cases:
        # each by the check its defect names, not by luck in another
        outcomes = {k["name"]: k["outcome"] for k in c["checks"]}
        assert c["verdict"] == "fail" and outcomes[catching_check(c["id"], c["defect"])] == "fail", (c["id"], outcomes)
    by_id = {c["id"]: c for c in cases}
    # the variance-only defects leave the mean right: the bias check passes them
    for cid in ("broken-uniform-shared-sample", "broken-control-independent"):
        assert {k["name"]: k["outcome"] for k in by_id[cid]["checks"]}["bias"] == "pass", cid


def test_every_defect_names_the_check_that_catches_it():
    from harness.estimators.abi import DEFECT, WALK_DEFECT
    assert (set(DEFECT) | set(WALK_DEFECT)) - {""} <= set(CAUGHT_BY)


def write(tmp_path, text, name="cases.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return str(p)


BAD = {
    "toml": ("[[case]\nid = 1", "not valid TOML"),
    "unknown-field": ('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "x"\nsampels = 3', "field 'sampels'"),
    "unknown-estimator": ('[[case]]\nid = "a"\nestimator = "uniformm"\nintegrand = "x"', "did you mean 'uniform'"),
    "expression": ('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "x^2"', "field 'integrand'"),
    "eval-attempt": ('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "__import__(os)"', "field 'integrand'"),
    "float-range": ('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "1e50*x"', "precision = \"double\""),
    "pdf-zero": ('[[case]]\nid = "a"\nestimator = "importance"\nintegrand = "1"\npdf = "8*max(0, x - 0.5)"\n'
                 'sample = "0.5 + sqrt(u)/2"', "is zero at"),
    "pdf-norm": ('[[case]]\nid = "a"\nestimator = "importance"\nintegrand = "x"\npdf = "x"\nsample = "sqrt(2*u)"',
                 "integrates to"),
    "inverse-cdf": ('[[case]]\nid = "a"\nestimator = "importance"\nintegrand = "x"\npdf = "2*x"\nsample = "u"',
                    "does not invert"),
    "missing-field": ('[[case]]\nid = "a"\nestimator = "roulette"\nintegrand = "x"', "field 'survival'"),
    "survival": ('[[case]]\nid = "a"\nestimator = "roulette"\nintegrand = "x"\nsurvival = 1.5', "field 'survival'"),
    "kernel-no-mean": ('[[case]]\nid = "a"\nestimator = "kernel"\nsource = "return 1;"', "field 'mean'"),
    "duplicate-id": ('[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "x"\n'
                     '[[case]]\nid = "a"\nestimator = "uniform"\nintegrand = "x"', "duplicate id"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_case_files(tmp_path, kind):
    text, words = BAD[kind]
    path = write(tmp_path, text)
    r = cli("run", path)
    assert r.returncode == EXIT_BAD_INPUT, r.stdout + r.stderr
    msg = r.stderr.strip()
    assert len(msg.splitlines()) == 1 and "cases.toml" in msg and words in msg, msg
    assert "Traceback" not in r.stderr


def test_bad_arguments_and_missing_file(tmp_path):
    r = cli("run", "integrals", "--alpha", "2")
    assert r.returncode == EXIT_BAD_INPUT and "--alpha" in r.stderr
    r = cli("run", "integralz")
    assert r.returncode == EXIT_BAD_INPUT and "did you mean the suite 'integrals'" in r.stderr
    missing = tmp_path / "missing.toml"
    for args, words in ((["run", str(missing)], "no such suite or case file"),
                        (["report", str(tmp_path / "missing.json")], "cannot be read")):
        r = cli(*args)
        msg = r.stderr.strip()
        assert r.returncode == EXIT_BAD_INPUT and len(msg.splitlines()) == 1, r.stdout + r.stderr
        assert str(tmp_path / "missing") in msg and words in msg and "Traceback" not in msg, msg


def test_kernel_that_does_not_compile(tmp_path):
    path = write(tmp_path, '[[case]]\nid = "k"\nestimator = "kernel"\nmean = 0.5\n'
                           'source = "REAL u = next_uniform(rng);\\nreturn u + undefined_thing;"\n')
    r = cli("run", path)
    assert r.returncode == EXIT_BUILD, r.stdout + r.stderr
    assert "case 'k'" in r.stderr and "undefined_thing" in r.stderr and "k.source:2" in r.stderr


def test_no_opencl_platform():
    r = cli("run", "integrals", env={"MC_HARNESS_PLATFORM": "no-such-platform"})
    assert r.returncode == EXIT_DEVICE and "install PoCL" in r.stderr


def test_list():
    r = cli("list")
    assert r.returncode == 0 and "integrals:" in r.stdout and "integrals-broken:" in r.stdout
    assert "mis-balance" in r.stdout


def test_results_are_written_readable_as_the_umask_allows(tmp_path):
    """mkstemp creates 0600 files; a report must be readable like any file the user writes."""
    import importlib
    import harness.core.atomic as atomic
    old = os.umask(0o022)
    try:
        importlib.reload(atomic)                 # the umask is read once, at import
        atomic.write_atomic(tmp_path / "r.json", "{}\n")
    finally:
        os.umask(old)
        importlib.reload(atomic)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("argv, names", [
    (["calibrate"], "SUITE"),
    (["calibrate", "integrals", "--seeds", "0"], "--seeds"),
    (["calibrate", "integrals", "--trials", "many"], "--trials"),
    (["calibrate", "integrals", "--alpha", "1.5"], "--alpha"),
    (["calibrate", "integrals", "--json"], "--json"),
    (["bench", "--quick", "--seeds", "2"], "--seeds"),
    (["bench", "--html"], "--html"),
    (["bench", "integrals"], "integrals"),
], ids=["calibrate-no-suite", "calibrate-seeds-0", "calibrate-trials-text", "calibrate-alpha", "calibrate-json-no-file",
        "bench-unknown-option", "bench-html-no-file", "bench-stray-argument"])
def test_calibrate_and_bench_refuse_bad_arguments_in_one_line(capsys, argv, names):
    """Bad arguments of calibrate and bench: exit 2 before any work, one error line naming what is
    wrong (after argparse's usage)."""
    from harness.cli import main
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == EXIT_BAD_INPUT
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("mc-harness: ")]
    assert len(err) == 1 and names in err[0], err


def test_calibrate_bad_targets_exit_2_in_one_line(tmp_path, capsys):
    from harness.cli import main
    bad = tmp_path / "bad.toml"
    bad.write_text('[[case]]\nid = "b"\nestimator = "uniform"\nintegrand = "x"\ntrails = 3\n')
    for argv, words in ((["calibrate", str(tmp_path / "missing.toml")], ["missing.toml", "no such suite or case file"]),
                        (["calibrate", "integralz"], ["did you mean the suite 'integrals'"]),
                        (["calibrate", str(bad), "--seeds", "2"], ["bad.toml", "trails", "did you mean 'trials'"])):
        assert main(argv) == EXIT_BAD_INPUT, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), (argv, err)


def test_calibrate_exits_1_on_a_significant_excess(tmp_path, capsys):
    """A check that rejects under every seed (an estimator 20 % off its stated mean) is an excess
    of false alarms: exit 1, the JSON and the page still written, the summary saying so."""
    from harness.cli import main
    cases = tmp_path / "off.toml"
    cases.write_text('[[case]]\nid = "off"\nestimator = "kernel"\nmean = 0.5\n'
                     'source = "return next_uniform(rng) * 1.2f;"\n')
    js, page = tmp_path / "c.json", tmp_path / "c.html"
    assert main(["calibrate", str(cases), "--seeds", "3", "--trials", "20000", "--json", str(js),
                 "--html", str(page)]) == 1
    d = json.loads(js.read_text())
    bias = next(c for c in d["checks"] if c["check"] == "bias")
    assert d["significant_excess"] is True and bias["false_alarms"] == bias["tests"] == 3
    assert "✘ significant excess" in page.read_text(encoding="utf-8")
    assert "  significant excess of false alarms" in capsys.readouterr().out
