"""The evidence that verdicts mean what they say: false alarms at the nominal rate under
the null, and detection of biases and broken twins at the rates power theory predicts."""
import numpy as np
import pytest
from scipy import stats

from harness.calibrate import calibrate, power
from harness.estimators.run import run_case
from harness.pipeline import prepare
from harness.core.verdicts import decide
from harness.estimators.verdicts import examine
from tests.helpers import catching_check


@pytest.mark.slow      # 6 seeds of the integrals suite and a power curve: 23 s here
def test_calibration_of_the_integrals_suite(device):
    from reports.calibration import render_calibration
    cal = calibrate(["integrals"], seeds=6, trials=1 << 18, device=device)
    cal["power"] = power(seeds=2, device=device, biases=(1e-1, 1e-4), trial_counts=(1 << 18,))
    html = render_calibration(cal)
    assert "False alarms" in html and "Power of the bias check" in html and "<script" not in html
    assert not cal["significant_excess"], cal["checks"]
    names = {c["check"] for c in cal["checks"]}
    assert {"bias", "variance"} <= names
    bias = next(c for c in cal["checks"] if c["check"] == "bias")
    assert bias["tests"] >= 6 * 22 and len(bias["p_values"]) == bias["tests"]
    lo, hi = bias["rate_interval_95"]
    assert lo <= cal["alpha"] <= hi
    # ~144 tests cannot tell a rate of 1 % from 0 %, so a check that never rejects (p-values
    # too large: its spread overstated) is found from below at 10 %: alarms ~ Binomial(n, 0.1),
    # bounded at its 0.05 % tails; and from the p-values' uniformity (false alarm 1e-3 each)
    for c in cal["checks"]:
        if c["check"] in ("bias", "variance"):
            k = int(np.sum(np.array(c["p_values"]) < 0.1))
            assert stats.binom.ppf(5e-4, c["tests"], 0.1) <= k <= stats.binom.isf(5e-4, c["tests"], 0.1), c["check"]
            assert c["uniformity_ks_p_value"] > 1e-3 and c["anticonservative_ks_p_value"] > 1e-3, c["check"]


def test_the_one_sided_ks_tells_a_conservative_check_from_one_that_alarms_too_often():
    """A check adjusted inside a case (Holm, Bonferroni) is conservative: its null p-values pile
    up at 1, which the two-sided KS rejects though the level holds; the one-sided KS passes it and
    rejects p-values that come too small (fixed seed; each test at 1e-3)."""
    from harness.calibrate import _ks
    u = np.random.default_rng(5).uniform(size=2000)
    exact, conservative, anticonservative = _ks(u), _ks(np.minimum(1.0, 3.0 * u)), _ks(u ** 1.3)
    assert exact["uniformity_ks_p_value"] > 1e-3 and exact["anticonservative_ks_p_value"] > 1e-3
    assert conservative["uniformity_ks_p_value"] < 1e-3 < conservative["anticonservative_ks_p_value"]
    assert anticonservative["anticonservative_ks_p_value"] < 1e-3


def test_power_curve_is_monotone_and_matches_theory(device):
    pw = power(seeds=6, device=device, biases=(1e-1, 3e-3, 1e-4), trial_counts=(1 << 18, 1 << 22))
    rate = {(r["relative_bias"], r["trials"]): r for r in pw["curves"]}
    assert rate[(1e-1, 1 << 18)]["rate"] == 1.0
    assert rate[(1e-4, 1 << 18)]["rate"] <= 1 / 6
    assert rate[(3e-3, 1 << 22)]["rate"] >= rate[(3e-3, 1 << 18)]["rate"]
    for r in pw["curves"]:
        assert r["rate_interval_95"][0] - 0.05 <= r["theory"] <= r["rate_interval_95"][1] + 0.05, r


@pytest.mark.slow      # both broken suites under three seeds: 48 s here
def test_broken_twins_are_caught_under_every_seed(device):
    cases = prepare(["integrals-broken", "walks-broken"])
    for seed in (1, 2, 3):
        verdicts = decide([examine(run_case(device, p.case, p.truth, 1 << 21, seed)) for p in cases], 0.01)
        # each by the check its defect names
        missed = [(v.run.case.id, seed) for v in verdicts if v.verdict != "fail" or
                  {c.name: c.outcome for c in v.checks}[catching_check(v.run.case.id, v.run.case.defect)] != "fail"]
        assert not missed, missed


def test_group_rates_flag_a_group_over_its_binomial_band():
    """Per-group false alarms: 40 seeds × 2 checks per group at α = 0.01. Uniform p-values stay
    inside; a group alarming 6 times in 40 (P = 5e-6 under Binomial(40, 0.01)) is outside even
    after Holm over the rows, and makes the run's excess significant in calibrate()."""
    import numpy as np
    from harness.calibrate import _group_rates
    rng = np.random.default_rng(3)
    grouped = {(f"scene s{i}", c): list(rng.uniform(size=40)) for i in range(10) for c in ("blocks", "image")}
    grouped[("scene s3", "blocks")] = [0.001] * 6 + list(rng.uniform(0.02, 1, size=34))
    rows = {(r["group"], r["check"]): r for r in _group_rates(grouped, 0.01)}
    bad = rows[("scene s3", "blocks")]
    assert bad["false_alarms"] == 6 and not bad["inside"] and bad["band_95"] == [0, 2]
    assert all(r["inside"] for k, r in rows.items() if k != ("scene s3", "blocks"))
