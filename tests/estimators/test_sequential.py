"""Sequential testing (`run --sequential`, harness/estimators/sequential.py).

First the statistics alone, on synthetic streams of chunk sums (no OpenCL): the always-valid
tests keep their level under optional stopping where a fixed-n test repeated at every look
does not, and they still catch a bias of the target size. Then end to end: the built-in suite
passes, every broken twin is still caught, and a sequential run that stops at N has exactly
the moments of a fixed run of N."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import catching_check

from harness.estimators.sequential import (MixtureSequence, SpendingSequence, boundary, detectable, log_e, trials_needed,
                                tune_rho)
from harness.core.statistics import norm_ppf, norm_sf

CHUNK = 4096
SEEDS = 2000
ALPHA = 0.05          # large enough that 2000 seeds measure the level to ±1 %


def upper(alpha: float, n: int) -> float:
    """A false-alarm rate above this is an excess at the 0.1 % level (normal approximation
    to the binomial; at n = 2000, α = 0.05 it is 0.0652)."""
    return alpha + norm_ppf(0.999) * math.sqrt(alpha * (1 - alpha) / n)


def chunk_sums(rng, seeds, chunks, kind="normal", bias=0.0):
    """Sums of CHUNK trial deviations per chunk, trials of variance 1: normal, or exponential
    (skewness 2; a sum of 4096 is Gamma(4096) exactly)."""
    if kind == "normal":
        x = rng.normal(0.0, math.sqrt(CHUNK), (seeds, chunks))
    else:
        x = rng.gamma(CHUNK, 1.0, (seeds, chunks)) - CHUNK
    return x + CHUNK * bias


@pytest.mark.parametrize("kind", ["normal", "exponential"])
def test_level_holds_at_every_chunk_while_repeated_fixed_n_inflates(kind):
    """The worst optional stopping: look after every one of 1024 chunks and stop at the first
    rejection. The normal-mixture sequence stays at α; a z-test at α repeated at each look
    rejects a correct estimator several times as often."""
    rng = np.random.default_rng(20261217)
    rho, _ = tune_rho(1.0, 0.01, ALPHA)
    s = np.cumsum(chunk_sums(rng, SEEDS, 1024, kind), axis=1)
    n = CHUNK * np.arange(1, 1025)
    seq = (log_e(np.abs(s), n * 1.0, rho) >= math.log(1 / ALPHA)).any(axis=1).mean()
    naive = (np.abs(s) / np.sqrt(n) >= norm_ppf(1 - ALPHA / 2)).any(axis=1).mean()
    fixed = (np.abs(s[:, -1]) / math.sqrt(n[-1]) >= norm_ppf(1 - ALPHA / 2)).mean()
    print(f"{kind}: sequential {seq:.4f}, naive repeated {naive:.4f}, one fixed-n test {fixed:.4f} at α = {ALPHA}")
    assert seq <= upper(ALPHA, SEEDS)
    assert naive > 3 * ALPHA and naive > 3 * seq
    assert abs(fixed - ALPHA) < 0.02     # the single fixed-n test is at its level


def simulate(rng, bias=0.0, sigma2=1.0, target=0.002, alpha=ALPHA, budget_factor=4, kind="normal"):
    """One case under the harness's schedule and stopping rules: (stop, trials, p)."""
    seq = MixtureSequence(sigma2, target, alpha, {"bias": 0.0}, ("bias",))
    fixed = seq.predicted * 1.6
    budget = budget_factor * fixed
    n, s, sq = 0, 0.0, 0.0
    nxt = max(64 * CHUNK, seq.predicted / 16)
    while True:
        chunks = max(1, math.ceil((nxt - n) / CHUNK))
        x = chunk_sums(rng, 1, chunks, kind, bias)[0] * math.sqrt(sigma2)
        s += x.sum()
        n += chunks * CHUNK
        stop = seq.look(n, s, 0.0, sigma2)
        if stop is None and n >= budget:
            stop = "budget"
        if stop:
            return stop, n, seq.p("bias")
        nxt = seq.next_trials(n, budget)


def test_harness_schedule_level_power_and_naive():
    """The schedule and stopping rules the harness uses (growing looks, stop when the target is
    resolved): level at most α over 2000 seeds; a bias of the target size is caught with at
    least the promised power 0.8; the same looks with a fixed-n z-test at each inflate α."""
    rng = np.random.default_rng(7)
    runs = [simulate(rng) for _ in range(SEEDS)]
    alarms = sum(r[0] == "reject" for r in runs) / SEEDS
    assert all(r[0] in ("reject", "resolved") for r in runs)
    assert alarms <= upper(ALPHA, SEEDS), alarms
    # always-valid p-values are super-uniform: P(p ≤ u) ≤ u
    p = np.array([r[2] for r in runs])
    for u in (0.01, 0.05, 0.2):
        assert (p <= u).mean() <= upper(u, SEEDS)
    # power at the target: the PASS rule stops only when this bias would be caught w.p. ≥ 0.8
    # and not far above it: a run stops as soon as it is resolved, so the power at the target is
    # near 0.8 (0.826 measured); a rule that stopped late (an overstated detectable bias) shows as
    # power near 1. 500 runs: sd 0.018, bounds 3.1 sd below 0.8 and 0.9 (4 sd above 0.826)
    caught = [simulate(rng, bias=0.002)[0] == "reject" for _ in range(500)]
    assert 0.8 - norm_ppf(0.999) * math.sqrt(0.16 / 500) <= np.mean(caught) <= 0.9, np.mean(caught)
    big = [simulate(rng, bias=0.006) for _ in range(200)]
    assert all(b[0] == "reject" for b in big)
    # ... and found early: a bias 3× the target stops in well under the correct runs' trials
    assert np.median([b[1] for b in big]) < 0.5 * np.median([r[1] for r in runs])
    print(f"harness schedule: false alarms {alarms:.4f} at α = {ALPHA}, power at the target {np.mean(caught):.3f}")


def test_repeated_fixed_n_on_the_harness_looks_inflates():
    """The looks the harness takes (1/16 of the predicted n, doubling): a z-test at α at each
    of them rejects too often; the mixture at the same looks does not."""
    rng = np.random.default_rng(11)
    seq = MixtureSequence(1.0, 0.01, ALPHA, {"bias": 0.0}, ("bias",))
    looks = [int(seq.predicted / 16 * 2 ** k) // CHUNK for k in range(7)]     # up to 4× predicted
    s = np.cumsum(chunk_sums(rng, SEEDS, looks[-1]), axis=1)[:, np.array(looks) - 1]
    n = CHUNK * np.array(looks)
    naive = (np.abs(s) / np.sqrt(n) >= norm_ppf(1 - ALPHA / 2)).any(axis=1).mean()
    mix = (log_e(np.abs(s), n * 1.0, seq.rho) >= math.log(1 / ALPHA)).any(axis=1).mean()
    print(f"7 looks: naive {naive:.4f}, mixture {mix:.4f}")
    assert naive > upper(ALPHA, SEEDS) and naive > 2 * ALPHA
    assert mix <= upper(ALPHA, SEEDS)


def test_skewed_trials_keep_the_level_under_the_schedule():
    rng = np.random.default_rng(5)
    runs = [simulate(rng, kind="exponential") for _ in range(SEEDS)]
    assert sum(r[0] == "reject" for r in runs) / SEEDS <= upper(ALPHA, SEEDS)


def test_boundary_and_p_value_agree():
    """p ≤ α exactly when |S| crosses the boundary of docs/theory.md §12."""
    rho, v = 123.0, 4567.0
    for alpha in (0.1, 0.01, 1e-4):
        b = float(boundary(v, rho, alpha))
        assert math.isclose(math.exp(-float(log_e(b, v, rho))), alpha, rel_tol=1e-9)
        assert math.exp(-float(log_e(b * 1.001, v, rho))) < alpha < math.exp(-float(log_e(b * 0.999, v, rho)))


def test_rho_is_tuned_to_the_target():
    """ρ minimises the trials the PASS rule needs; they are within 1.5× of a fixed-n z-test's
    (the price of validity under optional stopping), and the rule holds there."""
    sigma2, target, alpha = 0.7, 0.002, 0.01 / 50
    rho, n = tune_rho(sigma2, target, alpha)
    z = norm_ppf(1 - alpha / 2) + norm_ppf(0.8)
    fixed = sigma2 * (z / target) ** 2
    assert fixed < n < 1.5 * fixed
    assert detectable(n * 1.0001, sigma2, rho, alpha) <= target
    for other in (rho / 10, rho * 10):
        assert trials_needed(sigma2, target, other, alpha) > n


def test_larger_empirical_variance_only_widens():
    """A run whose variance came out above the theory's is tested with that variance: a
    variance-only defect is not mistaken for a bias."""
    seq = MixtureSequence(1.0, 0.01, 0.01, {"bias": 0.0}, ("bias",))
    n, s = 1e6, 5 * math.sqrt(1e6)                       # 5 theory standard errors ...
    assert seq.look(n, s, 0.0, 1.0) == "reject"
    seq = MixtureSequence(1.0, 0.01, 0.01, {"bias": 0.0}, ("bias",))
    assert seq.look(n, s, 0.0, 16.0) != "reject"           # ... but 1.25 of the real ones
    assert seq.variance_used == 16.0


def test_what_stays_fixed_n():
    from types import SimpleNamespace as NS
    from harness.estimators.sequential import why_not
    assert why_not(NS(trials=0), NS(mean=0.5, variance=1.0)) is None
    assert why_not(NS(trials=0), NS(mean=0.5, variance=math.inf)) is None        # alpha-spending
    assert "own trials" in why_not(NS(trials=1 << 32), NS(mean=0.5, variance=1.0))
    assert "mean is 0" in why_not(NS(trials=0), NS(mean=0.0, variance=1.0))
    assert "zero variance" in why_not(NS(trials=0), NS(mean=1.0, variance=0.0))


def test_spending_level():
    """Alpha-spending over 5 pre-set looks (infinite or unknown variance): a fixed-n z-test at
    each at α/5 keeps the family at α; at α each it would not."""
    rng = np.random.default_rng(3)
    looks = np.array([1, 2, 4, 8, 16]) * 64
    s = np.cumsum(chunk_sums(rng, SEEDS, looks[-1]), axis=1)[:, looks - 1]
    p = 2 * np.vectorize(norm_sf)(np.abs(s) / np.sqrt(CHUNK * looks))
    rates = []
    for row in p:
        seq = SpendingSequence(tuple(int(x) for x in looks * CHUNK), ALPHA, ("bias",), ("bias",), 0.0)
        stop = None
        for q in row:
            stop = seq.look({"bias": q}, 1.0)
            if stop:
                break
        rates.append(stop == "reject")
    assert np.mean(rates) <= upper(ALPHA, SEEDS)
    assert (p <= ALPHA).any(axis=1).mean() > upper(ALPHA, SEEDS)


# --- end to end (OpenCL) -------------------------------------------------------------------

def cli(*args):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True,
                          env=dict(os.environ))


@pytest.mark.parametrize("suite", ["integrals", "walks"])
def test_suite_sequential_passes_and_reports(tmp_path, suite):
    r = cli("run", suite, "--sequential", "--json", str(tmp_path / "r.json"), "--html", str(tmp_path / "r.html"))
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["harness"]["sequential"] is True
    html = (tmp_path / "r.html").read_text()
    assert "<dt>Sequential</dt>" in html
    used = fixed = 0
    for c in result["cases"]:
        assert c["verdict"] == "pass", c["id"]
        s = c["sequential"]
        if not s["on"]:
            assert s["reason"].startswith("fixed-n"), c["id"]
            continue
        assert s["stop"] == "resolved" and s["trials"] == c["trials"] == s["looks"][-1] and s["batches"] >= 1
        assert c["trials"] <= s["budget"]
        # the same power requirement as the fixed-n run: a 0.5 % bias is detectable
        assert c["detectable_relative_bias"] <= 0.005 + 1e-9, c["id"]
        assert f"sequential, {s['batches']} batches" in html
        if s["method"] == "normal-mixture":
            used, fixed = used + c["trials"], fixed + s["fixed_trials"]
    # the confidence sequence stops well before the fixed-n count (alpha-spending, for the
    # infinite-variance cases, may not: the fixed-n count of 2^24 need not reach the target)
    assert used < 0.7 * fixed


@pytest.mark.parametrize("suite", ["integrals-broken", "walks-broken"])
def test_broken_twins_still_caught(tmp_path, suite):
    r = cli("run", suite, "--sequential", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 1, r.stdout + r.stderr
    by_id = {c["id"]: c for c in json.loads((tmp_path / "b.json").read_text())["cases"]}
    for c in by_id.values():
        outcomes = {k["name"]: k["outcome"] for k in c["checks"]}
        assert c["verdict"] == "fail" and outcomes[catching_check(c["id"], c["defect"])] == "fail", (c["id"], outcomes)
    if suite == "integrals-broken":
        # as in the fixed-n run, the variance-only defects are the variance check's, not the bias's
        for cid in ("broken-uniform-shared-sample", "broken-control-independent"):
            outcomes = {k["name"]: k["outcome"] for k in by_id[cid]["checks"]}
            assert outcomes["variance"] == "fail" and outcomes["bias"] == "pass", cid
        # a defect that moves the mean stops at the first batch
        assert by_id["broken-kernel-wrong-mean"]["sequential"]["stop"] == "reject"
    else:
        assert by_id["broken-walk-infinite-variance-no-division"]["sequential"]["method"] == "alpha-spending"
        assert by_id["broken-walk-infinite-variance-no-division"]["sequential"]["stop"] == "reject"


@pytest.mark.parametrize("cid", ["kernel-product", "walk-separable-collision"])
def test_sequential_stop_at_n_is_bit_identical_to_fixed_n(device, cid):
    """Chunks [0, N) in several batches give the same bits as one fixed run of N."""
    from harness import pipeline
    from harness.estimators.run import run_case
    from harness.estimators.verdicts import examine
    prepared = {p.case.id: p for p in pipeline.prepare(["integrals", "walks"])}
    p = prepared[cid]
    v = pipeline.examine_case(device, p, 20261214, None, 0.01 / 50, sequential=True)
    assert v.sequential.on and len(v.sequential.looks) >= 2, v.sequential
    fixed = examine(run_case(device, p.case, p.truth, v.run.trials, 20261214))
    for k in ("n", "mean", "m2", "m3", "m4", "lo", "hi", "non_finite"):
        assert np.array_equal(getattr(v.run.chunks, k), getattr(fixed.run.chunks, k)), k
    for a, b in ((v.total, fixed.total),):
        assert a.mean[0] == b.mean[0] and a.m2[0] == b.m2[0] and a.m4[0] == b.m4[0]
    assert v.bias.estimate == fixed.bias.estimate and v.bias.std_error == fixed.bias.std_error
    assert v.variance.estimate == fixed.variance.estimate
    if v.run.extra is not None:
        assert np.array_equal(v.run.extra, fixed.run.extra)
