"""The report's plots: matplotlib figures -> inline SVG strings, byte-identical for identical
input (fixed hash salt, no dates, no generator URL, no XML prologue, ids made unique per plot).

Each function takes case dicts of the JSON result and returns SVG text, or None when the
JSON lacks what the plot needs (an older result, say)."""
from __future__ import annotations

import io
import math
import re
from typing import Any, Iterable

import matplotlib
import numpy as np
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from harness.core.jsonio import read_number

# Okabe–Ito: distinguishable with colour-blindness; markers and dashes differ too, so no
# series is told apart by colour alone.
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#999999")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
DASHES = ("-", "--", "-.", ":")
PASS, FAIL = "#0a6b2b", "#a4161a"

RC = {
    "svg.hashsalt": "mc-harness",       # deterministic ids
    "svg.fonttype": "none",             # real text: a third of the size, selectable and searchable
    "font.family": "sans-serif",        # laid out with DejaVu's metrics; narrower fallbacks still fit
    "font.sans-serif": ["DejaVu Sans", "Bitstream Vera Sans", "Verdana", "Arial", "Helvetica"],
    "font.size": 8.5,
    "axes.titlesize": 9.5,
    "axes.titleweight": "bold",
    "axes.labelsize": 8.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "axes.grid.which": "major",
    "grid.color": "#e4e4e4",
    "grid.linewidth": 0.6,
    "legend.frameon": False,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "lines.linewidth": 1.4,
    "lines.markersize": 4.5,
    "path.simplify": True,
    "figure.facecolor": "none",         # the page is white: no background to write
    "axes.facecolor": "none",
}

_ID = re.compile(r'\sid="([^"]+)"')
_REF = re.compile(r'(?:"#|url\(#)([^")]+)')
_COORD = re.compile(r"(-?\d+\.\d)\d+")
_ATTR = re.compile(r'\b(d|x|y|x1|x2|y1|y2|width|height)="([^"]*)"')
_STYLE = re.compile(r'style="([^"]*)"')
_FONT = re.compile(r"font-family: ?[^;\"]*;? ?")
_NO_ROTATION = re.compile(r' transform="rotate\(-?0 [^)]*\)"')


def _keep(m: re.Match) -> str:
    return m.group(1)


_num = read_number      # a JSON number (or "inf", or null) as a float (nan for null)


def _arr(xs: Iterable[Any]) -> np.ndarray:
    return np.array([_num(x) for x in xs], dtype=np.float64)


def _figure(w: float, h: float, margins: dict[str, float] | None = None) -> Figure:
    """Constrained layout, or fixed margins (twice as fast) where nothing sits outside the axes."""
    fig = Figure(figsize=(w, h), layout=None if margins else "constrained")
    if margins:
        fig.subplots_adjust(**margins)
    FigureCanvasSVG(fig)
    return fig


def _svg(fig: Figure, name: str) -> str:
    buf = io.StringIO()
    with matplotlib.rc_context(RC):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None, "Format": None, "Type": None})
    s = buf.getvalue()
    s = s[s.index("<svg"):]                                   # drop the XML prologue and DOCTYPE
    s = re.sub(r"\s*<metadata>.*?</metadata>", "", s, flags=re.S)
    s = re.sub(r'\s+xmlns(:\w+)?="[^"]*"', "", s)             # HTML needs no namespaces for inline SVG
    # a report holds a hundred plots: what follows halves each one, and changes no pixel
    s = re.sub(r">\s+<", "><", s)
    # path data is written a point a line, with spaces about its commands
    s = re.sub(r'\bd="([^"]*)"', lambda m: 'd="' + re.sub(r" ?([A-Za-z]) ?", r"\1", " ".join(m.group(1).split())) + '"', s)
    s = _NO_ROTATION.sub("", s)
    font = _FONT.search(s)                                    # one font rule for every label
    s = _STYLE.sub(lambda m: 'style="' + re.sub(r"([:;]) ", r"\1", _FONT.sub("", m.group(1))).rstrip(";") + '"', s)
    s = s.replace('style=""', "")
    s = re.sub(r'<path d="[^"]*" style="fill:none"/>', "", s)   # the transparent backgrounds
    s = s.replace('<style type="text/css">', "<style>", 1)
    if font:
        s = s.replace("<style>", "<style>text{" + font.group(0).strip().rstrip(";") + "}", 1)
    # a tenth of a point is a fifth of a pixel at the widest the page shows a plot
    s = _ATTR.sub(lambda m: f'{m.group(1)}="{_COORD.sub(_keep, m.group(2))}"', s)
    # ids are content hashes, so two plots may share one: those referred to become the plot's
    # name and a number, the rest go (matplotlib names every group)
    prefix = re.sub(r"[^A-Za-z0-9_-]", "_", name)
    refs = set(_REF.findall(s))
    short = {i: f"{prefix}-{k}" for k, i in enumerate(i for i in _ID.findall(s) if i in refs)}
    s = _ID.sub(lambda m: f' id="{short[m.group(1)]}"' if m.group(1) in short else "", s)
    s = _REF.sub(lambda m: m.group(0).replace(m.group(1), short[m.group(1)]) if m.group(1) in short else m.group(0), s)
    s = _bare_groups_dropped(s).replace("xlink:href=", "href=")
    # a <use> styled as what it uses (a tick mark) needs no style of its own
    own = dict(re.findall(r'<path id="([^"]+)" d="[^"]*" style="([^"]*)"', s))
    s = re.sub(r'(<use href="#([^"]+)"[^>]*?) style="([^"]*)"',
               lambda m: m.group(1) if own.get(m.group(2)) == m.group(3) else m.group(0), s)
    # a style written three times or more (grid lines, tick labels, markers) becomes a class
    styles = re.findall(r' style="([^"]*)"', s)
    common = [st for st in dict.fromkeys(styles) if styles.count(st) >= 3]
    names = {st: f"{prefix}-s{k}" for k, st in enumerate(common)}
    s = re.sub(r' style="([^"]*)"', lambda m: f' class="{names[m.group(1)]}"' if m.group(1) in names else m.group(0), s)
    s = s.replace("<style>", "<style>" + "".join(f".{names[st]}{{{st}}}" for st in common), 1)
    return s.replace("<svg ", '<svg role="img" aria-hidden="true" focusable="false" ', 1)


def _bare_groups_dropped(s: str) -> str:
    """Without <g> elements that have no attributes (they group nothing a renderer uses)."""
    out, bare, at = [], [], 0
    for m in re.finditer(r"<g\b[^>]*>|</g>", s):
        out.append(s[at:m.start()])
        at = m.end()
        tag = m.group(0)
        if tag == "</g>":
            if not bare.pop():
                out.append(tag)
        else:
            bare.append(tag == "<g>")
            if tag != "<g>":
                out.append(tag)
    out.append(s[at:])
    return "".join(out)


_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power_label(v: float, _pos: Any = None) -> str:
    """10⁻⁴ as plain text: mathtext would be slower and not real text in the SVG."""
    if v <= 0 or not math.isfinite(v):
        return ""
    k = round(math.log10(v))
    if abs(v / 10.0 ** k - 1) < 1e-6:
        return {0: "1", 1: "10"}.get(k, f"10{str(k).translate(_SUP)}")
    return f"{v:g}"


def _log_axes(ax: Any, x: bool = True, y: bool = True) -> None:
    """Log scales with plain-text labels; minor ticks only where a scale spans under a
    decade and a half (they cost a tick object each, and most plots span several)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter, NullLocator
    for on, axis, scale, lim in ((x, ax.xaxis, ax.set_xscale, ax.get_xlim), (y, ax.yaxis, ax.set_yscale, ax.get_ylim)):
        if not on:
            continue
        scale("log")
        lo, hi = sorted(lim())
        if hi / lo < 30:
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:.3g}"))
        else:
            axis.set_major_locator(LogLocator(numticks=8))
            axis.set_major_formatter(FuncFormatter(_power_label))
        axis.set_minor_locator(NullLocator())
        axis.set_minor_formatter(NullFormatter())


def _style(i: int) -> dict[str, Any]:
    return {"color": COLOURS[i % len(COLOURS)], "marker": MARKERS[i % len(MARKERS)],
            "linestyle": DASHES[(i // len(COLOURS) + i) % len(DASHES)]}


def _fmt_slope(s: Any) -> str:
    return "—" if s is None else f"{_num(s):.2f}".replace("-", "−")


# ---------------------------------------------------------------- per case

def convergence(c: dict[str, Any], name: str) -> str | None:
    """Error against trials, log–log: the running estimate's standard error and actual error,
    the empirical RMSE of estimates from N trials, and the theory's σ/√N."""
    cv = c.get("convergence")
    if not cv or not cv.get("prefix", {}).get("trials"):
        return None
    pn, se, err = _arr(cv["prefix"]["trials"]), _arr(cv["prefix"]["std_error"]), _arr(cv["prefix"]["abs_error"])
    bn, rmse = _arr(cv["blocks"]["trials"]), _arr(cv["blocks"]["rmse"])
    if not any((np.isfinite(a) & (a > 0)).any() for a in (se, err, rmse)):
        return None       # every error exactly zero (a zero-variance estimator): nothing for log axes;
                          # the convergence table beside it says so in numbers
    with matplotlib.rc_context(RC):
        fig = _figure(5.0, 3.8, {"left": 0.13, "right": 0.98, "bottom": 0.34, "top": 0.93})
        ax = fig.add_subplot()
        lo = float(np.nanmin(np.concatenate([pn, bn]))) if bn.size else float(pn.min())
        hi = float(pn.max())
        grid = np.array([lo, hi])                 # theory lines are straight on log–log axes
        var = _num(c.get("expected_variance"))
        if math.isfinite(var) and var > 0:
            ax.plot(grid, np.sqrt(var / grid), color="#000000", linestyle="--", linewidth=1.0,
                    label="theory σ/√N (slope −½)", zorder=4)
        else:
            anchor = se[np.isfinite(se) & (se > 0)]
            if anchor.size:
                ax.plot(grid, anchor[0] * np.sqrt(pn[np.isfinite(se) & (se > 0)][0] / grid), color="#000000",
                        linestyle="--", linewidth=1.0, label="slope −½ (no finite theory σ²)")
        ok = np.isfinite(se) & (se > 0)
        ax.plot(pn[ok], se[ok], color=COLOURS[1], linestyle="-", marker="", label="standard error, running mean")
        ok = np.isfinite(rmse) & (rmse > 0)
        if ok.any():
            ax.plot(bn[ok], rmse[ok], color=COLOURS[0], marker="o", linestyle="-",
                    label=f"RMSE of N-trial estimates, slope {_fmt_slope(cv.get('slope'))}")
        ok = np.isfinite(err) & (err > 0)
        ax.plot(pn[ok], err[ok], color="#777777", marker="x", linestyle="", label="|running mean − truth|")
        _log_axes(ax)
        ax.set_xlabel("trials N")
        ax.set_ylabel("error")
        ax.set_title("Convergence: error against trials")
        fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncols=2, bbox_to_anchor=(0.5, 0.0))
    return _svg(fig, name)


def mis(c: dict[str, Any], name: str) -> str | None:
    """For each heuristic, the weighted integrand g_i(t) of each technique over t."""
    m = c.get("mis")
    if not m or not m.get("heuristics"):
        return None
    t = _arr(m["t"])
    hs = m["heuristics"]
    cols = len(hs) if len(hs) <= 4 else 3
    rows = math.ceil(len(hs) / cols)
    allv = np.concatenate([_arr(row) for h in hs for row in h["terms"]])
    allv = allv[np.isfinite(allv)]
    top = float(np.max(allv)) if allv.size else 1.0
    q = float(np.quantile(allv, 0.98)) if allv.size else 1.0
    clipped = top > 3 * q > 0        # a singular term would flatten every other curve
    ymax = 1.25 * q if clipped else 1.08 * top
    ymin = min(0.0, float(np.min(allv)) * 1.08) if allv.size else 0.0
    with matplotlib.rc_context(RC):
        w, h = 2.55 * cols + 0.4, 2.0 * rows + 1.15
        fig = _figure(w, h, {"left": 0.62 / w, "right": 1 - 0.1 / w, "top": 1 - 0.5 / h, "bottom": 0.95 / h,
                             "wspace": 0.12, "hspace": 0.38})
        axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)
        for k, h in enumerate(hs):
            ax = axes[k // cols][k % cols]
            for i, (row, tech) in enumerate(zip(h["terms"], m["techniques"])):
                st = _style(i)
                ax.plot(t, _arr(row), color=st["color"], linestyle=st["linestyle"],
                        label=f"{i + 1}: p = {tech['pdf']}, n = {tech['samples']}")
            title = h["label"] + (" (this case)" if h["this_case"] else "")
            ax.set_title(title, color=COLOURS[0] if h["this_case"] else "#1b1b1b")
            ax.set_ylim(ymin, ymax)
            ax.set_xlim(0, 1)
            if k % cols == 0:
                ax.set_ylabel("w·f/p at x = P⁻¹(t)")
            if k // cols == rows - 1 or k + cols >= len(hs):
                ax.set_xlabel("t")
                ax.tick_params(labelbottom=True)
        for k in range(len(hs), rows * cols):
            axes[k // cols][k % cols].set_axis_off()
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncols=min(3, len(labels)), title="technique",
                   bbox_to_anchor=(0.5, 0.0))
        fig.suptitle("MIS: weighted integrand of each technique over t, by heuristic"
                     + (" (tall peaks clipped)" if clipped else ""), fontsize=9.5, fontweight="bold")
    return _svg(fig, name)


def walk_lengths(c: dict[str, Any], name: str) -> str | None:
    """Histogram of walk lengths, when the case JSON carries one (walk_length_histogram)."""
    h = c.get("walk_length_histogram")
    if not h or not h.get("counts"):
        return None
    edges, counts = _arr(h["edges"]), _arr(h["counts"])
    with matplotlib.rc_context(RC):
        fig = _figure(5.0, 2.8)
        ax = fig.add_subplot()
        ax.stairs(counts, edges, fill=True, color=COLOURS[0], alpha=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("walk length (steps)")
        ax.set_ylabel("walks")
        ax.set_title("Distribution of walk lengths")
    return _svg(fig, name)


# ---------------------------------------------------------------- per integrand

def rmse_at_time(c: dict[str, Any], seconds: np.ndarray) -> np.ndarray:
    """Expected error of an estimate that runs `seconds`: sqrt(bias² + σ²/(t·trials per s)),
    with the bias known by design (truncated walks) or zero."""
    var, tps = _num(c.get("variance")), _num(c.get("trials_per_second"))
    bias = _num(c.get("estimator_mean")) - _num(c.get("expected_mean"))
    bias = bias if math.isfinite(bias) else 0.0
    if not (math.isfinite(var) and var >= 0 and math.isfinite(tps) and tps > 0):
        return np.full_like(seconds, np.nan)
    return np.sqrt(bias * bias + var / (seconds * tps))


def accuracy_time(cases: list[dict[str, Any]], name: str, title: str) -> str | None:
    """Error against wall-clock seconds, every estimator of one integrand on common axes."""
    usable = [c for c in cases if math.isfinite(_num(c.get("trials_per_second"))) and _num(c.get("trials_per_second")) > 0]
    # least efficient first: the legend then reads top to bottom like the lines
    usable.sort(key=lambda c: (_num(c.get("efficiency")) if math.isfinite(_num(c.get("efficiency"))) else math.inf, c["id"]))
    if len(usable) < 2:
        return None
    # from one chunk of trials (4096), or one sample per pixel for renders
    t_lo = min(c.get("plot_min_trials", 4096) / _num(c["trials_per_second"]) for c in usable)
    t_hi = max(_num(c["seconds"]) for c in usable) * 4
    grid = np.geomspace(t_lo, t_hi, 30)     # straight lines, but for a bias's bend
    with matplotlib.rc_context(RC):
        fig = _figure(8.6, 4.2)
        ax = fig.add_subplot()
        for i, c in enumerate(usable):
            st = _style(i)
            y = rmse_at_time(c, grid)
            label = c["id"] + ("" if c["verdict"] == "pass" else " (✘ failed)")
            if np.isfinite(y).any() and np.any(y > 0):
                ax.plot(grid, y, color=st["color"], linestyle=st["linestyle"], label=label)
                label = None
            cv = c.get("convergence") or {}
            bn, rmse = _arr(cv.get("blocks", {}).get("trials", [])), _arr(cv.get("blocks", {}).get("rmse", []))
            ok = np.isfinite(rmse) & (rmse > 0)
            if ok.any():
                ax.plot(bn[ok] / _num(c["trials_per_second"]), rmse[ok], color=st["color"], marker=st["marker"],
                        linestyle="", markersize=3.5, label=label)
        _log_axes(ax)
        ax.set_xlabel("wall-clock seconds")
        ax.set_ylabel("error (RMSE)")
        ax.set_title(title)
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), title="least efficient first")
    return _svg(fig, name)


def efficiency(cases: list[dict[str, Any]], name: str, title: str) -> str | None:
    """Horizontal bars of 1/(σ²·t), best on top, log scale."""
    rows = [(c["id"], _num(c.get("efficiency")), c["verdict"]) for c in cases]
    rows = [r for r in rows if math.isfinite(r[1]) and r[1] > 0]
    if len(rows) < 2:
        return None
    rows.sort(key=lambda r: -r[1])
    with matplotlib.rc_context(RC):
        fig = _figure(6.4, 0.3 * len(rows) + 0.9)
        ax = fig.add_subplot()
        y = np.arange(len(rows))
        vals = np.array([r[1] for r in rows])
        ax.barh(y, vals, color=[COLOURS[0] if r[2] == "pass" else FAIL for r in rows], height=0.62)
        ax.set_yticks(y, [r[0] + ("" if r[2] == "pass" else " ✘") for r in rows])
        ax.invert_yaxis()
        ax.grid(axis="y", visible=False)
        best = vals[0]
        for yi, v in zip(y, vals):
            ax.text(v, yi, f"  {v:.3g}" + ("" if v == best else f"  (×{v / best:.2g})"), va="center", fontsize=7)
        ax.set_xlim(vals.min() / 3, best * 30)
        _log_axes(ax, y=False)
        ax.set_xlabel("efficiency 1/(σ²·t)  [per second; higher is better]")
        ax.set_title(title)
    return _svg(fig, name)


# ---------------------------------------------------------------- whole run

def calibration(cases: list[dict[str, Any]], name: str) -> str | None:
    """Raw p-values of the run: histogram, and a QQ plot against uniform on −log10 scales
    with a pointwise 95 % band. Checks rejected after Holm are marked."""
    from scipy.special import betaincinv    # far lighter to import than scipy.stats
    pts = [(_num(k["p_value"]), k["outcome"] == "fail") for c in cases for k in c["checks"]
           if k.get("p_value") is not None and math.isfinite(_num(k["p_value"]))]
    if len(pts) < 2:
        return None
    pts.sort()
    p = np.array([x for x, _ in pts])
    rej = np.array([r for _, r in pts])
    m = p.size
    i = np.arange(1, m + 1)
    expected = (i - 0.5) / m
    floor = 1e-300
    with matplotlib.rc_context(RC):
        fig = _figure(7.2, 3.0)
        a, b = fig.subplots(1, 2, width_ratios=[1, 1.15])
        bins = np.linspace(0, 1, 11)
        a.hist(p, bins=bins, color=COLOURS[0], edgecolor="white")
        a.axhline(m / 10, color="#000000", linestyle="--", linewidth=1.0, label="expected if calibrated")
        a.set_xlim(0, 1)
        a.set_xlabel("raw p-value")
        a.set_ylabel("checks")
        a.set_title(f"p-value histogram ({m} checks)")
        a.legend(loc="upper right")
        lo = betaincinv(i, m - i + 1, 0.025)     # the i-th of m uniform order statistics is Beta(i, m − i + 1)
        hi = betaincinv(i, m - i + 1, 0.975)
        ex = -np.log10(expected)
        b.fill_between(ex, -np.log10(hi), -np.log10(lo), color="#dddddd", label="95 % band if uniform")
        b.plot([0, ex.max()], [0, ex.max()], color="#000000", linestyle="--", linewidth=1.0, label="uniform")
        obs = -np.log10(np.maximum(p, floor))
        b.plot(ex[~rej], obs[~rej], linestyle="", marker="o", color=COLOURS[0], markersize=3.5, label="check passed")
        if rej.any():
            b.plot(ex[rej], obs[rej], linestyle="", marker="X", color=FAIL, markersize=5, label="✘ rejected (Holm)")
        b.set_xlabel("expected −log₁₀ p (uniform)")
        b.set_ylabel("observed −log₁₀ p")
        b.set_title("QQ plot against uniform")
        b.legend(loc="upper left")
    return _svg(fig, name)


# ---------------------------------------------------------------- calibration runs

def power_curves(pw: dict[str, Any], name: str) -> str | None:
    """Detection rate of the bias check against trials, one line per relative bias, with the
    normal-theory power dashed: how many trials a given bias needs."""
    rows = pw.get("curves") or []
    if not rows:
        return None
    biases = sorted({r["relative_bias"] for r in rows}, reverse=True)
    with matplotlib.rc_context(RC):
        fig = _figure(6.0, 3.4)
        ax = fig.add_subplot()
        for i, b in enumerate(biases):
            rs = sorted((r for r in rows if r["relative_bias"] == b), key=lambda r: r["trials"])
            n = _arr(r["trials"] for r in rs)
            ax.plot(n, _arr(r["rate"] for r in rs), marker=MARKERS[i % len(MARKERS)], color=COLOURS[i % len(COLOURS)],
                    label=f"b = {b:g}")
            ax.plot(n, _arr(r["theory"] for r in rs), linestyle="--", color=COLOURS[i % len(COLOURS)], linewidth=0.9)
        ax.set_xscale("log", base=2)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("trials")
        ax.set_ylabel("detection rate")
        ax.set_title("Power of the bias check (dashed: normal theory)")
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), title="relative bias")
    return _svg(fig, name)


def pvalue_histogram(p_values: list[float], name: str, title: str) -> str | None:
    if not p_values:
        return None
    with matplotlib.rc_context(RC):
        fig = _figure(4.2, 2.6)
        ax = fig.add_subplot()
        ax.hist(np.asarray(p_values, dtype=float), bins=20, range=(0, 1), color=COLOURS[0], alpha=0.85)
        ax.axhline(len(p_values) / 20, color="#444", linestyle="--", linewidth=0.9)
        ax.set_xlabel("raw p-value")
        ax.set_ylabel("checks")
        ax.set_title(title)
    return _svg(fig, name)


def pvalue_counts(counts: list[int], name: str, title: str) -> str | None:
    """A histogram of p-values given as counts in equal bins of [0, 1] (transport blocks: too
    many to keep each)."""
    c = np.asarray(counts, dtype=float)
    if not c.size or c.sum() == 0:
        return None
    edges = np.linspace(0, 1, c.size + 1)
    with matplotlib.rc_context(RC):
        fig = _figure(4.6, 2.6)
        ax = fig.add_subplot()
        ax.bar(edges[:-1], c, width=1 / c.size, align="edge", color=COLOURS[0], alpha=0.85)
        ax.axhline(c.sum() / c.size, color="#444", linestyle="--", linewidth=0.9, label="expected if calibrated")
        ax.set_xlabel("raw p-value of a block and channel")
        ax.set_ylabel("blocks")
        ax.set_title(title)
        ax.legend(loc="upper right", fontsize=7)
    return _svg(fig, name)


# ---------------------------------------------------------------- benchmark

def throughput_bars(rows: list[dict[str, Any]], name: str) -> str | None:
    """Throughput per workload and implementation on a log axis: how far ahead of NumPy, how
    close to C."""
    if not rows:
        return None
    workloads = list(dict.fromkeys(r["workload"] for r in rows))
    impls = [i for i in ("numpy", "c", "mc-harness") if any(r["implementation"] == i for r in rows)]
    label = {"numpy": "NumPy", "c": "plain C (ceiling)", "mc-harness": "mc-harness"}
    with matplotlib.rc_context(RC):
        fig = _figure(6.4, 0.42 * len(workloads) + 0.9)
        ax = fig.add_subplot()
        h = 0.8 / len(impls)
        for j, impl in enumerate(impls):
            rate = {r["workload"]: r["throughput"] for r in rows if r["implementation"] == impl}
            ys = [i + (j - (len(impls) - 1) / 2) * h for i in range(len(workloads))]
            ax.barh(ys, [rate.get(w, np.nan) for w in workloads], height=h, color=COLOURS[j], label=label[impl])
        ax.set_yticks(range(len(workloads)), workloads)
        ax.set_axisbelow(True)
        ax.invert_yaxis()
        ax.set_xscale("log")
        _log_axes(ax, x=True, y=False)
        ax.set_xlabel("trials (walks) per second")
        ax.set_title("Throughput, measured in one run")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=len(impls))   # below: bars reach both sides
    return _svg(fig, name)


def cost_against_trials(sc: dict[str, Any], name: str) -> str | None:
    rows = sc.get("rows") or []
    if len(rows) < 2:
        return None
    n, t = _arr(r["trials"] for r in rows), _arr(r["seconds"] for r in rows)
    with matplotlib.rc_context(RC):
        fig = _figure(4.2, 2.8)
        ax = fig.add_subplot()
        ax.plot(n, t, marker="o", color=COLOURS[0], label="measured")
        ax.plot(n, read_number(sc["overhead_seconds"]) + n / read_number(sc["marginal_throughput"]),
                linestyle="--", color="#444", linewidth=0.9, label="fixed cost + linear")
        _log_axes(ax)
        ax.set_xlabel("trials")
        ax.set_ylabel("seconds")
        ax.set_title(f"Cost against trials (top slope {sc['exponent']:.2f})")
        ax.legend(loc="upper left")
    return _svg(fig, name)


def mesh_cost(ms: dict[str, Any], name: str) -> str | None:
    """Cost per path against triangle count (issue 22's scaling), ours and each Mitsuba variant,
    with each one's no-mesh box as a level line: how the BVH's cost grows with the mesh."""
    rows = [r for r in ms.get("rows") or [] if r["triangles"]]
    base = next((r for r in ms.get("rows") or [] if not r["triangles"]), None)
    if not rows:
        return None
    n = _arr(r["triangles"] for r in rows)
    series = [(f"mc-harness {ms['method']}", lambda r: r["paths_per_second"])] + [
        (f"Mitsuba {v}", lambda r, v=v: (r["mitsuba"].get(v) or {}).get("paths_per_second"))
        for v in ms.get("variants_tried", [])]
    with matplotlib.rc_context(RC):
        fig = _figure(5.6, 3.4)
        ax = fig.add_subplot()
        for i, (label, rate) in enumerate(series):
            pps = np.array([_num(rate(r)) for r in rows])
            if not np.isfinite(pps).any():
                continue
            st = _style(i)
            ax.plot(n, 1e6 / pps, label=label, **st)
            if base is not None and rate(base):
                ax.axhline(1e6 / _num(rate(base)), color=st["color"], linestyle=":", linewidth=0.9)
        _log_axes(ax)
        from matplotlib.ticker import FuncFormatter, LogLocator
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0), numticks=12))   # costs span a decade or two
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:.3g}"))
        ax.set_xlabel("triangles")
        ax.set_ylabel("µs per path")
        ax.set_title("Cost per path against triangle count (dotted: no mesh)")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncols=len(series))     # below: the lines cross
    return _svg(fig, name)


# ---------------------------------------------------------------- sampler cases

MAP_DPI = 110                # the cells are drawn as an image inside the SVG: a vector quad each is megabytes
MIN_Z_RANGE = 3.0            # a map of noise alone is shown as noise, not stretched to look like a signal


def _cell_maps(fig: Any, axes: Any, bars: Any, c: Any, h: Any, compact: bool) -> None:
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.ticker import FuncFormatter, MaxNLocator
    x0, x1, y0, y1 = c.quads()
    quads = np.stack([np.column_stack([x0, y0]), np.column_stack([x1, y0]), np.column_stack([x1, y1]),
                      np.column_stack([x0, y1])], axis=1)
    obs, exp = c.density(c.observed), c.density(c.expected)
    # one scale for both, so they compare cell by cell: the expected density's range, widened to
    # the observed's in cells the χ² tests unpooled but for the extreme ones (an excess saturates
    # rather than dims the rest, and a sliver's few samples set nothing)
    positive = exp[np.isfinite(exp) & (exp > 0)]
    seen = obs[np.isfinite(obs) & (c.expected >= 5)]
    if positive.size:
        lo, hi = float(positive.min()), float(positive.max())
        if seen.size:
            lo, hi = min(lo, float(np.quantile(seen, 0.005))), max(hi, float(np.quantile(seen, 0.995)))
    else:
        top = float(np.nanmax(obs, initial=0.0))
        lo, hi = 0.0, top if top > 0 else 1.0
    peaked = c.peaked()
    norm = LogNorm(float(positive.min()), hi) if peaked else Normalize(lo, hi if hi > lo else lo + 1)
    # beyond the range (samples where the pdf is 0 included) cells take the ends' colours
    zmax = max(MIN_Z_RANGE, float(np.nanmax(c.score, initial=0.0)))
    shown = np.clip(c.deviation, -zmax, zmax)
    unit = "" if compact else " (per sr)" if c.domain == "sphere" else " (per unit area)"
    panels = ((obs, norm, colormaps["viridis"], f"Observed density{unit}"),
              (exp, norm, colormaps["viridis"], f"Expected density{unit}"),
              (shown, Normalize(-zmax, zmax), colormaps["RdBu_r"], "(O − E)/√E"))
    for ax, bar, (values, nm, cmap, title) in zip(axes, bars, panels):
        cmap = cmap.with_extremes(bad="#d9d9d9", under=cmap(0.0), over=cmap(1.0))
        coll = PolyCollection(quads, array=np.ma.masked_invalid(values), cmap=cmap, norm=nm, edgecolors="none",
                              antialiaseds=False, rasterized=True)
        ax.add_collection(coll)
        ax.grid(False)
        ax.set_title(title)
        if c.domain == "sphere":
            ax.set_xlim(0, 2 * math.pi)
            bottom = c.theta_shown()
            ax.set_xticks([0, math.pi / 2, math.pi, 3 * math.pi / 2, 2 * math.pi], ["0", "π/2", "π", "3π/2", "2π"])
            ax.set_xlabel("φ", labelpad=1)
            if peaked:
                _theta_by_mass(ax, c, bottom)
            elif bottom == math.pi:
                ax.set_ylim(bottom, 0)
                ax.set_yticks([0, math.pi / 2, math.pi], ["0", "π/2", "π"])
                ax.set_ylabel("θ", labelpad=1)
            else:
                ax.set_ylim(bottom, 0)
                ax.yaxis.set_major_locator(MaxNLocator(3))
                ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:.2g}"))
                ax.set_ylabel("θ (rad)", labelpad=1)
        else:
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_xticks([0, 0.5, 1], ["0", "0.5", "1"])
            ax.set_yticks([0, 0.5, 1], ["0", "0.5", "1"])
            ax.set_xlabel("x", labelpad=1)
            ax.set_ylabel("y", labelpad=1)
        for side in ("top", "right"):
            ax.spines[side].set_visible(True)
        fig.colorbar(coll, cax=bar)
        bar.grid(False)
        bar.tick_params(labelsize=6.5)
    if h is not None:
        axes[2].plot(*h.centre, marker="o", markersize=11, markerfacecolor="none", markeredgecolor="#000000",
                     markeredgewidth=1.3, linestyle="", clip_on=False)    # whole, on a pole's cell too


def _theta_by_mass(ax: Any, c: Any, bottom: float) -> None:
    """θ down a peaked lobe's maps spaced by the expected samples (samplers.theta_by_mass),
    labelled in radians near the quartiles of that spacing: round angles, or round distances
    from π (π−0.01) below the equator."""
    from matplotlib.ticker import FixedLocator, FuncFormatter
    edges, heights = c.theta_by_mass()
    top, bottom = float(edges[0]), min(bottom, float(edges[-1]))
    ax.set_yscale("function", functions=(lambda t: np.interp(t, edges, heights),
                                         lambda y: np.interp(y, heights, edges)))
    ax.set_ylim(bottom, top)
    lo, hi = np.interp([top, bottom], edges, heights)
    at = lambda t: float(np.interp(t, edges, heights))
    ticks: list[float] = []
    for y in np.linspace(lo, hi, 5):
        t = float(np.interp(y, heights, edges))
        far = t > math.pi / 2
        d = math.pi - t if far else t
        for digits in (1, 2, 3):          # the roundest angle near the quartile
            r = float(f"{d:.{digits}g}") if d > 0 else 0.0
            if abs(at(math.pi - r if far else r) - y) <= 0.06 * (hi - lo):
                break
        t = math.pi - r if far else r
        if top <= t <= bottom and all(abs(at(t) - at(u)) > 0.08 * (hi - lo) for u in ticks):
            ticks.append(t)
    label = lambda v, _p: ("π" if abs(v - math.pi) < 1e-12 else f"π−{math.pi - v:.3g}") if v > math.pi / 2 else f"{v:.3g}"
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FuncFormatter(label))
    ax.yaxis.set_minor_locator(FixedLocator([]))
    ax.set_ylabel("θ (rad), by mass", labelpad=1)


def sampler_maps(case: dict[str, Any], name: str, compact: bool = False) -> str | None:
    """Mitsuba's χ² pictures of a sampler case's map, side by side: the density of the samples,
    the density its pdf claims, and (O − E)/√E per cell (the cell furthest off circled); each
    cell drawn as its own quad, so rows with their own column edges draw right."""
    from . import samplers
    c = samplers.cells(case)
    if c is None:
        return None
    # fixed places (inches): constrained layout would take most of the time
    scale = 0.62 if compact else 1.0
    aw, ah = (2.8 * scale, 1.4 * scale) if c.domain == "sphere" else (2.0 * scale, 2.0 * scale)
    left, gap, bar, after, top, bottom = 0.52, 0.07, 0.09, 0.56, 0.28, 0.4
    panel = left + aw + gap + bar + after
    w, hgt = 3 * panel, bottom + ah + top
    with matplotlib.rc_context({**RC, "figure.dpi": MAP_DPI}):
        fig = Figure(figsize=(w, hgt))
        FigureCanvasSVG(fig)
        axes, bars = [], []
        for k in range(3):
            x = k * panel + left
            axes.append(fig.add_axes((x / w, bottom / hgt, aw / w, ah / hgt)))
            bars.append(fig.add_axes(((x + aw + gap) / w, bottom / hgt, bar / w, ah / hgt)))
        # a map no χ² rejects is noise: no cell to point at
        _cell_maps(fig, axes, bars, c, samplers.furthest_off(c) if samplers.chi2_failed(case) else None, compact)
    return _svg(fig, name)
