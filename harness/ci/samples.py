"""Values produced anywhere (a NumPy array, a file, a user's own generator), tested as a case:
the same checks, verdicts and JSON as `run`. No OpenCL here.

The values become the per-chunk moments a kernel would have written (sums of powers about the
expected mean, extremes, non-finite counts), and from there take exactly the path of a case's
trials: `verdicts.examine` (finite, bias on 64 batch means, variance, tail), `verdicts.decide`
(Holm over the case's checks at α) and `results.run_json`.

Assumptions, stated where they are used: the values are identically distributed and
independent, or at least the batch means of consecutive runs of n/64 values are (the bias test
holds then; the variance test needs independent values). NaN and ±Inf are counted, left out of
the moments, and fail the `finite` check, as a kernel's non-finite trials do.
"""
from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from ..estimators.cases import Case
from ..core.errors import HarnessError
from ..core.device import KernelSpec
from ..core.moments import BAD, HI, LO, S1, S2, S3, S4, WORDS, Moments
from ..estimators.records import CaseRun
from ..estimators.truth import Truth
from ..core.verdicts import decide
from ..estimators.verdicts import CaseVerdict, examine

MIN_VALUES = 1024            # 16 per batch of the bias test at least
TARGET_CHUNKS = 1024         # chunks the values are cut into: their extremes feed the tail estimate
SPEC = KernelSpec(source="", defines=(("LANES", "1"),))   # no kernel: the JSON names no path


class SamplesError(HarnessError):
    """A values file or array that cannot be tested (exit code 2)."""


def load_values(path: Path) -> np.ndarray:
    """A 1-D NumPy .npy file (any real dtype), or text with one number per line (blank lines
    and lines starting with # skipped; 'nan', 'inf' are numbers and are counted as non-finite)."""
    path = Path(path)
    if not path.exists():
        raise SamplesError(f"{path}: no such file")
    if path.suffix == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise SamplesError(f"{path}: not a readable .npy file ({e})",) from None
        return check_array(a, str(path))
    if path.suffix == ".npz":
        raise SamplesError(f"{path}: an .npz archive; save the one array with numpy.save(file.npy, values)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SamplesError(f"{path}: cannot be read as text ({e}); give a .npy file or one number per line") from None
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip().rstrip(",")
        if not s or s.startswith("#"):
            continue
        try:
            out.append(float(s))
        except ValueError:
            more = len(s.replace(",", " ").split()) > 1
            raise SamplesError(f"{path}, line {i}: {line.strip()[:60]!r} is not "
                               + ("one number (several columns?)" if more else "a number")
                               + "; write one value per line (a single column)") from None
    return check_array(np.array(out, dtype=np.float64), str(path))


def check_array(a: Any, where: str = "values") -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 2 and 1 in a.shape:
        a = a.ravel()
    if a.ndim != 1:
        raise SamplesError(f"{where}: an array of shape {a.shape}; give the values as one 1-D array "
                           "(ravel() it if every value is one independent trial)")
    if a.dtype.kind not in "fiu" and a.dtype != bool:
        raise SamplesError(f"{where}: values of dtype {a.dtype}; give real numbers")
    finite = int(np.isfinite(a.astype(np.float64)).sum())
    if finite < MIN_VALUES:
        raise SamplesError(f"{where}: {finite} finite values of {a.size}; the tests need at least {MIN_VALUES} "
                           "(16 per batch of the bias test)")
    return a


def chunk_moments(values: np.ndarray, starts: np.ndarray, shift: float) -> Moments:
    """The records a kernel writes for chunks values[starts[i]:starts[i+1]]: n and the sums of
    d, d², d³, d⁴ of the finite d = x − shift, their extremes, and the non-finite count."""
    x = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(x)
    d = np.where(ok, x - shift, 0.0)
    rec = np.empty((len(starts), WORDS))
    rec[:, 0] = np.add.reduceat(ok.astype(np.float64), starts)
    p = d.copy()
    for k in (S1, S2, S3, S4):
        rec[:, k] = np.add.reduceat(p, starts)
        p *= d
    rec[:, LO] = np.minimum.reduceat(np.where(ok, d, np.inf), starts)
    rec[:, HI] = np.maximum.reduceat(np.where(ok, d, -np.inf), starts)
    rec[:, BAD] = np.add.reduceat((~ok).astype(np.float64), starts)
    return Moments.from_chunks(rec, shift)


def values_run(values: np.ndarray, mean: float, variance: float | None = None, *, case_id: str = "samples",
               where: str = "values", starts: np.ndarray | None = None, seconds: float = 0.0) -> CaseRun:
    """A CaseRun of the values: chunks of about n/TARGET_CHUNKS values (or `starts`, the
    first index of each chunk: a generator's own batches)."""
    values = check_array(values, where)
    n = values.size
    if starts is None:
        count = min(n, TARGET_CHUNKS)
        starts = np.linspace(0, n, count + 1).round().astype(np.int64)[:-1]
    precision = "float" if values.dtype.kind == "f" and values.dtype.itemsize < 8 else "double"
    case = Case(id=case_id, estimator="samples", where=f"{where}: case {case_id!r}", mean=float(mean),
                variance=None if variance is None else float(variance), precision=precision)
    truth = Truth(mean=float(mean), variance=None if variance is None else float(variance),
                  mean_source="case", variance_source="unknown" if variance is None else "case")
    return CaseRun(case, truth, SPEC, n, chunk_moments(values, np.asarray(starts), float(mean)), seconds, seconds)


def batched(generate: Callable[[int, int], Iterable[float]], batches: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Values from generate(batch_index, seed) for batch_index in range(batches), and each
    batch's first index: each batch is one chunk, so 64 batches are the bias test's batches."""
    parts = []
    for i in range(batches):
        b = np.asarray(generate(i, seed))
        if b.ndim != 1 or b.size == 0:
            raise SamplesError(f"generate({i}, {seed}) returned shape {b.shape}; return a non-empty 1-D array")
        parts.append(b)
    sizes = np.array([p.size for p in parts])
    return np.concatenate(parts), np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)


def examine_values(values: np.ndarray, mean: float, variance: float | None = None, *, alpha: float = 0.01,
                   case_id: str = "samples", where: str = "values", starts: np.ndarray | None = None,
                   checks: tuple[str, ...] | None = None) -> CaseVerdict:
    """The case's checks decided at α (Holm over its p-valued checks, or over `checks` alone:
    e.g. ("finite", "bias") for a bias assertion)."""
    t0 = time.perf_counter()
    v = examine(values_run(values, mean, variance, case_id=case_id, where=where, starts=starts))
    if checks is not None:
        v = replace(v, checks=tuple(c for c in v.checks if c.name in checks))
    v = decide([v], alpha)[0]
    return replace(v, run=replace(v.run, seconds=time.perf_counter() - t0))


def values_result(verdict: CaseVerdict, *, alpha: float, command: list[str], target: str) -> dict[str, Any]:
    """The JSON `run --json` writes, for one case of values (no device: values came from outside)."""
    from .. import results
    r = results.run_json([verdict], seed=None, alpha=alpha, device={"device": "none (values from a file)",
                                                                    "pocl": None},
                         command=command, targets=[target], case_targets={verdict.run.case.id: target},
                         seconds=verdict.run.seconds)
    c = r["cases"][0]
    # no kernel ran: speeds and paths are not the harness's to report
    c.update(kernel_path=None, lanes=None, trials_per_second=None, efficiency=None, samples=1, draws_per_trial=1)
    c["values"] = c.pop("trials")
    c["trials"] = c["values"]
    return r

