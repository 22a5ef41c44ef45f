"""What changed between two saved runs: cases that flipped, variances and speeds that moved, and
samplers whose checks' p-values fell or whose detectable density error moved. For regressions
in CI: a case that flipped from pass to fail makes the exit code 1."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.core.errors import HarnessError
from harness.core.jsonio import read_number as _f

from .views import view_of

SPEED_THRESHOLD = 0.10    # timings of one run wander by a few per cent; report larger moves


class ResultError(HarnessError):
    """A file that is not a readable mc-harness result (exit code 2)."""


def load_result(path: Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ResultError(f"{path}: cannot be read ({e.strerror if isinstance(e, OSError) else e})") from None
    except json.JSONDecodeError as e:
        raise ResultError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("cases"), list) or "harness" not in data:
        raise ResultError(f"{path}: not an mc-harness result (no 'harness' and 'cases'); write one with run --json")
    for i, c in enumerate(data["cases"]):
        if not isinstance(c, dict) or "id" not in c or "verdict" not in c:
            raise ResultError(f"{path}: case #{i + 1} has no 'id' or 'verdict'")
    return data


@dataclass(frozen=True)
class Flip:
    id: str
    before: str
    after: str
    reason: str            # the first failed check's reason, for a flip to fail


@dataclass(frozen=True)
class Shift:
    id: str
    before: float
    after: float
    significant: bool = True
    unit: str = "trials"           # of a speed: what it counts per second

    @property
    def ratio(self) -> float:
        return self.after / self.before if self.before else math.inf


@dataclass
class Comparison:
    a: str
    b: str
    common: int = 0
    to_fail: list[Flip] = field(default_factory=list)
    to_pass: list[Flip] = field(default_factory=list)
    added: list[tuple[str, str]] = field(default_factory=list)     # (id, verdict)
    removed: list[str] = field(default_factory=list)
    variance: list[Shift] = field(default_factory=list)
    speed: list[Shift] = field(default_factory=list)
    drift: list[str] = field(default_factory=list)      # a family's own lines (a sampler's p-values, power)
    notes: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return 1 if self.to_fail else 0

    def text(self) -> str:
        lines = [f"mc-harness compare {self.a} → {self.b}: {self.common} cases in both; "
                 f"{len(self.to_fail)} flipped to fail, {len(self.to_pass)} to pass"]
        lines += [f"✘ pass → fail  {f.id}: {f.reason}" for f in self.to_fail]
        lines += [f"✔ fail → pass  {f.id}" for f in self.to_pass]
        lines += [f"+ new          {i} ({'✔ pass' if v == 'pass' else '✘ fail'})" for i, v in self.added]
        lines += [f"- gone         {i}" for i in self.removed]
        for s in self.variance:
            lines.append(f"~ variance     {s.id}: {s.before:.6g} → {s.after:.6g} (×{s.ratio:.3g}"
                         f"{', 99 % intervals disjoint' if s.significant else ''})")
        for s in self.speed:
            lines.append(f"~ speed        {s.id}: {s.before / 1e6:.4g} → {s.after / 1e6:.4g} M {s.unit}/s (×{s.ratio:.3g})")
        lines += self.drift
        lines += [f"note: {n}" for n in self.notes]
        if not (self.to_fail or self.to_pass or self.added or self.removed or self.variance or self.speed
                or self.drift):
            lines.append("no case flipped; no variance moved beyond its interval; no speed changed by "
                         f"more than {SPEED_THRESHOLD:.0%}")
        return "\n".join(lines)


def compare(a: dict[str, Any], b: dict[str, Any], a_name: str = "A", b_name: str = "B") -> Comparison:
    out = Comparison(a_name, b_name)
    ca = {c["id"]: c for c in a["cases"]}
    cb = {c["id"]: c for c in b["cases"]}
    out.added = [(i, c["verdict"]) for i, c in cb.items() if i not in ca]
    out.removed = [i for i in ca if i not in cb]
    for i, x in ca.items():
        y = cb.get(i)
        if y is None:
            continue
        out.common += 1
        if x["verdict"] == "pass" and y["verdict"] == "fail":
            out.to_fail.append(Flip(i, "pass", "fail", (y.get("reasons") or [""])[0]))
        elif x["verdict"] == "fail" and y["verdict"] == "pass":
            out.to_pass.append(Flip(i, "fail", "pass", ""))
        va, vb = _f(x.get("variance")), _f(y.get("variance"))
        ia, ib = x.get("variance_interval") or [None, None], y.get("variance_interval") or [None, None]
        lo_a, hi_a, lo_b, hi_b = (_f(v) for v in (*ia, *ib))
        if all(math.isfinite(v) for v in (va, vb, lo_a, hi_a, lo_b, hi_b)) and (hi_a < lo_b or hi_b < lo_a):
            out.variance.append(Shift(i, va, vb))
        view = view_of(y)
        rate, unit = view.speed
        sa, sb = _f(x.get(rate)), _f(y.get(rate))
        if math.isfinite(sa) and math.isfinite(sb) and sa > 0 and abs(sb / sa - 1) > SPEED_THRESHOLD:
            out.speed.append(Shift(i, sa, sb, unit=unit))
        if view_of(x) is view:
            out.drift += view.drift(x, y)
    ha, hb = a.get("harness", {}), b.get("harness", {})
    for key, what in (("seed", "seeds"), ("device", "devices"), ("pocl", "PoCL versions"), ("version", "mc-harness versions")):
        if ha.get(key) != hb.get(key):
            out.notes.append(f"{what} differ ({ha.get(key)} vs {hb.get(key)})")
    trials_differ = [i for i in ca if i in cb and ca[i].get("trials") != cb[i].get("trials")]
    if trials_differ:
        out.notes.append(f"trial counts differ for {len(trials_differ)} cases (e.g. {trials_differ[0]}): "
                         "intervals, and so flips, are not like for like")
    return out
