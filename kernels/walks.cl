/* walks.cl: random-walk estimators of f(x) = g(x) + ∫ K(x,y) f(y) dy at one point
 * (THEORY.md sections 6-8), one walk per trial.
 *
 * The harness prepends generated code defining source(x), kern(x, y), and as the method
 * needs: survival(x), sampling_pdf(x, y), sampling_sample(x, u), nee_pdf(x), nee_sample(u).
 * Knobs (-D), defaults here: METHOD, DEPTH, AT, MAX_STEPS, DEFECT, plus those of rng.h, moments.h.
 *
 * Each lane runs its own queue of walks (trials first + l, first + l + LANES, ...), starting
 * the next walk as soon as one ends, so lanes stay busy whatever the walk lengths. Step s
 * of a walk draws its uniforms from Philox blocks at counter (trial, s) (float) or
 * (trial, 2s), (trial, 2s + 1) (double): a function of (seed, case, trial, draw) alone.
 */
#define M_TRUNCATED 1
#define M_ROULETTE 2
#define M_COLLISION 3
#define M_NEXT_EVENT 4

#define WDEFECT_NONE 0
#define WDEFECT_NO_SURVIVAL_DIVISION 1  /* roulette: weight K/p instead of K/(P p) */
#define WDEFECT_SOURCE_TWICE 2          /* next-event: g scored at every vertex as well */
#define WDEFECT_SKIPS_LAST_VERTEX 3     /* collision: the vertex where the walk dies is not scored */

#ifndef METHOD
#define METHOD M_ROULETTE
#endif
#ifndef DEPTH
#define DEPTH 1
#endif
#ifndef MAX_STEPS
#define MAX_STEPS (1u << 20)            /* a safety cap: counted, reported, and it fails the case */
#endif
#ifndef DEFECT
#define DEFECT WDEFECT_NONE
#endif
#define WALK_WORDS 28                   /* moments (8), then Σ steps, max steps, capped walks, Σ steps²,
                                           then the length of each lane's first walk (16 words): a sample
                                           of the walk-length distribution at no cost to the walks */

#if LANES == 1
#define ANY(m) (m)
#else
#define ANY(m) any(m)
#endif

__kernel void run_walks(ulong seed, uint case_key, ulong first_chunk, uint n_chunks, double shift,
                        __global double *out) {
  size_t gid = get_global_id(0);
  if (gid >= n_chunks) return;
  const ulong base = (first_chunk + gid) * (ulong)CHUNK;
  const uint per_lane = CHUNK / LANES;
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32);
  acc_t acc = acc_init();
  doublev steps_sum = (doublev)(0.0), steps_sq = (doublev)(0.0), steps_max = (doublev)(0.0);
  doublev capped = (doublev)(0.0);

  uintv k = (uintv)(0);                  /* walks done by each lane */
  uintv first_len = (uintv)(0);
  uintv step = (uintv)(0);
  const REALV at = (REALV)((REAL)(AT));
  REALV x = at, W = (REALV)(1), est = source(at);
  MASKV active = (MASKV)(-1);

  while (ANY(active)) {
    ulongv trial = (ulongv)(base) + CONVERT(ulongv, k) * (ulong)LANES + LANE_IOTA;
    uintv t0 = CONVERT(uintv, trial), t1 = CONVERT(uintv, trial >> 32);
#if REAL_IS_DOUBLE
    philox4x32_10v_block b = philox4x32_10v(t0, t1, step * 2u, (uintv)(case_key), k0, k1);
    philox4x32_10v_block c = philox4x32_10v(t0, t1, step * 2u + 1u, (uintv)(case_key), k0, k1);
    REALV u_rr = u01_doublev(b.v[0], b.v[1]), u_s = u01_doublev(b.v[2], b.v[3]), u_q = u01_doublev(c.v[0], c.v[1]);
#else
    philox4x32_10v_block b = philox4x32_10v(t0, t1, step, (uintv)(case_key), k0, k1);
    REALV u_rr = u01_floatv(b.v[0]), u_s = u01_floatv(b.v[1]), u_q = u01_floatv(b.v[2]);
#endif

#if METHOD == M_NEXT_EVENT
    /* next-event estimation at this vertex: h's first integral by ζ ~ q */
    REALV zeta = nee_sample(u_q);
    est += kern(x, zeta) * source(zeta) / nee_pdf(zeta);
#else
    (void)u_q;
#endif

#if METHOD == M_TRUNCATED
    REALV P = (REALV)(1);
    MASKV go = CONVERT(MASKV, TRUTH(step < (uint)DEPTH));
#else
    REALV P = survival(x);
    MASKV go = TRUTH(u_rr < P);
#endif
    MASKV cap = CONVERT(MASKV, TRUTH(step + 1u >= (uint)MAX_STEPS));
    REALV y = sampling_sample(x, u_s);
#if METHOD == M_COLLISION || METHOD == M_NEXT_EVENT
    REALV Wn = W;                        /* K = P p: every weight is 1 */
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
    x = moving ? y : x;
    W = moving ? Wn : W;
    est = moving ? est + gain : est;
    step = step + CONVERT(uintv, -moving);       /* masks are -1 where true */

    MASKV ended = active & ~moving;
    longv endl = CONVERT(longv, ended);
    acc_add_where(&acc, est, shift, endl);
    doublev len = CONVERT(doublev, step);
    steps_sum += select((doublev)(0.0), len, endl);
    steps_sq += select((doublev)(0.0), len * len, endl);
    steps_max = fmax(steps_max, select((doublev)(0.0), len, endl));
    capped += select((doublev)(0.0), (doublev)(1.0), endl & CONVERT(longv, active & go & cap));
    first_len = select(first_len, step, CONVERT(intv, ended) & CONVERT(intv, TRUTH(k == 0u)));
    /* lanes whose walk ended start their next one */
    k = k + CONVERT(uintv, -ended);
    x = ended ? at : x;
    W = ended ? (REALV)(1) : W;
    est = ended ? source(at) : est;
    step = select(step, (uintv)(0), CONVERT(intv, ended));
    active = active & CONVERT(MASKV, TRUTH(k < per_lane));
  }
  __global double *o = out + gid * WALK_WORDS;
  acc_store(&acc, o);
  o[8] = HSUM(steps_sum); o[9] = HMAX(steps_max); o[10] = HSUM(capped); o[11] = HSUM(steps_sq);
  uint lens[16];
#if LANES == 1
  lens[0] = first_len;
#else
  MCH_PASTE(vstore, LANES)(first_len, 0, lens);
#endif
  for (int l = 0; l < 16; ++l) o[12 + l] = l < LANES ? (double)lens[l] : -1.0;
}
