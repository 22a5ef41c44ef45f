"""The integral and walk kernels' ABI: estimator, heuristic, method and defect numbers, the
moments record (core/moments.py's layout) and the walks' words after it, emitted as
kernels/abi.h (`python -m harness.estimators.abi`; tests/test_abi.py checks the file is current)."""
from __future__ import annotations

from ..core import abi
from ..core.device import CHUNK
from ..core.moments import BAD, HI, LO, N, S1, S2, S3, S4, WORDS

EST = {"uniform": 1, "stratified": 2, "importance": 3, "mis": 4, "control_variate": 5, "roulette": 6, "kernel": 7}
DEFECT = {"": 0, "shared_sample": 1, "overlapping_strata": 2, "no_pdf_division": 3, "weights_above_one": 4,
          "independent_control": 5, "no_survival_division": 6, "scaled": 7}
DEFECT_NOTES = {
    "shared_sample": "uniform: all samples of a trial reuse one point",
    "overlapping_strata": "stratified: stratum i covers [i, i+2)/(N+1)",
    "no_pdf_division": "importance: f(x) instead of f(x)/p(x)",
    "weights_above_one": "mis: weights that sum to more than 1",
    "independent_control": "control variate: g evaluated at another point",
    "no_survival_division": "roulette: f(x) instead of f(x)/P",
    "scaled": "any: every trial times 1 + DEFECT_SCALE (a bias of known size)"}
HEURISTIC = {"average": 1, "maximum": 2, "balance": 3, "power": 4}
WALK_METHOD = {"truncated": 1, "roulette": 2, "collision": 3, "next_event": 4}
WALK_DEFECT = {"": 0, "no_survival_division": 1, "source_twice": 2, "skips_last_vertex": 3}
WALK_DEFECT_NOTES = {
    "no_survival_division": "roulette: weight K/p instead of K/(P p)",
    "source_twice": "next-event: g scored at every vertex as well",
    "skips_last_vertex": "collision: the vertex where the walk dies is not scored"}
MAX_STEPS = 1 << 20              # walks' safety cap: hitting it is counted and fails the case
MOMENT_AT = {"n": N, "s1": S1, "s2": S2, "s3": S3, "s4": S4, "lo": LO, "hi": HI, "bad": BAD}
QUEUES = 16                      # rng.h's queues per chunk (walks.cl checks that the two agree)
# a walk chunk's words after its moments: Σ steps, max steps, capped walks, Σ steps², then the
# length of each queue's first walk: a sample of the walk lengths
WALK_FIELDS = (("steps_sum", 1), ("steps_max", 1), ("capped", 1), ("steps_sq", 1), ("first_lengths", QUEUES))
WALK_EXTRA_AT, _words = abi.layout(WALK_FIELDS)       # offsets in the words after the moments
WALK_AT = {k: WORDS + v for k, v in WALK_EXTRA_AT.items()}
WALK_WORDS = WORDS + _words


def header() -> str:
    return abi.header(
        "abi.h", "MCH_ABI_H", "the integral and walk kernels' numbers and record layouts, as the host reads them",
        [("a chunk's moments record (moments.h writes it, core/moments.py reads it), and the trials of a chunk",
          [f"#define MOM_{k.upper()} {v}" for k, v in MOMENT_AT.items()] + [f"#define MOMENT_WORDS {WORDS}"]
          + abi.knobs((("CHUNK", str(CHUNK), ""),))),
         ("integral estimators (ESTIMATOR) and MIS heuristics (HEURISTIC)",
          abi.codes("EST_", EST)
          + abi.codes("H_", HEURISTIC)),
         ("the integrals' broken twins (DEFECT)", abi.codes("DEFECT_", DEFECT, DEFECT_NOTES)),
         ("walk methods (METHOD) and broken twins (DEFECT)",
          abi.codes("M_", WALK_METHOD) + abi.codes("WDEFECT_", WALK_DEFECT, WALK_DEFECT_NOTES)),
         ("a walk chunk's words after its moments, and the walks' safety cap (MAX_STEPS's default)",
          [f"#define WALK_{k.upper()} {v}" for k, v in WALK_AT.items()]
          + [f"#define WALK_WORDS {WALK_WORDS}", f"#define WALK_MAX_STEPS {MAX_STEPS}u"])],
        "harness.estimators.abi")


if __name__ == "__main__":
    from ..core.device import KERNEL_DIR
    abi.write(KERNEL_DIR / "abi.h", header())
