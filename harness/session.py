"""One run of the harness: targets -> cases -> truth -> kernels -> moments -> verdicts -> JSON.

The CLI and the tests both come through `run`, so built-in suites and user files take
exactly the same path.
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable

from .cases import Case, resolve
from .errors import CaseError
from .kernels import CACHE_DIR, Device
from .run import DEFAULT_SEED, auto_trials, round_trials, run_case
from .truth import Truth, check_theory, derive_cached
from .verdicts import add_agreement, decide, examine
from . import results

DEFAULT_ALPHA = 0.01


@dataclass(frozen=True)
class Prepared:
    case: Case
    truth: Truth


def load(targets: list[str]) -> list[Case]:
    """Load every target and check every case's theory before anything slow, so bad input
    fails fast with exit code 2."""
    out: list[Case] = []
    seen: dict[str, str] = {}
    for target in targets:
        for case in resolve(target).cases:
            if case.id in seen:
                raise CaseError(case.field_where("id"), f"id {case.id!r} also appears in {seen[case.id]}",
                                "case ids must be unique within a run (they key the random streams)")
            seen[case.id] = case.where
            check_theory(case)
            out.append(case)
    for c in out:
        if c.agrees_with and c.agrees_with not in seen:
            raise CaseError(c.field_where("agrees_with"), f"no case {c.agrees_with!r} in this run",
                            "run the case it names in the same command")
    return out


def with_truths(cases: list[Case]) -> list[Prepared]:
    """Cases with their truths (cached across runs under the harness cache directory)."""
    return [Prepared(c, derive_cached(c, CACHE_DIR)) for c in cases]


def prepare(targets: list[str]) -> list[Prepared]:
    return with_truths(load(targets))


def run(targets: list[str], *, trials: int | None = None, seed: int = DEFAULT_SEED, alpha: float = DEFAULT_ALPHA,
        device: Device | None = None, progress: Callable[[str], None] | None = None,
        command: list[str] | None = None) -> dict[str, Any]:
    t0 = time.perf_counter()
    cases = load(targets)
    device = device or Device()
    # builds (PoCL threads, two at a time: two cores) while the truths are derived
    with ThreadPoolExecutor(max_workers=1) as ex:
        builds = ex.submit(device.build_all, cases)
        prepared = with_truths(cases)
        builds.result()
    verdicts = []
    for i, p in enumerate(prepared):
        n = trials or p.case.trials or auto_trials(p.truth, alpha / max(1, 2 * len(prepared)))
        label = f"[{i + 1}/{len(prepared)}] {p.case.id}"
        cb = (lambda f, label=label: progress(f"{label} {100 * f:3.0f}%")) if progress else None
        verdicts.append(examine(run_case(device, p.case, p.truth, round_trials(n), seed, progress=cb)))
    verdicts = decide(add_agreement(verdicts), alpha)
    return results.run_json(verdicts, seed=seed, alpha=alpha, device=device.info,
                            command=command or ["python", "-m", "harness", *sys.argv[1:]],
                            targets=targets, seconds=time.perf_counter() - t0)
