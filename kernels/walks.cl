/* walks.cl: random-walk estimators of f(x) = g(x) + ∫ K(x,y) f(y) dy at one point
 * (docs/theory.md §6-8), one walk per trial.
 *
 * The harness prepends generated code defining source(x), kern(x, y), and as the method
 * needs: survival(x), sampling_pdf(x, y), sampling_sample(x, u), nee_pdf(x), nee_sample(u).
 * Knobs (-D): walks.h's, plus those of rng.h, moments.h; AT, the point.
 *
 * Each lane runs one queue of walks (rng.h: trials b + q, b + q + QUEUES, ...), starting the
 * next walk as soon as one ends, so lanes stay busy whatever the walk lengths. Every step
 * of every lane draws the same uniforms from its queue's stream, in this order: roulette
 * (not for truncated walks), direction (only if NEEDS_DIRECTION), next-event point (for
 * next-event, and the collision defect). So the numbers of a walk are a function of
 * (seed, case, queue, draw) alone, and the buffer refills in all lanes at once.
 * NEEDS_DIRECTION = 0 when source, kernel, survival and pdf are all constants: then where
 * the walk goes changes nothing it scores, and the direction is not drawn.
 */
#include "walks.h"
/* a chunk's record (abi.h's WALK_ words): moments, then Σ steps, max steps, capped walks, Σ steps²,
 * then the length of each queue's first walk: a sample of the walk-length distribution at no cost */
#if WALK_WORDS != WALK_FIRST_LENGTHS + QUEUES
#error "abi.h's walk record holds a first length per queue: WALK_FIELDS in harness/estimators/abi.py"
#endif

static inline void walk_lengths_add(uintv *sum, ulongv *sq, uintv *mx, uintv len) {
  *sum += len;
  *sq += CONVERT(ulongv, len) * CONVERT(ulongv, len);
  *mx = max(*mx, len);
}

__kernel void run_walks(ulong seed, uint case_key, ulong first_chunk, uint n_chunks, double shift,
                        __global double *out) {
  size_t gid = get_global_id(0);
  if (gid >= n_chunks) return;
  const ulong base = (first_chunk + gid) * (ulong)CHUNK;
  const uint per_lane = CHUNK / QUEUES;
  acc_t acc = acc_init();
  uintv steps_sum = (uintv)(0), steps_max = (uintv)(0), capped = (uintv)(0);   /* < 256 · 2^20 per lane */
  ulongv steps_sq = (ulongv)(0);
#if MCH_COMPRESS
  /* each ended walk's estimate, and its length (AVX-512) or tag (AVX2), in the order they end, for
   * moments after all walks: a step pays two compresses instead of the accumulators, +22 %
   * (next-event) to +43 % (K = 0.9) with AVX-512; with AVX2, permutes and a reordering at the end,
   * +11 to +35 %, then +5 to +14 % with integer bits (no converts), and +2 % with tags */
  REAL vals[CHUNK + LANES];
  uint n_ended = 0;
#if MCH_COMPRESS == 1
  REAL lengths[CHUNK + LANES];
#else
  /* a tag is a walk's length above its slot, k·LANES + l for lane l's k-th walk, where its value
   * goes to be added in the accumulators' order: one word, so one permute and store a half-step */
#define SLOT_BITS 12
#if CHUNK > (1 << SLOT_BITS) || MAX_STEPS > (1u << (32 - SLOT_BITS))
#error "walks.cl: a tag packs a slot (< CHUNK) and a length (< MAX_STEPS) into 32 bits; CHUNK or MAX_STEPS is too large for SLOT_BITS"
#endif
  REAL tags[CHUNK + LANES];              /* integer bits in REAL, so that a float permute moves them */
  REAL in_order[CHUNK];                  /* the values in their slots, at the end */
  const uintv lane = CONVERT(uintv, LANE_IOTA);
#endif
#endif
  uint lens[QUEUES];                     /* the first walk of each queue */
  const REALV at = (REALV)((REAL)(AT));

  for (uint group = 0; group < QUEUES / LANES; ++group) {
    rng_t rng = rng_init(base + group * LANES, case_key, seed);
    uintv k = (uintv)(0);                /* walks done by each lane */
    uintv first_len = (uintv)(0);
    uintv step = (uintv)(0);
    REALV x = at, W = (REALV)(1), est = source(at);
    /* lanes still running walks; counters compared as signed (they are far below 2^31), which
     * AVX2 does in one instruction and unsigned in three */
#define ACTIVE CONVERT(MASKV, TRUTH(CONVERT(intv, k) < (int)per_lane))
    MASKV active = ACTIVE;

    while (MCH_ANY(active)) {
#if STEP_TAKE
      const uint w0 = rng_take(&rng, STEP_WORDS);
      const bool fits = true;
#else
      /* a step that draws nothing, or RNG_BLOCKS set by hand (walks.h sizes it to whole steps):
       * only a step whose words straddle a refill draws them one at a time */
      const uint w0 = rng.used;
      const bool fits = w0 + STEP_WORDS <= 4 * RNG_BLOCKS;
      if (fits) rng.used += STEP_WORDS;
#endif
#define STEP_UNIFORM(j) (fits ? uniform_at(&rng, w0 + (j) * UNIFORM_WORDS) : next_uniform(&rng))
#if METHOD != M_TRUNCATED
      REALV u_rr = STEP_UNIFORM(0);
#endif
#if NEEDS_DIRECTION
      REALV u_s = STEP_UNIFORM(DRAWS_ROULETTE);
#else
      REALV u_s = (REALV)(0.5);
#endif
#if DRAWS_POINT
      REALV u_q = STEP_UNIFORM(DRAWS_ROULETTE + NEEDS_DIRECTION);
#endif

#if METHOD == M_NEXT_EVENT
      /* next-event estimation at this vertex: h's first integral by ζ ~ q */
      REALV zeta = nee_sample(u_q);
      est += kern(x, zeta) * source(zeta) / nee_pdf(zeta);
#endif

#if METHOD == M_TRUNCATED
      REALV P = (REALV)(1);
      MASKV go = CONVERT(MASKV, TRUTH(CONVERT(intv, step) < (int)DEPTH));
#else
      REALV P = survival(x);
      MASKV go = TRUTH(u_rr < P);
#endif
      MASKV cap = CONVERT(MASKV, TRUTH(CONVERT(intv, step) >= (int)MAX_STEPS - 1));
      REALV y = sampling_sample(x, u_s);
#if METHOD == M_COLLISION || METHOD == M_NEXT_EVENT
      REALV Wn = W;                      /* K = P p: every weight is 1 */
#elif DEFECT == WDEFECT_NO_SURVIVAL_DIVISION
      REALV Wn = W * kern(x, y) / sampling_pdf(x, y);
#else
      REALV Wn = W * kern(x, y) / (P * sampling_pdf(x, y));
#endif
#if METHOD == M_NEXT_EVENT
#if DEFECT == WDEFECT_SOURCE_TWICE
      REALV gain = source(y);
#else
      REALV gain = (REALV)(0);
#endif
#elif METHOD == M_COLLISION && DEFECT == WDEFECT_SKIPS_LAST_VERTEX
      /* scores y only if the walk will survive y's roulette too (a classic off-by-one) */
      REALV gain = TRUTH(u_q < survival(y)) ? source(y) : (REALV)(0);
#else
      REALV gain = Wn * source(y);
#endif
      MASKV moving = active & go & ~cap;
      x = select(x, y, moving);
      W = select(W, Wn, moving);
      est = select(est, est + gain, moving);
      step = step + CONVERT(uintv, -moving);       /* masks are -1 where true */

      MASKV ended = active & ~moving;
      intv endi = CONVERT(intv, ended);
#if MCH_COMPRESS == 1
      append_where(lengths, n_ended, CONVERT(REALV, step), ended);   /* exact: steps <= MAX_STEPS < 2^24 */
      n_ended = append_where(vals, n_ended, est, ended);
#elif MCH_COMPRESS == 2
      /* one left-pack of each half's mask serves the values and their tags */
      {
        REALV tag = as_float16((step << SLOT_BITS) | (k * LANES + lane));   /* integer bits, moved only */
        uint c;
        int8 pick = left_pack8(ended.lo, &c);
        vstore8(PERMUTE8(est.lo, pick), 0, vals + n_ended);
        vstore8(PERMUTE8(tag.lo, pick), 0, tags + n_ended);
        n_ended += c;
        pick = left_pack8(ended.hi, &c);
        vstore8(PERMUTE8(est.hi, pick), 0, vals + n_ended);
        vstore8(PERMUTE8(tag.hi, pick), 0, tags + n_ended);
        n_ended += c;
      }
#else
#if ACC_WHEN_ENDED
      if (MCH_ANY(ended))
#endif
      {
        acc_add_where(&acc, est, shift, ended);
        walk_lengths_add(&steps_sum, &steps_sq, &steps_max, select((uintv)(0), step, endi));
      }
#endif
      capped -= CONVERT(uintv, endi & CONVERT(intv, go & cap));
      first_len = select(first_len, step, endi & CONVERT(intv, TRUTH(k == 0u)));
      /* lanes whose walk ended start their next one */
      k = k + CONVERT(uintv, -ended);
      x = select(x, at, ended);
      W = select(W, (REALV)(1), ended);
      est = select(est, source(at), ended);
      step = select(step, (uintv)(0), CONVERT(intv, ended));
      active = ACTIVE;
    }
#if LANES == 1
    lens[group] = first_len;
#else
    MCH_PASTE(vstore, LANES)(first_len, group, lens);
#endif
  }
#if MCH_COMPRESS
#if MCH_COMPRESS == 2
  for (uint i = 0; i < CHUNK / LANES; ++i)
    walk_lengths_add(&steps_sum, &steps_sq, &steps_max, as_uint16(VLOADR(i, tags)) >> SLOT_BITS);
  /* the values back in each lane's order, where accumulating as the walks ended would have added
   * them: the same sums, bit for bit */
  for (uint i = 0; i < CHUNK; ++i) in_order[as_uint(tags[i]) & ((1u << SLOT_BITS) - 1)] = vals[i];
  acc_add_all(&acc, in_order, CHUNK / LANES, shift);
#else
  for (uint i = 0; i < CHUNK / LANES; ++i)
    walk_lengths_add(&steps_sum, &steps_sq, &steps_max, CONVERT(uintv, VLOADR(i, lengths)));
  acc_add_all(&acc, vals, CHUNK / LANES, shift);
#endif
#endif
  __global double *o = out + gid * WALK_WORDS;
  acc_store(&acc, shift, o);
  o[WALK_STEPS_SUM] = (double)HSUM(CONVERT(ulongv, steps_sum)); o[WALK_STEPS_MAX] = (double)HMAXU(steps_max);
  o[WALK_CAPPED] = (double)HSUM(capped); o[WALK_STEPS_SQ] = (double)HSUM(steps_sq);
  for (int q = 0; q < QUEUES; ++q) o[WALK_FIRST_LENGTHS + q] = (double)lens[q];
}
