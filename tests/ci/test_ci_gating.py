"""CI gating: run --junit, the GitHub step summary, and check-samples on values made elsewhere.

Statistical tests use fixed seeds (NumPy default_rng) and the harness's default α = 0.01 unless
stated; each says what it expects at that level."""
import json
import math
import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from harness import cli
from harness.ci import samples
from reports import step_summary
from reports.junit import junit_xml


def run_cli(*args, env=None):
    e = {k: v for k, v in os.environ.items() if k != "GITHUB_STEP_SUMMARY"}
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "harness", *map(str, args)], capture_output=True, text=True, env=e)


def result_of(values, mean, variance=None, alpha=0.01, case_id="values", target="v.npy"):
    v = samples.examine_values(values, mean, variance, alpha=alpha, case_id=case_id, where=target)
    return samples.values_result(v, alpha=alpha, command=["python", "-m", "harness", "check-samples", target],
                                 target=target)


# ---- check-samples ------------------------------------------------------------------------

def test_biased_array_is_caught_and_a_correct_one_passes(tmp_path, capsys):
    """Exponential(mean 2), 2^20 values, seed 7. A 0.5 % bias must fail at α = 0.01 (the
    detectable bias there is 0.35 %); the unbiased array, and its variance, pass."""
    rng = np.random.default_rng(7)
    good, bad = rng.exponential(2.0, 1 << 20), rng.exponential(2.0, 1 << 20) * 1.005
    np.save(tmp_path / "good.npy", good)
    np.save(tmp_path / "bad.npy", bad)
    assert cli.main(["check-samples", str(tmp_path / "good.npy"), "--mean", "2", "--variance", "4",
                     "--json", str(tmp_path / "g.json")]) == 0
    code = cli.main(["check-samples", str(tmp_path / "bad.npy"), "--mean", "2", "--variance", "4",
                     "--json", str(tmp_path / "b.json"), "--html", str(tmp_path / "b.html"),
                     "--junit", str(tmp_path / "b.xml")])
    assert code == 1
    g = json.loads((tmp_path / "g.json").read_text())["cases"][0]
    b = json.loads((tmp_path / "b.json").read_text())["cases"][0]
    assert g["verdict"] == "pass" and b["verdict"] == "fail"
    assert g["detectable_relative_bias"] < 0.004
    bias = next(k for k in b["checks"] if k["name"] == "bias")
    assert bias["outcome"] == "fail" and bias["p_value"] < 0.005
    z = (b["mean"] - b["expected_mean"]) / b["std_error"]
    assert 2.5 < z < 5, z                  # +0.5 % of 2 over a standard error of 0.0018
    assert b["reasons"][0].startswith("bias: mean 2.006")
    assert {k["name"] for k in b["checks"]} == {"finite", "bias", "variance"}
    html = (tmp_path / "b.html").read_text()
    assert "✘" in html and "values made elsewhere" in html and "bad" in html
    assert "<script" not in html
    out = capsys.readouterr().out
    assert "✘ FAIL" in out and "1048576 values" in out


def test_variance_test_and_heavy_tails():
    """Uniform values: variance 1/12 passes, 1/12·1.02 fails (z ≈ −10 at 2^20 values). Pareto
    values with tail index 1.5 (infinite variance): a finite stated variance fails as
    unverifiable; --variance inf is accepted (the tail is consistent with ξ ≥ 1/2)."""
    u = np.random.default_rng(11).random(1 << 20)
    assert samples.examine_values(u, 0.5, 1 / 12).verdict == "pass"
    v = samples.examine_values(u, 0.5, 1.02 / 12)
    var = next(k for k in v.checks if k.name == "variance")
    assert v.verdict == "fail" and var.p_value < 1e-10
    pareto = np.random.default_rng(12).pareto(1.5, 1 << 20) + 1        # mean 3, infinite variance
    heavy = samples.examine_values(pareto, 3.0, 10.0)
    assert heavy.verdict == "fail" and "cannot be verified" in heavy.failed_reasons[0]
    inf = samples.examine_values(pareto, 3.0, math.inf)
    assert inf.verdict == "pass", inf.failed_reasons
    assert inf.bias.stable_alpha is not None        # referred to stable batch means


def test_level_of_the_bias_check_on_values():
    """200 arrays of 4096 standard exponential values (skewed; seeds 0..199), each tested
    against its true mean 1: the bias check's false alarms at 5 % must be within the binomial
    99.9 % interval around 5 % (2 to 20 of 200), and its p-values uniform (KS p > 0.001)."""
    from scipy import stats
    ps = [samples.examine_values(np.random.default_rng(s).exponential(size=4096), 1.0).bias.p_value
          for s in range(200)]
    lo, hi = stats.binom.interval(0.999, 200, 0.05)
    alarms = sum(p < 0.05 for p in ps)
    assert lo <= alarms <= hi, (alarms, lo, hi)
    assert stats.kstest(ps, "uniform").pvalue > 1e-3


def test_text_files_nan_and_bad_input(tmp_path, capsys):
    rng = np.random.default_rng(3)
    x = rng.random(5000)
    (tmp_path / "ok.txt").write_text("# my renderer's pixel estimates\n" + "\n".join(map(str, x.tolist())) + "\n\n")
    assert cli.main(["check-samples", str(tmp_path / "ok.txt"), "--mean", "0.5", "--variance", str(1 / 12)]) == 0
    y = x.copy()
    y[17] = np.nan
    y[99] = np.inf
    (tmp_path / "nan.txt").write_text("\n".join(map(str, y.tolist())))
    assert cli.main(["check-samples", str(tmp_path / "nan.txt"), "--mean", "0.5", "--json",
                     str(tmp_path / "n.json")]) == 1
    c = json.loads((tmp_path / "n.json").read_text())["cases"][0]
    assert c["non_finite"] == 2 and c["reasons"] == ["finite: 2 of 5000 trials were not finite (NaN or Inf)"]
    capsys.readouterr()
    bad = {"cols.txt": "0.1\n0.2 0.3\n", "words.txt": "0.1\nabc\n", "short.txt": "1\n2\n3\n"}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
    np.save(tmp_path / "two.npy", np.zeros((64, 64)))
    np.save(tmp_path / "str.npy", np.array(["a"] * 2000))
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    expect = {"cols.txt": "line 2", "words.txt": "line 2", "short.txt": "at least 1024",
              "two.npy": "shape (64, 64)", "str.npy": "dtype", "junk.npy": "not a readable .npy",
              "missing.npy": "no such file"}
    for name, msg in expect.items():
        assert cli.main(["check-samples", str(tmp_path / name), "--mean", "1"]) == 2, name
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1 and err.startswith("mc-harness: "), (name, err)
    for args, msg in ((["--mean", "nan"], "finite"), ([], "--mean"), (["--mean", "1", "--variance", "-1"], ">= 0")):
        with pytest.raises(SystemExit) as e:
            cli.main(["check-samples", str(tmp_path / "ok.txt"), *args])
        assert e.value.code == 2 and msg in capsys.readouterr().err
    r = run_cli("check-samples", tmp_path / "cols.txt", "--mean", "1")     # and through a real process
    assert r.returncode == 2 and "line 2" in r.stderr


def test_float32_values_use_float_resolution():
    x = np.random.default_rng(5).random(1 << 16).astype(np.float32)
    v = samples.examine_values(x, 0.5)
    assert v.run.case.precision == "float" and v.bias.resolution == pytest.approx(0.5 * 2.0 ** -22)


# ---- JUnit --------------------------------------------------------------------------------

def test_junit_from_a_result_dict(tmp_path):
    rng = np.random.default_rng(9)
    r = result_of(rng.random(1 << 16) * 1.02, 0.5, 1 / 12 * 1.02 ** 2, case_id="scaled<&>\"", target="dir/v.npy")
    ok = result_of(rng.random(1 << 16), 0.5, 1 / 12, case_id="fine", target="dir/v.npy")
    both = {**r, "cases": r["cases"] + ok["cases"], "summary": {"cases": 2, "passed": 1, "failed": 1}}
    both["cases"][0]["seconds"], both["cases"][1]["seconds"] = 1.25, 0.5     # the times JUnit must carry
    text = junit_xml(both)
    root = ET.fromstring(text.encode())
    assert root.tag == "testsuites" and root.get("tests") == "2" and root.get("failures") == "1"
    suite = root.find("testsuite")
    assert suite.get("name") == "dir/v.npy" and suite.get("tests") == "2" and suite.get("failures") == "1"
    sprops = {p.get("name"): p.get("value") for p in suite.find("properties")}
    assert sprops["alpha"] == "0.01" and sprops["holm_family_size"] == "2" and "check-samples" in sprops["command"]
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ['scaled<&>"', "fine"]
    assert all(c.get("classname") == "dir/v.npy" for c in cases)
    assert [c.get("time") for c in cases] == ["1.250", "0.500"] and suite.get("time") == "1.750"
    f = cases[0].find("failure")
    assert f is not None and f.get("type") == "bias" and "\n" not in f.get("message")
    assert f.get("message") == r["cases"][0]["reasons"][0] and f.text == "\n".join(r["cases"][0]["reasons"])
    assert cases[1].find("failure") is None
    props = {p.get("name"): p.get("value") for p in cases[0].find("properties")}
    for key in ("mean", "truth", "z", "trials", "detectable_bias", "check.bias.p_value", "check.bias.holm_p_value",
                "check.variance.p_value", "std_error"):
        assert key in props, key
    assert float(props["z"]) > 5 and float(props["check.bias.p_value"]) < 1e-6 and props["trials"] == "65536"
    assert "bias: mean" in cases[0].find("system-out").text


def test_junit_parses_with_junitparser(tmp_path):
    """junitparser (PyPI) is how many CI tools read JUnit; optional."""
    import junitparser      # the test extra: a broken install fails, never skips
    r = result_of(np.random.default_rng(1).random(1 << 14) + 0.01, 0.5)
    (tmp_path / "j.xml").write_text(junit_xml(r))
    xml = junitparser.JUnitXml.fromfile(str(tmp_path / "j.xml"))
    suites = list(xml) if isinstance(xml, junitparser.JUnitXml) else [xml]
    cases = [c for s in suites for c in s]
    assert len(cases) == 1 and cases[0].name == "values" and cases[0].classname == "v.npy"
    assert not cases[0].is_passed and cases[0].result[0].message.startswith("bias: mean")
    assert suites[0].tests == 1 and suites[0].failures == 1


# ---- the step summary ---------------------------------------------------------------------

def test_step_summary_is_short_and_capped(tmp_path):
    r = result_of(np.random.default_rng(1).random(1 << 14) + 0.01, 0.5, case_id="a|b")
    md = step_summary.markdown(r)
    assert md.startswith("### ✘ mc-harness: 1 of 1 cases failed")
    assert "| `a\\|b` | v.npy | bias | bias: mean" in md and "α = 0.01" in md
    assert "```sh\npython -m harness check-samples v.npy\n```" in md
    # 20 000 failed cases with long reasons: the table is cut under the cap, with a note
    big = dict(r, cases=[dict(r["cases"][0], id=f"case-{i}", reasons=["bias: " + "x" * 2000])
                         for i in range(20000)], summary={"cases": 20000, "passed": 0, "failed": 20000})
    md = step_summary.markdown(big)
    assert len(md.encode()) < step_summary.LIMIT and "more failed cases left out" in md and md.endswith("```\n")
    path = tmp_path / "summary.md"
    path.write_text("earlier step output\n" * 30000)       # 600 kB already there
    before = path.stat().st_size
    step_summary.append(big, path)
    assert path.stat().st_size <= 1024 * 1024 and path.stat().st_size > before
    ok = result_of(np.random.default_rng(2).random(1 << 14), 0.5)
    assert step_summary.markdown(ok).startswith("### ✔ mc-harness: all 1 cases passed") and "|---|" not in \
        step_summary.markdown(ok)


# ---- run --junit with the step summary, end to end on the device --------------------------

def test_run_writes_junit_and_step_summary(tmp_path):
    """A correct user kernel and the same kernel scaled by 1.01 (2^20 trials each): exit 1,
    one failure, and the JUnit and step summary say which and why."""
    cases = tmp_path / "cases.toml"
    cases.write_text(textwrap.dedent("""
        [[case]]
        id = "square"
        estimator = "kernel"
        source = "REAL u = next_uniform(rng); return u * u;"
        mean = 0.3333333333333333
        variance = 0.08888888888888889
        trials = 1048576

        [[case]]
        id = "square-scaled"
        estimator = "kernel"
        source = "REAL u = next_uniform(rng); return u * u;"
        mean = 0.3333333333333333
        variance = 0.08888888888888889
        defect = "scaled"
        defect_size = 0.01
        trials = 1048576
    """))
    summary = tmp_path / "step.md"
    r = run_cli("run", cases, "--junit", tmp_path / "out" / "r.xml", "--json", tmp_path / "r.json",
                env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert r.returncode == 1, r.stdout + r.stderr
    root = ET.parse(tmp_path / "out" / "r.xml").getroot()
    suite = root.find("testsuite")
    assert suite.get("name") == str(cases) and suite.get("tests") == "2" and suite.get("failures") == "1"
    props = {p.get("name"): p.get("value") for p in suite.find("properties")}
    assert props["seed"] == "20261214" and props["alpha"] == "0.01"
    tc = {c.get("name"): c for c in suite.findall("testcase")}
    assert tc["square"].find("failure") is None
    assert tc["square-scaled"].find("failure").get("message").startswith("bias: mean 0.33")
    result = json.loads((tmp_path / "r.json").read_text())
    seconds = {c["id"]: c["seconds"] for c in result["cases"]}
    assert all(c.get("classname") == str(cases) and c.get("time") == f"{seconds[k]:.3f}" != "0.000"
               for k, c in tc.items()), seconds
    assert {c["target"] for c in result["cases"]} == {str(cases)}
    md = summary.read_text()
    assert "✘ mc-harness: 1 of 2 cases failed" in md and "`square-scaled`" in md and "seed 20261214" in md
    assert f"python -m harness run {cases}" in md
    # without the variable nothing is written there, and exit codes are unchanged
    r = run_cli("run", cases, "--junit", tmp_path / "r2.xml")
    assert r.returncode == 1 and (tmp_path / "r2.xml").exists()


def test_builtin_suite_cases_carry_their_suite_name():
    from pathlib import Path
    from harness.case_files import Suite, resolve
    suite = resolve("integrals")
    assert suite.label == "integrals.toml" and suite.cases[0].where.startswith("integrals.toml: ")
    assert Suite("y", Path("x/y.toml")).label == "x/y.toml"


def test_junit_of_a_render_case():
    """Transport cases (the dict harness/transport/results.py writes) keep their block tests."""
    case = {"id": "cb-nee", "estimator": "transport", "family": "transport", "target": "transport", "verdict": "fail",
            "reasons": ["blocks: 12 of 256 blocks differ (worst z = +7.1)", "image: z = +5"],
            "checks": [{"name": "blocks", "outcome": "fail", "p_value": 1e-9, "adjusted_p_value": 2e-8,
                        "reason": "12 of 256 blocks differ"},
                       {"name": "image", "outcome": "fail", "p_value": 1e-6, "adjusted_p_value": 1e-5, "reason": "z"}],
            "scene": "cornell-box", "method": "path_nee", "spp": 64, "paths": 4194304, "seconds": 1.5,
            "image_mean": [0.1, 0.2, 0.3], "truth_mean": None,
            "tests": [{"against": "truth", "p_value": 1e-9, "image_p_value": 1e-6, "max_abs_z": 7.1, "blocks": 256,
                       "detectable_bias": 0.01, "detectable_relative_bias": 0.02}]}
    result = {"harness": {"seed": 1, "alpha": 0.01, "family_size": 2, "seconds": 2.0, "targets": ["transport"],
                          "command": ["python", "-m", "harness", "run", "transport"], "device": "cpu", "pocl": "3.1",
                          "version": "0.1.0"},
              "summary": {"cases": 1, "passed": 0, "failed": 1}, "cases": [case]}
    tc = ET.fromstring(junit_xml(result)).find("testsuite/testcase")
    props = {p.get("name"): p.get("value") for p in tc.find("properties")}
    assert tc.get("classname") == "transport" and tc.get("time") == "1.500"
    assert props["vs_truth.max_abs_z"] == "7.1" and props["spp"] == "64" and props["image_mean"] == "0.1 0.2 0.3"
    assert "truth_mean" not in props and tc.find("failure").get("type") == "blocks"
    assert step_summary.markdown(result).count("| `cb-nee` | transport | blocks |") == 1
