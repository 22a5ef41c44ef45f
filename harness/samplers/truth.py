"""What a sampler's counts must agree with: the grids (a pilot run's quantiles shape the
adapted ones) and each cell's mass under the claimed pdf, by adaptive quadrature; with `eval`,
its integral (the directional albedo). A function of the case alone, cached across runs."""
from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.device import CACHE_DIR, KERNEL_DIR, Device
from . import grids as G
from .cases import SamplerCase
from .kernel import spec_for

PILOT_SAMPLES = 1 << 21
HIDDEN_P = 1e-9          # a cell whose pilot count this improbable under its quadrature mass hides mass
HIDDEN_SPLIT = 32        # from its nodes (a sliver of support between them): split k × k, integrate again
HIDDEN_PASSES = 2
HIDDEN_MAX = 1 << 21    # rectangles a pass may add, at most
INTEGRANDS = 4                 # samplers.cl: pdf, and pdf times each coordinate of the point
PILOT_KEY = (0x2545F491, 0x4F6CDD1D)     # the pilot's own Philox key: independent of every run's


@dataclass(frozen=True)
class SamplerTruth:
    grids: tuple[G.Grid, ...]
    refinement: G.Grid                  # what the kernel counts in (grids.common_refinement)
    owners: np.ndarray                  # (refinement cells, grids): each one's cell in each grid
    mass: tuple[np.ndarray, ...]        # per grid, each cell's ∫pdf
    mass_error: tuple[np.ndarray, ...]  # and its estimated quadrature error
    pdf_integral: float
    quadrature_error: float
    unresolved: float                   # error of rectangles the quadrature gave up on
    evaluations: int
    mean: np.ndarray                    # ∫x pdf / ∫pdf: the successful samples' mean point (x, y, z)
    mean_error: np.ndarray
    eval_integral: float | None = None  # ∫eval, with eval
    eval_error: float | None = None
    seconds: float = 0.0

    @property
    def packed(self) -> dict[str, np.ndarray]:
        return G.pack(self.refinement)


_DEVICE: list[Device] = []


def device() -> Device:
    """The process's device for truths (the pipeline derives truths before it holds one)."""
    if not _DEVICE:
        _DEVICE.append(Device())
    return _DEVICE[0]


def _integrator(dev: Device, prg, which: int):
    cl = dev.cl
    kern = cl.Kernel(prg, "integrate")

    def integrate(rects: np.ndarray, order: int, whole: bool) -> np.ndarray:
        out = np.empty((len(rects), 5, INTEGRANDS))
        for s in range(0, len(rects), 1 << 18):
            r = np.ascontiguousarray(rects[s:s + (1 << 18)], dtype=np.float64)
            rb = cl.Buffer(dev.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=r)
            ob = cl.Buffer(dev.context, cl.mem_flags.WRITE_ONLY, size=r.shape[0] * 5 * INTEGRANDS * 8)
            kern(dev.queue, (r.shape[0],), None, rb, np.int32(which), np.int32(order), np.int32(whole), ob)
            cl.enqueue_copy(dev.queue, out[s:s + len(r)].reshape(-1), ob)
        return out
    return integrate


def pilot_points(dev: Device, prg, case: SamplerCase, n: int = PILOT_SAMPLES) -> np.ndarray:
    """Cell coordinates of the pilot run's valid samples."""
    cl = dev.cl
    ab = cl.Buffer(dev.context, cl.mem_flags.WRITE_ONLY, size=n * 16)
    ok = cl.Buffer(dev.context, cl.mem_flags.WRITE_ONLY, size=n)
    cl.Kernel(prg, "pilot")(dev.queue, (n,), None, np.uint64(0), np.uint32(case.key), np.uint32(PILOT_KEY[0]),
                            np.uint32(PILOT_KEY[1]), ab, ok)
    h_ab, h_ok = np.empty((n, 2)), np.empty(n, dtype=np.uint8)
    cl.enqueue_copy(dev.queue, h_ab, ab)
    cl.enqueue_copy(dev.queue, h_ok, ok)
    return h_ab[h_ok != 0]


def derive(case: SamplerCase, dev: Device | None = None) -> SamplerTruth:
    import time
    t0 = time.perf_counter()
    dev = dev or device()
    _, prg = dev.program(spec_for(case), case.where)
    pilot = pilot_points(dev, prg, case)
    grids = G.grids_for(case.domain, pilot)
    fine, owners = G.common_refinement(grids)
    rects = G.rectangles(fine)
    q = _with_hidden_mass(G.adaptive(rects, _integrator(dev, prg, 0), case.samples), rects, fine, pilot,
                          _integrator(dev, prg, 0), case.samples)
    mass, err = [], []
    for k, g in enumerate(grids):
        mass.append(np.bincount(owners[:, k], weights=q.values[:, 0], minlength=g.cells))
        err.append(np.bincount(owners[:, k], weights=q.errors[:, 0], minlength=g.cells))
    ev = ee = None
    evals = q.evaluations
    if case.has_eval:
        qe = G.adaptive(rects, _integrator(dev, prg, 1), case.samples)
        ev, ee = float(qe.values[:, 0].sum()), float(qe.errors[:, 0].sum() + qe.unresolved)
        evals += qe.evaluations
    total, total_err = q.values.sum(axis=0), q.errors.sum(axis=0)
    p = total[0]
    mean = total[1:] / p
    mean_err = (total_err[1:] + np.abs(mean) * total_err[0]) / p
    return SamplerTruth(tuple(grids), fine, owners, tuple(mass), tuple(err), float(p), float(total_err[0] + q.unresolved),
                        q.unresolved, evals, mean, mean_err, ev, ee, time.perf_counter() - t0)


def _with_hidden_mass(q: G.Quadrature, rects: np.ndarray, fine: G.Grid, pilot: np.ndarray, integrate,
                      samples: int) -> G.Quadrature:
    """Where the pilot's samples crowd a cell the quadrature gives (almost) no mass, the rules'
    nodes all missed a sliver of support (a thin spherical triangle seen edge-on): those cells
    are integrated again from a k × k split, up to HIDDEN_PASSES times. A sampler that really
    draws where its pdf has no mass keeps its cells' masses, and the checks see it."""
    from scipy import stats
    values, errors, evaluations = q.values.copy(), q.errors.copy(), q.evaluations
    seen = G.counts(fine, pilot)
    split = HIDDEN_SPLIT
    for _ in range(HIDDEN_PASSES):
        lam = PILOT_SAMPLES * np.maximum(values[:, 0] + errors[:, 0], 0.0)
        hidden = np.nonzero((seen >= 10) & (stats.poisson.sf(seen - 1, lam) < HIDDEN_P))[0]
        if hidden.size == 0 or hidden.size * split * split > HIDDEN_MAX:
            break           # nothing hidden; or hidden so widely that the sampler, not a sliver, is off
        sub = G.adaptive(G.subdivide(rects[hidden], split), integrate, samples)
        k2 = split * split
        values[hidden] = sub.values.reshape(len(hidden), k2, -1).sum(axis=1)
        errors[hidden] = sub.errors.reshape(len(hidden), k2, -1).sum(axis=1)
        evaluations += sub.evaluations
        split *= 4
    return G.Quadrature(values, errors, evaluations, q.levels, q.unresolved)


def truth_key(case: SamplerCase) -> str:
    h = hashlib.sha256(f"{case.source_hash} {case.id} {case.samples}".encode())
    for p in [Path(__file__).parent / n for n in ("truth.py", "grids.py", "kernel.py")] + sorted(KERNEL_DIR.rglob("*.h")) \
            + [KERNEL_DIR / "samplers.cl"]:
        h.update(p.read_bytes())
    return h.hexdigest()[:32]


def derive_cached(case: SamplerCase, cache_dir: Path | None = CACHE_DIR) -> SamplerTruth:
    """derive(case), from cache_dir/truth when this code derived it before."""
    path = None if cache_dir is None else cache_dir / "truth" / f"sampler-{truth_key(case)}.pickle"
    if path is not None:
        try:
            t = pickle.loads(path.read_bytes())
            if isinstance(t, SamplerTruth):
                return t
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, TypeError):
            pass
    t = derive(case)
    if path is not None:
        try:
            from ..core.atomic import replace_atomic
            replace_atomic(path, lambda tmp: Path(tmp).write_bytes(pickle.dumps(t)))
        except OSError:
            pass                                  # a read-only cache only costs time
    return t
