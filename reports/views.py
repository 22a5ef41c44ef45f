"""How a case of each family reads outside the HTML page: its terminal line, its JUnit
properties, what the pytest plugin counts, what `compare` puts side by side, and where a
failure lies. One View per family, chosen by the JSON's `family` (integrals and walks carry
none); the HTML page gives each family its own template (reports/templates/)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from harness.core.jsonio import read_number

from . import samplers

P_DRIFT = 100.0            # compare: a check's p-value fallen this many times is worth a line
POWER_DRIFT = 0.10         # and a detectable error moved by more than this fraction


def _g(x: Any, digits: int = 7) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return "∞" if x == "inf" else x
    return f"{x:.{digits}g}"


def _pct(x: float | str | None) -> str:
    if x is None or isinstance(x, str):      # the JSON's null, or "inf" (nothing counted: no power)
        return "—" if x is None else "∞" if x == "inf" else x
    return f"{100 * x:.2g} %"


@dataclass(frozen=True)
class View:
    family: str
    line: Callable[[dict[str, Any]], str]       # the terminal's line after the verdict mark
    properties: Callable[[dict[str, Any]], list[tuple[str, Any]]]   # JUnit's, after verdict and estimator
    count: Callable[[dict[str, Any]], tuple[Any, str]]      # (how many, of what): "262144 trials"
    speed: tuple[str, str] = ("trials_per_second", "trials")  # the JSON's rate, and what it counts
    drift: Callable[[dict[str, Any], dict[str, Any]], list[str]] = lambda a, b: []  # compare's own lines
    where: Callable[[dict[str, Any]], str | None] = lambda c: None     # where a failure is, one line


# ---------------------------------------------------------------- integrals and walks

def _integral_line(c: dict[str, Any]) -> str:
    sq = c.get("sequential") or {}
    return (f"{c['id']:30s} {c['estimator']:16s} mean {_g(c['mean'])} ± {_g(c['std_error'], 2)} "
            f"(truth {_g(c['expected_mean'])}), var {_g(c['variance'], 4)} (theory {_g(c['expected_variance'], 4)}), "
            f"detects {_pct(c['detectable_relative_bias'])} bias"
            + (f", {_g(c['trials_per_second'] / 1e6, 3)} M trials/s" if c.get('trials_per_second') is not None
               else f", {c['trials']} values")
            + (f"; sequential: {sq['trials']} trials (fixed-n {sq['fixed_trials']}), {sq['stop_text']}"
               if sq.get("on") else ""))


def _z(c: dict[str, Any]) -> float | None:
    m, se = read_number(c.get("mean")), read_number(c.get("std_error"))
    e = read_number(c["estimator_mean"] if c.get("estimator_mean") is not None else c.get("expected_mean"))
    return (m - e) / se if all(map(math.isfinite, (m, se, e))) and se > 0 else None


def _integral_properties(c: dict[str, Any]) -> list[tuple[str, Any]]:
    expected = c["estimator_mean"] if c.get("estimator_mean") is not None else c.get("expected_mean")
    props: list[tuple[str, Any]] = [
        ("trials", c.get("trials")), ("mean", c.get("mean")), ("std_error", c.get("std_error")),
        ("truth", expected), ("z", _z(c)),
        ("detectable_bias", c.get("detectable_bias")),
        ("detectable_relative_bias", c.get("detectable_relative_bias")),
        ("variance", c.get("variance")), ("expected_variance", c.get("expected_variance")),
        ("tail_index", c.get("tail_index")), ("non_finite", c.get("non_finite"))]
    if c.get("estimator_mean") is not None:
        props.append(("solution", c.get("expected_mean")))
    if (sq := c.get("sequential") or {}).get("on"):
        props += [("sequential.trials", sq.get("trials")), ("sequential.fixed_trials", sq.get("fixed_trials")),
                  ("sequential.looks", sq.get("batches")), ("sequential.stop", sq.get("stop"))]
    return props


INTEGRALS = View("integrals", _integral_line, _integral_properties,
                 lambda c: (c.get("trials"), "values" if c.get("estimator") == "samples" else "trials"))


# ---------------------------------------------------------------- light transport

def _transport_line(c: dict[str, Any]) -> str:
    return (f"{c['id']:30s} {c['method']:9s} {c['scene']:18s} mean "
            + "/".join(_g(x, 5) for x in c["image_mean"])
            + (" (truth " + "/".join(_g(x, 5) for x in c["truth_mean"]) + ")" if c["truth_mean"] else "")
            + "".join(f", vs {t['against']}: {t['blocks']} blocks, worst |z| {_g(t['max_abs_z'], 3)}, "
                      f"detects {_pct(t['detectable_relative_bias'])} bias" for t in c["tests"])
            + f", {_g(c['paths_per_second'] / 1e6, 3)} M paths/s")


def _transport_properties(c: dict[str, Any]) -> list[tuple[str, Any]]:
    props: list[tuple[str, Any]] = [
        ("scene", c.get("scene")), ("method", c.get("method")), ("spp", c.get("spp")),
        ("paths", c.get("paths")), ("image_mean", c.get("image_mean")), ("truth_mean", c.get("truth_mean"))]
    for t in c.get("tests", []):
        k = f"vs_{t.get('against')}"
        props += [(f"{k}.p_value", t.get("p_value")), (f"{k}.image_p_value", t.get("image_p_value")),
                  (f"{k}.max_abs_z", t.get("max_abs_z")), (f"{k}.blocks", t.get("blocks")),
                  (f"{k}.detectable_bias", t.get("detectable_bias")),
                  (f"{k}.detectable_relative_bias", t.get("detectable_relative_bias"))]
    return props


TRANSPORT = View("transport", _transport_line, _transport_properties, lambda c: (c.get("paths"), "paths"))


# ---------------------------------------------------------------- sampling routines

def _checks_p(c: dict[str, Any]) -> str:
    return ", ".join(f"{k['name']} {'✘ ' if k.get('outcome') == 'fail' else ''}p {_g(k['p_value'], 2)}"
                     for k in c.get("checks", []) if k.get("p_value") is not None)


def _sampler_line(c: dict[str, Any]) -> str:
    rate = read_number(c.get("samples_per_second"))
    return (f"{c['id']:30s} sampler/{c.get('domain', '?'):9s} {c.get('samples')} samples, "
            f"detects {_pct(c.get('detectable_density_error'))} density error"
            + (f" ({_checks_p(c)})" if _checks_p(c) else "")
            + (f", {_g(rate / 1e6, 3)} M samples/s" if math.isfinite(rate) else ""))


def _sampler_properties(c: dict[str, Any]) -> list[tuple[str, Any]]:
    props: list[tuple[str, Any]] = [
        ("domain", c.get("domain")), ("samples", c.get("samples")), ("successes", c.get("successes")),
        ("samples_per_second", c.get("samples_per_second")),
        ("detectable_density_error", c.get("detectable_density_error")),
        ("pdf_integral", c.get("pdf_integral")), ("quadrature_error", c.get("quadrature_error")),
        ("mean_point", c.get("mean_point")), ("expected_mean_point", c.get("expected_mean_point")),
        ("non_finite", c.get("non_finite")), ("outside", c.get("outside")), ("pdf_bad", c.get("pdf_bad")),
        ("density_mismatches", c.get("density_mismatches")), ("max_density_error", c.get("max_density_error")),
        ("first_bad_u", c.get("first_bad_u"))]
    if c.get("weight"):
        props += [(f"weight.{k}", c["weight"].get(k)) for k in ("mean", "std_error", "albedo", "mismatches")]
    for g in c.get("grids") or []:
        k = f"grid.{g.get('name')}"
        props += [(f"{k}.chi2", g.get("chi2")), (f"{k}.dof", g.get("dof")), (f"{k}.p_value", g.get("p_value")),
                  (f"{k}.detectable_density_error", g.get("detectable_density_error"))]
    failing = [k["name"] for k in c.get("checks", []) if k.get("outcome") == "fail"]
    if failing:
        props.append(("failed_checks", ", ".join(failing)))
    if w := samplers.where(c):
        props.append(("map", w))
    return props


def _sampler_drift(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Checks whose p-value fell a hundredfold, and a detectable error that moved: a sampler
    drifting towards failure while it still passes."""
    lines = []
    pa = {k["name"]: read_number(k.get("p_value")) for k in a.get("checks", [])}
    for k in b.get("checks", []):
        before, after = pa.get(k["name"], math.nan), read_number(k.get("p_value"))
        if math.isfinite(before) and math.isfinite(after) and after * P_DRIFT <= before:
            lines.append(f"~ p-value      {b['id']}: {k['name']} p {before:.3g} → {after:.3g}")
    da, db = read_number(a.get("detectable_density_error")), read_number(b.get("detectable_density_error"))
    if math.isfinite(da) and math.isfinite(db) and da > 0 and abs(db / da - 1) > POWER_DRIFT:
        lines.append(f"~ power        {b['id']}: detectable density error {_pct(da)} → {_pct(db)} (×{db / da:.3g})")
    if lines and a.get("samples") != b.get("samples"):
        lines = [f"{s} (samples {a.get('samples')} → {b.get('samples')}: not like for like)" for s in lines]
    return lines


SAMPLERS = View("samplers", _sampler_line, _sampler_properties, lambda c: (c.get("samples"), "samples"),
                speed=("samples_per_second", "samples"), drift=_sampler_drift,
                where=samplers.where)

VIEWS = {v.family: v for v in (TRANSPORT, SAMPLERS)}


def view_of(case: dict[str, Any]) -> View:
    return VIEWS.get(case.get("family"), INTEGRALS)
