"""The `images` command's summary (harness/images/command.py) -> one self-contained HTML page,
its images inline as PNG data URIs."""
from __future__ import annotations

from typing import Any

import jinja2

from .render import TEMPLATES, _fmt, _pct


def _p(x: Any) -> str:
    """A p-value as a person reads it: p = 0.43, p = 3.1e-05, p < 1e-300."""
    if x is None or isinstance(x, str):
        return "p = —"
    return "p < 1e-300" if x < 1e-300 else f"p = {x:.2g}"


def render_images(s: dict[str, Any], images: dict[str, str]) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["g"] = _fmt
    env.filters["pct"] = _pct
    env.filters["p"] = _p
    return env.get_template("images.html.j2").render(
        s=s, img=images, css=(TEMPLATES / "report.css").read_text(encoding="utf-8"))
