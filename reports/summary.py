"""A run's readable summary for the terminal (the HTML report is in reports/)."""
from __future__ import annotations

from typing import Any

from .views import view_of


def summary_text(result: dict[str, Any]) -> str:
    h, s = result["harness"], result["summary"]
    where = f"{h['device']}  PoCL {h['pocl']}" if h.get("pocl") else f"{h['device']}"
    lines = [f"mc-harness {h['version']}  seed {h['seed'] if h['seed'] is not None else '—'}  α {h['alpha']:g} "
             f"(Holm over {h['family_size']} checks)  {where}"]
    for c in sorted(result["cases"], key=lambda c: c["verdict"] != "fail"):
        mark = "✔ pass" if c["verdict"] == "pass" else "✘ FAIL"
        view = view_of(c)
        lines.append(f"{mark}  {view.line(c)}")
        lines += [f"          {r}" for r in c["reasons"]]
        if w := view.where(c):
            lines.append(f"          {w}")
    seq = [c["sequential"] for c in result["cases"] if (c.get("sequential") or {}).get("on")]
    if seq:
        used, fixed = sum(q["trials"] for q in seq), sum(q["fixed_trials"] for q in seq)
        lines.append(f"sequential: {len(seq)} cases used {used} trials where fixed-n runs take {fixed} "
                     f"({100 * (used / fixed - 1):+.0f} %)")
    lines.append(f"{s['passed']} passed, {s['failed']} failed of {s['cases']} cases in {h['seconds']:.1f} s")
    return "\n".join(lines)
