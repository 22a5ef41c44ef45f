"""Sampler cases: `estimator = "sampler"` tables of a case file -> SamplerCase.

A case is the user's OpenCL C: `sample(u, &density)` and `pdf(x)` on a domain, optionally
`eval(x)` (then `sample` also writes its weight). What the family checks is in verdicts.py.
"""
from __future__ import annotations

import difflib
import hashlib
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import CaseError
from .grids import ADAPTED, UNIFORM

FIELDS = {"id", "estimator", "description", "domain", "source", "source_file", "defines", "samples",
          "precision", "expect", "fails", "agrees_with"}
DOMAINS = ("sphere", "square")
DEFAULT_SAMPLES = 100_000_000
MIN_SAMPLES = 1 << 16
MAX_SAMPLES = 1 << 40
# the checks verdicts.py makes, for a broken twin's `fails`
CHECK_NAMES = ("domain", "density", "pdf_integral", "mean",
               *sorted({f"chi2 uniform {r}×{c}" for r, c in UNIFORM.values()}
                       | {f"chi2 adapted {r}×{c}" for v in ADAPTED.values() for r, c in v}),
               "quadrature", "weight", "weight_mean", "albedo")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_SIGNATURES = {   # what each domain's functions look like, for the messages
    "sphere": ("float3 sample(float2 u, float *density)", "float pdf(float3 w)"),
    "square": ("float2 sample(float2 u, float *density)", "float pdf(float2 x)"),
}


def _defines_function(source: str, name: str) -> bool:
    """Whether the source defines a function `name` (a type, the name, a parenthesis)."""
    return re.search(rf"\b(?:float|double|REAL)[234]?\s+{name}\s*\(", source) is not None


@dataclass(frozen=True)
class SamplerCase:
    family = "samplers"             # its room (harness/families.py); not a field
    id: str
    where: str
    domain: str
    source: str
    source_name: str                # the file the compiler's messages name
    defines: tuple[tuple[str, str], ...] = ()
    samples: int = DEFAULT_SAMPLES
    precision: str = "float"
    expect: str = ""
    fails: tuple[str, ...] = ()     # for expect = "fail": the checks that must catch it
    description: str = ""
    agrees_with: str = ""           # samplers agree with nothing: each has its own pdf
    estimator: str = "sampler"
    defect: str = ""

    @property
    def key(self) -> int:
        """The case's word of the RNG counter: a function of its id alone."""
        return zlib.crc32(self.id.encode())

    @property
    def has_eval(self) -> bool:
        return _defines_function(self.source, "eval")

    @property
    def source_hash(self) -> str:
        h = hashlib.sha256(repr((self.domain, self.source, self.defines, self.precision)).encode())
        return h.hexdigest()[:20]

    def field_where(self, name: str) -> str:
        return f"{self.where}, field '{name}'"


def sampler_case(t: dict[str, Any], where: str, base: Path | None) -> SamplerCase:
    def at(name: str) -> str:
        return f"{where}, field '{name}'"

    for key in t:
        if key not in FIELDS:
            hint = difflib.get_close_matches(key, sorted(FIELDS), n=1)
            raise CaseError(at(key), "not a field of a 'sampler' case",
                            f"did you mean {hint[0]!r}?" if hint else f"fields: {', '.join(sorted(FIELDS))}")
    domain = t.get("domain")
    if domain not in DOMAINS:
        hint = difflib.get_close_matches(str(domain), DOMAINS, n=1)
        raise CaseError(at("domain"), f"unknown domain {domain!r}" if domain is not None else "missing",
                        f"did you mean {hint[0]!r}?" if hint else
                        "use \"sphere\" (unit directions, density per steradian) or \"square\" ([0,1)², per unit area)")
    source, name = _source(t, at, base, t["id"])
    sample_sig, pdf_sig = _SIGNATURES[domain]
    for fn, sig in (("sample", sample_sig), ("pdf", pdf_sig)):
        if not _defines_function(source, fn):
            raise CaseError(at("source_file" if "source_file" in t else "source"), f"defines no function {fn!r}",
                            f"a {domain} sampler defines {sample_sig} and {pdf_sig}")
    defines = t.get("defines", {})
    if not isinstance(defines, dict):
        raise CaseError(at("defines"), f"must be a table of NAME = value, got {defines!r}", "e.g. defines = { ALPHA = 0.3 }")
    out_defines = []
    for k, v in defines.items():
        if not _NAME.fullmatch(k) or k.startswith("MCH_"):
            raise CaseError(at(f"defines.{k}"), f"{k!r} is not a macro name a case may set",
                            "use letters, digits and _ (not starting with a digit or MCH_)")
        if isinstance(v, bool):
            v = int(v)
        if isinstance(v, float):
            v = repr(v) + ("f" if t.get("precision", "float") == "float" and "inf" not in repr(v) and "nan" not in repr(v) else "")
        elif not isinstance(v, (int, str)) or (isinstance(v, str) and ("\n" in v or not v.strip())):
            raise CaseError(at(f"defines.{k}"), f"must be a number or a one-line string, got {v!r}")
        out_defines.append((k, str(v)))
    samples = t.get("samples", DEFAULT_SAMPLES)
    if isinstance(samples, bool) or not isinstance(samples, int) or not MIN_SAMPLES <= samples <= MAX_SAMPLES:
        raise CaseError(at("samples"), f"must be a whole number in [{MIN_SAMPLES}, 2^40], got {samples!r}")
    precision = t.get("precision", "float")
    if precision not in ("float", "double"):
        raise CaseError(at("precision"), f"must be 'float' or 'double', got {precision!r}")
    expect = t.get("expect", "")
    if expect not in ("", "fail"):
        raise CaseError(at("expect"), f"must be 'fail' if given, got {expect!r}",
                        "a sampler case either passes every check or, as a broken twin, expects to fail")
    fails = t.get("fails", [])
    if isinstance(fails, str):
        fails = [fails]
    if not isinstance(fails, list) or not all(isinstance(f, str) and f for f in fails):
        raise CaseError(at("fails"), f"must be a list of check names, got {fails!r}", 'e.g. fails = ["chi2"]')
    for f in fails:
        if not any(n.startswith(f) for n in CHECK_NAMES):
            raise CaseError(at("fails"), f"no check is named {f!r}", f"checks: {', '.join(CHECK_NAMES)}")
    if fails and expect != "fail":
        raise CaseError(at("fails"), "names the checks that catch a broken twin, but expect is not \"fail\"",
                        "add expect = \"fail\", or remove fails")
    if "agrees_with" in t:
        raise CaseError(at("agrees_with"), "a sampler is checked against its own pdf, not another case",
                        "remove the field")
    return SamplerCase(t["id"], where, domain, source, name, tuple(out_defines), samples, precision, expect,
                       tuple(fails), str(t.get("description", "")))


def _source(t: dict[str, Any], at, base: Path | None, cid: str) -> tuple[str, str]:
    if ("source" in t) == ("source_file" in t):
        raise CaseError(at("source"), "give exactly one of source and source_file",
                        "source = \"\"\"...\"\"\" (OpenCL C), or source_file = \"my_sampler.cl\" beside the case file")
    if "source" in t:
        src = t["source"]
        if not isinstance(src, str) or not src.strip():
            raise CaseError(at("source"), f"must be OpenCL C text, got {src!r}")
        return src, f"{cid}.source"
    rel = t["source_file"]
    if not isinstance(rel, str) or not rel:
        raise CaseError(at("source_file"), f"must be a path, got {rel!r}")
    path = Path(rel)
    if not path.is_absolute() and base is not None:
        path = base / path
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as e:
        raise CaseError(at("source_file"), f"cannot read {str(path)!r} ({e.strerror if isinstance(e, OSError) else e})",
                        "the path is relative to the case file") from None
