"""A sampler case's run: its samples in units of UNIT_SAMPLES, each unit's counts and checks'
counters from the kernel, joined in unit order (integers and per-work-item sums added in a
fixed order: the same numbers whatever the work-group size or the number of workers)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.device import Device
from ..core.family import Unit
from .cases import SamplerCase
from .kernel import PER_ITEM, STATS, SUMS, spec_for
from .truth import SamplerTruth

UNIT_SAMPLES = 1 << 24          # a second or a few of one sampler on two cores: what workers share
NONE = 0xFFFFFFFF
_FIRSTS = ("first_bad", "first_mismatch", "first_weight")
_MAXES = ("max_rel", "max_weight_rel")


def case_samples(case: SamplerCase, samples: int | None = None) -> int:
    """The samples a run draws: the case's (or the run's override), in whole work-items."""
    n = samples if samples is not None else case.samples
    return max(PER_ITEM, -(-n // PER_ITEM) * PER_ITEM)


def units(case: SamplerCase, samples: int | None = None) -> list[Unit]:
    n = case_samples(case, samples)
    return [(f, min(UNIT_SAMPLES, n - f)) for f in range(0, n, UNIT_SAMPLES)]


@dataclass(frozen=True)
class UnitCounts:
    """One unit's output: counts per cell of the grids' refinement, the checks' counters (firsts as
    absolute sample indices, or -1), and the weights' sum and sum of squares."""
    first: int
    samples: int
    cells: np.ndarray
    stats: dict[str, float]
    sums: np.ndarray                # kernel.SUMS, added over work-items in order
    seconds: float
    u_at: dict[str, tuple[float, float]] = field(default_factory=dict)   # the u of each first


def run_unit(device: Device, case: SamplerCase, truth: SamplerTruth, unit: Unit, seed: int) -> UnitCounts:
    cl = device.cl
    t0 = time.perf_counter()
    _, prg = device.program(spec_for(case), case.where)
    first, count = unit
    packed = truth.packed
    mf = cl.mem_flags
    bufs = [cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=packed[k])
            for k in ("row_edges", "col_edges", "row_info", "row_table", "col_table")]
    cells = np.zeros(int(packed["cells"]), dtype=np.uint32)
    stats = np.zeros(len(STATS), dtype=np.uint32)
    for k in _FIRSTS:
        stats[STATS.index(k)] = NONE
    items = count // PER_ITEM
    cb = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=cells)
    sb = cl.Buffer(device.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=stats)
    wb = cl.Buffer(device.context, mf.WRITE_ONLY, size=items * len(SUMS) * 8)
    cl.Kernel(prg, "histogram")(device.queue, (items,), None, np.uint64(first), np.uint32(case.key),
                                np.uint32(seed & 0xFFFFFFFF), np.uint32(seed >> 32 & 0xFFFFFFFF),
                                *bufs, packed["rows"], cb, sb, wb)
    sums = np.empty((items, len(SUMS)))
    cl.enqueue_copy(device.queue, cells, cb)
    cl.enqueue_copy(device.queue, stats, sb)
    cl.enqueue_copy(device.queue, sums, wb)
    st: dict[str, float] = {}
    for k, v in zip(STATS, stats.tolist()):
        if k in _FIRSTS:
            st[k] = -1 if v == NONE else first + v
        elif k in _MAXES:
            st[k] = float(np.uint32(v).view(np.float32))
        else:
            st[k] = v
    u_at = {k: uniforms_of(device, case, int(st[k]), seed) for k in _FIRSTS if st[k] >= 0}
    return UnitCounts(first, count, cells.astype(np.int64), st, _ordered_sum(sums), time.perf_counter() - t0, u_at)


def _ordered_sum(rows: np.ndarray) -> np.ndarray:
    """Rows added one after another (numpy's pairwise sum depends on how many there are: a
    unit's sums must not depend on how the run was cut)."""
    out = np.zeros(rows.shape[1])
    for r in rows:
        out += r
    return out


def uniforms_of(device: Device, case: SamplerCase, index: int, seed: int) -> tuple[float, float]:
    """The u of sample `index` of a run: what a message about a bad sample quotes."""
    cl = device.cl
    _, prg = device.program(spec_for(case), case.where)
    ob = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, size=16)
    cl.Kernel(prg, "uniforms_of")(device.queue, (1,), None, np.uint64(index), np.uint32(case.key),
                                  np.uint32(seed & 0xFFFFFFFF), np.uint32(seed >> 32 & 0xFFFFFFFF), ob)
    out = np.empty(2)
    cl.enqueue_copy(device.queue, out, ob)
    return float(out[0]), float(out[1])


@dataclass(frozen=True)
class SamplerRun:
    case: SamplerCase
    truth: SamplerTruth
    samples: int
    cells: np.ndarray               # per cell of the truth's refinement
    stats: dict[str, float]
    sums: np.ndarray                # as UnitCounts'
    seconds: float
    u_at: dict[str, tuple[float, float]] = field(default_factory=dict)   # the u of each first bad sample

    def weight_mean(self) -> tuple[float, float]:
        """E[weight] over every sample (a failed one weighs 0), and its standard error."""
        n = self.samples
        mean = float(self.sums[0]) / n
        return mean, math.sqrt(max(0.0, float(self.sums[1]) / n - mean * mean) / max(1, n - 1))

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """The samples' first moments (3,) and second (3, 3), summed."""
        s = self.sums
        return s[2:5], np.array([[s[5], s[6], s[7]], [s[6], s[8], s[9]], [s[7], s[9], s[10]]])

    def grid_counts(self) -> list[np.ndarray]:
        """Each grid's counts, from those in the refinement of them all."""
        t = self.truth
        return [np.bincount(t.owners[:, k], weights=self.cells, minlength=g.cells).astype(np.int64)
                for k, g in enumerate(t.grids)]


def join(case: SamplerCase, truth: SamplerTruth, parts: list[UnitCounts]) -> SamplerRun:
    """The units' outputs added, in unit order."""
    st: dict[str, float] = {}
    u_at: dict[str, tuple[float, float]] = {}
    for k in STATS:
        vals = [p.stats[k] for p in parts]
        if k in _FIRSTS:
            hits = [p for p in parts if p.stats[k] >= 0]
            st[k] = hits[0].stats[k] if hits else -1      # units are in sample order
            if hits:
                u_at[k] = hits[0].u_at[k]
        elif k in _MAXES:
            st[k] = max(vals)
        else:
            st[k] = int(sum(vals))
    cells = np.sum([p.cells for p in parts], axis=0)
    return SamplerRun(case, truth, sum(p.samples for p in parts), cells, st, _ordered_sum(np.array([p.sums for p in parts])),
                      sum(p.seconds for p in parts), u_at)
