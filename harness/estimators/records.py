"""What a run of an integral or walk case leaves: the per-chunk records its kernel wrote
(ChunkRecords, computed in one process or joined from many) and the CaseRun made of them,
which the verdicts examine. No device here: running is run.py's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.device import CHUNK, KernelSpec
from ..core.moments import WORDS, Moments

if TYPE_CHECKING:
    from .cases import Case
    from .truth import Truth


@dataclass(frozen=True)
class CaseRun:
    case: Case
    truth: Truth
    spec: KernelSpec
    trials: int
    chunks: Moments
    seconds: float          # device time of the trials, builds excluded
    cpu_seconds: float = math.nan   # CPU time of this process (PoCL's threads) over the same span:
                                    # on a shared VM, stolen time inflates `seconds` but not this
    extra: np.ndarray | None = None   # per-chunk words beyond the moments (walk lengths)

    @property
    def trials_per_second(self) -> float:
        return self.trials / self.seconds if self.seconds > 0 else math.inf

    @property
    def trials_per_cpu_second(self) -> float:
        return self.trials / self.cpu_seconds if self.cpu_seconds > 0 else math.inf


@dataclass(frozen=True)
class ChunkRecords:
    """What the kernel wrote for chunks [first, first + len(rec)): one record each, a function
    of (seed, case, chunk) alone, so records computed anywhere concatenate to the same bits."""
    spec: KernelSpec
    first: int
    rec: np.ndarray         # (chunks, spec.words)
    shift: float            # the records' values are x − shift (the truth's mean)
    seconds: float
    cpu_seconds: float

    @staticmethod
    def join(parts: list["ChunkRecords"]) -> "ChunkRecords":
        """Consecutive parts, in chunk order, as one."""
        parts = sorted(parts, key=lambda p: p.first)
        for a, b in zip(parts, parts[1:]):
            if a.first + len(a.rec) != b.first:
                raise ValueError(f"chunk records are not consecutive: {a.first}+{len(a.rec)} then {b.first}")
        return ChunkRecords(parts[0].spec, parts[0].first, np.concatenate([p.rec for p in parts]), parts[0].shift,
                            sum(p.seconds for p in parts), sum(p.cpu_seconds for p in parts))


def case_run(case: Case, truth: Truth, r: ChunkRecords) -> CaseRun:
    """The CaseRun of chunks [0, n) from their records (computed here or anywhere)."""
    if r.first != 0:
        raise ValueError(f"a case run starts at chunk 0, not {r.first}")
    words = r.spec.words
    return CaseRun(case, truth, r.spec, len(r.rec) * CHUNK, Moments.from_chunks(r.rec[:, :WORDS], r.shift),
                   r.seconds, r.cpu_seconds, r.rec[:, WORDS:] if words > WORDS else None)
