"""One run of the harness: targets -> cases -> truth -> kernels -> moments -> verdicts -> JSON.

The CLI and the tests both come through `run`, so built-in suites and user files take
exactly the same path.
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Callable

from .estimators.cases import Case, resolve
from .core.errors import CaseError, HarnessError
from .core.device import CACHE_DIR, Device
from .estimators.kernel import spec_for
from .estimators.run import DEFAULT_SEED, case_trials, run_case
from .estimators.truth import Truth, check_theory, derive_cached
from .core.verdicts import Check, add_agreement, decide, examine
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
            if not is_transport(case):
                check_theory(case)
            out.append(case)
    by_id = {c.id: c for c in out}
    for c in out:
        if c.agrees_with and c.agrees_with not in seen:
            raise CaseError(c.field_where("agrees_with"), f"no case {c.agrees_with!r} in this run",
                            "run the case it names in the same command")
        other = by_id.get(c.agrees_with)
        if other is not None and is_transport(c) != is_transport(other):
            raise CaseError(c.field_where("agrees_with"), f"{c.agrees_with!r} is not a case of the same family",
                            "a render agrees with another render, an integral with another integral")
        if other is not None and is_transport(c) and (
                c.scene.text_hash != other.scene.text_hash or c.scene.camera != other.scene.camera):
            raise CaseError(c.field_where("agrees_with"), f"{c.agrees_with!r} renders another scene "
                            f"({other.scene.name!r}, not {c.scene.name!r})", "compare renders of one scene")
    return out


def is_transport(case) -> bool:
    return case.estimator == "transport"


def with_truths(cases: list[Case]) -> list[Prepared]:
    """Cases with their truths (cached across runs under the harness cache directory); a
    transport case's is its per-pixel image truth, or None where it is checked by agreement."""
    out = []
    for c in cases:
        if is_transport(c):
            from .transport.run import case_truth
            out.append(Prepared(c, case_truth(c)))
        else:
            out.append(Prepared(c, derive_cached(c, CACHE_DIR)))
    checked = {c.agrees_with for c in cases if c.agrees_with} | {c.id for c in cases if c.agrees_with}
    for p in out:
        if is_transport(p.case) and p.truth.image is None and p.case.id not in checked:
            raise CaseError(p.case.where, f"scene {p.case.scene.name!r} has no truth the harness can derive"
                            + (f" at max_depth {p.case.max_depth}" if p.case.max_depth >= 0 else "") + ", and "
                            "no case agrees with this one: nothing would check it",
                            "add agrees_with = \"<another case of the same scene>\" (a different method, say)")
    return out


def examine_case(device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float, progress=None,
                 sequential: bool = False):
    """Run and examine one prepared case of any family. An integral or walk runs `trials`, its
    own, or enough for auto_trials at case_alpha (its share of the run's α); a render runs
    its case's spp. With `sequential`, an integral or walk runs in growing batches until its
    always-valid bias test decides, within BUDGET_FACTOR × that count (harness/sequential.py)."""
    if is_transport(p.case):
        from .transport.run import run_transport_case
        from .transport.verdicts import examine_transport
        return examine_transport(run_transport_case(device, p.case, seed, progress=progress, truth=p.truth))
    n = case_trials(p.case, p.truth, trials, case_alpha)
    if sequential:
        from . import sequential as seq
        why = seq.why_not(p.case, p.truth)
        if why is None:
            r, s = seq.run_sequential(device, p.case, p.truth, seed, n, case_alpha, progress=progress)
            return seq.apply(examine(r), s)
        return replace(examine(run_case(device, p.case, p.truth, n, seed, progress=progress)), sequential=seq.off(why))
    return examine(run_case(device, p.case, p.truth, n, seed, progress=progress))


def build_all(device: Device, cases: list) -> None:
    """Every program the cases need, built in parallel (PoCL compiles release the GIL)."""
    from .transport.kernel import kernel_spec
    device.build_all([(spec_for(c), c.where) for c in cases if not is_transport(c)])
    specs = {kernel_spec(c.scene, c.spec): c.where for c in cases if is_transport(c)}
    with ThreadPoolExecutor(max_workers=2) as ex:
        for f in [ex.submit(device.build, s, w) for s, w in specs.items()]:
            f.result()


def decide_all(verdicts: list, alpha: float) -> list:
    """Agreement checks of every family, then Holm over every p-valued check of the run."""
    from .transport.verdicts import add_transport_agreement
    return decide(add_transport_agreement(add_agreement(verdicts)), alpha)


def prepare(targets: list[str]) -> list[Prepared]:
    return with_truths(load(targets))


def run(targets: list[str], *, trials: int | None = None, seed: int = DEFAULT_SEED, alpha: float = DEFAULT_ALPHA,
        device: Device | None = None, progress: Callable[[str], None] | None = None,
        command: list[str] | None = None, executor=None,
        sequential: bool = False) -> dict[str, Any]:
    """`executor` (harness.executors: InProcess, LocalPool, DaskPool) says where the cases run;
    by default in this process, one after the other. Any executor gives the same numbers.
    `sequential` (in-process only) stops each integral and walk case once its decision is clear."""
    from .executors import InProcess, LostCase
    if executor is None or isinstance(executor, InProcess):
        executor = InProcess(sequential)
    elif sequential:
        raise HarnessError("--sequential runs in this process: its batches depend on what the earlier ones "
                           "showed; drop --workers / --scheduler / --case-timeout, or --sequential")
    t0 = time.perf_counter()
    cases = load(targets)
    device = device or Device()
    # builds (PoCL threads, two at a time: two cores) while the truths are derived; with workers,
    # this fills the disk caches (builds, truths) they load from
    with ThreadPoolExecutor(max_workers=1) as ex:
        builds = ex.submit(build_all, device, cases)
        prepared = with_truths(cases)
        builds.result()
    with executor:
        verdicts = executor.verdicts(device, prepared, targets, seed, trials, alpha / max(1, 2 * len(prepared)),
                                     progress)
    # a case that did not finish fails; the cases that agree with it are not compared with it
    gone = {v.case.id: v for v in verdicts if isinstance(v, LostCase)}
    kept = decide_all([v for v in verdicts if not isinstance(v, LostCase)], alpha)
    kept = [replace(v, checks=v.checks + (Check("agreement", "fail", None, f"not compared: {v.run.case.agrees_with!r} "
                                                 f"did not finish ({gone[v.run.case.agrees_with].reason})"),))
            if v.run.case.agrees_with in gone else v for v in kept]
    it = iter(kept)
    verdicts = [v if isinstance(v, LostCase) else next(it) for v in verdicts]
    info = dict(device.info)
    if not isinstance(executor, InProcess):
        info["executor"] = getattr(executor, "name", type(executor).__name__)
    return results.run_json(verdicts, seed=seed, alpha=alpha, device=info,
                            command=command or ["python", "-m", "harness", *sys.argv[1:]],
                            targets=targets, seconds=time.perf_counter() - t0, sequential=sequential)
