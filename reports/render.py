"""JSON result -> one self-contained HTML file (no network, no JavaScript needed).

Reads only the JSON, so a saved result can be re-rendered later."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import jinja2

TEMPLATES = Path(__file__).parent / "templates"


def _fmt(x: Any, digits: int = 6) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return "∞" if x == "inf" else x
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return f"{x:,}".replace(",", " ")
    return f"{x:.{digits}g}"


def _pct(x: Any) -> str:
    return "—" if x is None or isinstance(x, str) else f"{100 * x:.2g} %"


def render(result: dict[str, Any]) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["g"] = _fmt
    env.filters["pct"] = _pct
    cases = sorted(result["cases"], key=lambda c: c["verdict"] != "fail")
    css = (TEMPLATES / "report.css").read_text(encoding="utf-8")
    return env.get_template("report.html.j2").render(r=result, h=result["harness"], s=result["summary"],
                                                     cases=cases, css=css)
