"""Statistical checks on moments alone (no OpenCL): bias, variance, heavy tails, and
family-wise control of false alarms across a run.

Each check returns a frozen result with its p-value, a `confidence_interval()` and a
one-line `summary()`; `holm` turns a run's p-values into verdicts at family-wise α.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from .moments import Moments

BATCHES = 64          # batch means for the bias test: robust to heavy tails, t with 63 dof
POWER = 0.8           # detectable bias: the bias found with this probability
TAIL_K = 64           # exceedances used by the Hill estimator
VOV_LIMIT = 0.1       # MCNP's limit on the relative variance of the variance
STABLE_DRAWS = 40_000       # simulated t statistics per stable law: two-sided p-values down to 5e-5
STABLE_ALPHA_MIN = 1.1      # the heaviest tail the infinite-variance bias test allows for (α = 1: no mean),
                            # and what it assumes where the theory gives no tail index
STABLE_ALPHA_STEP = 0.05    # α rounded down to this grid (conservative), one simulation per grid point


# Distribution functions from scipy.special: scipy.stats takes seconds to import (it builds
# every distribution's docstring), longer than the built-in suite's trials.
def t_ppf(q: float, dof: float) -> float:
    return float(special.stdtrit(dof, q))


def t_sf(x: float, dof: float) -> float:
    return float(special.stdtr(dof, -x))


def norm_ppf(q: float) -> float:
    return float(special.ndtri(q))


def norm_cdf(x: float) -> float:
    return float(special.ndtr(x))


def norm_sf(x: float) -> float:
    return float(special.ndtr(-x))


@dataclass(frozen=True)
class BiasTest:
    """Batch-means t-test of the trial mean against the truth."""
    estimate: float
    expected: float
    std_error: float
    dof: int
    p_value: float
    resolution: float = 0.0
    stable_alpha: float | None = None   # set when the variance is infinite: the p-value allows for
                                        # batch means as skewed as an α-stable law with α ≥ this

    @property
    def t(self) -> float:
        return (self.estimate - self.expected) / self.std_error if self.std_error > 0 else (
            0.0 if self.estimate == self.expected else math.copysign(math.inf, self.estimate - self.expected))

    def confidence_interval(self, level: float = 0.99) -> tuple[float, float]:
        h = t_ppf(0.5 + level / 2, self.dof) * self.std_error
        return self.estimate - h, self.estimate + h

    def detectable_bias(self, alpha: float, power: float = POWER) -> float:
        """Smallest |bias| a two-sided test at level alpha detects with the given power. With an
        infinite variance, the larger of the two sides': on the short side, the stable law's
        quantiles, Q(power) − Q(alpha/2) standard errors (Student's t_{1−α/2} + t_power)."""
        student = float((t_ppf(1 - alpha / 2, self.dof) + t_ppf(power, self.dof)) * self.std_error)
        if self.stable_alpha is None:
            return student
        law = stable_t(self.stable_alpha, self.dof + 1)
        return max(student, float((np.quantile(law, power) - np.quantile(law, alpha / 2)) * self.std_error))

    def summary(self) -> str:
        res = f", biases below {self.resolution:.2g} untested" if self.resolution > 0 else ""
        law = (f"; infinite variance: p against a stable law with α ≥ {self.stable_alpha:.2f} on the short side"
               if self.stable_alpha is not None else "")
        return (f"mean {self.estimate:.9g} ± {self.std_error:.3g} vs {self.expected:.9g} "
                f"(t = {self.t:+.2f}, p = {self.p_value:.3g}{res}{law})")


def bias_test(batches: Moments, expected: float, resolution: float = 0.0,
              stable_alpha: float | None = None, heavy_side: int = 1) -> BiasTest:
    """Batches are independent, near-normal means of many trials; unequal sizes weighted.

    `resolution`: a bias this small is below what the arithmetic can represent (float
    rounding of a zero-variance estimator, say) and is not tested: H0 is |bias| ≤ resolution.
    `stable_alpha`: given when the trials' variance is infinite, the tail index α (1 < α ≤ 2)
    of their heavy tail, on side `heavy_side` (+1 upper, -1 lower). No central limit holds
    then: batch means follow a skewed α-stable law, and a run that missed the rare large values
    has both its mean and its spread too small, so Student's t alarms too often on that side
    (3.8 % at a nominal 1 % on a walk with α = 1.76). The t statistic is then referred, on that
    side, to its law under stable batch means (`stable_t`, α rounded down), and on the other
    side to Student's t (α = 2), whose tail is the larger there. α must come from the theory:
    a tail estimated from the same run is lightest exactly in the runs that missed the large
    values, and undoes the correction (measured)."""
    n = batches.n
    N = n.sum()
    mean = float((n * batches.mean).sum() / N)
    B = int((n > 0).sum())
    if B < 2:
        raise ValueError("the bias test needs at least two non-empty batches")
    var_mean = float((n ** 2 * (batches.mean - mean) ** 2).sum() / N ** 2 * B / (B - 1))
    se = math.sqrt(var_mean)
    dof = B - 1
    excess = max(0.0, abs(mean - expected) - resolution)
    alpha = None
    if stable_alpha is not None and stable_alpha < 2:     # at α = 2 batch means are normal: Student
        alpha = math.floor(max(STABLE_ALPHA_MIN, stable_alpha) / STABLE_ALPHA_STEP + 1e-9) * STABLE_ALPHA_STEP
    if se <= 0:
        p = 1.0 if excess == 0 else 0.0
    elif alpha is None:
        p = float(2 * t_sf(excess / se, dof))
    else:
        t = math.copysign(excess / se, mean - expected) * heavy_side   # > 0: towards the heavy tail
        if t > 0:
            p = float(2 * t_sf(t, dof))
        else:
            law = stable_t(alpha, B)
            p = 2 * (np.searchsorted(law, t, side="right") + 1) / (law.size + 1)
        p = min(1.0, float(p))
    return BiasTest(mean, expected, se, dof, p, resolution, alpha)


def stable_draws(alpha: float, size: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Totally skewed (β = 1) α-stable variates, Chambers–Mallows–Stuck, in the S1
    parametrisation: for 1 < α < 2 their mean is 0, the location."""
    v = rng.uniform(-math.pi / 2, math.pi / 2, size)
    w = rng.exponential(1.0, size)
    tb = math.tan(math.pi * alpha / 2)
    b = math.atan(tb) / alpha
    scale = (1 + tb * tb) ** (1 / (2 * alpha))
    return (scale * np.sin(alpha * (v + b)) / np.cos(v) ** (1 / alpha)
            * (np.cos(v - alpha * (v + b)) / w) ** ((1 - alpha) / alpha))


_STABLE_T: dict[tuple[float, int], np.ndarray] = {}


def stable_t(alpha: float, batches: int) -> np.ndarray:
    """The batch-means t statistic when batch means are iid β = 1 α-stable about the true mean,
    sorted, STABLE_DRAWS of them (fixed seed, memoised). Scale-free, so it depends on α and the
    number of batches alone; its lower tail is the heavy one."""
    key = (round(alpha, 6), batches)
    if key not in _STABLE_T:
        rng = np.random.default_rng([20261216, round(alpha * 1e6), batches])
        z = stable_draws(alpha, (STABLE_DRAWS, batches), rng)
        _STABLE_T[key] = np.sort(math.sqrt(batches) * z.mean(axis=1) / z.std(axis=1, ddof=1))
    return _STABLE_T[key]


@dataclass(frozen=True)
class TailDiagnostic:
    """Hill estimates of the tail index ξ of both tails (k̂ of Pareto-smoothed IS; the
    variance is infinite for ξ ≥ 1/2, the 4th moment for ξ ≥ 1/4), from the largest
    exceedances of the chunk extremes, and MCNP's relative variance of the variance."""
    xi: float            # the heavier of the two tails
    xi_se: float
    k: int
    vov: float
    xi_half: float = math.nan   # the same tail's estimate from its k/2 largest exceedances
    side: int = 1               # which tail that is: +1 the upper, -1 the lower

    def confidence_interval(self, level: float = 0.99) -> tuple[float, float]:
        h = norm_ppf(0.5 + level / 2) * self.xi_se
        return self.xi - h, self.xi + h

    @property
    def fourth_moment_unreliable(self) -> bool:
        """ξ significantly above 1/4 (at 0.1 %), or the variance itself too noisy to use."""
        return (self.xi - norm_ppf(0.999) * self.xi_se > 0.25) or self.vov > VOV_LIMIT

    def p_infinite(self) -> float:
        """p-value of H0 'ξ ≥ 1/2' (variance infinite): small when the tail is clearly lighter.

        Hill's ξ/√k is exact for a Pareto tail; on a tail that is not yet Pareto at these
        exceedances, or on lattice values (a walk's weights are powers of one ratio), the
        estimate moves with k. That movement, between k and k/2, is added to the error so
        that a boundary case is not rejected on the estimator's own instability."""
        drift = abs(self.xi - self.xi_half) if math.isfinite(self.xi_half) else 0.0
        se = math.hypot(self.xi_se, drift)
        if se <= 0:
            return 0.0 if self.xi < 0.5 else 1.0
        return float(norm_cdf((self.xi - 0.5) / se))

    def summary(self) -> str:
        return f"tail index ξ̂ = {self.xi:.3f} ± {self.xi_se:.3f} (k = {self.k}), VOV = {self.vov:.2g}"


def hill(exceedances: np.ndarray, k: int = TAIL_K) -> tuple[float, float, int]:
    """Hill's estimator from the k largest of the chunks' extremes; k stays well below the
    number of chunks, so the largest extremes are (nearly always) the largest trials."""
    x = np.sort(exceedances[exceedances > 0])[::-1]
    k = min(k, exceedances.size // 8, x.size - 1)
    if k < 8:
        return 0.0, 0.0, max(k, 0)
    xi = float(np.mean(np.log(x[:k] / x[k])))
    return xi, xi / math.sqrt(k), k


def tail_diagnostic(chunks: Moments, total: Moments) -> TailDiagnostic:
    """Largest chunk extremes stand in for the largest order statistics of all trials
    (exact when no chunk holds two of the top k, which is the typical case)."""
    mean = float(total.mean[0])
    tails = [chunks.hi - mean, mean - chunks.lo]
    fits = [hill(t) for t in tails]
    heavy = int(fits[1][0] > fits[0][0])
    xi, se, k = fits[heavy]
    xi_half = hill(tails[heavy], max(8, k // 2))[0] if k >= 16 else math.nan
    m2, m4, n = float(total.m2[0]), float(total.m4[0]), float(total.n[0])
    vov = m4 / (m2 * m2) - 1.0 / n if m2 > 0 else 0.0
    return TailDiagnostic(xi, se, k, vov, xi_half, -1 if heavy else 1)


@dataclass(frozen=True)
class VarianceTest:
    """Empirical variance of one trial against the analytic one.

    The interval is on log s² with the sample kurtosis (the 4th-moment asymptotic
    interval, Bonett 2006 form): it stays right for skewed, long-tailed estimators where the
    chi-square interval, which assumes normal trials, is far too narrow."""
    estimate: float
    expected: float | None
    log_se: float              # standard error of log s²
    p_value: float | None      # None when no test could be made
    outcome: str               # "test", "infinite", "unverifiable", "zero", "unknown"
    reason: str

    def confidence_interval(self, level: float = 0.99) -> tuple[float, float]:
        if not math.isfinite(self.log_se) or self.estimate <= 0:
            return (self.estimate, math.inf) if self.estimate > 0 else (0.0, math.inf)
        h = norm_ppf(0.5 + level / 2) * self.log_se
        return self.estimate * math.exp(-h), self.estimate * math.exp(h)

    @property
    def ratio(self) -> float | None:
        if self.expected is None or not math.isfinite(self.expected) or self.expected == 0:
            return None
        return self.estimate / self.expected

    def summary(self) -> str:
        return self.reason


def variance_test(total: Moments, expected: float | None, tail: TailDiagnostic,
                  zero_tolerance: float) -> VarianceTest:
    """zero_tolerance: the variance rounding alone can produce (for zero-variance estimators)."""
    n = float(total.n[0])
    s2 = total.variance
    kurt = total.kurtosis
    log_se = math.sqrt(max(kurt - (n - 3) / (n - 1), 1e-300) / n) if math.isfinite(kurt) else math.inf
    if expected is None:
        return VarianceTest(s2, None, log_se, None, "unknown", "no analytic variance: give `variance` in the case")
    if math.isinf(expected):
        p = tail.p_infinite()
        return VarianceTest(s2, expected, log_se, p, "infinite",
                            f"variance is infinite in theory; empirical {tail.summary()}, "
                            f"{'consistent with' if p > 0.01 else 'lighter than'} ξ ≥ 1/2 (p = {p:.3g})")
    if expected == 0:
        ok = s2 <= zero_tolerance
        return VarianceTest(s2, expected, log_se, None, "zero",
                            f"zero variance in theory; empirical {s2:.3g} "
                            f"{'within' if ok else 'exceeds'} rounding tolerance {zero_tolerance:.3g}")
    if tail.fourth_moment_unreliable:
        return VarianceTest(s2, expected, log_se, None, "unverifiable",
                            f"variance cannot be verified: heavy tail, {tail.summary()} "
                            f"(the 4th moment is infinite or the variance estimate too noisy)")
    if s2 <= 0:
        z = math.inf
    else:
        z = (math.log(s2) - math.log(expected)) / log_se
    p = float(2 * norm_sf(abs(z)))
    return VarianceTest(s2, expected, log_se, p, "test",
                        f"variance {s2:.6g} vs {expected:.6g} (ratio {s2 / expected:.4f}, z = {z:+.2f}, p = {p:.3g})")


def holm(p_values: list[float], alpha: float) -> tuple[list[bool], list[float]]:
    """Holm's step-down procedure: (rejected, adjusted p) per input, family-wise error ≤ alpha."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return [a <= alpha for a in adjusted], adjusted


# ---- goodness of fit (THEORY §13) ----

MIN_EXPECTED = 5.0     # Pearson's rule: cells expecting fewer are pooled


@dataclass(frozen=True)
class PearsonTest:
    """Pearson's X² of observed counts against expected ones, cells expecting fewer than
    MIN_EXPECTED pooled into one (itself merged into the smallest other cell when it still
    expects too few). A few samples where the pdf has no mass can hide in that merge: a
    sampler's own check of density against pdf at each sample is what sees them."""
    statistic: float
    dof: int
    p_value: float
    pooled: int                 # cells that went into the pool

    def detectable_relative_error(self, alpha: float, n: int, mass: float = 0.1, power: float = POWER) -> float:
        """The smallest relative density error over a region of `mass` (compensated on the rest)
        the test finds with `power` at level alpha: its non-centrality is n·mass·ε²/(1 − mass),
        with the region's edges on the cells' (THEORY §13)."""
        if n <= 0:
            return math.inf
        return math.sqrt(chi2_noncentrality(self.dof, alpha, power) * (1 - mass) / (n * mass))


def pearson_test(observed: np.ndarray, expected: np.ndarray, expected_error: np.ndarray | None = None) -> PearsonTest:
    """`expected_error`: a bound on each expected count's own error (a quadrature's), whose
    square joins the cell's variance, so that the test keeps its level where E is uncertain."""
    from scipy import stats
    o = np.asarray(observed, dtype=np.float64).ravel()
    e = np.asarray(expected, dtype=np.float64).ravel()
    d = np.zeros_like(e) if expected_error is None else np.asarray(expected_error, dtype=np.float64).ravel()
    small = e < MIN_EXPECTED
    o_big, e_big, d_big = o[~small], e[~small], d[~small]
    o_pool, e_pool, d_pool = o[small].sum(), e[small].sum(), d[small].sum()
    if small.any():
        if e_pool < MIN_EXPECTED and e_big.size:
            k = int(np.argmin(e_big))
            o_big, e_big, d_big = o_big.copy(), e_big.copy(), d_big.copy()
            o_big[k] += o_pool
            e_big[k] += e_pool
            d_big[k] += d_pool
        else:
            o_big, e_big, d_big = np.append(o_big, o_pool), np.append(e_big, e_pool), np.append(d_big, d_pool)
    dof = max(1, e_big.size - 1)
    var = e_big + d_big ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(var > 0, (o_big - e_big) ** 2 / var, np.where(o_big > 0, np.inf, 0.0))
    x2 = float(terms.sum())
    return PearsonTest(x2, dof, float(stats.chi2.sf(x2, dof)) if math.isfinite(x2) else 0.0, int(small.sum()))


def chi2_noncentrality(dof: int, alpha: float, power: float = POWER) -> float:
    """The non-centrality at which a χ²(dof) test at level alpha rejects with `power`."""
    from scipy import optimize, stats
    crit = stats.chi2.isf(alpha, dof)
    f = lambda lam: stats.ncx2.sf(crit, dof, lam) - power      # noqa: E731
    hi = 1.0
    while f(hi) < 0:
        hi *= 2
    return float(optimize.brentq(f, 0.0, hi, xtol=1e-6 * hi))


def binomial_two_sided(k: int, n: int, p: float) -> float:
    """Two-sided p-value of k successes in n trials with probability p (the smaller tail,
    doubled, at most 1); p outside [0, 1] is clipped."""
    from scipy import stats
    p = min(1.0, max(0.0, p))
    lo, hi = stats.binom.cdf(k, n, p), stats.binom.sf(k - 1, n, p)
    return float(min(1.0, 2 * min(lo, hi)))
