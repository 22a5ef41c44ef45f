"""A sampler case's map (the JSON's `map`: counts of one grid) as the report shows it: each
cell's observed and expected density and (O − E)/√E, over θ–φ on the sphere and x–y on the
square, and the cell furthest off. Reads only the JSON.

Cell coordinates (a, b) ∈ [0,1)² have uniform measure: on the sphere a = (1 − cos θ)/2 and
b = φ/2π, so a density per unit (a, b) is 4π times one per steradian; on the square a = x and
b = y. A grid is rows of a, each with its own column edges in b."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness.core.jsonio import read_number

SPHERE_AREA = 4 * math.pi


@dataclass(frozen=True)
class Cells:
    """A map's cells, flat (row by row): their edges in (a, b), the row and column of each,
    and the counts observed and expected."""
    domain: str
    grid: str
    a0: np.ndarray
    a1: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    row: np.ndarray
    col: np.ndarray
    observed: np.ndarray
    expected: np.ndarray
    failed_observed: int
    failed_expected: float

    @property
    def samples(self) -> float:
        """The samples counted (all but non-finite ones and those outside the domain): the
        expected counts, with the failed cell's, add up to this."""
        return float(self.observed.sum()) + self.failed_observed

    @property
    def deviation(self) -> np.ndarray:
        """(O − E)/√E per cell, with E taken as 1 where the pdf expects less: a sliver the pdf
        gives next to nothing (a pole's, the outside of a cone's rim) and a few samples in it
        are not the story when a whole region is off by hundreds of σ; a cell where the pdf is
        zero and samples fell is as far off as it has samples."""
        return (self.observed - self.expected) / np.sqrt(np.maximum(self.expected, 1.0))

    @property
    def score(self) -> np.ndarray:
        return np.abs(self.deviation)

    def peaked(self) -> bool:
        """Whether half the area of the pdf's support has under a twentieth of its top expected
        density: a linear colour scale would show one bright spot and the rest dark. By area,
        not by cell (adapted cells are small where the density is high), and over the support
        alone (a uniform cone is not peaked)."""
        exp = self.density(self.expected)
        support = np.isfinite(exp) & (exp > 0)
        if not support.any():
            return False
        exp = exp[support]
        area = ((self.a1 - self.a0) * (self.b1 - self.b0))[support]
        order = np.argsort(exp)
        half = order[min(len(order) - 1, int(np.searchsorted(np.cumsum(area[order]), 0.5 * area.sum())))]
        return float(exp[half]) < 0.05 * float(exp.max())

    def theta_by_mass(self) -> tuple[np.ndarray, np.ndarray]:
        """A θ axis on which each row of cells is as tall as its share of the expected samples
        (a tenth of the height spread by θ, so rows the pdf gives nothing keep some): the rows
        of a peaked lobe's adapted grid, sub-pixel on a θ axis, become visible. Returns the rows'
        θ edges and their heights on the axis, both increasing, from 0 to 1."""
        rows = int(self.row.max()) + 1
        edges = np.empty(rows + 1)
        edges[0] = theta(self.a0[self.row == 0][:1])[0]
        edges[1:] = [theta(self.a1[self.row == r][:1])[0] for r in range(rows)]
        mass = np.bincount(self.row, weights=np.maximum(np.nan_to_num(self.expected), 0.0), minlength=rows)
        total = mass.sum()
        cum = np.concatenate([[0.0], np.cumsum(mass) / total]) if total > 0 else (edges - edges[0]) / np.ptp(edges)
        return edges, 0.9 * cum + 0.1 * (edges - edges[0]) / np.ptp(edges)

    def theta_shown(self) -> float:
        """How far down in θ the sphere's maps go: to π, or to just past the last row that
        holds anything (an expected or observed sample), when that is above the equator: a
        cone's or a peaked lobe's cells would otherwise be a strip along the top."""
        content = (self.expected >= 1) | (self.observed >= 10)
        if self.domain != "sphere" or not content.any():
            return math.pi
        last = float(theta(self.a1[content]).max())
        return math.pi if last >= math.pi / 2 else min(math.pi, 1.15 * last)

    def density(self, counts: np.ndarray) -> np.ndarray:
        """Counts as densities: per steradian on the sphere, per unit area on the square."""
        area = (self.a1 - self.a0) * (self.b1 - self.b0) * (SPHERE_AREA if self.domain == "sphere" else 1.0)
        n = self.samples
        return counts / (n * area) if n > 0 else np.full(counts.shape, np.nan)

    def quads(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each cell as (x0, x1, y0, y1) in the plot's coordinates: φ across and θ down on the
        sphere (radians), x across and y up on the square."""
        if self.domain == "sphere":
            return 2 * math.pi * self.b0, 2 * math.pi * self.b1, theta(self.a0), theta(self.a1)
        return self.a0, self.a1, self.b0, self.b1


def theta(a: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(1 - 2 * np.asarray(a, dtype=np.float64), -1.0, 1.0))


def cells(case: dict[str, Any]) -> Cells | None:
    """The case's map as cells, or None when the JSON has none (or one whose shapes disagree)."""
    m = case.get("map")
    if not m or not m.get("row_edges") or case.get("domain") not in ("sphere", "square"):
        return None
    re_ = np.asarray([read_number(x) for x in m["row_edges"]])
    rows = len(re_) - 1
    if not (len(m.get("col_edges", ())) == len(m.get("observed", ())) == len(m.get("expected", ())) == rows):
        return None
    a0, a1, b0, b1, r, c, o, e = ([] for _ in range(8))
    for k in range(rows):
        ce = np.asarray([read_number(x) for x in m["col_edges"][k]])
        n = len(ce) - 1
        if len(m["observed"][k]) != n or len(m["expected"][k]) != n:
            return None
        a0.append(np.full(n, re_[k]))
        a1.append(np.full(n, re_[k + 1]))
        b0.append(ce[:-1])
        b1.append(ce[1:])
        r.append(np.full(n, k))
        c.append(np.arange(n))
        o.append(np.asarray(m["observed"][k], dtype=np.float64))
        e.append(np.asarray([read_number(x) for x in m["expected"][k]]))
    cat = np.concatenate
    return Cells(case["domain"], m.get("grid", ""), cat(a0), cat(a1), cat(b0), cat(b1), cat(r).astype(int),
                 cat(c).astype(int), cat(o), cat(e), int(m.get("failed_observed") or 0),
                 read_number(m.get("failed_expected") or 0.0))


@dataclass(frozen=True)
class FurthestOff:
    """The cell furthest off (by Cells.score)."""
    index: int
    row: int
    col: int
    z: float
    observed: float
    expected: float
    x: tuple[float, float]          # its extent in the plot's coordinates (φ, θ or x, y)
    y: tuple[float, float]
    zero_pdf_cells: int             # cells with samples where the pdf is zero

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x[0] + self.x[1]), 0.5 * (self.y[0] + self.y[1])


def furthest_off(c: Cells) -> FurthestOff | None:
    score = c.score
    if not np.isfinite(score).any() or not c.observed.any():
        return None
    # ties go to the cell with the most samples
    best = np.lexsort((-c.observed, -score))[0]
    z = c.deviation
    x0, x1, y0, y1 = c.quads()
    return FurthestOff(int(best), int(c.row[best]), int(c.col[best]), float(z[best]), float(c.observed[best]),
                   float(c.expected[best]), (float(x0[best]), float(x1[best])), (float(y0[best]), float(y1[best])),
                   int(np.sum((c.expected <= 0) & (c.observed > 0))))


def _pair(lo: float, hi: float) -> str:
    """lo–hi with the digits that tell them apart (a sliver at a pole is 3.1411–3.1416)."""
    d = 3
    while d < 8 and f"{lo:.{d}g}" == f"{hi:.{d}g}":
        d += 1
    return f"{lo:.{d}g}–{hi:.{d}g}"


def _span(lo: float, hi: float, angle: bool) -> str:
    if angle:
        return f"{_pair(lo, hi)} rad ({_pair(math.degrees(lo), math.degrees(hi))}°)"
    return _pair(lo, hi)


def location(c: Cells, h: FurthestOff) -> str:
    """Where a cell is, in the domain's own coordinates."""
    if c.domain == "sphere":
        return f"θ {_span(*h.y, True)}, φ {_span(*h.x, True)}"
    return f"x {_span(*h.x, False)}, y {_span(*h.y, False)}"


def _signed(z: float) -> str:
    return ("+∞" if z > 0 else "−∞") if math.isinf(z) else f"{z:+.3g}".replace("-", "−")


def is_chi2(check: dict[str, Any]) -> bool:
    """A Pearson χ² check of one grid (the family names them "chi2 <grid>")."""
    return check["name"].startswith("chi2")


def chi2_failed(case: dict[str, Any]) -> bool:
    """Whether a χ² check rejected: only then does the map show where the sampler is off."""
    return any(is_chi2(k) and k.get("outcome") == "fail" for k in case.get("checks", []))


def caught(case: dict[str, Any]) -> bool:
    """Whether anything is wrong to show: a check failed (a broken twin's, expected to, too),
    or the case failed."""
    return case.get("verdict") == "fail" or any(k.get("outcome") == "fail" for k in case.get("checks", []))


def where(case: dict[str, Any]) -> str | None:
    """One line: the map's cell furthest off, where it is and its counts; None when no χ²
    check failed (a map of noise is off nowhere in particular)."""
    if not chi2_failed(case):
        return None
    c = cells(case)
    h = furthest_off(c) if c else None
    if h is None:
        return None
    return (f"furthest off at {location(c, h)}: (O − E)/√E {_signed(h.z)}, {_count(h.observed)} samples where "
            f"{h.expected:.4g} expected (grid {c.grid})")


def _count(x: float) -> str:
    return f"{int(x):,}".replace(",", " ")


def explanation(case: dict[str, Any]) -> str | None:
    """What a failed case's map shows, and where it is furthest off; for a case no χ² check
    rejects, that its map shows noise."""
    c = cells(case)
    h = furthest_off(c) if c else None
    if h is None:
        return None
    if not chi2_failed(case):
        failed = ", ".join(k["name"] for k in case.get("checks", []) if k.get("outcome") == "fail")
        return (f"The density of the samples, the density the pdf claims, and (O − E)/√E of each cell of grid "
                f"{c.grid}: no χ² test rejects, so the counts agree with the pdf"
                + (f"; what failed is {failed} (the checks' table says why)." if failed else "."))
    bottom = c.theta_shown()
    axes = (f"θ down from 0 to {'π' if bottom == math.pi else f'{bottom:.3g} rad'}, φ across from 0 to 2π"
            if c.domain == "sphere" else "x across, y up")
    n_cells = len(c.observed)
    rows = int(c.row.max()) + 1 if n_cells else 0
    text = (f"The maps are of grid {c.grid} ({rows} rows, {n_cells} cells; {axes}). Left, the density the samples "
            f"have; middle, the density the pdf claims; right, (O − E)/√E of each cell, red where the sampler draws "
            f"more than its pdf says and blue where fewer, about N(0, 1) in each cell if it is right. Furthest off "
            f"(circled) is the cell at {location(c, h)}: {_count(h.observed)} samples where {h.expected:.4g} were "
            f"expected, (O − E)/√E = {_signed(h.z)}.")
    if h.zero_pdf_cells:
        text += f" {h.zero_pdf_cells} cells hold samples where the pdf is zero."
    if (c.expected < 1).any():
        text += " Where the pdf expects less than one sample, E counts as 1."
    if bottom < math.pi:
        text += " Below it the pdf expects nothing and the sampler drew next to nothing."
    if c.domain == "sphere" and c.peaked():
        text += (" The density is peaked: colours are logarithmic, and θ is spaced by the samples each row of "
                 "cells expects, so that the narrow rows about the peak show.")
    failed = (c.failed_observed - c.failed_expected) / math.sqrt(max(c.failed_expected, 1.0))
    if abs(failed) >= 3:
        text += (f" Failed samples (density 0): {_count(c.failed_observed)}, where the pdf's integral expects "
                 f"{c.failed_expected:.4g}.")
    return text
