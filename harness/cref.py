"""A plain C reference for the benchmark, compiled at bench time with the system compiler:
the same estimator, the same Philox4x32-10 stream layout, OpenMP over chunks and SIMD
over trials, double accumulation of the same four power sums. It is our ceiling.

Only the uniform (primary/secondary) estimator is generated so far; other workloads
report no C ratio rather than a wrong one."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from .cases import Case
from .expr import C_ALIASES

CFLAGS = ["-O3", "-march=native", "-fopenmp", "-fno-math-errno"]

_SOURCE = r"""
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
typedef float REAL;
typedef float REALV;
#ifndef NO_MVEC
/* glibc's vector maths (libmvec), as its own headers declare it under -ffast-math */
#pragma omp declare simd notinbranch
float sinf(float);
#pragma omp declare simd notinbranch
float cosf(float);
#pragma omp declare simd notinbranch
float expf(float);
#pragma omp declare simd notinbranch
float logf(float);
#endif
#define sin sinf
#define cos cosf
#define exp expf
#define log logf
#define sqrt sqrtf
#define fabs fabsf
#define fmin fminf
#define fmax fmaxf
#define pow powf
#define tan tanf

static inline float integrand(float x) { return EXPR; }

static inline void philox4(uint64_t t, uint32_t block, uint32_t ckey, uint32_t k0, uint32_t k1, uint32_t *w) {
  uint32_t c0 = (uint32_t)t, c1 = (uint32_t)(t >> 32), c2 = block, c3 = ckey;
  for (int r = 0; r < 10; ++r) {
    uint64_t p0 = (uint64_t)c0 * 0xD2511F53u, p1 = (uint64_t)c2 * 0xCD9E8D57u;
    uint32_t n0 = (uint32_t)(p1 >> 32) ^ c1 ^ k0, n2 = (uint32_t)(p0 >> 32) ^ c3 ^ k1;
    c1 = (uint32_t)p1; c3 = (uint32_t)p0; c0 = n0; c2 = n2;
    k0 += 0x9E3779B9u; k1 += 0xBB67AE85u;
  }
  w[0] = c0; w[1] = c1; w[2] = c2; w[3] = c3;
}

int main(int argc, char **argv) {
  uint64_t chunks = strtoull(argv[1], 0, 10);
  uint64_t seed = strtoull(argv[2], 0, 10);
  uint32_t ckey = (uint32_t)strtoul(argv[3], 0, 10);
  double shift = atof(argv[4]);
  double s1 = 0, s2 = 0, s3 = 0, s4 = 0;
  double t0 = omp_get_wtime();
#pragma omp parallel for reduction(+:s1,s2,s3,s4) schedule(static)
  for (uint64_t c = 0; c < chunks; ++c) {
    double a1 = 0, a2 = 0, a3 = 0, a4 = 0;
#pragma omp simd reduction(+:a1,a2,a3,a4)
    for (int i = 0; i < 4096; ++i) {
      /* rng.h's queues: trial c·4096 + q + 16·it draws words it·SAMPLES... of stream c·4096 + q */
      uint64_t s = c * 4096 + (uint64_t)(i % 16);
      uint32_t first = (uint32_t)(i / 16) * SAMPLES;
      float acc = 0.0f;
      for (uint32_t d = first; d < first + SAMPLES; ++d) {
        uint32_t w[4];
        philox4(s, d / 4, ckey, (uint32_t)seed, (uint32_t)(seed >> 32), w);
        acc += integrand((float)((w[d % 4] >> 8) | 1u) * 0x1p-24f);
      }
      double d = (double)(acc / (float)SAMPLES) - shift, d2 = d * d;
      a1 += d; a2 += d2; a3 += d2 * d; a4 += d2 * d2;
    }
    s1 += a1; s2 += a2; s3 += a3; s4 += a4;
  }
  double dt = omp_get_wtime() - t0;
  printf("%.17g %.17g %.17g\n", (double)chunks * 4096.0 / dt, shift + s1 / ((double)chunks * 4096.0), s2);
  return 0;
}
"""


def supported(case: Case) -> bool:
    return case.estimator == "uniform" and case.dims == 1 and not case.defect and case.precision == "float"


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def run(case: Case, trials: int, seed: int, shift: float, workdir: Path | None = None) -> tuple[float, float] | None:
    """(trials per second, mean) of the C reference, or None where it cannot be built."""
    cc = compiler()
    if cc is None or not supported(case):
        return None
    with tempfile.TemporaryDirectory(dir=workdir) as d:
        src, exe = Path(d) / "ref.c", Path(d) / "ref"
        src.write_text(_SOURCE.replace("EXPR", case.integrand.to_c("float")).replace("#define tan tanf\n", "#define tan tanf\n" + C_ALIASES))
        base = [cc, *CFLAGS, f"-DSAMPLES={case.samples}", str(src), "-o", str(exe)]
        # with glibc's vector maths where it links, else scalar maths
        if subprocess.run([*base, "-lm", "-lmvec"], capture_output=True).returncode != 0 and \
                subprocess.run([*base, "-DNO_MVEC", "-lm"], capture_output=True).returncode != 0:
            return None
        chunks = max(1, trials // 4096)
        best, mean = 0.0, float("nan")
        for _ in range(2):            # best of two, on the same stream
            out = subprocess.run([str(exe), str(chunks), str(seed), str(case.key), repr(shift)],
                                 capture_output=True, text=True, timeout=600)
            if out.returncode != 0:
                return None
            rate, m, _ = (float(v) for v in out.stdout.split())
            if rate > best:
                best, mean = rate, m
        return best, mean
