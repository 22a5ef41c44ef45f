"""A plain C reference for the benchmark, compiled at bench time with the system compiler.
It is our ceiling: the same estimator on the same Philox4x32-10 stream, written the way a
performance engineer would write it for this CPU, with nothing of OpenCL in the way.

The program is fixed C in c/ (ref.c; lanes, rng, append, moments, maths headers; integrals.h's
trial() and walks.h's walks_step()), and one generated header per case, case.h: the estimator
and its knobs as defines, and the case's expressions as inline float functions (Expr.to_c).

Float precision, no defects, 1-D, the estimators of `supported`; other cases report no C
ratio rather than a wrong one."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..estimators.cases import Case
from ..estimators.expr import C_ALIASES

# 512-bit vectors: gcc's -march=native prefers 256 on AVX-512 parts (1.5x slower here).
# -fno-trapping-math and -fallow-store-data-races let gcc if-convert the walks' selects and
# conditional stores (to locals of one thread) instead of branching; neither changes a result.
CFLAGS = ["-O3", "-march=native", "-mprefer-vector-width=512", "-fopenmp", "-fno-math-errno", "-fno-trapping-math",
          "-fallow-store-data-races"]
C_DIR = Path(__file__).parent / "c"      # package data


def _mis_terms(case: Case) -> str:
    """Balance heuristic: each technique's samples in turn, f / Σ_k n_k p_k(x) (integrals.cl's
    mis_term), as integrals.h's MIS_TERMS."""
    denom = " ".join(f"s += (REAL){t.samples} * pdf_{k}(x);" for k, t in enumerate(case.techniques))
    body = "".join(f"""
  for (int j = 0; j < {t.samples}; ++j) {{
    next_uniform(r, u);
    EACH {{ REAL x = sample_{i}(u[l]), s = 0.0f; {denom} acc[l] += integrand(x) / s; }}
  }}""" for i, t in enumerate(case.techniques))
    return "#define MIS_TERMS" + body.replace("\n", " \\\n") + "\n"


_INTEGRALS = {"uniform", "stratified", "importance", "mis", "roulette"}     # integrals.h's E_*
_METHODS = {"truncated", "roulette", "collision", "next_event"}     # walks.h's M_*


def supported(case: Case) -> bool:
    if case.defect or case.precision != "float" or case.dims != 1:
        return False
    if case.estimator == "mis":
        return case.heuristic == "balance"
    return case.estimator in _INTEGRALS or (case.estimator == "walk" and case.method in _METHODS)


def case_header(case: Case) -> str:
    """case.h for a supported case: the expression aliases, the estimator's knobs and the
    case's functions (ref.c includes it between maths.h and the estimator)."""
    from ..estimators.kernel import MAX_STEPS, _lit, _walk_moves_matter, case_functions, inline_function
    fns = [inline_function(*f, "float") + "\n" for f in case_functions(case)]
    if case.estimator == "walk":
        knobs = {"METHOD": f"M_{case.method.upper()}", "DEPTH": case.depth, "AT": _lit(case.at, "double"),
                 "MAX_STEPS": f"{MAX_STEPS}u", "NEEDS_DIRECTION": int(_walk_moves_matter(case))}
    else:
        knobs = {"ESTIMATOR": f"E_{case.estimator.upper()}", "SAMPLES": case.samples, "STRATA": case.strata,
                 "SURVIVAL": _lit(case.survival, "double")}
    defines = "".join(f"#define {k} {v}\n" for k, v in knobs.items())
    return C_ALIASES + defines + "".join(fns) + (_mis_terms(case) if case.estimator == "mis" else "")


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def build(case: Case, exe: Path, extra: tuple[str, ...] = ()) -> bool:
    """Compile the case's program to exe, with libmvec where it links, else scalar maths."""
    cc = compiler()
    if cc is None or not supported(case):
        return False
    (exe.parent / "case.h").write_text(case_header(case))
    base = [cc, *CFLAGS, *extra, f"-I{exe.parent}", str(C_DIR / "ref.c"), "-o", str(exe)]
    return subprocess.run([*base, "-lm", "-lmvec"], capture_output=True).returncode == 0 or \
        subprocess.run([*base, "-DNO_MVEC", "-lm"], capture_output=True).returncode == 0


class Reference:
    """A case's C program, compiled once (`ok` is False where it cannot be) and timed as often
    as asked, so a benchmark can interleave it with the kernel it is the ceiling for.
    extra: more compiler flags (tests build the portable paths with -mno-avx512f, -DNO_MVEC)."""

    def __init__(self, case: Case, workdir: Path | None = None, extra: tuple[str, ...] = ()):
        self.case = case
        self._dir = tempfile.TemporaryDirectory(dir=workdir)
        self.exe = Path(self._dir.name) / "ref"
        self.ok = build(case, self.exe, extra)

    def measure(self, trials: int, seed: int, shift: float, reps: int = 2) -> dict | None:
        """Rate (best of reps, trials per second), mean and the summed chunk records, or None."""
        if not self.ok:
            return None
        chunks = max(1, trials // 4096)
        out = subprocess.run([str(self.exe), str(chunks), str(seed), str(self.case.key), repr(float(shift)), str(reps)],
                             capture_output=True, text=True, timeout=600)
        if out.returncode != 0:
            return None
        v = [float(t) for t in out.stdout.split()]
        names = ("rate_cpu", "n", "s1", "s2", "s3", "s4", "min", "max", "bad", "steps", "steps_sq", "max_steps", "capped")
        return {"rate": v[0], "mean": v[1], **dict(zip(names, v[2:]))}

    def close(self) -> None:
        self._dir.cleanup()

    def __enter__(self) -> "Reference":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def measure(case: Case, trials: int, seed: int, shift: float, reps: int = 2,
            workdir: Path | None = None, extra: tuple[str, ...] = ()) -> dict | None:
    """Reference(case).measure once: compile, run, clean up."""
    with Reference(case, workdir, extra) as ref:
        return ref.measure(trials, seed, shift, reps)


def reps_for(trials: int) -> int:
    """Short runs repeat more (a 2^21-trial run lasts milliseconds), all within one process."""
    return max(2, min(16, (1 << 24) // max(1, trials)))
