"""JSON result -> one self-contained HTML file (no network, no JavaScript needed), and
optionally a folder beside it with the full images whose previews the page shows shrunk.

Reads only the JSON, so a saved result can be re-rendered later; identical JSON gives
identical bytes."""
from __future__ import annotations

import math
import re
import shlex
from pathlib import Path
from typing import Any

import jinja2
import markupsafe
import numpy as np

from harness.core.atomic import replace_atomic, write_atomic

from . import plots, samplers
from .pictures import PREVIEW_SIDE, THUMB_SIDE, Pictures
from .views import view_of

TEMPLATES = Path(__file__).parent / "templates"
TARGET_RELATIVE_SE = 1e-3     # the accuracy table's "time to 0.1 % standard error"


def _fmt(x: Any, digits: int = 6) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return "∞" if x == "inf" else x
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return f"{x:,}".replace(",", " ")
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    return f"{x:.{digits}g}"


def _pct(x: Any) -> str:
    return "—" if x is None or isinstance(x, str) else f"{100 * x:.2g} %"


def _seconds(x: Any) -> str:
    """A duration a person reads at a glance: µs to days."""
    if x is None or isinstance(x, str) or not math.isfinite(x):
        return "—"
    for unit, s in (("d", 86400), ("h", 3600), ("min", 60), ("s", 1), ("ms", 1e-3), ("µs", 1e-6)):
        if x >= s:
            return f"{x / s:.3g} {unit}"
    return f"{x * 1e9:.3g} ns"


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", s).strip("-") or "x"


def _ident(s: Any) -> markupsafe.Markup:
    """A case id that may break across lines after its hyphens, and nowhere else."""
    return markupsafe.Markup("-<wbr>").join(markupsafe.escape(str(s)).split("-"))


def _unbroken(x: Any, digits: int = 6) -> markupsafe.Markup:
    """A number for a cell that wraps: browsers break 7.1e-05 after its hyphen, so a number
    with one is kept whole."""
    s = _fmt(x, digits)
    return markupsafe.Markup('<span class="n">%s</span>') % s if "-" in s else markupsafe.escape(s)


def quantity(c: dict[str, Any]) -> str:
    """What a case estimates: its efficiency compares only with cases of the same quantity.
    Transport cases say so (`quantity`: scene and the paths counted); integrals and walks
    by their integrand."""
    if c.get("quantity"):
        return c["quantity"]
    if c.get("family") == "transport" and c.get("integrand"):
        # older results: bounded and unbounded renders apart at least (strategies unknown)
        return f"{c['integrand']}, max depth {'unbounded' if c.get('max_depth', -1) == -1 else c['max_depth']}"
    return c.get("integrand") or f"(case {c['id']})"


def _f(x: Any) -> float:
    return plots._num(x)


def _first_reason(c: dict[str, Any]) -> str:
    return c["reasons"][0] if c.get("reasons") else ""


def _group_rows(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The accuracy-against-time table: cost per trial, efficiency and the time each
    estimator needs for a standard error of 0.1 % of the truth."""
    effs = [_f(c.get("efficiency")) for c in cases]
    best = max((e for e in effs if math.isfinite(e) and e > 0), default=math.nan)
    rows = []
    for c, e in zip(cases, effs):
        tps, var, truth = _f(c.get("trials_per_second")), _f(c.get("variance")), _f(c.get("expected_mean"))
        target = (TARGET_RELATIVE_SE * abs(truth)) ** 2
        need = var / (tps * target) if tps > 0 and math.isfinite(var) and target > 0 else math.nan
        rows.append({"case": c, "efficiency": e, "relative": e / best if math.isfinite(e) and best > 0 else None,
                     "seconds_per_trial": 1 / tps if tps > 0 else None, "seconds_to_target": need})
    return sorted(rows, key=lambda r: -(r["efficiency"] if math.isfinite(r["efficiency"]) else -1.0))


def _groups(cases: list[dict[str, Any]], plot: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Cases by the quantity they estimate, in run order: groups of two or more get plots
    and a ranking; the rest share one table, unranked. `plot` starts the plots' names."""
    by: dict[str, list[dict[str, Any]]] = {}
    for c in cases:
        by.setdefault(quantity(c), []).append(c)
    multi, single = [], []
    for n, (key, cs) in enumerate(by.items()):
        if len(cs) >= 2:
            name = f"g{n}-{_slug(key)[:24]}"
            multi.append({"integrand": key, "cases": cs, "rows": _group_rows(cs), "id": name,
                          "time_svg": plots.accuracy_time(cs, f"{plot}{n}t", "Accuracy against time"),
                          "eff_svg": plots.efficiency(cs, f"{plot}{n}e", "Efficiency (1/(σ²·t))")})
        else:
            single.extend(cs)
    return multi, _group_rows(single) if single else []


def _block_pvalues(transport: list[dict[str, Any]]) -> str | None:
    """Raw block p-values of the correct transport cases tested against a truth: uniform if the
    block means are as normal as their sizes promise."""
    counts = [t["p_histogram"] for c in transport if not c.get("defect") and c.get("expect") != "fail"
              for t in c.get("tests", []) if t.get("against") == "truth" and t.get("p_histogram")]
    if not counts:
        return None
    return plots.pvalue_counts(np.sum(counts, axis=0).tolist(), "transport-blocks",
                               "Blocks against their truths")


def _wavelength_pairs(transport: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Spectral cases of one scene and method that sample wavelengths differently, against the
    hero case: how much colour noise (variance per sample) and time the sampling costs."""
    hero = {(c["scene"], c["method"]): c for c in transport if c.get("wavelengths") == "hero" and not c.get("defect")
            and c.get("max_depth", -1) == -1}
    def var(x):
        return x["variance"] if isinstance(x.get("variance"), float) else None

    def eff(x):
        return x["efficiency"] if isinstance(x.get("efficiency"), float) else None

    rows = []
    for c in transport:
        h = hero.get((c["scene"], c["method"]))
        if h is None or c is h or not c.get("wavelengths") or c.get("defect") or c.get("max_depth", -1) != -1:
            continue
        rows.append({"scene": c["scene"], "method": c["method"], "hero": h["id"], "other": c["id"],
                     "wavelengths": c["wavelengths"],
                     "variance_ratio": var(c) / var(h) if var(c) and var(h) else None,
                     "efficiency_ratio": eff(h) / eff(c) if eff(c) and eff(h) else None})
    return rows


def _sampler_section(cases: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The sampling routines' section: failed cases first, then broken twins their checks
    caught, each with its maps at full size and what they show; then the rest with small
    maps, collapsed. In the table the χ² of each grid share a column, the other checks another."""
    if not cases:
        return None
    cases = sorted(cases, key=lambda c: (c["verdict"] != "fail", not samplers.caught(c)))
    shown = [c for c in cases if samplers.caught(c)]
    return {"cases": cases, "expanded": shown, "collapsed": [c for c in cases if not samplers.caught(c)],
            "chi2": {c["id"]: [k for k in c["checks"] if samplers.is_chi2(k)] for c in cases},
            "others": {c["id"]: [k for k in c["checks"] if not samplers.is_chi2(k)] for c in cases},
            # plots' names prefix their SVG ids: short ones
            "maps": {c["id"]: plots.sampler_maps(c, f"s{i}", compact=not samplers.caught(c))
                     for i, c in enumerate(cases)},
            "explain": {c["id"]: samplers.explanation(c) for c in shown},
            "located": {c["id"]: samplers.chi2_failed(c) for c in shown}}


def render(result: dict[str, Any]) -> str:
    """The page alone: images larger than a preview are shown shrunk, with no full image."""
    return render_with_images(result, None)[0]


def images_folder(path: Path) -> Path:
    """Where the full images of the report at `path` go: REPORT-images/ beside it."""
    return path.with_name(path.stem + "-images")


def write_report(path: Path, result: dict[str, Any]) -> None:
    """The report at `path` and its full images in images_folder(path): each image, then the
    page, replaced atomically (a reader sees the old page or the new, each with its images);
    images the new page does not link are removed after it."""
    path = Path(path)
    folder = images_folder(path)
    html, files = render_with_images(result, folder.name)
    for name, data in files.items():
        replace_atomic(folder / name, lambda tmp, data=data: Path(tmp).write_bytes(data))
    write_atomic(path, html)
    if folder.is_dir():
        for old in folder.glob("*.png"):
            if old.name not in files:
                old.unlink(missing_ok=True)
        if not any(folder.iterdir()):
            folder.rmdir()


def render_with_images(result: dict[str, Any], folder: str | None) -> tuple[str, dict[str, bytes]]:
    """(the page, {file name: PNG} of the full images it links in `folder`, a URL relative to
    the page); with folder None the page links none."""
    pictures = Pictures(folder)
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["g"] = _fmt
    env.filters["pct"] = _pct
    env.filters["secs"] = _seconds
    env.filters["slug"] = _slug
    env.filters["shell"] = shlex.join
    env.filters["ident"] = _ident
    env.filters["gn"] = _unbroken
    env.globals.update(show=pictures.show, preview_side=PREVIEW_SIDE, thumb_side=THUMB_SIDE, quantity=quantity)
    every = result["cases"]
    failures = [{"case": c, "reason": _first_reason(c)}
                for c in sorted(every, key=lambda c: c["verdict"] != "fail") if c["verdict"] == "fail"]
    family: dict[str, list[dict[str, Any]]] = {}
    for c in every:
        family.setdefault(view_of(c).family, []).append(c)
    transport, run_order = family.get("transport", []), family.get("integrals", [])
    cases = sorted(run_order, key=lambda c: c["verdict"] != "fail")
    tgroups, tsingles = _groups(transport, "t")
    # plots' names prefix their SVG ids, referred to many times each: short ones
    per_case = {c["id"]: {"convergence": plots.convergence(c, f"c{i}"), "mis": plots.mis(c, f"m{i}"),
                          "walk": plots.walk_lengths(c, f"w{i}")} for i, c in enumerate(run_order)}
    # values tested by check-samples have no speed: nothing to put against time
    groups, singles = _groups([c for c in run_order if c.get("trials_per_second") is not None], "g")
    pvalues = [k for c in run_order for k in c["checks"] if k.get("p_value") is not None]
    css = (TEMPLATES / "report.css").read_text(encoding="utf-8")
    if family.get("samplers"):
        css += (TEMPLATES / "samplers.css").read_text(encoding="utf-8")
    page = dict(
        r=result, h=result["harness"], s=result["summary"], cases=cases, failures=failures,
        plots=per_case, groups=groups, singles=singles,
        calibration_svg=plots.calibration(run_order, "calibration"), pvalue_count=len(pvalues),
        blocks_svg=_block_pvalues(transport), wavelength_pairs=_wavelength_pairs(transport),
        transport=sorted(transport, key=lambda c: c["verdict"] != "fail"), tgroups=tgroups, tsingles=tsingles,
        renders={c["id"]: c["images"]["render"] for c in transport if c.get("images")},
        references={r: [c["id"] for c in transport if c.get("agrees_with") == r]
                    for r in {c.get("agrees_with") for c in transport} if r},
        mis_cases=[c for c in run_order if per_case[c["id"]]["mis"]],
        samplers=_sampler_section(family.get("samplers", [])), css=css)
    template = env.get_template("report.html.j2")
    template.render(**page, picture_css="")          # counts the uses of each image
    pictures.share()
    return template.render(**page, picture_css=pictures.css()), pictures.files
