"""Moments of trial values: from the kernels' per-chunk power sums to central moments,
merged exactly (Pébay 2008) in a fixed order, so any launch split gives the same bits.
Pure NumPy: no OpenCL here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Layout of one chunk's record as kernels/moments.h writes it.
N, S1, S2, S3, S4, LO, HI, BAD = range(8)
WORDS = 8


@dataclass(frozen=True)
class Moments:
    """Count, mean and central sums M2..M4 (Σ(x−mean)^k) of one set of finite trial
    values, with their extremes and the count of non-finite values. Arrays broadcast:
    a Moments may hold many sets at once (one per chunk or batch)."""
    n: np.ndarray
    mean: np.ndarray
    m2: np.ndarray
    m3: np.ndarray
    m4: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    non_finite: np.ndarray

    @classmethod
    def from_chunks(cls, rec: np.ndarray, shift: float) -> "Moments":
        """rec[c] = (n, Σd, Σd², Σd³, Σd⁴, min d, max d, non-finite) with d = x − shift."""
        n = rec[:, N]
        safe = np.where(n > 0, n, 1.0)
        d = rec[:, S1] / safe
        s2, s3, s4 = rec[:, S2], rec[:, S3], rec[:, S4]
        m2 = np.maximum(s2 - n * d * d, 0.0)
        m3 = s3 - 3 * d * s2 + 2 * n * d ** 3
        m4 = np.maximum(s4 - 4 * d * s3 + 6 * d * d * s2 - 3 * n * d ** 4, 0.0)
        return cls(n, shift + d, m2, m3, m4, shift + rec[:, LO], shift + rec[:, HI], rec[:, BAD])

    @classmethod
    def of_values(cls, x: np.ndarray) -> "Moments":
        """Moments of a 1-D array of values (for tests and NumPy reference runs)."""
        x = np.asarray(x, dtype=np.float64)
        ok = np.isfinite(x)
        v = x[ok]
        m = v.mean() if v.size else 0.0
        d = v - m
        a = lambda t: np.array([t], dtype=np.float64)  # noqa: E731
        return cls(a(v.size), a(m), a((d ** 2).sum()), a((d ** 3).sum()), a((d ** 4).sum()),
                   a(v.min() if v.size else np.inf), a(v.max() if v.size else -np.inf), a((~ok).sum()))

    def __len__(self) -> int:
        return self.n.shape[0]

    def take(self, sl: slice | np.ndarray) -> "Moments":
        return Moments(*(getattr(self, k)[sl] for k in self.__dataclass_fields__))

    @staticmethod
    def merge(a: "Moments", b: "Moments") -> "Moments":
        """Pébay's pairwise update, elementwise."""
        n = a.n + b.n
        safe = np.where(n > 0, n, 1.0)
        delta = b.mean - a.mean
        d_n = delta / safe
        mean = a.mean + b.n * d_n
        m2 = a.m2 + b.m2 + delta * d_n * a.n * b.n
        m3 = (a.m3 + b.m3 + d_n * d_n * delta * a.n * b.n * (a.n - b.n)
              + 3 * d_n * (a.n * b.m2 - b.n * a.m2))
        m4 = (a.m4 + b.m4
              + d_n ** 3 * delta * a.n * b.n * (a.n * a.n - a.n * b.n + b.n * b.n)
              + 6 * d_n * d_n * (a.n * a.n * b.m2 + b.n * b.n * a.m2)
              + 4 * d_n * (a.n * b.m3 - b.n * a.m3))
        return Moments(n, mean, m2, m3, m4, np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi),
                       a.non_finite + b.non_finite)

    def total(self) -> "Moments":
        """All sets merged into one, by a pairwise tree over the fixed order of the sets."""
        m = self
        while len(m) > 1:
            if len(m) % 2:
                last = m.take(slice(-1, None))
                m = m.take(slice(None, -1))
            else:
                last = None
            m = Moments.merge(m.take(slice(0, None, 2)), m.take(slice(1, None, 2)))
            if last is not None:
                m = Moments(*(np.concatenate([getattr(m, k), getattr(last, k)]) for k in self.__dataclass_fields__))
        return m

    def batches(self, count: int) -> "Moments":
        """Contiguous groups of sets (sizes differing by at most one), each merged."""
        edges = np.linspace(0, len(self), count + 1).round().astype(int)
        parts = [self.take(slice(a, b)).total() for a, b in zip(edges[:-1], edges[1:])]
        return Moments(*(np.concatenate([getattr(p, k) for p in parts]) for k in self.__dataclass_fields__))

    # scalar views of a single set
    @property
    def count(self) -> int:
        return int(self.n.sum())

    @property
    def variance(self) -> float:
        """Unbiased sample variance of a single set."""
        n = float(self.n[0])
        return float(self.m2[0]) / (n - 1) if n > 1 else float("nan")

    @property
    def kurtosis(self) -> float:
        """Sample kurtosis m4/m2² (3 for a normal distribution)."""
        n, m2, m4 = float(self.n[0]), float(self.m2[0]), float(self.m4[0])
        return n * m4 / (m2 * m2) if m2 > 0 else float("nan")

    @property
    def skewness(self) -> float:
        n, m2, m3 = float(self.n[0]), float(self.m2[0]), float(self.m3[0])
        return np.sqrt(n) * m3 / m2 ** 1.5 if m2 > 0 else float("nan")
