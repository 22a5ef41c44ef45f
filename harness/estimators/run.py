"""Running cases on the device: trials in chunks, launches in batches, moments back.

Chunk c holds trials [c·CHUNK, (c+1)·CHUNK) and is always reduced by one work-item, so
the per-chunk records, and everything computed from them in a fixed order, are the
same whatever the work-group size or the number of chunks per launch.
"""
from __future__ import annotations

import math
import resource
import time
from typing import Callable

import numpy as np

from .cases import Case
from ..core.device import CHUNK, Device, KernelSpec
from .kernel import spec_for
from .records import CaseRun, ChunkRecords, case_run
from ..core.statistics import BATCHES, POWER, norm_ppf
from .truth import Truth

DEFAULT_SEED = 20261214
MIN_AUTO_TRIALS = 1 << 20
MAX_AUTO_TRIALS = 1 << 28
TARGET_RELATIVE_BIAS = 0.005      # default trials make a 0.5 % bias detectable
LOCAL_SIZE = 8                    # explicit: left to choose, PoCL may use one core
DRAWS_PER_LAUNCH = 1 << 25        # launches of ~tens of ms amortise the ~0.4 ms launch cost


def round_trials(trials: int) -> int:
    """Whole chunks, and at least one chunk per batch of the bias test."""
    return max(BATCHES, math.ceil(trials / CHUNK)) * CHUNK


def auto_trials(truth: Truth, alpha: float) -> int:
    """Enough trials that a bias of TARGET_RELATIVE_BIAS of the mean is detected with
    probability POWER at level alpha (normal approximation), within fixed bounds."""
    var = truth.variance
    if var is None or not math.isfinite(var) or truth.mean == 0:
        return round_trials(1 << 24)
    z = norm_ppf(1 - alpha / 2) + norm_ppf(POWER)
    need = var * (z / (TARGET_RELATIVE_BIAS * abs(truth.mean))) ** 2
    # 1.15: t(63) against normal quantiles; 1.4: the batch-means standard error is itself
    # estimated (±9 % at 63 dof), and the promise should hold for the estimate too
    need = 1 << max(0, math.ceil(math.log2(max(need * 1.15 * 1.4, 1.0))))
    return round_trials(min(MAX_AUTO_TRIALS, max(MIN_AUTO_TRIALS, need)))


def case_trials(case: Case, truth: Truth, trials: int | None, case_alpha: float) -> int:
    """The trials an integral or walk case runs: the run's `trials`, else its own, else enough
    for auto_trials at its share of the run's α; whole chunks. One rule for every executor."""
    return round_trials(trials or case.trials or auto_trials(truth, case_alpha))


def run_case(device: Device, case: Case, truth: Truth, trials: int, seed: int,
             local_size: int = LOCAL_SIZE, launch_chunks: int | None = None,
             progress: Callable[[float], None] | None = None, spec: KernelSpec | None = None) -> CaseRun:
    """Trials [0, trials) of the case; `spec` overrides the kernel the device would choose."""
    trials = round_trials(trials)
    r = chunk_records(device, case, truth, 0, trials // CHUNK, seed, local_size, launch_chunks, progress, spec)
    return case_run(case, truth, r)


def record_shift(truth: Truth) -> float:
    return float(truth.mean) if math.isfinite(truth.mean) else 0.0


def chunk_records(device: Device, case: Case, truth: Truth, first_chunk: int, n_chunks: int, seed: int,
                  local_size: int = LOCAL_SIZE, launch_chunks: int | None = None,
                  progress: Callable[[float], None] | None = None, spec: KernelSpec | None = None) -> ChunkRecords:
    """Chunks [first_chunk, first_chunk + n_chunks) of the case (CHUNK trials each)."""
    cl = device.cl
    if spec is None:
        spec, prg = device.program(spec_for(case), case.where)
    else:
        prg = device.build(spec, case.where)
    kernel = cl.Kernel(prg, spec.entry)
    if launch_chunks is None:
        draws = case.draws_per_trial * (1 + (truth.mean_steps or 0))
        launch_chunks = max(1, int(DRAWS_PER_LAUNCH // (CHUNK * max(1, draws))))
    launch_chunks = max(local_size, (launch_chunks // local_size) * local_size)
    launch_chunks = min(launch_chunks, math.ceil(n_chunks / local_size) * local_size)
    rec = np.empty((n_chunks, spec.words), dtype=np.float64)
    buf = cl.Buffer(device.context, cl.mem_flags.WRITE_ONLY, launch_chunks * spec.words * 8)
    shift = np.float64(record_shift(truth))
    # an empty launch first: PoCL compiles the work-group function lazily, and that is build
    # time, not trial time
    kernel(device.queue, (local_size,), (local_size,), np.uint64(seed), np.uint32(case.key), np.uint64(0),
           np.uint32(0), shift, buf)
    device.queue.finish()
    t0, c0 = time.perf_counter(), _cpu()
    for first in range(0, n_chunks, launch_chunks):
        count = min(launch_chunks, n_chunks - first)
        global_size = math.ceil(count / local_size) * local_size
        kernel(device.queue, (global_size,), (local_size,), np.uint64(seed), np.uint32(case.key),
               np.uint64(first_chunk + first), np.uint32(count), shift, buf)
        cl.enqueue_copy(device.queue, rec[first:first + count], buf, is_blocking=True)
        if progress:
            progress((first + count) / n_chunks)
    return ChunkRecords(spec, first_chunk, rec, float(shift), time.perf_counter() - t0, _cpu() - c0)


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
