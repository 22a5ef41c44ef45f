"""Integral and walk cases: `[[case]]` tables -> validated, immutable Case objects.

One validation function per entry point (`parse_case`, called by harness/case_files.py for
the tables whose estimator is one of ESTIMATORS); every message names the file, the case,
the field and the fix.
"""
from __future__ import annotations

import difflib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import CaseError
from .expr import Expr, ExprError, parse

ESTIMATORS = ("uniform", "stratified", "importance", "mis", "control_variate", "roulette", "kernel", "walk")
WALK_METHODS = ("truncated", "roulette", "collision", "next_event")
HEURISTICS = ("average", "maximum", "balance", "power")
PRECISIONS = ("float", "double")
# A planted bug per family, so tests can show the checks catch it (see kernels/integrals.cl).
# "scaled" multiplies every trial by 1 + defect_size: a bias of known size, for power studies.
DEFECTS = {
    "uniform": ("shared_sample", "scaled"),
    "stratified": ("overlapping_strata", "scaled"),
    "importance": ("no_pdf_division", "scaled"),
    "mis": ("weights_above_one", "scaled"),
    "control_variate": ("independent_control", "scaled"),
    "roulette": ("no_survival_division", "scaled"),
    "kernel": ("scaled",),
    "walk": ("no_survival_division", "source_twice", "skips_last_vertex"),
}
_WALK_DEFECT_METHOD = {"no_survival_division": "roulette", "source_twice": "next_event",
                       "skips_last_vertex": "collision"}

_COMMON = {"id", "estimator", "description", "precision", "math", "mean", "variance", "trials", "defect", "defect_size",
           "expect", "agrees_with"}
_FIELDS = {
    "uniform": {"integrand", "samples"},
    "stratified": {"integrand", "strata"},
    "importance": {"integrand", "pdf", "sample", "samples"},
    "mis": {"integrand", "techniques", "heuristic", "beta"},
    "control_variate": {"integrand", "control", "control_integral", "samples"},
    "roulette": {"integrand", "survival", "samples"},
    "kernel": {"source", "samples"},
    "walk": {"source", "kernel", "at", "method", "depth", "survival", "sampling", "next_event"},
}
_REQUIRED = {
    "uniform": {"integrand"},
    "stratified": {"integrand", "strata"},
    "importance": {"integrand", "pdf", "sample"},
    "mis": {"integrand", "techniques", "heuristic"},
    "control_variate": {"integrand", "control"},
    "roulette": {"integrand", "survival"},
    "kernel": {"source", "mean"},
    "walk": {"source", "kernel", "at", "method"},
}
_TECHNIQUE_FIELDS = {"pdf", "sample", "samples"}
MAX_SAMPLES = 1 << 16
MIN_TRIALS = 1 << 12


@dataclass(frozen=True)
class Technique:
    pdf: Expr
    sample: Expr
    samples: int = 1


@dataclass(frozen=True)
class Case:
    family = "estimators"           # its room (harness/families.py); not a field
    id: str
    estimator: str
    where: str                      # "file.toml: case 'id'", the prefix of every message about it
    integrand: Expr | None = None
    samples: int = 1
    strata: int = 0
    pdf: Expr | None = None
    sample: Expr | None = None
    techniques: tuple[Technique, ...] = ()
    heuristic: str = ""
    beta: float = 2.0
    control: Expr | None = None
    control_integral: float | None = None
    survival: float = 1.0
    source: str = ""
    mean: float | None = None
    variance: float | None = None
    precision: str = "float"
    math: str = "accurate"          # "native": the device's native_ functions (float only; faster, less accurate)
    trials: int | None = None
    defect: str = ""
    defect_size: float = 0.0        # the relative bias of defect "scaled"
    expect: str = ""                # "biased": known to be biased (truncated walks); "fail": known to fail
                                    # (float where it breaks down): the case passes when the harness says so
    agrees_with: str = ""           # id of a case in the same run whose mean must agree (float vs double)
    description: str = ""
    # random walks (estimator = "walk"): f(x) = g(x) + ∫ K(x,y) f(y) dy at x = at
    walk_source: Expr | None = None         # g, in x
    walk_kernel: Expr | None = None         # K, in x and y
    at: float = 0.5
    method: str = ""
    depth: int = 0
    walk_survival: Expr | None = None       # P, in x (a constant is an expression too)
    sampling_pdf: Expr | None = None        # p(y | x), in x and y
    sampling_sample: Expr | None = None     # its inverse CDF, in x and u
    nee_pdf: Expr | None = None             # q, in x
    nee_sample: Expr | None = None          # its inverse CDF, in u

    @property
    def dims(self) -> int:
        return 2 if self.integrand is not None and "y" in self.integrand.variables else 1

    @property
    def key(self) -> int:
        """The case's word of the RNG counter: a function of its id alone, so a case
        draws the same numbers in any suite and any order."""
        return zlib.crc32(self.id.encode())

    @property
    def draws_per_trial(self) -> int:
        """Uniforms one trial uses (a cost measure); user kernels count as `samples`."""
        if self.estimator == "mis":
            return sum(t.samples for t in self.techniques)
        if self.estimator == "stratified":
            return self.strata * self.dims
        if self.estimator == "walk":
            return 3
        per = self.dims * (2 if self.defect == "independent_control" else 1)
        return self.samples * per

    def field_where(self, name: str) -> str:
        return f"{self.where}, field '{name}'"


def parse_case(t: dict[str, Any], where: str, base: Path | None = None) -> Case:
    """One [[case]] table of an integral or walk estimator (`where` names it in messages)."""
    cid = t["id"]

    def at(name: str) -> str:
        return f"{where}, field '{name}'"

    est = t["estimator"]
    allowed = _COMMON | _FIELDS[est]
    for key in t:
        if key not in allowed:
            hint = difflib.get_close_matches(key, sorted(allowed), n=1)
            raise CaseError(at(key), f"not a field of a {est!r} case",
                            f"did you mean {hint[0]!r}?" if hint else f"fields: {', '.join(sorted(allowed))}")
    for key in sorted(_REQUIRED[est]):
        if key not in t:
            raise CaseError(at(key), f"required for estimator {est!r} but missing", f"add {key} = ...")

    def expr(name: str, variables: tuple[str, ...], value: Any = None, label_: str | None = None) -> Expr:
        value = t.get(name) if value is None else value
        w = at(label_ or name)
        if not isinstance(value, str):
            raise CaseError(w, f"must be an expression string, got {value!r}", 'write it in quotes, e.g. "x**2"')
        try:
            parsed = parse(value, variables)
        except ExprError as e:
            raise CaseError(w, f"cannot parse {value!r}: {e.message}",
                            f"expressions use {', '.join(variables)}, numbers, pi, + - * / **, "
                            "exp log sqrt sin cos tan abs pow min max") from None
        try:
            parsed.to_c(precision)       # a constant the precision cannot hold: here, not at the build
        except ExprError as err:
            raise CaseError(w, err.message, "set precision = \"double\", or rescale the expression") from None
        return parsed

    def integer(name: str, default: int, lo: int, hi: int) -> int:
        v = t.get(name, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise CaseError(at(name), f"must be an integer in [{lo}, {hi}], got {v!r}")
        return v

    def number(name: str, default: float | None = None) -> float | None:
        v = t.get(name, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CaseError(at(name), f"must be a number, got {v!r}")
        return float(v)

    kw: dict[str, Any] = {"id": cid, "estimator": est, "where": where,
                          "description": str(t.get("description", ""))}
    precision = t.get("precision", "float")
    if precision not in PRECISIONS:
        raise CaseError(at("precision"), f"must be 'float' or 'double', got {precision!r}")
    kw["precision"] = precision
    math = t.get("math", "accurate")
    if math not in ("accurate", "native"):
        raise CaseError(at("math"), f"must be 'accurate' or 'native', got {math!r}")
    if math == "native" and precision != "float":
        raise CaseError(at("math"), "'native' functions exist only in float; drop math or set precision = 'float'")
    kw["math"] = math
    kw["mean"] = number("mean")
    variance = number("variance")
    if variance is not None and not variance >= 0:
        raise CaseError(at("variance"), f"must be >= 0 (or inf), got {variance!r}")
    kw["variance"] = variance
    if "trials" in t:
        kw["trials"] = integer("trials", 0, MIN_TRIALS, 1 << 40)
    defect = t.get("defect", "")
    if defect and defect not in DEFECTS[est]:
        raise CaseError(at("defect"), f"unknown defect {defect!r} for {est!r}",
                        f"defects of this family: {', '.join(DEFECTS[est]) or 'none'}")
    kw["defect"] = defect
    size = number("defect_size", 0.0)
    if ("defect_size" in t) != (defect == "scaled"):
        raise CaseError(at("defect_size"), "goes with defect = \"scaled\", and only with it")
    kw["defect_size"] = size

    expect = t.get("expect", "")
    if expect not in ("", "biased", "fail"):
        raise CaseError(at("expect"), f"must be 'biased' or 'fail' if given, got {expect!r}")
    kw["expect"] = expect
    other = t.get("agrees_with", "")
    if not isinstance(other, str) or other == cid:
        raise CaseError(at("agrees_with"), f"must be the id of another case, got {other!r}")
    kw["agrees_with"] = other
    if est == "walk":
        return Case(**kw, **_walk_fields(t, at, expr, integer))
    if est != "kernel":
        kw["integrand"] = expr("integrand", ("x", "y") if est in ("uniform", "stratified") else ("x",))
    if "samples" in _FIELDS[est]:
        kw["samples"] = integer("samples", 1, 1, MAX_SAMPLES)
    if est == "stratified":
        kw["strata"] = integer("strata", 0, 1, 4096)
    if est == "importance":
        kw["pdf"] = expr("pdf", ("x",))
        kw["sample"] = expr("sample", ("u",))
    if est == "mis":
        techs = t["techniques"]
        if not isinstance(techs, list) or not techs or not all(isinstance(x, dict) for x in techs):
            raise CaseError(at("techniques"), "must be a non-empty list of {pdf, sample, samples} tables")
        if len(techs) > 16:
            raise CaseError(at("techniques"), f"at most 16 techniques, got {len(techs)}")
        parsed = []
        for j, tech in enumerate(techs):
            name = f"techniques[{j}]"
            extra = set(tech) - _TECHNIQUE_FIELDS
            if extra or not {"pdf", "sample"} <= set(tech):
                raise CaseError(at(name), f"needs pdf and sample (and optionally samples), got keys {sorted(tech)}")
            n = tech.get("samples", 1)
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SAMPLES:
                raise CaseError(at(f"{name}.samples"), f"must be an integer in [1, {MAX_SAMPLES}], got {n!r}")
            parsed.append(Technique(expr("", ("x",), tech["pdf"], f"{name}.pdf"),
                                    expr("", ("u",), tech["sample"], f"{name}.sample"), n))
        kw["techniques"] = tuple(parsed)
        h = t["heuristic"]
        if h not in HEURISTICS:
            raise CaseError(at("heuristic"), f"unknown heuristic {h!r}", f"use one of {', '.join(HEURISTICS)}")
        kw["heuristic"] = h
        beta = number("beta", 2.0)
        if not 0 < beta <= 1000:
            raise CaseError(at("beta"), f"must be in (0, 1000], got {beta!r}")
        if "beta" in t and h != "power":
            raise CaseError(at("beta"), f"only the power heuristic takes beta (heuristic is {h!r})")
        kw["beta"] = beta
    if est == "control_variate":
        kw["control"] = expr("control", ("x",))
        kw["control_integral"] = number("control_integral")
    if est == "roulette":
        p = number("survival")
        if not 0 < p <= 1:
            raise CaseError(at("survival"), f"must be in (0, 1], got {p!r}")
        kw["survival"] = p
    if est == "kernel":
        src = t["source"]
        if not isinstance(src, str) or "return" not in src:
            raise CaseError(at("source"), "must be OpenCL C statements that return the trial's value",
                            "e.g. source = \"REAL u = next_uniform(rng); return u*u;\"")
        kw["source"] = src
    if kw.get("integrand") is not None and "y" in kw["integrand"].variables and est not in ("uniform", "stratified"):
        raise CaseError(at("integrand"), "2-D integrands (using y) are supported by uniform and stratified only")
    return Case(**kw)


def _walk_fields(t: dict[str, Any], at, expr, integer) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    method = t["method"]
    if method not in WALK_METHODS:
        hint = difflib.get_close_matches(str(method), WALK_METHODS, n=1)
        raise CaseError(at("method"), f"unknown method {method!r}",
                        f"did you mean {hint[0]!r}?" if hint else f"use one of {', '.join(WALK_METHODS)}")
    kw["method"] = method
    kw["walk_source"] = expr("source", ("x",))
    kw["walk_kernel"] = expr("kernel", ("x", "y"))
    point = t["at"]
    if isinstance(point, bool) or not isinstance(point, (int, float)) or not 0 <= point <= 1:
        raise CaseError(at("at"), f"must be a number in [0, 1], got {point!r}")
    kw["at"] = float(point)
    if method == "truncated":
        if "depth" not in t:
            raise CaseError(at("depth"), "required for method 'truncated' but missing", "add depth = ...")
        kw["depth"] = integer("depth", 0, 0, 100000)
        for f in ("survival", "next_event"):
            if f in t:
                raise CaseError(at(f), "a truncated walk has no roulette or next-event estimation")
    elif "depth" in t:
        raise CaseError(at("depth"), f"only method 'truncated' takes depth (method is {method!r})")
    if method in ("roulette", "collision", "next_event"):
        if "survival" not in t:
            raise CaseError(at("survival"), f"required for method {method!r} but missing",
                            "add survival = P (a number or an expression in x)")
        sv = t["survival"]
        if isinstance(sv, bool) or not isinstance(sv, (int, float, str)):
            raise CaseError(at("survival"), f"must be a number or an expression in x, got {sv!r}")
        if not isinstance(sv, str) and not 0 < sv <= 1:
            raise CaseError(at("survival"), f"must be in (0, 1], got {sv!r}")
        kw["walk_survival"] = expr("survival", ("x",), str(float(sv)) if not isinstance(sv, str) else sv)
    sampling = t.get("sampling")
    if sampling is None:
        if method in ("collision", "next_event"):
            raise CaseError(at("sampling"), f"required for method {method!r}: the subcritical walk samples "
                            "y from K(x,y)/P(x)", 'add sampling = { pdf = "...", sample = "..." }')
        sampling = {"pdf": "1", "sample": "u"}
    if not isinstance(sampling, dict) or set(sampling) != {"pdf", "sample"}:
        raise CaseError(at("sampling"), f"must be a table {{pdf, sample}}, got {sampling!r}")
    kw["sampling_pdf"] = expr("", ("x", "y"), sampling["pdf"], "sampling.pdf")
    kw["sampling_sample"] = expr("", ("x", "u"), sampling["sample"], "sampling.sample")
    nee = t.get("next_event")
    if method == "next_event":
        if not isinstance(nee, dict) or set(nee) != {"pdf", "sample"}:
            raise CaseError(at("next_event"), "method 'next_event' needs next_event = { pdf = q(x), sample = "
                            "inverse CDF in u }, with q shaped like the source")
        kw["nee_pdf"] = expr("", ("x",), nee["pdf"], "next_event.pdf")
        kw["nee_sample"] = expr("", ("u",), nee["sample"], "next_event.sample")
    elif nee is not None:
        raise CaseError(at("next_event"), f"only method 'next_event' takes next_event (method is {method!r})")
    defect = t.get("defect", "")
    if defect and _WALK_DEFECT_METHOD[defect] != method:
        raise CaseError(at("defect"), f"defect {defect!r} belongs to method {_WALK_DEFECT_METHOD[defect]!r}")
    return kw
