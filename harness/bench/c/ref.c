/* The benchmark's plain C ceiling (harness/bench/cref.py compiles it at bench time with the
 * system compiler): the case's estimator on the same Philox4x32-10 stream as the kernel,
 * written the way a performance engineer would write it for this CPU, with nothing of OpenCL
 * in the way. OpenMP over groups of chunks, timed after a warm-up, best of REPS runs, in trials
 * per second of wall time and per CPU second (robust on a shared machine).
 *
 * case.h is generated per case into the build folder: the expression aliases, the case's
 * knobs and its expressions as inline float functions (Expr.to_c). */
#include "lanes.h"
#include "rng.h"
#include "append.h"
#include "moments.h"
#include "maths.h"
#include "case.h"
#ifdef METHOD                    /* a random walk, else an integral estimator */
#include "walks.h"
#else
#include "integrals.h"
#endif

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
