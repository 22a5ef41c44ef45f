"""Sampling routines as a family (harness/core/family.py): a user's sample/pdf in OpenCL C,
its samples counted in cells on the device, the pdf's cell masses by adaptive quadrature,
and the checks of THEORY §13."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from ..core.device import Device
from ..core.family import Prepared, Unit
from ..core.verdicts import Check, null_checks
from . import run as R
from .cases import SamplerCase, sampler_case
from .kernel import spec_for
from .results import case_json
from .truth import SamplerTruth, derive_cached
from .verdicts import SamplerVerdict, examine


class Samplers:
    name = "samplers"
    estimators = ("sampler",)
    not_sequential = "fixed-n: a sampler's χ² runs its samples whole"

    def parse(self, table: dict[str, Any], where: str, base: Path | None) -> SamplerCase:
        return sampler_case(table, where, base)

    def check(self, case: SamplerCase) -> None:
        pass                        # a case is checked as it is parsed; its source by the compiler

    def check_agreement(self, case: SamplerCase, other: SamplerCase) -> str | None:
        return "a sampler is checked against its own pdf"

    def truth(self, case: SamplerCase) -> SamplerTruth:
        return derive_cached(case)

    def unchecked(self, p: Prepared) -> str | None:
        return None                 # its pdf is its truth

    def kernels(self, case: SamplerCase):
        return [spec_for(case)]

    def units(self, p: Prepared, trials: int | None, case_alpha: float) -> list[Unit]:
        """`trials`, when given, is the run's sample count for every sampler case."""
        return R.units(p.case, trials)

    def run_unit(self, device: Device, p: Prepared, unit: Unit, seed: int) -> R.UnitCounts:
        return R.run_unit(device, p.case, p.truth, unit, seed)

    def join(self, p: Prepared, parts: list[R.UnitCounts]) -> R.SamplerRun:
        return R.join(p.case, p.truth, parts)

    def examine(self, p: Prepared, run: R.SamplerRun) -> SamplerVerdict:
        return examine(run)

    def examine_case(self, device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float,
                     progress: Callable[[float], None] | None = None, sequential: bool = False) -> SamplerVerdict:
        todo = self.units(p, trials, case_alpha)
        parts = []
        for k, u in enumerate(todo):
            parts.append(self.run_unit(device, p, u, seed))
            if progress:
                progress((k + 1) / len(todo))
        return examine(self.join(p, parts))

    def agree(self, verdict: SamplerVerdict, other: SamplerVerdict) -> SamplerVerdict:
        return verdict

    def json(self, verdict: SamplerVerdict, alpha: float, family_size: int) -> dict[str, Any]:
        return case_json(verdict, alpha, family_size)

    def null_checks(self, v: SamplerVerdict) -> list[Check]:
        # a sampler that cannot fail, with a pdf integrating to 1, has a ∫pdf p-value of 1 by
        # construction: not a p-value uniform under the null
        return [c for c in null_checks(v) if not (c.name == "pdf_integral" and v.run.stats["failed"] == 0
                                                   and c.p_value == 1.0)]

    def block_p_values(self, v: SamplerVerdict) -> list[float]:
        return []

    def calibration_group(self, case) -> str:
        return case.id


FAMILY = Samplers()
