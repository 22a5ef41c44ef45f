"""The versioned JSON result of a run, written atomically. Reports read only this.

Each case's entry is written by its family (estimators/results.py, transport/results.py);
this module adds the run around them.
"""
from __future__ import annotations

from typing import Any

from . import __version__
from .core.verdicts import LostCase, family_size
from .families import family_of

SCHEMA = 1


def run_json(verdicts: list, *, seed: int | None, alpha: float, device: dict[str, str], command: list[str],
             targets: list[str], case_targets: dict[str, str], seconds: float,
             sequential: bool = False) -> dict[str, Any]:
    """`case_targets`: each case id's target (suite name or case file): CI reports group by it."""
    m = family_size(verdicts)
    cases = []
    for v in verdicts:
        fam = family_of(v.run.case)
        c = v.json() if isinstance(v, LostCase) else fam.json(v, alpha, m)
        c.setdefault("sequential", {"on": False, "reason": fam.not_sequential}
                     if sequential and fam.not_sequential else {"on": False})
        c.setdefault("target", case_targets[v.run.case.id])
        cases.append(c)
    return {
        "schema": SCHEMA,
        "harness": {"version": __version__, "seed": seed, "alpha": alpha, "family_size": m,
                    "device": device.get("device"), "pocl": device.get("pocl"), "opencl": device,
                    "command": command, "targets": targets, "seconds": seconds,
                    "sequential": sequential},
        "summary": {"cases": len(cases), "passed": sum(c["verdict"] == "pass" for c in cases),
                    "failed": sum(c["verdict"] == "fail" for c in cases)},
        "cases": cases,
    }
