"""Case files: TOML files of `[[case]]` tables, each parsed by the family its `estimator`
names. Built-in suites live in harness/suites/ in the same format users write.

One validation function per entry point (`load`); every message names the file, the case,
the field and the fix.
"""
from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .core.errors import CaseError
from .families import FAMILIES, family_named

SUITES_DIR = Path(__file__).parent / "suites"


@dataclass(frozen=True)
class Suite:
    name: str
    path: Path
    cases: tuple[Any, ...] = field(default_factory=tuple)
    description: str = ""

    @property
    def label(self) -> str:
        """The file label of its cases' messages (`where`), and the target reports group by."""
        return self.path.name if self.path.parent == SUITES_DIR else str(self.path)


def builtin_suites() -> dict[str, Path]:
    return {p.stem.replace("_", "-"): p for p in sorted(SUITES_DIR.glob("*.toml"))}


def resolve(target: str) -> Suite:
    """A built-in suite name or a case file path."""
    suites = builtin_suites()
    if target in suites:
        return load(suites[target], name=target)
    path = Path(target)
    if not path.exists():
        hint = difflib.get_close_matches(target, suites, n=1)
        fix = f"did you mean the suite '{hint[0]}'?" if hint else f"built-in suites: {', '.join(suites)}"
        raise CaseError(target, "no such suite or case file", fix)
    return load(path)


def load(path: Path, name: str | None = None) -> Suite:
    label = Suite("", path).label
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise CaseError(label, f"not valid TOML ({e})", "fix the syntax at the line named") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CaseError(label, f"cannot be read ({e})") from None
    unknown = set(data) - {"case", "description", "trials"}
    if unknown:
        raise CaseError(label, f"unknown top-level key {sorted(unknown)[0]!r}",
                        "a case file holds [[case]] tables and optionally 'description' and 'trials'")
    tables = data.get("case")
    if not isinstance(tables, list) or not tables:
        raise CaseError(label, "no [[case]] tables", "add at least one [[case]] table")
    default_trials = data.get("trials")
    cases: list[Any] = []
    seen: set[str] = set()
    for i, table in enumerate(tables):
        if not isinstance(table, dict):
            raise CaseError(f"{label}: case #{i + 1}", "is not a table", "write it as [[case]]")
        if default_trials is not None and "trials" not in table:
            table = {**table, "trials": default_trials}
        case = parse_table(table, label, i, path.parent)
        if case.id in seen:
            raise CaseError(case.field_where("id"), f"duplicate id {case.id!r}", "give every case its own id")
        seen.add(case.id)
        cases.append(case)
    return Suite(name or path.stem, path, tuple(cases), str(data.get("description", "")))


def parse_table(t: dict[str, Any], label: str, index: int, base: Path | None = None) -> Any:
    """One [[case]] table, by the family of its estimator."""
    cid = t.get("id")
    if not isinstance(cid, str) or not cid.strip():
        raise CaseError(f"{label}: case #{index + 1}, field 'id'", f"missing or not a string: {cid!r}",
                        "give each case an id = \"...\"")
    where = f"{label}: case {cid!r}"
    est = t.get("estimator")
    fam = family_named(est)
    if fam is None:
        names = [e for f in FAMILIES for e in f.estimators]
        hint = difflib.get_close_matches(str(est), names, n=1)
        raise CaseError(f"{where}, field 'estimator'", f"unknown estimator {est!r}",
                        f"did you mean {hint[0]!r}?" if hint else f"use one of {', '.join(names)}")
    return fam.parse(t, where, base)
