"""Trusting the verdicts: a suite under many seeds (false-alarm rates against the nominal α,
p-values against uniform), and detection-rate curves of deliberately biased estimators
against bias and trial count (power). Pure orchestration over session/run/verdicts."""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Callable

import numpy as np
from scipy import stats

from .core.device import Device
from .core.errors import HarnessError
from .core.family import Prepared
from .core.statistics import holm
from .core.verdicts import LostCase, decide
from .estimators.run import round_trials, run_case
from .estimators.verdicts import examine
from .families import family_of
from .executors import InProcess
from .pipeline import DEFAULT_ALPHA, build_all, decide_all, prepare

# the bias family of the power study: a correct estimator whose every trial is scaled by (1 + b)
POWER_BASE = "uniform-smooth"
POWER_BIASES = (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4)
POWER_TRIALS = (1 << 18, 1 << 20, 1 << 22, 1 << 24, 1 << 26)


def _clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    a = (1 - level) / 2
    lo = stats.beta.ppf(a, k, n - k + 1) if k > 0 else 0.0
    hi = stats.beta.ppf(1 - a, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def _ks(ps: np.ndarray) -> dict[str, float]:
    """KS tests of null p-values against uniform: two-sided (are they uniform?), and one-sided for
    small p-values coming too often (the sample's CDF above the diagonal), all a level needs. A
    check Holm- or Bonferroni-adjusted inside a case has atoms at 1 and fails the first by design,
    being conservative; the second holds it to what it promises."""
    return {"uniformity_ks_p_value": float(stats.kstest(ps, "uniform").pvalue),
            "anticonservative_ks_p_value": float(stats.kstest(ps, "uniform", alternative="greater").pvalue)}


def _block_rates(ps: np.ndarray, alpha: float) -> dict[str, Any]:
    """Raw per-block, per-channel p-values of transport cases against their truths (blocks of
    one image are independent, so these test the normal approximation of block means)."""
    k, n = int((ps < alpha).sum()), ps.size
    return {"tests": n, "false_alarms": k, "rate": k / n, "rate_interval_95": _clopper_pearson(k, n),
            "rate_at_5_percent": float((ps < 0.05).mean()),
            **_ks(ps)}


def _group_rates(grouped: dict[tuple[str, str], list[float]], alpha: float) -> list[dict[str, Any]]:
    """False alarms per group (a scene's cases) and check: the count against Binomial(n, α),
    with the central 95 % band of counts and the one-sided excess p-value, Holm-adjusted over
    the rows (so that 'outside' is not one row in twenty by chance)."""
    rows = []
    for (group, check), ps in sorted(grouped.items()):
        k, n = int(sum(p < alpha for p in ps)), len(ps)
        rows.append({"group": group, "check": check, "tests": n, "false_alarms": k, "rate": k / n,
                     "band_95": [int(stats.binom.ppf(0.025, n, alpha)), int(stats.binom.ppf(0.975, n, alpha))],
                     "excess_p_value": float(stats.binomtest(k, n, alpha, alternative="greater").pvalue)})
    _, adjusted = holm([r["excess_p_value"] for r in rows], 0.01)
    for r, a in zip(rows, adjusted):
        r["excess_adjusted_p_value"] = a
        r["inside"] = a >= 0.01
    return rows


def _null_checks(p: Prepared) -> bool:
    """Cases whose checks are all under the null (no planted or expected failure)."""
    return not p.case.defect and p.case.expect != "fail"


def calibrate(targets: list[str], seeds: int, *, trials: int | None = None, alpha: float = DEFAULT_ALPHA,
              device: Device | None = None, progress: Callable[..., None] | None = None,
              executor=None) -> dict[str, Any]:
    """`executor` (harness.executors) runs each seed's cases, here or on workers; any gives the
    same numbers, so a calibration splits as a run does."""
    t0 = time.perf_counter()
    prepared = [p for p in prepare(targets) if _null_checks(p)]
    device = device or Device()
    build_all(device, [p.case for p in prepared])
    raw: dict[str, list[float]] = {}           # check name -> raw p-values over cases and seeds
    family_alarms = 0
    blocks: list[float] = []                   # transport: every block's raw p-value against its truth
    grouped: dict[tuple[str, str], list[float]] = {}   # (group, check) -> raw p-values
    n = len(prepared)
    with executor or InProcess() as ex:
        for s in range(seeds):
            seed = 1 + s
            # progress in cases: seeds × cases, fractional within a case
            cb = (lambda done, _, label, s=s: progress(s * n + done, seeds * n, f"seed {s + 1}/{seeds} {label}")) \
                if progress else None
            verdicts = ex.verdicts(device, prepared, targets, seed, trials, alpha / max(1, 2 * n), cb)
            gone = [v for v in verdicts if isinstance(v, LostCase)]
            if gone:
                # a missing case would bias every rate below: nothing to report but why
                raise HarnessError(f"calibration stopped: under seed {seed}, case {gone[0].case.id!r} did not finish "
                                   f"({gone[0].reason}); give a longer --case-timeout")
            verdicts = decide_all(verdicts, alpha)
            alarm = False
            for v in verdicts:
                fam = family_of(v.run.case)
                blocks.extend(fam.block_p_values(v))   # raw block p-values: is each block's z normal?
                for c in fam.null_checks(v):
                    raw.setdefault(c.name, []).append(c.p_value)
                    grouped.setdefault((fam.calibration_group(v.run.case), c.name), []).append(c.p_value)
                    alarm |= c.outcome == "fail"
            family_alarms += alarm
    checks = []
    for name, ps in sorted(raw.items()):
        ps_a = np.array(ps)
        k, n = int((ps_a < alpha).sum()), ps_a.size
        checks.append({
            "check": name, "tests": n, "false_alarms": k, "rate": k / n, "rate_interval_95": _clopper_pearson(k, n),
            "excess_p_value": float(stats.binomtest(k, n, alpha, alternative="greater").pvalue),
            **_ks(ps_a),
            "p_values": [round(float(x), 6) for x in ps_a],
        })
    fw_lo, fw_hi = _clopper_pearson(family_alarms, seeds)
    groups = _group_rates(grouped, alpha)
    excess = [c["excess_p_value"] for c in checks] + [
        float(stats.binomtest(family_alarms, seeds, alpha, alternative="greater").pvalue)]
    return {
        "targets": targets, "seeds": seeds, "alpha": alpha, "trials": trials, "device": device.info,
        "cases": [p.case.id for p in prepared],
        "checks": checks,
        "family_wise": {"runs": seeds, "runs_with_a_false_alarm": family_alarms, "rate": family_alarms / seeds,
                        "rate_interval_95": [fw_lo, fw_hi]},
        **({"transport_blocks": _block_rates(np.array(blocks), alpha)} if blocks else {}),
        "groups": groups,
        # significant excess of false alarms anywhere (Holm over the rates tested, at 1 %)
        "significant_excess": any(holm(excess, 0.01)[0]) or not all(r["inside"] for r in groups),
        "seconds": time.perf_counter() - t0,
    }


def power(seeds: int = 10, *, alpha: float = DEFAULT_ALPHA, device: Device | None = None,
          biases: tuple[float, ...] = POWER_BIASES, trial_counts: tuple[int, ...] = POWER_TRIALS,
          progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Detection rate of the bias check for estimators biased by a relative b, at each
    trial count: how many trials a given bias needs. Each (b, trials, seed) is a run of its
    own (Holm over that case's checks), as a user would run one case."""
    device = device or Device()
    base = next(p for p in prepare(["integrals"]) if p.case.id == POWER_BASE)
    rows = []
    for b in biases:
        case = replace(base.case, id=f"{base.case.id}-biased-{b:g}", defect="scaled", defect_size=b)
        for n in trial_counts:
            hits = 0
            if progress:
                progress(f"bias {b:g}, {n} trials")
            for s in range(seeds):
                v = decide([examine(run_case(device, case, base.truth, n, 1000 + s))], alpha)[0]
                hits += next(c for c in v.checks if c.name == "bias").outcome == "fail"
            sigma = math.sqrt(base.truth.variance)
            z = b * abs(base.truth.mean) / (sigma / math.sqrt(round_trials(n)))
            crit = stats.norm.ppf(1 - alpha / 4)          # Holm's first step over 2 checks
            theory = float(stats.norm.sf(crit - z) + stats.norm.cdf(-crit - z))
            lo, hi = _clopper_pearson(hits, seeds)
            rows.append({"relative_bias": b, "trials": round_trials(n), "detected": hits, "runs": seeds,
                         "rate": hits / seeds, "rate_interval_95": [lo, hi], "theory": theory})
    return {"base_case": POWER_BASE, "alpha": alpha, "seeds": seeds, "curves": rows}


def summary(cal: dict[str, Any]) -> str:
    lines = [f"calibration of {', '.join(cal['targets'])}: {cal['seeds']} seeds × {len(cal['cases'])} cases, "
             f"nominal α = {cal['alpha']:g} per check"]
    for c in cal["checks"]:
        lo, hi = c["rate_interval_95"]
        lines.append(f"  {c['check']:10s} {c['false_alarms']:4d} / {c['tests']:5d} raw p < α: rate {c['rate']:.4f} "
                     f"[{lo:.4f}, {hi:.4f}], excess p = {c['excess_p_value']:.3g}, KS uniform p = "
                     f"{c['uniformity_ks_p_value']:.3g}, too small {c['anticonservative_ks_p_value']:.3g}")
    if "transport_blocks" in cal:
        b = cal["transport_blocks"]
        lo, hi = b["rate_interval_95"]
        lines.append(f"  blocks (raw, each block and channel against its truth) {b['false_alarms']} / {b['tests']}: "
                     f"rate {b['rate']:.4f} [{lo:.4f}, {hi:.4f}], at 5 %: {b['rate_at_5_percent']:.4f}, KS uniform p = "
                     f"{b['uniformity_ks_p_value']:.3g}, too small {b['anticonservative_ks_p_value']:.3g}")
    out = [g for g in cal.get("groups", []) if not g["inside"]]
    groups = {g["group"] for g in cal.get("groups", [])}
    if len(groups) > 1:
        lines.append(f"  per group ({len(groups)}): " + ("every group's alarms inside Binomial(n, α) (Holm over "
                     f"{len(cal['groups'])} rows at 1 %)" if not out else ", ".join(
                         f"{g['group']} {g['check']} {g['false_alarms']}/{g['tests']} outside (adjusted excess p = "
                         f"{g['excess_adjusted_p_value']:.3g})" for g in out)))
    fw = cal["family_wise"]
    lines.append(f"  family-wise (Holm): {fw['runs_with_a_false_alarm']} of {fw['runs']} runs had a false alarm, "
                 f"rate {fw['rate']:.3f} [{fw['rate_interval_95'][0]:.3f}, {fw['rate_interval_95'][1]:.3f}]")
    lines.append("  significant excess of false alarms" if cal["significant_excess"] else
                 "  no significant excess of false alarms")
    return "\n".join(lines)


def power_summary(pw: dict[str, Any]) -> str:
    lines = [f"power of the bias check ({pw['base_case']} scaled by 1 + b), {pw['seeds']} runs per point:"]
    trials = sorted({r["trials"] for r in pw["curves"]})
    lines.append("  b \\ trials " + " ".join(f"{t:>12d}" for t in trials))
    for b in sorted({r["relative_bias"] for r in pw["curves"]}, reverse=True):
        cells = {r["trials"]: r for r in pw["curves"] if r["relative_bias"] == b}
        lines.append(f"  {b:<10g} " + " ".join(f"{cells[t]['rate']:5.2f} ({cells[t]['theory']:4.2f})" for t in trials))
    lines.append("  (observed detection rate, with the normal-theory power in parentheses)")
    return "\n".join(lines)
