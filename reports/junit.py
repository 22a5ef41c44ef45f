"""JUnit XML of a run, for CI (GitHub, GitLab, Jenkins, Azure all read it). Reads only the
result dict that `run --json` writes (harness/results.py run_json).

One <testsuite> per target (a suite name or a case file), one <testcase> per case:
classname = the target, name = the case id, time = the case's seconds. A failed case has a
<failure> whose message is its first failed check's reason (one line) and whose text is every
reason (and, for a sampler, where its map is furthest off). Every case carries its statistics as
<properties> (mean, truth, z, p-values, detectable bias, trials; a sampler's samples, χ² per grid,
detectable density error, failing checks); every suite the run's seed, α and the size of the
Holm family.
"""
from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from typing import Any

from .views import view_of

# XML 1.0 cannot hold most control characters, even escaped
_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")
MESSAGE_CHARS = 1000


def _text(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (list, tuple)):
        return " ".join(_text(v) for v in x)
    return _INVALID.sub("?", str(x))


def _one_line(s: str) -> str:
    s = " ".join(_text(s).split())
    return s if len(s) <= MESSAGE_CHARS else s[:MESSAGE_CHARS - 1] + "…"


def case_properties(c: dict[str, Any]) -> list[tuple[str, Any]]:
    """The statistics a CI user wants beside a verdict, as (name, value) pairs."""
    props: list[tuple[str, Any]] = [("verdict", c.get("verdict")), ("estimator", c.get("estimator"))]
    props += view_of(c).properties(c)
    for k in c.get("checks", []):
        props.append((f"check.{k['name']}.outcome", k.get("outcome")))
        if k.get("p_value") is not None:
            props += [(f"check.{k['name']}.p_value", k["p_value"]),
                      (f"check.{k['name']}.holm_p_value", k.get("adjusted_p_value"))]
    return [(n, v) for n, v in props if v is not None]


def _properties(parent: ET.Element, props: list[tuple[str, Any]]) -> None:
    el = ET.SubElement(parent, "properties")
    for name, value in props:
        ET.SubElement(el, "property", name=name, value=_text(value))


def junit_xml(result: dict[str, Any]) -> str:
    h = result["harness"]
    cases = result["cases"]
    targets: dict[str, list[dict[str, Any]]] = {}
    for c in cases:
        targets.setdefault(c.get("target") or ",".join(h.get("targets") or ["mc-harness"]), []).append(c)
    root = ET.Element("testsuites", name="mc-harness", tests=str(len(cases)),
                      failures=str(sum(c["verdict"] == "fail" for c in cases)), errors="0",
                      time=f"{float(h.get('seconds') or 0):.3f}")
    for target, cs in targets.items():
        suite = ET.SubElement(root, "testsuite", name=_text(target), tests=str(len(cs)),
                              failures=str(sum(c["verdict"] == "fail" for c in cs)), errors="0", skipped="0",
                              time=f"{sum(float(c.get('seconds') or 0) for c in cs):.3f}")
        _properties(suite, [("seed", h.get("seed")), ("alpha", h.get("alpha")),
                            ("holm_family_size", h.get("family_size")), ("device", h.get("device")),
                            ("pocl", h.get("pocl")), ("harness_version", h.get("version")),
                            ("command", " ".join(h.get("command") or []))])
        for c in cs:
            tc = ET.SubElement(suite, "testcase", classname=_text(target), name=_text(c["id"]),
                               time=f"{float(c.get('seconds') or 0):.3f}")
            _properties(tc, case_properties(c))
            if c["verdict"] == "fail":
                reasons = c.get("reasons") or ["failed"]
                first = next((k["name"] for k in c.get("checks", []) if k.get("outcome") == "fail"), "expect")
                f = ET.SubElement(tc, "failure", message=_one_line(reasons[0]), type=_text(first))
                where = view_of(c).where(c)
                f.text = _text("\n".join(reasons + ([where] if where else [])))
            out = ET.SubElement(tc, "system-out")
            out.text = _text("\n".join(f"{'✘' if k.get('outcome') == 'fail' else '✔' if k.get('outcome') == 'pass' else '–'}"
                                       f" {k['name']}: {k.get('reason', '')}" for k in c.get("checks", [])))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
