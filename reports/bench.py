"""The benchmark JSON (harness/bench/) -> a self-contained HTML page."""
from __future__ import annotations

from typing import Any

import jinja2

from . import plots
from .render import TEMPLATES, _fmt


def _rate(x: Any) -> str:
    """Throughput as a person reads it: 163 M/s, 12.5 k/s."""
    if x is None:
        return "—"
    for unit, s in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if x >= s:
            return f"{x / s:.3g} {unit}/s"
    return f"{x:.3g} /s"


def _ratio(x: Any) -> str:
    """Ratios to two decimals, so 1.00× and 0.95× read as measured, not rounded to 1×."""
    return "—" if x is None else f"{x:.2f}×"


def _us(pps: Any) -> str:
    """A rate as the time one path costs, in µs."""
    return "—" if not pps else f"{1e6 / pps:.3g}"


def render_bench(b: dict[str, Any]) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["g"] = _fmt
    env.filters["rate"] = _rate
    env.filters["ratio"] = _ratio
    env.filters["us"] = _us
    table: dict[str, dict[str, Any]] = {}
    for r in b["results"]:
        table.setdefault(r["workload"], {})[r["implementation"]] = r
    sc = b.get("scaling") or {}
    return env.get_template("bench.html.j2").render(
        b=b, table=table, sc=sc, suite=b.get("suite"),
        bars=plots.throughput_bars(b["results"], "throughput"),
        trials_svg=plots.cost_against_trials(sc["trials"], "cost-trials") if "trials" in sc else None,
        ms=b.get("meshes"), mesh_svg=plots.mesh_cost(b["meshes"], "mesh-cost") if b.get("meshes") else None,
        css=(TEMPLATES / "report.css").read_text(encoding="utf-8"))
