/* integrals.cl: one trial of each integral estimator of docs/theory.md §1-5 and §7.
 *
 * The harness prepends generated code defining, for the case at hand,
 *   integrand(x[, y]), and as the estimator needs: pdf(x), sample(u), control(x),
 *   tech_samples(i), tech_sample(i, u), tech_pdfs(x, q) (q[k] = n_k p_k(x)),
 *   or the user's estimate(rng).
 * Knobs (-D), defaults here: ESTIMATOR, DEFECT, DIMS, SAMPLES, STRATA, N_TECH, HEURISTIC,
 *   BETA (BETA_IS_TWO), SURVIVAL, CONTROL_INTEGRAL, plus those of rng.h and moments.h.
 * A DEFECT other than DEFECT_NONE plants a known bug, so tests can show the checks catch it.
 */
#include "abi.h"                /* the EST_, DEFECT_ and H_ numbers, from harness/estimators/abi.py */

#ifndef ESTIMATOR
#define ESTIMATOR EST_UNIFORM
#endif
#ifndef DEFECT
#define DEFECT DEFECT_NONE
#endif
#ifndef DIMS
#define DIMS 1
#endif
#ifndef SAMPLES
#define SAMPLES 1
#endif
#ifndef STRATA
#define STRATA 1
#endif
#ifndef HEURISTIC
#define HEURISTIC H_BALANCE
#endif
#ifndef BETA
#define BETA 2.0
#endif
#ifndef BETA_IS_TWO
#define BETA_IS_TWO 0
#endif
#ifndef SURVIVAL
#define SURVIVAL 1.0
#endif
#ifndef CONTROL_INTEGRAL
#define CONTROL_INTEGRAL 0.0
#endif

#if ESTIMATOR == EST_STRATIFIED && DIMS == 2 && LANES != 1
#error "N-rooks sampling shuffles per trial and is built with LANES=1"
#endif

#if ESTIMATOR == EST_MIS
/* w_i f / (n_i p_i) for the sample x of technique i; q[k] = n_k p_k(x). */
static inline REALV mis_term(int i, const REALV *q, REALV f) {
#if DEFECT == DEFECT_WEIGHTS_ABOVE_ONE
  /* the classic slip: the last technique left out of the other techniques' normaliser */
  const int last = (i == N_TECH - 1) ? N_TECH : N_TECH - 1;
#else
  const int last = N_TECH;
#endif
#if HEURISTIC == H_AVERAGE
#if DEFECT == DEFECT_WEIGHTS_ABOVE_ONE
  return f / ((REAL)(N_TECH - 1) * q[i]);
#else
  return f / ((REAL)N_TECH * q[i]);
#endif
#elif HEURISTIC == H_BALANCE
  REALV s = (REALV)(0);
  for (int k = 0; k < last; ++k) s += q[k];
  return f / s;
#elif HEURISTIC == H_POWER
  /* w_i = 1 / sum_k (q_k/q_i)^beta: ratios, so large beta does not overflow q^beta */
  REALV s = (REALV)(0);
  for (int k = 0; k < last; ++k) {
    REALV r = q[k] / q[i];
#if BETA_IS_TWO
    s += r * r;
#else
    s += pow(r, (REALV)(BETA));
#endif
  }
  return f / (q[i] * s);
#elif HEURISTIC == H_MAXIMUM
  /* ties go to the lowest index, so weights sum to exactly 1 */
  MASKV wins = (MASKV)(-1);
  for (int k = 0; k < N_TECH; ++k) {
#if DEFECT == DEFECT_WEIGHTS_ABOVE_ONE
    if (k != i) wins = wins & (q[i] >= (REAL)0.5 * q[k]);
#else
    if (k < i) wins = wins & (q[i] > q[k]);
    if (k > i) wins = wins & (q[i] >= q[k]);
#endif
  }
  return wins ? f / q[i] : (REALV)(0);
#endif
}
#endif

static inline REALV trial_estimate(rng_t *rng) {
#if ESTIMATOR == EST_UNIFORM
  REALV acc = (REALV)(0);
#if DEFECT == DEFECT_SHARED_SAMPLE
  REALV x0 = next_uniform(rng);
#if DIMS == 2
  REALV y0 = next_uniform(rng);
#endif
#endif
  for (int j = 0; j < SAMPLES; ++j) {
#if DEFECT == DEFECT_SHARED_SAMPLE
    REALV x = x0;
#if DIMS == 2
    REALV y = y0;
#endif
#else
    REALV x = next_uniform(rng);
#if DIMS == 2
    REALV y = next_uniform(rng);
#endif
#endif
#if DIMS == 2
    acc += integrand(x, y);
#else
    acc += integrand(x);
#endif
  }
  return acc / (REAL)SAMPLES;

#elif ESTIMATOR == EST_STRATIFIED
#if DEFECT == DEFECT_OVERLAPPING_STRATA
#define STRATUM(i, u) (((REAL)(i) + (REAL)2 * (u)) / (REAL)(STRATA + 1))
#else
#define STRATUM(i, u) (((REAL)(i) + (u)) / (REAL)STRATA)
#endif
  REALV acc = (REALV)(0);
#if DIMS == 2
  /* N-rooks: x in stratum i, y in stratum perm[i], perm uniform (Fisher-Yates) */
  uint perm[STRATA];
  for (uint i = 0; i < STRATA; ++i) perm[i] = i;
  for (uint i = STRATA - 1; i > 0; --i) {
    uint j = next_below(rng, i + 1);
    uint t = perm[i]; perm[i] = perm[j]; perm[j] = t;
  }
  for (uint i = 0; i < STRATA; ++i) {
    REALV u = next_uniform(rng);
    REALV v = next_uniform(rng);
    acc += integrand(STRATUM(i, u), STRATUM(perm[i], v));
  }
#else
  for (int i = 0; i < STRATA; ++i) acc += integrand(STRATUM(i, next_uniform(rng)));
#endif
  return acc / (REAL)STRATA;

#elif ESTIMATOR == EST_IMPORTANCE
  REALV acc = (REALV)(0);
  for (int j = 0; j < SAMPLES; ++j) {
    REALV x = sample(next_uniform(rng));
#if DEFECT == DEFECT_NO_PDF_DIVISION
    acc += integrand(x);
#else
    acc += integrand(x) / pdf(x);
#endif
  }
  return acc / (REAL)SAMPLES;

#elif ESTIMATOR == EST_MIS
  REALV acc = (REALV)(0);
  for (int i = 0; i < N_TECH; ++i) {
    for (int j = 0; j < tech_samples(i); ++j) {
      REALV x = tech_sample(i, next_uniform(rng));
      REALV q[N_TECH];
      tech_pdfs(x, q);
      acc += mis_term(i, q, integrand(x));
    }
  }
  return acc;

#elif ESTIMATOR == EST_CONTROL_VARIATE
  REALV acc = (REALV)(0);
  for (int j = 0; j < SAMPLES; ++j) {
    REALV x = next_uniform(rng);
#if DEFECT == DEFECT_INDEPENDENT_CONTROL
    REALV xg = next_uniform(rng);
#else
    REALV xg = x;
#endif
    acc += integrand(x) - control(xg);
  }
  return acc / (REAL)SAMPLES + (REAL)(CONTROL_INTEGRAL);

#elif ESTIMATOR == EST_ROULETTE
  REALV acc = (REALV)(0);
  for (int j = 0; j < SAMPLES; ++j) {
    REALV xi = next_uniform(rng);
    REALV x = fmin(xi / (REAL)(SURVIVAL), (REALV)(1));
#if DEFECT == DEFECT_NO_SURVIVAL_DIVISION
    REALV v = integrand(x);
#else
    REALV v = integrand(x) / (REAL)(SURVIVAL);
#endif
    acc += (xi < (REAL)(SURVIVAL)) ? v : (REALV)(0);
  }
  return acc / (REAL)SAMPLES;

#elif ESTIMATOR == EST_KERNEL
  return estimate(rng);
#else
#error "unknown ESTIMATOR"
#endif
}

__kernel void run_trials(ulong seed, uint case_key, ulong first_chunk, uint n_chunks, double shift,
                         __global double *out) {
  size_t g = get_global_id(0);
  if (g >= n_chunks) return;
  ulong base = (first_chunk + g) * (ulong)CHUNK;
  acc_t acc = acc_init();
  for (uint group = 0; group < QUEUES / LANES; ++group) {
    /* the lanes' queues: trials base + q + QUEUES·i, drawn in order from stream base + q */
    rng_t rng = rng_init(base + group * LANES, case_key, seed);
    REAL vals[CHUNK / QUEUES * LANES];     /* the group's trials, added after them (acc_add_all) */
    for (uint it = 0; it < CHUNK / QUEUES; ++it) {
#if DEFECT == DEFECT_SCALED
      VSTORER(trial_estimate(&rng) * (REAL)(1.0 + DEFECT_SCALE), it, vals);
#else
      VSTORER(trial_estimate(&rng), it, vals);
#endif
    }
    acc_add_all(&acc, vals, CHUNK / QUEUES, shift);
  }
  acc_store(&acc, shift, out + g * MOMENT_WORDS);
}
