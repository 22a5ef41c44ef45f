"""A plain C reference for the benchmark, compiled at bench time with the system compiler.
It is our ceiling: the same estimator on the same Philox4x32-10 stream, written the way a
performance engineer would write it for this CPU, with nothing of OpenCL in the way.

One C frame holds what every workload shares:
  * lanes: a chunk's QUEUES = 16 queues are 16 SIMD lanes (arrays of 16 and `#pragma omp
    simd` loops, one 512-bit vector each), as rng.h's LANES = 16;
  * the RNG: Philox over the 16 lanes and NB blocks at once (2·NB independent chains for the
    out-of-order core; AVX-512 or AVX2 intrinsics where gcc's own code is slow, plain C elsewhere)
    into a buffer of 4·NB words per lane that every lane consumes at the same draw, so lane
    q draws stream c·4096 + q word by word: the kernel's stream, whatever NB is;
  * moments: a chunk's values go to a buffer, then one pass computes moments.h's eight words
    (finite count, Σd..Σd⁴ in double for d = value − shift, min, max, non-finite count);
    one record per chunk, summed in chunk order, so every run prints the same sums;
  * OpenMP over groups of chunks, timed after a warm-up, best of `reps` runs, in trials per
    second of wall time and per CPU second (robust on a shared machine).
A small body per estimator goes in it: `trial()` for the integral estimators (integrals.cl's
trial_estimate, lane by lane), or `walks_step()` for random walks (one iteration of walks.cl's
run_walks loop; two chunks' walks interleave so one's long dependency chain hides the other's).
The case's expressions become inline float functions (Expr.to_c), vectorised by gcc with
glibc's vector maths (libmvec, 16-lane AVX-512 variants) where it links, scalar libm otherwise.

Float precision, no defects, 1-D, the estimators of `supported`; other cases report no C
ratio rather than a wrong one."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from .estimators.cases import Case
from .estimators.expr import C_ALIASES

# 512-bit vectors: gcc's -march=native prefers 256 on AVX-512 parts (1.5x slower here).
# -fno-trapping-math and -fallow-store-data-races let gcc if-convert the walks' selects and
# conditional stores (to locals of one thread) instead of branching; neither changes a result.
CFLAGS = ["-O3", "-march=native", "-mprefer-vector-width=512", "-fopenmp", "-fno-math-errno", "-fno-trapping-math",
          "-fallow-store-data-races"]
WORDS = 12       # per-chunk record: the 8 moment words, then Σ steps, Σ steps², max steps, capped walks

_FRAME = r"""
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

#define L 16                     /* the QUEUES of a chunk, one SIMD lane each */
#define CHUNK 4096
#define PER_LANE (CHUNK / L)     /* trials (or walks) of each queue */
#define NB 2                     /* Philox blocks per lane per refill */
#define WORDS 12
#define EACH _Pragma("omp simd") for (int l = 0; l < L; ++l)
#define A64 __attribute__((aligned(64)))

/* ---- rng.h's stream: word d of stream s is word d % 4 of Philox4x32-10 at
 * counter (s_lo, s_hi, d / 4, case_key), key (seed_lo, seed_hi) */
typedef struct {
  uint32_t w[4 * NB][L] A64;     /* the buffer: w[k][l] is lane l's k-th word of the refill */
  uint32_t t0[L] A64, t1[L] A64; /* each lane's stream */
  uint32_t block, ckey, k0, k1, used;
} rng_t;

static inline void rng_init(rng_t *r, uint64_t first_stream, uint32_t ckey, uint64_t seed) {
  EACH { uint64_t t = first_stream + (uint64_t)l; r->t0[l] = (uint32_t)t; r->t1[l] = (uint32_t)(t >> 32); }
  r->block = 0; r->ckey = ckey; r->k0 = (uint32_t)seed; r->k1 = (uint32_t)(seed >> 32);
  r->used = 4 * NB;
}

/* NB blocks of every lane, as independent Philox chains for the out-of-order core (2·NB vectors
 * with AVX-512, 4·NB with AVX2) */
static void __attribute__((noinline)) rng_refill(rng_t *r) {
#if defined(__AVX512F__) || defined(__AVX2__)
  /* VW lanes a vector, each lane's word in the low half of a 64-bit element, so vpmuludq
   * gives the whole 32x32->64 product (gcc 12 makes slow vpmullq of the plain C below);
   * the high halves move down by a shuffle (port 5) rather than a shift (port 0, with the products) */
#ifdef __AVX512F__
  typedef __m512i V;
#define VW 8
#define LOADW(p) _mm512_cvtepu32_epi64(_mm256_load_si256((const __m256i *)(p)))
#define SET1 _mm512_set1_epi64
#define MULU _mm512_mul_epu32
#define SWAP(x) _mm512_shuffle_epi32((x), _MM_PERM_CDAB)
#define XOR3(a, b, c) _mm512_ternarylogic_epi64((a), (b), (c), 0x96)
#define STOREW(p, x) _mm256_store_si256((__m256i *)(p), _mm512_cvtepi64_epi32(x))
#else
  /* AVX2 has no 64 -> 32 bit narrowing: the low halves are gathered back into words by a permute */
  typedef __m256i V;
#define VW 4
  const __m256i low = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
#define LOADW(p) _mm256_cvtepu32_epi64(_mm_load_si128((const __m128i *)(p)))
#define SET1 _mm256_set1_epi64x
#define MULU _mm256_mul_epu32
#define SWAP(x) _mm256_shuffle_epi32((x), 0xB1)
#define XOR3(a, b, c) _mm256_xor_si256(_mm256_xor_si256((a), (b)), (c))
#define STOREW(p, x) _mm_store_si128((__m128i *)(p), _mm256_castsi256_si128(_mm256_permutevar8x32_epi32((x), low)))
#endif
#define PER (L / VW)             /* vectors per block of the 16 lanes: 2 * NB or 4 * NB chains */
  V c0[PER * NB], c1[PER * NB], c2[PER * NB], c3[PER * NB];
  for (int j = 0; j < PER * NB; ++j) {
    int b = j / PER, h = j % PER;
    c0[j] = LOADW(r->t0 + VW * h);
    c1[j] = LOADW(r->t1 + VW * h);
    c2[j] = SET1(r->block + (uint32_t)b);
    c3[j] = SET1(r->ckey);
  }
  const V m0 = SET1(0xD2511F53u), m1 = SET1(0xCD9E8D57u);
  uint32_t k0 = r->k0, k1 = r->k1;
  for (int i = 0; i < 10; ++i) {
    const V K0 = SET1(k0), K1 = SET1(k1);
    for (int j = 0; j < PER * NB; ++j) {
      V p0 = MULU(c0[j], m0), p1 = MULU(c2[j], m1);
      c0[j] = XOR3(SWAP(p1), c1[j], K0);
      c2[j] = XOR3(SWAP(p0), c3[j], K1);
      c1[j] = p1; c3[j] = p0;     /* the high halves are junk the next products ignore */
    }
    k0 += 0x9E3779B9u; k1 += 0xBB67AE85u;
  }
  for (int j = 0; j < PER * NB; ++j) {
    int b = j / PER, h = j % PER;
    STOREW(r->w[4 * b] + VW * h, c0[j]);
    STOREW(r->w[4 * b + 1] + VW * h, c1[j]);
    STOREW(r->w[4 * b + 2] + VW * h, c2[j]);
    STOREW(r->w[4 * b + 3] + VW * h, c3[j]);
  }
#undef VW
#undef LOADW
#undef SET1
#undef MULU
#undef SWAP
#undef XOR3
#undef STOREW
#undef PER
#else
  for (int b = 0; b < NB; ++b)
    EACH {
      uint32_t c0 = r->t0[l], c1 = r->t1[l], c2 = r->block + (uint32_t)b, c3 = r->ckey, k0 = r->k0, k1 = r->k1;
      for (int i = 0; i < 10; ++i) {
        uint64_t p0 = (uint64_t)c0 * 0xD2511F53u, p1 = (uint64_t)c2 * 0xCD9E8D57u;
        uint32_t n0 = (uint32_t)(p1 >> 32) ^ c1 ^ k0, n2 = (uint32_t)(p0 >> 32) ^ c3 ^ k1;
        c1 = (uint32_t)p1; c3 = (uint32_t)p0; c0 = n0; c2 = n2;
        k0 += 0x9E3779B9u; k1 += 0xBB67AE85u;
      }
      r->w[4 * b][l] = c0; r->w[4 * b + 1][l] = c1; r->w[4 * b + 2][l] = c2; r->w[4 * b + 3][l] = c3;
    }
#endif
  r->block += NB; r->used = 0;
}

/* the next uniform of every lane: 24 high bits, lowest forced to 1, so strictly inside (0,1) */
static inline void next_uniform(rng_t *r, float *restrict u) {
  if (r->used == 4 * NB) rng_refill(r);
  const uint32_t *w = r->w[r->used++];
  EACH u[l] = (float)(int32_t)((w[l] >> 8) | 1u) * 0x1p-24f;
}

#if !defined(__AVX512F__) && defined(__AVX2__)
/* left_pack[m]: the byte indices of mask m's set bits, lowest first (main() fills it) */
static uint64_t left_pack[256];
static void left_pack_init(void) {
  for (unsigned m = 0; m < 256; ++m) {
    uint64_t t = 0;
    for (unsigned b = 0, k = 0; b < 8; ++b)
      if (m >> b & 1) t |= (uint64_t)b << (8 * k++);
    left_pack[m] = t;
  }
}
#else
static void left_pack_init(void) {}
#endif

/* the lanes' values where take[l] is nonzero, appended to out[*n...] in lane order */
static inline void append_where(float *restrict out, int *n, const float *restrict v, const int32_t *restrict take) {
#ifdef __AVX512F__
  __mmask16 m = _mm512_test_epi32_mask(_mm512_load_si512(take), _mm512_set1_epi32(-1));
  _mm512_storeu_ps(out + *n, _mm512_maskz_compress_ps(m, _mm512_load_ps(v)));
  *n += __builtin_popcount(m);
#elif defined(__AVX2__)
  /* AVX2 has no compress: 8 lanes at a time, permuted by a table of the 256 masks' left-packs */
  const __m256i zero = _mm256_setzero_si256();
  for (int h = 0; h < L; h += 8) {
    __m256i t = _mm256_cmpeq_epi32(_mm256_load_si256((const __m256i *)(take + h)), zero);
    unsigned m = ~(unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(t)) & 0xFFu;
    __m256i perm = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)&left_pack[m]));
    _mm256_storeu_ps(out + *n, _mm256_permutevar8x32_ps(_mm256_load_ps(v + h), perm));
    *n += __builtin_popcount(m);
  }
#else
  for (int l = 0; l < L; ++l) if (take[l]) out[(*n)++] = v[l];
#endif
}

/* ---- moments.h's eight words of n values: count of finite values, Σd, Σd², Σd³, Σd⁴ in
 * double for d = value - shift, min d, max d, count of non-finite values. Counts and
 * extremes in a first pass in float; the power sums skip the finiteness masks when all are. */
static void moments(const float *restrict v, int n, double shift, double *out) {
  int cnt = 0;
  float lo = INFINITY, hi = -INFINITY;
#pragma omp simd reduction(+:cnt) reduction(min:lo) reduction(max:hi)
  for (int i = 0; i < n; ++i) {
    float x = v[i];
    int ok = __builtin_isfinite(x);
    float xl = ok ? x : INFINITY, xh = ok ? x : -INFINITY;
    cnt += ok;
    lo = xl < lo ? xl : lo;
    hi = xh > hi ? xh : hi;
  }
  double s1 = 0, s2 = 0, s3 = 0, s4 = 0;
  if (cnt == n) {
#pragma omp simd reduction(+:s1,s2,s3,s4)
    for (int i = 0; i < n; ++i) {
      double d = (double)v[i] - shift, d2 = d * d;
      s1 += d; s2 += d2; s3 += d2 * d; s4 += d2 * d2;
    }
  } else {
    for (int i = 0; i < n; ++i)          /* non-finite values are counted, never summed */
      if (__builtin_isfinite(v[i])) {
        double d = (double)v[i] - shift, d2 = d * d;
        s1 += d; s2 += d2; s3 += d2 * d; s4 += d2 * d2;
      }
  }
  out[0] = cnt; out[1] = s1; out[2] = s2; out[3] = s3; out[4] = s4;
  out[5] = (double)lo - shift; out[6] = (double)hi - shift; out[7] = n - cnt;
}

/* ---- the case's expressions: float maths, vector versions from libmvec */
typedef float REAL;
typedef float REALV;
#ifndef NO_MVEC
#pragma omp declare simd notinbranch
float sinf(float);
#pragma omp declare simd notinbranch
float cosf(float);
#pragma omp declare simd notinbranch
float tanf(float);
#pragma omp declare simd notinbranch
float expf(float);
#pragma omp declare simd notinbranch
float logf(float);
#pragma omp declare simd notinbranch
float powf(float, float);
#endif
/* fmin/fmax as C defines them (a NaN argument loses), in a form that vectorises: gcc does
 * not vectorise fminf/fmaxf without -ffinite-math-only */
static inline float mch_fminf(float a, float b) { return (a < b || b != b) ? a : b; }
static inline float mch_fmaxf(float a, float b) { return (a > b || b != b) ? a : b; }
#define sin sinf
#define cos cosf
#define tan tanf
#define exp expf
#define log logf
#define pow powf
#define sqrt sqrtf
#define fabs fabsf
#define fmin mch_fminf
#define fmax mch_fmaxf
"""

# ---- integral estimators: trial() writes one trial's estimate in every lane (integrals.cl)
_TRIAL = r"""
static inline void trial(rng_t *restrict r, float *restrict v) {
  float acc[L] A64, u[L] A64;
  EACH acc[l] = 0.0f;
BODY
}

/* GROUP chunks of 4096 trials, one after another: trial it of lane l at vals[it·16 + l], then their moments */
#define GROUP 4
static void chunks(uint64_t c, int n, uint64_t seed, uint32_t ckey, double shift, double *out) {
  rng_t r;
  float vals[CHUNK] A64;
  for (int g = 0; g < n; ++g, out += WORDS) {
    rng_init(&r, (c + g) * CHUNK, ckey, seed);
    for (int it = 0; it < PER_LANE; ++it) trial(&r, vals + it * L);
    moments(vals, CHUNK, shift, out);
    for (int k = 8; k < WORDS; ++k) out[k] = 0.0;
  }
}
"""

_BODIES = {
    "uniform": r"""
  for (int j = 0; j < SAMPLES; ++j) {
    next_uniform(r, u);
    EACH acc[l] += integrand(u[l]);
  }
  EACH v[l] = acc[l] / (REAL)SAMPLES;""",
    "stratified": r"""
  for (int i = 0; i < STRATA; ++i) {
    next_uniform(r, u);
    EACH acc[l] += integrand(((REAL)i + u[l]) / (REAL)STRATA);
  }
  EACH v[l] = acc[l] / (REAL)STRATA;""",
    "importance": r"""
  for (int j = 0; j < SAMPLES; ++j) {
    next_uniform(r, u);
    EACH { REAL x = sample(u[l]); acc[l] += integrand(x) / pdf(x); }
  }
  EACH v[l] = acc[l] / (REAL)SAMPLES;""",
    "roulette": r"""
  for (int j = 0; j < SAMPLES; ++j) {
    next_uniform(r, u);
    EACH {
      REAL xi = u[l], x = fmin(xi / (REAL)(SURVIVAL), 1.0f);
      REAL f = integrand(x) / (REAL)(SURVIVAL);
      acc[l] += xi < (REAL)(SURVIVAL) ? f : 0.0f;
    }
  }
  EACH v[l] = acc[l] / (REAL)SAMPLES;""",
    # "mis": generated per technique by _mis_body
}


def _mis_body(case: Case) -> str:
    """Balance heuristic: each technique's samples in turn, f / Σ_k n_k p_k(x) (integrals.cl's mis_term)."""
    denom = " ".join(f"s += (REAL){t.samples} * pdf_{k}(x);" for k, t in enumerate(case.techniques))
    return "".join(f"""
  for (int j = 0; j < {t.samples}; ++j) {{
    next_uniform(r, u);
    EACH {{ REAL x = sample_{i}(u[l]), s = 0.0f; {denom} acc[l] += integrand(x) / s; }}
  }}""" for i, t in enumerate(case.techniques)) + "\n  EACH v[l] = acc[l];"


# ---- random walks (walks.cl's run_walks): each lane runs its queue's 256 walks one after
# another; every iteration of every lane draws roulette, direction, next-event uniforms
_WALKS = r"""
#define M_TRUNCATED 1
#define M_ROULETTE 2
#define M_COLLISION 3
#define M_NEXT_EVENT 4

/* One chunk's walks in flight: lane l runs queue l's PER_LANE walks one after another.
 * Each ended walk's estimate and length is appended to vals, lens. */
typedef struct {
  rng_t r;
  float x[L] A64, W[L] A64, est[L] A64, len[L] A64, u_rr[L] A64, u_s[L] A64, u_q[L] A64;
  uint32_t k[L] A64, step[L] A64;
  int32_t active[L] A64, ended[L] A64, capped[L] A64;
  int nv, nl;
  float vals[CHUNK + L] A64, lens[CHUNK + L] A64;
} walks_t;

static void walks_init(walks_t *w, uint64_t c, uint64_t seed, uint32_t ckey, REAL at, REAL est0) {
  rng_init(&w->r, c * CHUNK, ckey, seed);
  w->nv = w->nl = 0;
  EACH { w->x[l] = at; w->W[l] = 1.0f; w->est[l] = est0; w->k[l] = 0; w->step[l] = 0; w->active[l] = 1;
         w->capped[l] = 0; w->u_s[l] = 0.5f; }
}

/* one step of every lane: the draws in walks.cl's order, then move, score, or end and restart */
static inline void walks_step(walks_t *restrict w, REAL at, REAL est0) {
#if METHOD != M_TRUNCATED
  next_uniform(&w->r, w->u_rr);
#endif
#if NEEDS_DIRECTION
  next_uniform(&w->r, w->u_s);
#endif
#if METHOD == M_NEXT_EVENT
  next_uniform(&w->r, w->u_q);
#endif
  EACH {
    REAL xl = w->x[l], e = w->est[l];
#if METHOD == M_NEXT_EVENT
    /* next-event estimation at this vertex */
    REAL zeta = nee_sample(w->u_q[l]);
    e += kern(xl, zeta) * source(zeta) / nee_pdf(zeta);
#endif
#if METHOD == M_TRUNCATED
    REAL P = 1.0f;
    int go = w->step[l] < (uint32_t)DEPTH;
#else
    REAL P = survival(xl);
    int go = w->u_rr[l] < P;
#endif
    int cap = w->step[l] + 1u >= (uint32_t)MAX_STEPS;
    REAL y = sampling_sample(xl, w->u_s[l]);
#if METHOD == M_COLLISION || METHOD == M_NEXT_EVENT
    REAL Wn = w->W[l];                   /* K = P p: every weight is 1 */
    REAL gain = METHOD == M_NEXT_EVENT ? 0.0f : Wn * source(y);
#else
    REAL Wn = w->W[l] * kern(xl, y) / (P * sampling_pdf(xl, y));
    REAL gain = Wn * source(y);
#endif
    int moving = w->active[l] & go & !cap, end = w->active[l] & !moving;
    uint32_t s = w->step[l] + (uint32_t)moving, kk = w->k[l] + (uint32_t)end;
    w->est[l] = moving ? e + gain : e;
    w->len[l] = (float)(int32_t)s;
    w->ended[l] = end;
    w->capped[l] += end & go & cap;
    /* lanes whose walk ended start their next one */
    REAL xn = moving ? y : xl, Wm = moving ? Wn : w->W[l];
    w->x[l] = end ? at : xn;
    w->W[l] = end ? 1.0f : Wm;
    w->step[l] = end ? 0u : s;
    w->k[l] = kk;
    w->active[l] = kk < PER_LANE;
  }
  append_where(w->vals, &w->nv, w->est, w->ended);
  append_where(w->lens, &w->nl, w->len, w->ended);
  EACH w->est[l] = w->ended[l] ? est0 : w->est[l];
}

static void walks_store(const walks_t *w, double shift, double *out) {
  moments(w->vals, w->nv, shift, out);
  double ss = 0, sq = 0, mx = 0, cp = 0;
  for (int l = 0; l < L; ++l) cp += w->capped[l];
#pragma omp simd reduction(+:ss,sq) reduction(max:mx)
  for (int i = 0; i < w->nl; ++i) { double n = w->lens[i]; ss += n; sq += n * n; mx = n > mx ? n : mx; }
  out[8] = ss; out[9] = sq; out[10] = mx; out[11] = cp;
}

/* GROUP chunks' walks interleaved step by step: a step's chain (weight, division, select,
 * through memory) is long, and the other chunk's independent chain fills the core meanwhile */
#ifndef GROUP
#define GROUP 2
#endif
static void chunks(uint64_t c, int n, uint64_t seed, uint32_t ckey, double shift, double *out) {
  walks_t w[GROUP];
  const REAL at = (REAL)(AT), est0 = source(at);
  for (int g = 0; g < n; ++g) walks_init(&w[g], c + g, seed, ckey, at, est0);
  for (int live = n; live;) {
    live = 0;
    for (int g = 0; g < n; ++g)
      if (w[g].nv < CHUNK) { walks_step(&w[g], at, est0); ++live; }   /* until all its lanes' walks ended */
  }
  for (int g = 0; g < n; ++g) walks_store(&w[g], shift, out + g * WORDS);
}
"""

_MAIN = r"""
static void time_chunks(uint64_t n, uint64_t seed, uint32_t ckey, double shift, double *rec) {
#pragma omp parallel for schedule(dynamic, 1)
  for (uint64_t c = 0; c < n; c += GROUP) chunks(c, n - c < GROUP ? (int)(n - c) : GROUP, seed, ckey, shift, rec + c * WORDS);
}

int main(int argc, char **argv) {
  if (argc != 6) { fprintf(stderr, "usage: ref CHUNKS SEED CASE_KEY SHIFT REPS\n"); return 2; }
  uint64_t n_chunks = strtoull(argv[1], 0, 10), seed = strtoull(argv[2], 0, 10);
  uint32_t ckey = (uint32_t)strtoul(argv[3], 0, 10);
  double shift = atof(argv[4]);
  int reps = atoi(argv[5]);
  left_pack_init();
  double *rec = calloc(n_chunks * WORDS, sizeof(double));
  if (!rec) return 1;
  time_chunks(n_chunks < 64 ? n_chunks : 64, seed, ckey, shift, rec);   /* threads and pages, untimed */
  double best = 0, best_cpu = 0;       /* trials per second, and per CPU second of all threads */
  for (int r = 0; r < reps; ++r) {
    struct timespec c0, c1;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    double t0 = omp_get_wtime();
    time_chunks(n_chunks, seed, ckey, shift, rec);
    double rate = (double)n_chunks * CHUNK / (omp_get_wtime() - t0);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    double cpu = (double)n_chunks * CHUNK / ((double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec));
    best = rate > best ? rate : best;
    best_cpu = cpu > best_cpu ? cpu : best_cpu;
  }
  double t[WORDS] = {0};
  t[5] = INFINITY; t[6] = -INFINITY;
  for (uint64_t c = 0; c < n_chunks; ++c) {        /* in chunk order: the same sums every run */
    const double *o = rec + c * WORDS;
    for (int k = 0; k < WORDS; ++k)
      t[k] = k == 5 ? (o[k] < t[k] ? o[k] : t[k]) : (k == 6 || k == 10) ? (o[k] > t[k] ? o[k] : t[k]) : t[k] + o[k];
  }
  /* rate, mean, rate per CPU second, then count, Σd, Σd², Σd³, Σd⁴, min d, max d, non-finite, Σ steps, Σ steps², max steps, capped */
  printf("%.17g %.17g %.17g", best, shift + t[1] / t[0], best_cpu);
  for (int k = 0; k < WORDS; ++k) printf(" %.17g", t[k]);
  printf("\n");
  free(rec);
  return 0;
}
"""

_INTEGRALS = {"uniform", "stratified", "importance", "mis", "roulette"}
_METHODS = {"truncated": 1, "roulette": 2, "collision": 3, "next_event": 4}


def supported(case: Case) -> bool:
    if case.defect or case.precision != "float" or case.dims != 1:
        return False
    if case.estimator == "mis":
        return case.heuristic == "balance"
    return case.estimator in _INTEGRALS or (case.estimator == "walk" and case.method in _METHODS)


def source(case: Case) -> str:
    """The C program for a supported case: frame, the case's functions, its estimator body."""
    from .estimators.kernel import MAX_STEPS, _lit, _walk_moves_matter, case_functions, inline_function
    fns = [inline_function(*f, "float") + "\n" for f in case_functions(case)]
    if case.estimator == "walk":
        knobs = {"METHOD": _METHODS[case.method], "DEPTH": case.depth, "AT": _lit(case.at, "double"),
                 "MAX_STEPS": f"{MAX_STEPS}u", "NEEDS_DIRECTION": int(_walk_moves_matter(case))}
        body = _WALKS
    else:
        knobs = {"SAMPLES": case.samples, "STRATA": case.strata, "SURVIVAL": _lit(case.survival, "double")}
        body = _TRIAL.replace("BODY", _mis_body(case) if case.estimator == "mis" else _BODIES[case.estimator])
    defines = "".join(f"#define {k} {v}\n" for k, v in knobs.items())
    return _FRAME + C_ALIASES + defines + "".join(fns) + body + _MAIN


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def build(case: Case, exe: Path, extra: tuple[str, ...] = ()) -> bool:
    """Compile the case's program to exe, with libmvec where it links, else scalar maths."""
    cc = compiler()
    if cc is None or not supported(case):
        return False
    src = exe.with_suffix(".c")
    src.write_text(source(case))
    base = [cc, *CFLAGS, *extra, str(src), "-o", str(exe)]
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
