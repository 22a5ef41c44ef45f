"""Light transport as a family (harness/core/family.py): scenes rendered by a specialised
kernel, per-pixel truths, and block tests against a truth or another render."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from ..core.device import Device
from ..core.family import Prepared, Unit
from ..core.verdicts import Check, null_checks
from .cases import TransportCase, transport_case
from .source import kernel_spec
from .results import case_json
from .launch import join_parts, render_part, render_units
from .run import TransportRun, TransportTruth, case_pictures, case_truth, has_pictures, run_transport_case
from .sequential import run_sequential, why_not
from .verdicts import TransportVerdict, agree, examine_transport


PICTURES = 1 << 30              # the unit of a bdpt case's strategy pictures: after every range


class Transport:
    name = "transport"
    estimators = ("transport",)
    not_sequential = None                   # renders with a truth stop by alpha-spending (sequential.py)

    def parse(self, table: dict[str, Any], where: str, base: Path | None) -> TransportCase:
        return transport_case(table, where, base)

    def check(self, case: TransportCase) -> None:
        pass                        # a scene is checked as it is parsed

    def check_agreement(self, case: TransportCase, other: TransportCase) -> str | None:
        if case.scene.text_hash != other.scene.text_hash or case.scene.camera != other.scene.camera:
            return f"{other.id!r} renders another scene ({other.scene.name!r}, not {case.scene.name!r})"
        return None

    def truth(self, case: TransportCase) -> TransportTruth:
        return case_truth(case)

    def unchecked(self, p: Prepared) -> str | None:
        if p.truth.image is not None:
            return None
        depth = f" at max_depth {p.case.max_depth}" if p.case.max_depth >= 0 else ""
        return f"scene {p.case.scene.name!r} has no truth the harness can derive{depth}"

    def kernels(self, case: TransportCase):
        return [kernel_spec(case.scene, case.spec)]

    def units(self, p: Prepared, trials: int | None, case_alpha: float) -> list[Unit]:
        """Ranges of pixels (of batches, for a splatting method) at the case's spp, whatever
        `trials` says; a bdpt case's strategy pictures last."""
        c = p.case
        return render_units(c.scene, c.spec, c.spp) + ([(PICTURES, 0)] if has_pictures(c) else [])

    def run_unit(self, device: Device, p: Prepared, unit: Unit, seed: int):
        c = p.case
        if unit[0] == PICTURES:
            return case_pictures(device, c, seed)
        return render_part(device, c.scene, c.spec, c.spp, seed, c.key, unit, c.where)

    def join(self, p: Prepared, parts: list) -> TransportRun:
        c = p.case
        pictures = has_pictures(c)
        sums = join_parts(c.scene, c.spec, c.spp, parts[:-1] if pictures else parts)
        return TransportRun(c, sums, sums.moments(), p.truth, parts[-1] if pictures else None)

    def examine(self, p: Prepared, run: TransportRun) -> TransportVerdict:
        return examine_transport(run)

    def examine_case(self, device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float,
                     progress: Callable[[float], None] | None = None, sequential: bool = False) -> TransportVerdict:
        """The case's spp, whatever `trials` says; with `sequential`, in looks that stop once the
        block and image tests decide (sequential.py)."""
        if sequential:
            why = why_not(p.case, p.truth)
            if why is None:
                return run_sequential(device, p.case, p.truth, seed, case_alpha, progress)
        v = examine_transport(run_transport_case(device, p.case, seed, progress=progress, truth=p.truth))
        return replace(v, sequential={"on": False, "reason": why}) if sequential else v

    def agree(self, verdict: TransportVerdict, other: TransportVerdict) -> TransportVerdict:
        return agree(verdict, other)

    def json(self, verdict: TransportVerdict, alpha: float, family_size: int) -> dict[str, Any]:
        return case_json(verdict, alpha, family_size)

    def null_checks(self, v: TransportVerdict) -> list[Check]:
        return null_checks(v)

    def calibration_group(self, case: TransportCase) -> str:
        return f"scene {case.scene.name}"       # its cases share the scene's tails

    def block_p_values(self, v: TransportVerdict) -> list[float]:
        # raw block p-values against the truth (black blocks equal their truth exactly)
        return [float(x) for t in v.tests if t.against == "truth" for x in t.p[t.block_se > 0]]


FAMILY = Transport()
