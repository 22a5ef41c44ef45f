"""The cells a sampler's samples are counted in, and the quadrature of its pdf over them.

Every domain is seen through cell coordinates (a, b) in [0,1)² of uniform measure (kernels/
samplers.cl): on the sphere a = (1 − cos θ)/2 and b = φ/2π, so cells of equal (a, b)-area are
cells of equal solid angle. A grid is rows of `a`, each row with its own column edges in `b`:
uniform grids (Mitsuba's equal-measure cells) and grids adapted to a pilot run's quantiles,
whose cells hold equal mass and so resolve a peaked density where uniform cells cannot.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

# (rows, columns) of each grid, per domain
UNIFORM = {"sphere": (32, 64), "square": (32, 32)}
ADAPTED = {"sphere": ((8, 16), (64, 128)), "square": ((8, 8), (64, 64))}
MIN_PER_CELL = 16          # pilot points a column of an adapted row needs, at least

# adaptive quadrature: a rectangle is accepted when its rule and its quarters' disagree by at
# most REL_TOL of its mass, or by ABS_COUNTS / N of the whole mass (a twentieth of a count of N
# samples): where an edge of the support cuts it, the error falls only as its area does, and
# needs to be small only against the counts' own noise, to which the χ² adds it (verdicts.py)
REL_TOL = 1e-7
ABS_COUNTS = 0.05
HIGH_ORDER_LEVELS = 3       # levels refined with the 5-point rule; deeper ones with 3 points
MAX_LEVELS = 28
MAX_ACTIVE = 1 << 22


@dataclass(frozen=True)
class Grid:
    name: str
    kind: str                       # "uniform" | "adapted"
    row_edges: np.ndarray           # (R + 1,) in a, from 0 to 1
    col_edges: tuple[np.ndarray, ...]   # per row, (C_r + 1,) in b, from 0 to 1

    @property
    def rows(self) -> int:
        return len(self.row_edges) - 1

    @property
    def cells(self) -> int:
        return sum(len(c) - 1 for c in self.col_edges)

    def split(self, flat: np.ndarray) -> list[np.ndarray]:
        """A flat per-cell array as one array per row."""
        ends = np.cumsum([len(c) - 1 for c in self.col_edges])
        return np.split(np.asarray(flat), ends[:-1])


def uniform_grid(rows: int, cols: int) -> Grid:
    edges = np.linspace(0.0, 1.0, cols + 1)
    return Grid(f"uniform {rows}×{cols}", "uniform", np.linspace(0.0, 1.0, rows + 1), tuple(edges for _ in range(rows)))


EDGE_SPACINGS = 8          # an edge this many of the extreme pilot points' spacings past them


def _quantile_edges(v: np.ndarray, k: int) -> np.ndarray:
    """k cells at the quantiles of v, and an edge just past each extreme of v (EDGE_SPACINGS of
    the outer cells' mean spacings beyond them): where the support ends (a small cone's rim), the
    cell that holds the edge is then thin, and its quadrature converges in a few levels."""
    if not v.size:
        return np.array([0.0, 1.0])
    inner = np.quantile(v, np.arange(1, k) / k)
    per = max(1.0, v.size / k)
    lo, hi = v.min(), v.max()
    below = lo - EDGE_SPACINGS * ((inner[0] if inner.size else hi) - lo) / per
    above = hi + EDGE_SPACINGS * (hi - (inner[-1] if inner.size else lo)) / per
    e = np.unique(np.concatenate([[0.0, below, above, 1.0], inner]))
    return e[(e >= 0) & (e <= 1)]


def adapted_grid(ab: np.ndarray, rows: int, cols: int) -> Grid:
    """Rows at the pilot points' quantiles of a, columns at each row's quantiles of b."""
    a, b = ab[:, 0], ab[:, 1]
    re = _quantile_edges(a, rows)
    row_of = np.clip(np.searchsorted(re, a, side="right") - 1, 0, len(re) - 2)
    cols_ = []
    for r in range(len(re) - 1):
        br = b[row_of == r]
        cols_.append(_quantile_edges(br, max(1, min(cols, br.size // MIN_PER_CELL))))
    return Grid(f"adapted {rows}×{cols}", "adapted", re, tuple(cols_))


def grids_for(domain: str, pilot_ab: np.ndarray) -> tuple[Grid, ...]:
    return (uniform_grid(*UNIFORM[domain]),) + tuple(adapted_grid(pilot_ab, r, c) for r, c in ADAPTED[domain])


ROW_SHIFT = 16             # rows looked up by the float bits of a >> ROW_SHIFT (128 bins an octave)
COL_BINS = 256             # and columns by 256 equal steps of b, each row's own


def pack(g: Grid) -> dict[str, np.ndarray]:
    """A grid as the histogram kernel reads it (samplers.cl): row edges; every row's column
    edges, one after another; per row (first column edge, columns, first cell); and the lookup
    tables that bound a sample's row and column before a short binary search: the row of each
    float-bits bin's first value, and per row the column of each b = k / COL_BINS."""
    ri, n_c, n_cells, ct = [], 0, 0, []
    for c in g.col_edges:
        ri.append((n_c, len(c) - 1, n_cells))
        n_c += len(c)
        n_cells += len(c) - 1
        ct.append(np.clip(np.searchsorted(c, np.arange(COL_BINS + 1) / COL_BINS, side="right") - 1, 0, len(c) - 2))
    bins = (np.float32(1).view(np.uint32) >> ROW_SHIFT) + 2
    starts = (np.arange(bins, dtype=np.uint32) << ROW_SHIFT).view(np.float32).astype(np.float64)
    rt = np.clip(np.searchsorted(g.row_edges, np.minimum(starts, 1.0), side="right") - 1, 0, g.rows - 1)
    return {"row_edges": np.asarray(g.row_edges, dtype=np.float64),
            "col_edges": np.concatenate(g.col_edges).astype(np.float64),
            "row_info": np.asarray(ri, dtype=np.int32).ravel(), "rows": np.int32(g.rows), "cells": np.int64(n_cells),
            "row_table": rt.astype(np.int32), "col_table": np.concatenate(ct).astype(np.int32)}


def common_refinement(grids: tuple[Grid, ...]) -> tuple[Grid, np.ndarray]:
    """The coarsest grid whose every cell lies in one cell of each grid (rows at every grid's row
    edges, each row's columns at the column edges of every grid's row over it), and (n, len(grids))
    the cell of each grid each of its cells lies in. Samples are counted in it once; each grid's
    counts and masses are sums over it."""
    bands = np.unique(np.concatenate([g.row_edges for g in grids]))
    offsets = np.cumsum([0] + [g.cells for g in grids])
    cols, owners = [], []
    for a0, a1 in zip(bands[:-1], bands[1:]):
        mid = 0.5 * (a0 + a1)
        rows = [int(np.clip(np.searchsorted(g.row_edges, mid, side="right") - 1, 0, g.rows - 1)) for g in grids]
        edges = np.unique(np.concatenate([g.col_edges[r] for g, r in zip(grids, rows)]))
        bm = 0.5 * (edges[:-1] + edges[1:])
        own = []
        for k, (g, r) in enumerate(zip(grids, rows)):
            first = offsets[k] + sum(len(c) - 1 for c in g.col_edges[:r])
            own.append(first + np.clip(np.searchsorted(g.col_edges[r], bm, side="right") - 1, 0, len(g.col_edges[r]) - 2))
        cols.append(edges)
        owners.append(np.column_stack(own) - offsets[:-1])
    return Grid("refinement", "refinement", bands, tuple(cols)), np.concatenate(owners).astype(np.int64)


def counts(g: Grid, ab: np.ndarray) -> np.ndarray:
    """Points' counts per cell of g (as the kernel bins them: e[k] <= v < e[k + 1])."""
    row = np.clip(np.searchsorted(g.row_edges, ab[:, 0], side="right") - 1, 0, g.rows - 1)
    out = np.zeros(g.cells, dtype=np.int64)
    first = 0
    for r, c in enumerate(g.col_edges):
        b = ab[row == r, 1]
        col = np.clip(np.searchsorted(c, b, side="right") - 1, 0, len(c) - 2)
        out[first:first + len(c) - 1] = np.bincount(col, minlength=len(c) - 1)
        first += len(c) - 1
    return out


def subdivide(rects: np.ndarray, k: int) -> np.ndarray:
    """Each rectangle as k × k equal ones, in order (rectangle i's are rows i·k² .. (i + 1)·k²)."""
    t = np.arange(k + 1) / k
    a = rects[:, :1] + (rects[:, 1:2] - rects[:, :1]) * t
    b = rects[:, 2:3] + (rects[:, 3:4] - rects[:, 2:3]) * t
    out = np.empty((len(rects), k, k, 4))
    out[..., 0] = a[:, :-1, None]
    out[..., 1] = a[:, 1:, None]
    out[..., 2] = b[:, None, :-1]
    out[..., 3] = b[:, None, 1:]
    return out.reshape(-1, 4)


def rectangles(g: Grid) -> np.ndarray:
    """A grid's cells as (a0, a1, b0, b1), in its cells' order."""
    return np.concatenate([np.column_stack([np.full(len(c) - 1, a0), np.full(len(c) - 1, a1), c[:-1], c[1:]])
                           for a0, a1, c in zip(g.row_edges[:-1], g.row_edges[1:], g.col_edges)])


@dataclass(frozen=True)
class Quadrature:
    values: np.ndarray              # per rectangle and integrand (n, K)
    errors: np.ndarray              # and their estimated errors (the rule against its quarters)
    evaluations: int
    levels: int
    unresolved: float               # error estimate of the first integrand's rectangles given up on


def adaptive(rects: np.ndarray, integrate: Callable[[np.ndarray, int, bool], np.ndarray], samples: int) -> Quadrature:
    """Each rectangle's integrals, refined by quarters where the rule on a rectangle and on its
    quarters disagree on the first integrand (the pdf: an edge of its support, a peak), to what
    `samples` samples can see. `integrate(rects, order, whole)` returns, per rectangle, the rule
    of `order` points on the whole (where `whole`) and on its four quarters, for each integrand:
    (n, 5, K), or (n, 5) for one."""
    abs_tol = ABS_COUNTS / samples
    n = len(rects)
    values = errors = None
    active, owner, coarse = rects, np.arange(n), None
    evaluations, level, unresolved = 0, 0, 0.0
    while active.size:
        order = 5 if level < HIGH_ORDER_LEVELS else 3
        out = integrate(active, order, coarse is None)
        out = out[:, :, None] if out.ndim == 2 else out
        if values is None:
            values, errors = np.zeros((n, out.shape[2])), np.zeros((n, out.shape[2]))
        evaluations += (5 if coarse is None else 4) * order * order * len(active)
        whole = out[:, 0] if coarse is None else coarse
        fine = out[:, 1:].sum(axis=1)
        err = np.abs(fine - whole)
        # every rectangle is refined once: two rules agreeing by chance (both missing a peak) is rarer
        done = ((err[:, 0] <= np.maximum(REL_TOL * np.abs(fine[:, 0]), abs_tol)) & (level > 0)) | ~np.isfinite(err[:, 0])
        last = level == MAX_LEVELS or 4 * int((~done).sum()) > MAX_ACTIVE
        if last:
            unresolved = float(err[~done, 0].sum())
            done[:] = True
        np.add.at(values, owner[done], fine[done])
        np.add.at(errors, owner[done], err[done])
        keep = ~done
        if not keep.any():
            break
        q = active[keep]
        am, bm = 0.5 * (q[:, 0] + q[:, 1]), 0.5 * (q[:, 2] + q[:, 3])
        kids = np.stack([np.column_stack([q[:, 0], am, q[:, 2], bm]), np.column_stack([am, q[:, 1], q[:, 2], bm]),
                         np.column_stack([q[:, 0], am, bm, q[:, 3]]), np.column_stack([am, q[:, 1], bm, q[:, 3]])], axis=1)
        active = kids.reshape(-1, 4)
        coarse = out[keep, 1:].reshape(-1, out.shape[2])
        owner = np.repeat(owner[keep], 4)
        level += 1
    return Quadrature(values, errors, evaluations, level, unresolved)
