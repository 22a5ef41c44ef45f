"""The calibration JSON (harness/calibrate.py) -> a self-contained HTML page."""
from __future__ import annotations

from typing import Any

import jinja2

from . import plots
from .render import TEMPLATES, _fmt, _pct


def render_calibration(cal: dict[str, Any]) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["g"] = _fmt
    env.filters["pct"] = _pct
    hists = {c["check"]: plots.pvalue_histogram(c["p_values"], f"p-{c['check']}", f"{c['check']}: raw p-values")
             for c in cal["checks"]}
    power = cal.get("power")
    trials = sorted({r["trials"] for r in power["curves"]}) if power else []
    table = {}
    if power:
        for r in power["curves"]:
            table.setdefault(r["relative_bias"], {})[r["trials"]] = r
    return env.get_template("calibration.html.j2").render(
        cal=cal, hists=hists, power=power, power_svg=plots.power_curves(power, "power") if power else None,
        trials=trials, table=dict(sorted(table.items(), reverse=True)),
        css=(TEMPLATES / "report.css").read_text(encoding="utf-8"))
