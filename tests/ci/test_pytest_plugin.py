"""The pytest plugin, as a user's own test suite sees it (pytest's `pytester`).

Statistical user tests use fixed seeds; where a test needs a p-value of a given size, the values
are shifted so that the batch-means t statistic is exactly what the test needs (the shift moves
the mean, not the standard error), so the outcome is the same on every machine."""
import importlib.metadata

import pytest

pytest_plugins = ["pytester"]


def run(pytester, *args):
    # a subprocess, as a user's pytest is: in process, pytester drops the modules first imported
    # inside the run, and extension modules (numpy's, pyopencl's, Mitsuba's) reloaded crashed it
    # the plugin comes in through the installed entry point only, as a user's does
    return pytester.runpytest_subprocess("-p", "no:cacheprovider",
                                        "-W", "ignore::pytest.PytestAssertRewriteWarning", *args)


SHIFTED = '''
import numpy as np
from harness.ci.samples import examine_values

def shifted(seed, t, n=1 << 16):
    """Standard normal values shifted so that the bias test's t against mean 0 is exactly t."""
    x = np.random.default_rng(seed).normal(size=n)
    b = examine_values(x, 0.0).bias
    return x + (t - b.t) * b.std_error
'''


def test_entry_point_is_installed():
    """The installed metadata (the editable install's here; the wheel's in test_wheel) registers the
    plugin with pytest once, under its name, and the entry point loads the plugin module."""
    eps = [e for e in importlib.metadata.entry_points(group="pytest11") if e.value == "harness.ci.pytest_plugin"]
    assert [(e.name, e.dist.name) for e in eps] == [("mc_harness", "mc-harness")], eps
    p = eps[0].load()
    assert callable(p.pytest_addoption) and callable(p.pytest_terminal_summary)


def test_passing_and_failing_user_tests(pytester):
    """2^20 uniforms (seed 1) pass the bias and variance checks at α = 0.01; 2^20 others (seed 2)
    scaled by 1.002 (a 0.2 % bias; the detectable bias is 0.18 %) fail with z = +4.6, and the
    message says by how much."""
    pytester.makepyfile(test_user='''
        import numpy as np
        from harness.ci.pytest_plugin import assert_unbiased, assert_variance, assert_samples, HarnessCheckFailed

        def test_correct():
            x = np.random.default_rng(1).random(1 << 20)
            r = assert_unbiased(x, mean=0.5)
            assert r["verdict"] == "pass" and r["trials"] == 1 << 20
            assert_variance(x, variance=1 / 12)
            assert_samples(x, mean=0.5, variance=1 / 12)

        def test_biased():
            x = np.random.default_rng(2).random(1 << 20) * 1.002
            assert_unbiased(x, mean=0.5)

        def test_wrong_variance():
            x = np.random.default_rng(3).random(1 << 20)
            assert_variance(x, variance=1.02 / 12)

        def test_nan():
            x = np.random.default_rng(4).random(1 << 12)
            x[5] = np.nan
            assert_unbiased(x, mean=0.5)

        def test_generator(mc_harness):
            seen = []
            def batch(i, seed):
                seen.append((i, seed))
                return np.random.default_rng([seed, i]).random(4096) ** 2
            r = mc_harness.assert_unbiased(batch, mean=1 / 3)
            assert [i for i, _ in seen] == list(range(64)) and {s for _, s in seen} == {mc_harness.seed}
            assert r["trials"] == 64 * 4096

        def test_biased_generator(mc_harness):
            mc_harness.assert_unbiased(lambda i, s: np.random.default_rng([s, i]).random(4096) ** 2 + 0.003,
                                       mean=1 / 3)

        def test_exception_carries_the_result():
            try:
                assert_unbiased(np.random.default_rng(5).random(1 << 16) + 0.01, mean=0.5)
            except HarnessCheckFailed as e:
                assert e.result["verdict"] == "fail" and isinstance(e, AssertionError)
            else:
                raise AssertionError("not caught")
    ''')
    r = run(pytester, "-q")
    r.assert_outcomes(passed=3, failed=4)
    out = r.stdout.str()
    # what differed, by how much, against what the run could detect
    assert "unbiased 'test_biased' failed at α = 0.01 (1048576 values)" in out
    assert "bias: mean 0.5012" in out and "vs expected 0.5: differs by +0.0012" in out and "(+0.241 %)" in out
    assert "z = +4.6" in out and "p = 1.84e-05" in out and "smallest bias this run detects (80 % power) is 0.000912" in out
    assert "variance: variance 0.0833347 vs 0.085 (ratio 0.9804, z = -22.66" in out
    assert "finite: 1 of 4096 trials were not finite" in out
    assert "test_biased_generator" in out and "differs by +0.003" in out
    assert "harness/ci/pytest_plugin.py" not in out          # the plugin's frames are hidden


def test_alpha_and_seed_options(pytester):
    """A sample at t = 2.8 exactly (p = 0.0068 on 63 dof): fails at α = 0.01, passes at 0.001.
    --harness-seed reaches generators and the fixture."""
    pytester.makepyfile(shifted=SHIFTED)
    pytester.makepyfile(test_opts='''
        import numpy as np
        from harness.ci.pytest_plugin import assert_unbiased
        from shifted import shifted

        def test_marginal():
            assert_unbiased(shifted(0, 2.8), mean=0.0)

        def test_explicit_alpha_wins():
            assert_unbiased(shifted(0, 2.8), mean=0.0, alpha=0.001)

        def test_seed(mc_harness):
            seeds = set()
            mc_harness.assert_unbiased(lambda i, s: seeds.add(s) or np.random.default_rng([s, i]).normal(size=1024),
                                       mean=0.0)
            assert seeds == {mc_harness.seed}
            print("SEED", mc_harness.seed, "ALPHA", mc_harness.alpha)
    ''')
    r = run(pytester, "-q", "-s")
    r.assert_outcomes(passed=2, failed=1)
    assert "p = 0.00678" in r.stdout.str() and "SEED 20261214 ALPHA 0.01" in r.stdout.str()
    r = run(pytester, "-q", "-s", "--harness-alpha", "0.001", "--harness-seed", "0x7b")
    r.assert_outcomes(passed=3)
    assert "SEED 123 ALPHA 0.001" in r.stdout.str()
    r = run(pytester, "-q", "--harness-alpha", "2")
    assert r.ret == pytest.ExitCode.USAGE_ERROR


HOLM_TESTS = '''
    from harness.ci.pytest_plugin import assert_unbiased
    from shifted import shifted

    def test_strong():
        assert_unbiased(shifted(1, 8.0), mean=0.0)       # p ~ 4e-11: fails after Holm too

    def test_marginal():
        assert_unbiased(shifted(2, 2.8), mean=0.0)       # p = 0.0068: fails alone, not after Holm over 3

    def test_clean():
        assert_unbiased(shifted(3, 0.5), mean=0.0)       # p = 0.62
'''


def test_holm_report(pytester):
    """Holm over the session's three checks at α = 0.01: p = 4e-11, 0.0068, 0.62. Both the
    first two fail their own test; only the first survives Holm (0.0068 × 2 > 0.01)."""
    pytester.makepyfile(shifted=SHIFTED)
    pytester.makepyfile(test_holm=HOLM_TESTS)
    r = run(pytester, "-q", "--harness-holm")
    r.assert_outcomes(passed=1, failed=2)
    out = r.stdout.str()
    assert "mc-harness: Holm over the session" in out
    assert "3 checks, family-wise α = 0.01: 1 rejected after Holm (2 at their own level α)" in out
    lines = {ln.split("test_holm.py::")[1].split(" ")[0]: ln for ln in out.splitlines() if "test_holm.py::" in ln
             and "Holm p =" in ln}
    assert "✘ FAIL after Holm" in lines["test_strong"]
    assert "fails alone, passes after Holm" in lines["test_marginal"] and "Holm p = 0.0136" in lines["test_marginal"]
    assert "✔" in lines["test_clean"]
    # without the flag there is no section
    assert "Holm over the session" not in run(pytester, "-q").stdout.str()


def test_holm_gate(pytester):
    """Gate mode: no assertion fails on its p-value; the session fails because Holm rejects the
    strong one, and passes when only the marginal one is there."""
    pytester.makepyfile(shifted=SHIFTED)
    pytester.makepyfile(test_holm=HOLM_TESTS)
    r = run(pytester, "-q", "--harness-holm-gate")
    r.assert_outcomes(passed=3)
    assert r.ret == 1
    assert "1 rejected after Holm" in r.stdout.str() and "the session fails" in r.stdout.str()
    r = run(pytester, "-q", "--harness-holm-gate", "-k", "marginal or clean")
    r.assert_outcomes(passed=2)
    assert r.ret == 0


def test_kernel_case_and_suite_on_the_device(pytester):
    """On OpenCL: a user kernel (u², 2^20 trials) passes and the same ×1.01 fails its bias check;
    a case table and a case file run as `run` would, with the session's seed."""
    pytester.makefile(".toml", cases='''
        [[case]]
        id = "suite-importance"
        estimator = "importance"
        integrand = "x**2"
        pdf = "2*x"
        sample = "sqrt(u)"
        trials = 1048576
    ''')
    pytester.makepyfile(test_dev='''
        from harness.ci.pytest_plugin import check_case, check_kernel, run_suite

        SRC = "REAL u = next_uniform(rng); return u * u;"

        def test_kernel():
            c = check_kernel(SRC, mean=1 / 3, variance=4 / 45, trials=1 << 20)
            assert c["verdict"] == "pass" and c["estimator"] == "kernel"

        def test_kernel_biased():
            check_kernel("REAL u = next_uniform(rng); return u * u * 1.01f;", mean=1 / 3, variance=4 / 45,
                         trials=1 << 20, id="biased-kernel")

        def test_case():
            c = check_case({"estimator": "importance", "integrand": "x**2", "pdf": "2*x", "sample": "sqrt(u)",
                            "trials": 1 << 20})
            assert c["id"] == "test_case" and c["verdict"] == "pass"

        def test_bad_case():
            check_case({"estimator": "importance", "integrand": "x**2", "pdf": "3*x", "sample": "sqrt(u)"})

        def test_suite(mc_harness):
            r = mc_harness.run_suite("cases.toml")
            assert r["summary"]["passed"] == 1 and r["harness"]["seed"] == mc_harness.seed
    ''')
    r = run(pytester, "-q", "--harness-holm")
    r.assert_outcomes(passed=3, failed=2)
    out = r.stdout.str()
    assert "case 'biased-kernel' failed" in out and "bias: mean 0.336" in out and "(+1.02 %)" in out
    assert "z = +11.77" in out and "detects (80 % power) is 0.00108 (0.325 %)" in out
    assert "reproduce: save as case.toml:" in out and 'source = "REAL u = next_uniform(rng); return u * u * 1.01f;"' in out
    # a case the theory refuses: the harness's one line, naming the field and the fix, no traceback
    assert "mc-harness: check_case table: case 'test_bad_case', field 'pdf': integrates to 1.5" in out
    assert "truth.py" not in out
    assert "biased-kernel:bias" in out                 # device checks take part in the session's Holm
