"""Integrals and random walks as a family (harness/core/family.py): cases of ESTIMATORS,
truths by quadrature and Nyström, trials in chunks of CHUNK, moments, and their checks."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from ..core.device import CACHE_DIR, CHUNK, Device
from ..core.family import Prepared, Unit
from ..core.verdicts import Check, null_checks
from . import sequential as seq
from .cases import ESTIMATORS, Case, parse_case
from .kernel import spec_for
from .records import ChunkRecords, case_run
from .results import case_json
from .run import LOCAL_SIZE, case_trials, chunk_records, run_case
from .truth import Truth, check_theory, derive_cached
from .verdicts import CaseVerdict, agree, examine

BATCH_DRAWS = 1 << 27            # random draws per unit: ~0.1 s of one machine's cores


def batch_chunks(case: Case, truth: Truth, n_chunks: int) -> int:
    """Chunks per unit: about BATCH_DRAWS draws, whole work-groups; from the case alone, never
    from the number of workers."""
    steps = truth.mean_steps or 0
    draws = case.draws_per_trial * (1 + (steps if math.isfinite(steps) else 0))
    per = max(LOCAL_SIZE, int(BATCH_DRAWS // (CHUNK * max(1, draws))) // LOCAL_SIZE * LOCAL_SIZE)
    return min(per, n_chunks)


class Estimators:
    name = "estimators"
    estimators = ESTIMATORS
    not_sequential = None

    def parse(self, table: dict[str, Any], where: str, base: Path | None) -> Case:
        return parse_case(table, where, base)

    def check(self, case: Case) -> None:
        check_theory(case)

    def check_agreement(self, case: Case, other: Case) -> str | None:
        return None

    def truth(self, case: Case) -> Truth:
        return derive_cached(case, CACHE_DIR)

    def unchecked(self, p: Prepared) -> str | None:
        return None                 # every case has a mean to be checked against

    def kernels(self, case: Case):
        return [spec_for(case)]

    def units(self, p: Prepared, trials: int | None, case_alpha: float) -> list[Unit]:
        n = case_trials(p.case, p.truth, trials, case_alpha) // CHUNK
        b = batch_chunks(p.case, p.truth, n)
        return [(f, min(b, n - f)) for f in range(0, n, b)]

    def run_unit(self, device: Device, p: Prepared, unit: Unit, seed: int) -> ChunkRecords:
        return chunk_records(device, p.case, p.truth, unit[0], unit[1], seed)

    def join(self, p: Prepared, parts: list[ChunkRecords]):
        return case_run(p.case, p.truth, ChunkRecords.join(parts))

    def examine(self, p: Prepared, run) -> CaseVerdict:
        return examine(run)

    def examine_case(self, device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float,
                     progress: Callable[[float], None] | None = None, sequential: bool = False) -> CaseVerdict:
        """`trials`, the case's own, or enough for auto_trials at case_alpha (its share of the run's
        α); with `sequential`, growing batches until the always-valid bias test decides, within
        BUDGET_FACTOR × that count (estimators/sequential.py)."""
        n = case_trials(p.case, p.truth, trials, case_alpha)
        if sequential:
            why = seq.why_not(p.case, p.truth)
            if why is None:
                r, s = seq.run_sequential(device, p.case, p.truth, seed, n, case_alpha, progress=progress)
                return seq.apply(examine(r), s)
            return replace(examine(run_case(device, p.case, p.truth, n, seed, progress=progress)),
                           sequential=seq.off(why))
        return examine(run_case(device, p.case, p.truth, n, seed, progress=progress))

    def agree(self, verdict: CaseVerdict, other: CaseVerdict) -> CaseVerdict:
        return agree(verdict, other)

    def json(self, verdict: CaseVerdict, alpha: float, family_size: int) -> dict[str, Any]:
        return case_json(verdict, alpha, family_size)

    def null_checks(self, v: CaseVerdict) -> list[Check]:
        # a zero-variance case's bias and solution p-values are 1 by construction (bias below resolution)
        return [c for c in null_checks(v) if not (v.run.truth.variance == 0 and c.name in ("bias", "solution"))]

    def block_p_values(self, v: CaseVerdict) -> list[float]:
        return []

    def calibration_group(self, case) -> str:
        return case.id


FAMILY = Estimators()
