"""The interface every estimator family implements (integrals and walks, transport, ...).

The pipeline, the executors, the results and the calibration hold a `Family` and call it;
none of them asks which family it holds. A family is a room (harness/estimators/,
harness/transport/) with one `family.py` that implements this protocol; harness/families.py
lists them. Adding a family touches its room and one line of that list.

A case's work is cut into *units* (a family's chunk ranges, or one unit for the whole
case); a unit's output is a function of (seed, case, unit) alone, so units computed in any
process, joined in order, give the bits an in-process run gives.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

from .device import Device, KernelSpec
from .verdicts import Check


@dataclass(frozen=True)
class Prepared:
    """A case with its truth, and the target (suite name or case file) it came from."""
    case: Any
    truth: Any
    target: str = ""


Unit = tuple[int, int]      # (first, count) in the family's own units; (0, 0): the whole case


@runtime_checkable
class Family(Protocol):
    name: str                           # as the JSON's "family" and the report name it
    estimators: tuple[str, ...]         # the `estimator` values of its case tables
    not_sequential: str | None          # why `run --sequential` does not apply, or None if it does

    def parse(self, table: dict[str, Any], where: str, base: Path | None) -> Any:
        """A validated, immutable case from one [[case]] table; CaseError names file and field."""

    def check(self, case: Any) -> None:
        """Refuse, before anything slow, a case the theory says cannot work."""

    def check_agreement(self, case: Any, other: Any) -> str | None:
        """Why `case` cannot agree with `other` (a case of the same family), or None."""

    def truth(self, case: Any) -> Any:
        """What the case's estimates must agree with (cached across runs)."""

    def unchecked(self, p: Prepared) -> str | None:
        """Why nothing but an agreement could check this case (its truth is unknown), or None."""

    def kernels(self, case: Any) -> Sequence[KernelSpec]:
        """The programs the case runs, to build before anything runs."""

    def units(self, p: Prepared, trials: int | None, case_alpha: float) -> list[Unit]:
        """The case's work in pieces of about a tenth of a second, from the case alone."""

    def run_unit(self, device: Device, p: Prepared, unit: Unit, seed: int) -> Any:
        """One unit's output (picklable: it may come back from a worker process)."""

    def join(self, p: Prepared, parts: list[Any]) -> Any:
        """The case's run from its units' outputs, in unit order."""

    def examine_case(self, device: Device, p: Prepared, seed: int, trials: int | None, case_alpha: float,
                     progress: Callable[[float], None] | None = None, sequential: bool = False) -> Any:
        """Run and examine the case in this process (checks still pending Holm)."""

    def examine(self, p: Prepared, run: Any) -> Any:
        """A run's checks, p-valued ones pending the run's Holm procedure."""

    def agree(self, verdict: Any, other: Any) -> Any:
        """The verdict with its agreement checks against another case's verdict added."""

    def json(self, verdict: Any, alpha: float, family_size: int) -> dict[str, Any]:
        """The case's entry in the run's JSON (the report reads only that)."""

    def null_checks(self, verdict: Any) -> list[Check]:
        """The verdict's p-valued checks whose raw p-values are uniform when the case is right:
        what calibration counts as false alarms and compares with the uniform distribution."""

    def block_p_values(self, verdict: Any) -> list[float]:
        """Raw per-block p-values against a truth (image families); [] for the others."""

    def calibration_group(self, case: Any) -> str:
        """What calibration pools a case's false alarms under: cases that share a weakness (a
        transport case's scene), else the case itself."""
