"""A run's readable summary for the terminal (the HTML report is in reports/)."""
from __future__ import annotations

from typing import Any


def summary_text(result: dict[str, Any]) -> str:
    h, s = result["harness"], result["summary"]
    where = f"{h['device']}  PoCL {h['pocl']}" if h.get("pocl") else f"{h['device']}"
    lines = [f"mc-harness {h['version']}  seed {h['seed'] if h['seed'] is not None else '—'}  α {h['alpha']:g} "
             f"(Holm over {h['family_size']} checks)  {where}"]
    for c in sorted(result["cases"], key=lambda c: c["verdict"] != "fail"):
        mark = "✔ pass" if c["verdict"] == "pass" else "✘ FAIL"
        if c.get("family") == "transport":
            lines.append(f"{mark}  {c['id']:30s} {c['method']:9s} {c['scene']:18s} mean "
                         + "/".join(_g(x, 5) for x in c["image_mean"])
                         + (" (truth " + "/".join(_g(x, 5) for x in c["truth_mean"]) + ")" if c["truth_mean"] else "")
                         + "".join(f", vs {t['against']}: {t['blocks']} blocks, worst |z| {_g(t['max_abs_z'], 3)}, "
                                   f"detects {_pct(t['detectable_relative_bias'])} bias" for t in c["tests"])
                         + f", {_g(c['paths_per_second'] / 1e6, 3)} M paths/s")
            lines += [f"          {r}" for r in c["reasons"]]
            continue
        det = c["detectable_relative_bias"]
        lines.append(f"{mark}  {c['id']:30s} {c['estimator']:16s} mean {_g(c['mean'])} ± {_g(c['std_error'], 2)} "
                     f"(truth {_g(c['expected_mean'])}), var {_g(c['variance'], 4)} (theory {_g(c['expected_variance'], 4)}), "
                     f"detects {_pct(det)} bias"
                     + (f", {_g(c['trials_per_second'] / 1e6, 3)} M trials/s" if c.get('trials_per_second') is not None
                        else f", {c['trials']} values")
                     + (f"; sequential: {sq['trials']} trials (fixed-n {sq['fixed_trials']}), {sq['stop_text']}"
                        if (sq := c.get("sequential") or {}).get("on") else ""))
        for r in c["reasons"]:
            lines.append(f"          {r}")
    seq = [c["sequential"] for c in result["cases"] if (c.get("sequential") or {}).get("on")]
    if seq:
        used, fixed = sum(q["trials"] for q in seq), sum(q["fixed_trials"] for q in seq)
        lines.append(f"sequential: {len(seq)} cases used {used} trials where fixed-n runs take {fixed} "
                     f"({100 * (used / fixed - 1):+.0f} %)")
    lines.append(f"{s['passed']} passed, {s['failed']} failed of {s['cases']} cases in {h['seconds']:.1f} s")
    return "\n".join(lines)


def _g(x: Any, digits: int = 7) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return "∞" if x == "inf" else x
    return f"{x:.{digits}g}"


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.2g} %"
