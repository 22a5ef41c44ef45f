"""A short Markdown summary of a run for GitHub Actions' job summary ($GITHUB_STEP_SUMMARY).
Reads only the result dict `run --json` writes.

GitHub refuses a step's summary above 1 MiB (and shows nothing of it), so the summary is kept
under LIMIT bytes together with whatever the step already wrote: the table of failed cases
is cut, with a note saying how many rows were left out.
"""
from __future__ import annotations

import os
import shlex
from pathlib import Path
from typing import Any

from .views import view_of

LIMIT = 1024 * 1024 - 16 * 1024    # GitHub's cap is 1 MiB per step; keep a margin
REASON_CHARS = 300


def _cell(s: Any, limit: int = REASON_CHARS) -> str:
    s = " ".join(str(s).split()).replace("|", "\\|").replace("<", "&lt;")
    return s if len(s) <= limit else s[:limit - 1] + "…"


def markdown(result: dict[str, Any], limit: int = LIMIT) -> str:
    h, s = result["harness"], result["summary"]
    ok = not s["failed"]
    head = [f"### {'✔' if ok else '✘'} mc-harness: "
            + (f"all {s['cases']} cases passed" if ok else f"{s['failed']} of {s['cases']} cases failed"),
            "",
            f"{s['passed']} passed, {s['failed']} failed · seed {h.get('seed') if h.get('seed') is not None else '—'}"
            f" · α = {h['alpha']:g} family-wise (Holm over {h.get('family_size')} checks)"
            f" · {float(h.get('seconds') or 0):.1f} s · {h.get('device')}", ""]
    tail = ["", "Reproduce:", "", "```sh", shlex.join(h.get("command") or []), "```", ""]
    rows: list[str] = []
    failed = [c for c in result["cases"] if c["verdict"] == "fail"]
    if failed:
        rows = ["| case | target | failed check | reason |", "|---|---|---|---|"]
    body = "\n".join(head + rows)
    end = "\n".join(tail)
    used = len(body.encode()) + len(end.encode()) + 200
    kept = 0
    lines = []
    for c in failed:
        check = next((k["name"] for k in c.get("checks", []) if k.get("outcome") == "fail"), "expect")
        reasons = c.get("reasons") or ["failed"]
        where = view_of(c).where(c)
        line = (f"| `{_cell(c['id'], 100)}` | {_cell(c.get('target', ''), 100)} | {check} | {_cell(reasons[0])}"
                + (f" (+{len(reasons) - 1} more)" if len(reasons) > 1 else "")
                + (f"; {_cell(where)}" if where else "") + " |")
        n = len(line.encode()) + 1
        if used + n > limit:
            break
        lines.append(line)
        used += n
        kept += 1
    note = [f"", f"… {len(failed) - kept} more failed cases left out to stay under GitHub's 1 MiB summary limit; "
            "see the JUnit file or the JSON/HTML report."] if kept < len(failed) else []
    return "\n".join([body, *lines, *note]) + "\n" + end


def append(result: dict[str, Any], path: str | os.PathLike | None = None) -> Path | None:
    """Append to $GITHUB_STEP_SUMMARY (or `path`); None when there is nowhere to write."""
    target = path or os.environ.get("GITHUB_STEP_SUMMARY")
    if not target:
        return None
    p = Path(target)
    existing = p.stat().st_size if p.exists() else 0
    text = markdown(result, limit=max(4096, LIMIT - existing))
    with open(p, "a", encoding="utf-8") as f:
        f.write(text)
    return p
