"""The stages of a run, for cases of any family: targets -> cases -> truths -> kernels ->
verdicts -> the run's decisions. The session (harness/session.py) and the executors
(harness/executors.py) both go through here, and neither asks which family a case is of.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

from .case_files import resolve
from .core.device import Device
from .core.errors import CaseError
from .core.family import Prepared
from .core.verdicts import decide
from .families import family_of

DEFAULT_ALPHA = 0.01


def load(targets: list[str]) -> list[Prepared]:
    """Every target's cases (truths still to derive), each theory checked before anything
    slow, so bad input fails fast with exit code 2."""
    out: list[Prepared] = []
    seen: dict[str, str] = {}
    for target in targets:
        for case in resolve(target).cases:
            if case.id in seen:
                raise CaseError(case.field_where("id"), f"id {case.id!r} also appears in {seen[case.id]}",
                                "case ids must be unique within a run (they key the random streams)")
            seen[case.id] = case.where
            family_of(case).check(case)
            out.append(Prepared(case, None, target))
    by_id = {p.case.id: p.case for p in out}
    for c in (p.case for p in out):
        if not c.agrees_with:
            continue
        other = by_id.get(c.agrees_with)
        if other is None:
            raise CaseError(c.field_where("agrees_with"), f"no case {c.agrees_with!r} in this run",
                            "run the case it names in the same command")
        if family_of(other) is not family_of(c):
            raise CaseError(c.field_where("agrees_with"), f"{c.agrees_with!r} is not a case of the same family",
                            "a render agrees with another render, an integral with another integral")
        why = family_of(c).check_agreement(c, other)
        if why:
            raise CaseError(c.field_where("agrees_with"), why, "compare cases of one scene or integrand")
    return out


def with_truths(loaded: list[Prepared], require_checks: bool = True) -> list[Prepared]:
    """The cases with their truths (cached across runs under the harness cache directory). A
    case whose truth is unknown must be checked by an agreement (unless `require_checks` is off:
    a worker rebuilding what its host validated, or a render that checks nothing)."""
    cases = [p.case for p in loaded]
    checked = {c.agrees_with for c in cases if c.agrees_with} | {c.id for c in cases if c.agrees_with}
    out = []
    for p in loaded:
        p = replace(p, truth=family_of(p.case).truth(p.case))
        why = family_of(p.case).unchecked(p)
        if why and p.case.id not in checked and require_checks:
            raise CaseError(p.case.where, f"{why}, and no case agrees with this one: nothing would check it",
                            "add agrees_with = \"<another case of the same scene>\" (a different method, say)")
        out.append(p)
    return out


def prepare(targets: list[str]) -> list[Prepared]:
    return with_truths(load(targets))


def build_all(device: Device, cases: list) -> None:
    """Every program the cases need, built in parallel (PoCL compiles release the GIL)."""
    device.build_all([(spec, c.where) for c in cases for spec in family_of(c).kernels(c)])


def examine_case(device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float,
                 progress: Callable[[float], None] | None = None, sequential: bool = False):
    """Run and examine one prepared case in this process; its checks pend the run's Holm."""
    return family_of(p.case).examine_case(device, p, seed, trials, case_alpha, progress, sequential)


def join_units(p: Prepared, parts: list):
    """A case's run from its units' outputs (computed anywhere), in unit order."""
    return family_of(p.case).join(p, parts)


def examine_units(p: Prepared, parts: list):
    """A case's verdict from its units' outputs, in unit order."""
    return family_of(p.case).examine(p, join_units(p, parts))


def decide_all(verdicts: list, alpha: float) -> list:
    """Each case's agreement with the case it names (when that one finished), then Holm over
    every p-valued check of the run."""
    by_id = {v.run.case.id: v for v in verdicts}
    agreed = [family_of(v.run.case).agree(v, by_id[v.run.case.agrees_with])
              if v.run.case.agrees_with in by_id else v for v in verdicts]
    return decide(agreed, alpha)
