"""Sequential testing (`run --sequential`): each integral or walk case runs in growing batches of
chunks and stops as soon as its bias decision is clear, with a test that stays valid under
optional stopping. The statistics (the top of this module) need no OpenCL; `run_sequential`
at the bottom drives the device through `run.chunk_records`, so the trials of a run that stops
at N are exactly chunks [0, N/CHUNK) and its moments are bit-identical to a fixed run of N.

Two always-valid tests, chosen by what the theory knows about the case:

* **Finite analytic variance σ² > 0: the normal-mixture confidence sequence** (Robbins 1970;
  Howard, Ramdas, McAuliffe & Sekhon 2021; docs/theory.md §12). With S_n = Σ(Xᵢ − μ₀) over n trials
  and V_n = n·σ², the mixture E_n = √(ρ/(V_n+ρ)) · exp(S_n²/(2(V_n+ρ))) is a nonnegative
  martingale under H0 when the increments are N(0, σ²), so by Ville's inequality
  P(sup_n E_n ≥ 1/α) ≤ α: rejecting at the first n with
  |S_n| ≥ √((V_n+ρ)(ln((V_n+ρ)/ρ) + 2 ln(1/α))) has level α at ANY stopping time, and
  p = min(1, 1/max_{looks} E) is an always-valid p-value. We look only at chunk boundaries,
  so the increments are chunk sums of CHUNK = 4096 iid trials: Gaussian to the CLT's accuracy
  (the asymptotic confidence sequences of Waudby-Smith et al. 2021 make this precise), and the
  tests measure the level on exactly Gaussian and on skewed (exponential) trials.
  The variance used is V_n = n·max(σ²_theory, s²_n), s²_n the run's empirical variance. The
  boundary grows with V, so this only widens it: when the theory is right (H0: the case is
  correct) the test is at least as conservative as the known-variance one, and when the
  theory's variance is too small (a variance-only defect, which the variance check fails) the
  empirical term keeps the bias test from mistaking extra spread for a bias (it is then the
  asymptotic CS with the plug-in variance). ρ is fixed before any trial is drawn: the value that
  minimises the trials the PASS rule below needs, from σ²_theory, the target and α.
  Biases below the arithmetic's resolution r are not tested (H0: |bias| ≤ r): |S_n| is reduced
  by n·r, which gives the e-value of the least favourable mean in the interval.

* **Infinite or unknown variance: Bonferroni alpha-spending over pre-set looks.** No normal
  boundary holds (batch means follow a skewed α-stable law; a run that missed the rare large
  values has a low mean and a small spread), so the existing fixed-n bias test, with its
  stable-law reference on the short side (statistics.bias_test), is run at looks fixed in
  advance, SPENDING_LOOKS × the fixed-n count, each at α/K (K looks): the union bound makes the
  family valid whatever the dependence between looks, and p = min(1, K·min_k p_k).

Stopping rules, per case at its share α_c of the run's α (the Bonferroni share auto_trials uses):
  - FAIL: the sequence rejects the truth (p ≤ α_c) on a check that fails the case (the bias
    check, and the `solution` check of a truncated walk not marked `expect = "biased"`), or a
    trial is not finite;
  - PASS ("resolved"): the test now has the power the fixed-n run promises: its detectable bias
    (the half-width of the confidence sequence plus z_POWER standard errors: a bias that large
    is caught with probability POWER) is at most TARGET_RELATIVE_BIAS·|mean|;
  - "budget": BUDGET_FACTOR × the fixed-n trial count is spent (but never more than
    run.MAX_AUTO_TRIALS, the most any case gets, unless the fixed-n count is already above it);
    the p-value is still valid.
Each case contributes its always-valid p-value to the run's Holm procedure as before.

The other checks (variance, tail, walk cap, agreement) run on all trials used, as fixed-n tests
at the final n. They are not sequential tests. Their validity: the PASS rule depends on n and
max(σ²_theory, s²_n) alone, not on S_n, so under H0 (outside the ≤ α_c event of a false bias
rejection) the stopping n is fixed in advance by the theory whenever s²_n ≤ σ²_theory at every
look. Where the variance came out above the theory's, the run stops later, and the extra trials
dilute the high estimate. Either way the variance check is at most as liable to a false alarm
as at a fixed n. The level is measured over seeds (docs/results.md).

Not sequential (they run fixed-n, and the JSON says why): renders (their block tests are
fixed-n), cases that set their own `trials` (stab-float-2^32-trials checks float accumulation
over 2^32 trials: stopping it early would defeat it), cases whose mean is 0 (no relative
target) and zero-variance cases.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ..core.device import CHUNK
from ..core.moments import BAD, N as W_N, S1, Moments
from ..core.statistics import BATCHES, POWER, STABLE_ALPHA_MIN, bias_test, norm_ppf, tail_diagnostic
from ..core.verdicts import RESOLUTION
from .records import ChunkRecords, case_run
from .run import MAX_AUTO_TRIALS, TARGET_RELATIVE_BIAS, chunk_records, round_trials

BUDGET_FACTOR = 4                 # the budget: this many times the fixed-n trial count
FIRST_FRACTION = 1 / 16           # the first look: this share of the predicted stopping n ...
GROWTH = 2.0                      # ... then each look at most doubles the trials ...
MIN_STEP = 0.125                  # ... and adds at least an eighth
SPENDING_LOOKS = (0.25, 0.5, 1.0, 2.0, 4.0)   # × the fixed-n count; the last is the budget


# --- the normal-mixture boundary (all in units of sums of trial deviations) ---------------

def log_e(s, v, rho):
    """log of the normal-mixture e-value for a sum s of deviations with variance v (arrays ok)."""
    return 0.5 * np.log(rho / (v + rho)) + s * s / (2 * (v + rho))


def boundary(v, rho, alpha):
    """|S| at which the mixture rejects at level alpha, at intrinsic time v = n·σ²."""
    return np.sqrt((v + rho) * (np.log((v + rho) / rho) + 2 * math.log(1 / alpha)))


def half_width(n, sigma2, rho, alpha):
    """Half-width of the (1 − alpha) confidence sequence for the mean after n trials."""
    return boundary(n * sigma2, rho, alpha) / n


def detectable(n, sigma2, rho, alpha, power: float = POWER):
    """The bias the sequence catches with probability ≥ power by n trials: the half-width plus
    z_power standard errors (the estimate must land beyond the half-width)."""
    return half_width(n, sigma2, rho, alpha) + norm_ppf(power) * np.sqrt(sigma2 / n)


def trials_needed(sigma2: float, target: float, rho: float, alpha: float, power: float = POWER) -> float:
    """Smallest n (real) with detectable(n) ≤ target (bisection in log n; detectable falls in n
    once n·σ² is past ρ, which is where the search ends up)."""
    c, zp = 2 * math.log(1 / alpha), norm_ppf(power)

    def det(n: float) -> float:     # detectable(), in scalar maths (this runs at every look)
        v = n * sigma2 + rho
        return math.sqrt(v * (math.log(v / rho) + c)) / n + zp * math.sqrt(sigma2 / n)

    lo, hi = 0.0, 80.0
    if det(math.exp(hi)) > target:
        return math.inf
    for _ in range(60):
        mid = (lo + hi) / 2
        if det(math.exp(mid)) <= target:
            hi = mid
        else:
            lo = mid
    return math.exp(hi)


def tune_rho(sigma2: float, target: float, alpha: float, power: float = POWER) -> tuple[float, float]:
    """(ρ, n): the ρ that minimises the trials the PASS rule needs, and those trials. Depends on
    the theory and the settings alone, never on the trials."""
    z = norm_ppf(1 - alpha / 2) + norm_ppf(power)
    v_fixed = sigma2 * sigma2 * (z / target) ** 2          # n·σ² of the fixed-n normal test
    best = (math.inf, v_fixed)
    for g in np.linspace(-4, 1, 51):
        rho = v_fixed * 10 ** g
        n = trials_needed(sigma2, target, rho, alpha, power)
        if n < best[0]:
            best = (n, rho)
    return best[1], best[0]


@dataclass
class MixtureSequence:
    """The normal-mixture confidence sequence of one case, against one or more null means
    (`nulls`: check name → μ₀). Feed it looks in order; it keeps the running maximum e-value of
    each null, so `p` is always-valid."""
    sigma2: float                       # the theory's variance of one trial
    target: float                       # the detectable bias the PASS rule asks for
    alpha: float                        # the case's level for the stopping decision
    nulls: dict[str, float]
    fails: tuple[str, ...]              # nulls whose rejection fails the case (stop)
    resolution: float = 0.0
    power: float = POWER
    rho: float = 0.0
    predicted: float = 0.0              # trials the PASS rule needs at σ²_theory
    log_e_max: dict[str, float] = field(default_factory=dict)
    variance_used: float = 0.0

    def __post_init__(self):
        if not self.rho:
            self.rho, self.predicted = tune_rho(self.sigma2, self.target, self.alpha, self.power)
        self.log_e_max = {k: -math.inf for k in self.nulls}

    def look(self, n: float, sum_dev: float, shift: float, s2: float = 0.0) -> str | None:
        """After n trials whose deviations from `shift` sum to sum_dev, with empirical variance
        s2: "reject", "resolved" or None (go on)."""
        self.variance_used = max(self.sigma2, s2 if math.isfinite(s2) else math.inf)
        v = n * self.variance_used
        for k, mu0 in self.nulls.items():
            s = max(0.0, abs(sum_dev - n * (mu0 - shift)) - n * self.resolution)
            self.log_e_max[k] = max(self.log_e_max[k], float(log_e(s, v, self.rho)))
        if any(self.p(k) <= self.alpha for k in self.fails):
            return "reject"
        if self.detectable(n) <= self.target:
            return "resolved"
        return None

    def p(self, name: str) -> float:
        return float(min(1.0, math.exp(-self.log_e_max[name]))) if self.log_e_max[name] > -math.inf else 1.0

    def detectable(self, n: float, alpha: float | None = None) -> float:
        return float(detectable(n, self.variance_used or self.sigma2, self.rho, alpha or self.alpha, self.power))

    def next_trials(self, n: float, budget: float) -> float:
        """Where to look next: the predicted PASS point at the variance seen so far, but at
        most GROWTH× and at least (1 + MIN_STEP)× the trials so far (a bias shows early)."""
        need = trials_needed(self.variance_used or self.sigma2, self.target, self.rho, self.alpha, self.power)
        return min(budget, max(n * (1 + MIN_STEP), min(n * GROWTH, need)))


@dataclass
class SpendingSequence:
    """Bonferroni alpha-spending over looks fixed in advance: a fixed-n test at each, at α/K."""
    looks: tuple[int, ...]              # trials at each look, increasing
    alpha: float
    nulls: tuple[str, ...]
    fails: tuple[str, ...]
    target: float
    p_min: dict[str, float] = field(default_factory=dict)
    last_detectable: float = math.inf

    def __post_init__(self):
        self.p_min = {k: 1.0 for k in self.nulls}

    @property
    def level(self) -> float:
        return self.alpha / len(self.looks)

    def look(self, p_values: dict[str, float], detectable_at_level: float) -> str | None:
        """p_values: the fixed-n p of each null at this look; detectable_at_level: the fixed-n
        test's detectable bias at α/K."""
        for k, p in p_values.items():
            self.p_min[k] = min(self.p_min[k], p)
        self.last_detectable = detectable_at_level
        if any(self.p(k) <= self.alpha for k in self.fails):
            return "reject"
        if detectable_at_level <= self.target:
            return "resolved"
        return None

    def p(self, name: str) -> float:
        return min(1.0, len(self.looks) * self.p_min[name])


# --- what a sequential case reports ---------------------------------------------------------

STOP_TEXT = {"reject": "bias found", "resolved": "resolved the target bias", "budget": "budget spent",
             "non_finite": "non-finite trial"}


@dataclass(frozen=True)
class SequentialResult:
    on: bool
    reason: str                          # why off, or the stopping reason (a STOP_TEXT key)
    method: str = ""                     # "normal-mixture" | "alpha-spending"
    trials: int = 0
    looks: tuple[int, ...] = ()          # trials at each look
    budget: int = 0
    fixed_trials: int = 0
    alpha: float = 0.0                   # the case's level for the stopping decision
    target: float = 0.0
    p_values: dict[str, float] = field(default_factory=dict)
    rho: float | None = None
    variance_used: float | None = None
    spending_looks: int = 0
    power: float = POWER

    def detectable_bias(self, alpha: float, bias_test=None) -> float:
        """The bias this case's sequential test catches with probability POWER at level alpha."""
        if self.method == "normal-mixture":
            return float(detectable(self.trials, self.variance_used, self.rho, alpha, self.power))
        return bias_test.detectable_bias(alpha / max(1, self.spending_looks))

    def json(self) -> dict[str, Any]:
        if not self.on:
            return {"on": False, "reason": self.reason}
        return {"on": True, "method": self.method, "stop": self.reason, "stop_text": STOP_TEXT[self.reason],
                "trials": self.trials, "batches": len(self.looks), "looks": list(self.looks),
                "budget": self.budget, "fixed_trials": self.fixed_trials, "case_alpha": self.alpha,
                "target_bias": self.target, "p_values": dict(self.p_values), "rho": self.rho,
                "variance_used": self.variance_used}

    def check_reason(self, name: str, fixed_summary: str) -> str:
        how = (f"normal-mixture confidence sequence (ρ = {self.rho:.3g}, σ² = {self.variance_used:.4g})"
               if self.method == "normal-mixture" else f"alpha-spending over {self.spending_looks} pre-set looks")
        return (f"{fixed_summary.split(' (t =')[0]}: always-valid p = {self.p_values[name]:.3g}, {how}; "
                f"{STOP_TEXT[self.reason]} after {len(self.looks)} looks, {self.trials} trials "
                f"(fixed-n {self.fixed_trials}, budget {self.budget})")


def off(reason: str) -> SequentialResult:
    return SequentialResult(False, reason)


def why_not(case, truth) -> str | None:
    """Why a case runs fixed-n even under --sequential, or None."""
    if case.trials:
        return "fixed-n: the case sets its own trials (what it checks may need them all)"
    if not math.isfinite(truth.mean) or truth.mean == 0:
        return "fixed-n: the mean is 0, so there is no relative bias target to stop at"
    if truth.variance == 0:
        return "fixed-n: zero variance in theory (one chunk decides)"
    return None


# --- the device side -----------------------------------------------------------------------

def run_sequential(device, case, truth, seed: int, fixed_trials: int, alpha: float,
                   budget_factor: float = BUDGET_FACTOR, progress: Callable[[float], None] | None = None):
    """Run one integral or walk case sequentially: (CaseRun of chunks [0, N), SequentialResult).
    `fixed_trials` is what the fixed-n run would use; `alpha` the case's share of the run's α."""

    min_chunks = BATCHES
    # a case the fixed-n run already gives the most trials any case gets is not run beyond them
    budget = round_trials(int(min(budget_factor * fixed_trials, max(fixed_trials, MAX_AUTO_TRIALS))))
    target = TARGET_RELATIVE_BIAS * abs(truth.mean)
    res = max(RESOLUTION[case.precision] * abs(truth.mean), 2 * truth.mean_error)
    expected = truth.estimator_mean if truth.estimator_mean is not None else truth.mean
    nulls = {"bias": expected}
    fails = ["bias"]
    if truth.estimator_mean is not None:
        nulls["solution"] = truth.mean
        if case.expect != "biased":
            fails.append("solution")
    finite = truth.variance is not None and math.isfinite(truth.variance)

    def chunks_of(trials: float) -> int:
        return min(budget // CHUNK, max(min_chunks, math.ceil(min(trials, budget) / CHUNK)))

    parts: list[ChunkRecords] = []
    looks: list[int] = []
    done = 0

    def extend(to_chunks: int) -> ChunkRecords:
        nonlocal done
        cb = (lambda f: progress(min(1.0, (done + f * (to_chunks - done)) / max(1, budget // CHUNK)))) \
            if progress else None
        parts.append(chunk_records(device, case, truth, done, to_chunks - done, seed, progress=cb))
        done = to_chunks
        looks.append(done * CHUNK)
        return ChunkRecords.join(parts) if len(parts) > 1 else parts[0]

    if finite:
        seq = MixtureSequence(truth.variance, target, alpha, nulls, tuple(fails), res)
        nxt = chunks_of(max(seq.predicted * FIRST_FRACTION, 1.0))
        sum_dev = 0.0
        while True:
            r = extend(nxt)
            new = parts[-1].rec
            sum_dev += float(new[:, S1].sum())
            n = float(r.rec[:, W_N].sum())
            if r.rec[:, BAD].sum() > 0:
                stop = "non_finite"
                break
            total = Moments.from_chunks(r.rec[:, :8], r.shift).total()
            stop = seq.look(n, sum_dev, r.shift, total.variance)
            if stop is None and done * CHUNK >= budget:
                stop = "budget"
            if stop is not None:
                break
            nxt = max(done + 1, chunks_of(seq.next_trials(done * CHUNK, budget)))
        result = SequentialResult(True, stop, "normal-mixture", done * CHUNK, tuple(looks), budget, fixed_trials,
                                  alpha, target, {k: seq.p(k) for k in nulls}, seq.rho, seq.variance_used)
    else:
        schedule = tuple(sorted({chunks_of(f * fixed_trials) * CHUNK for f in SPENDING_LOOKS}))
        seq = SpendingSequence(schedule, alpha, tuple(nulls), tuple(fails), target)
        heavy = math.isinf(truth.variance) if truth.variance is not None else False
        stop = "budget"
        for trials in schedule:
            r = extend(trials // CHUNK)
            if r.rec[:, BAD].sum() > 0:
                stop = "non_finite"
                break
            chunks = Moments.from_chunks(r.rec[:, :8], r.shift)
            batches = chunks.batches(BATCHES)
            kw = {}
            if heavy:
                kw = {"stable_alpha": truth.tail_exponent or STABLE_ALPHA_MIN,
                      "heavy_side": tail_diagnostic(chunks, chunks.total()).side}
            tests = {k: bias_test(batches, mu0, res, **kw) for k, mu0 in nulls.items()}
            s = seq.look({k: t.p_value for k, t in tests.items()}, tests["bias"].detectable_bias(seq.level))
            if s is not None:
                stop = s
                break
        result = SequentialResult(True, stop, "alpha-spending", done * CHUNK, tuple(looks), budget, fixed_trials,
                                  alpha, target, {k: seq.p(k) for k in nulls}, spending_looks=len(schedule))
    joined = ChunkRecords.join(parts) if len(parts) > 1 else parts[0]
    return case_run(case, truth, joined), result


def apply(verdict, result: SequentialResult):
    """The verdict of examine() on the trials used, its bias (and solution) checks' p-values
    replaced by the sequential test's always-valid ones."""
    checks = []
    for c in verdict.checks:
        if c.name in result.p_values and c.outcome == "pending":
            summary = verdict.bias.summary() if c.name == "bias" else c.reason
            if c.name == "solution":
                head = c.reason.split(": ", 1)[0]
                reason = f"{head}: " + result.check_reason(c.name, c.reason.split(": ", 1)[1])
            else:
                reason = result.check_reason(c.name, summary)
            c = replace(c, p_value=result.p_values[c.name], reason=reason)
        checks.append(c)
    return replace(verdict, checks=tuple(checks), sequential=result)
