/* rng.h: Philox4x32-10 (Salmon et al., SC'11) and conversions to uniforms in (0,1).
 *
 * Every random number is a pure function of (seed, case, stream, draw):
 *   word d of stream s is word d % 4 of Philox4x32-10 at
 *   counter = (s_lo, s_hi, d / 4, case_key), key = (seed_lo, seed_hi).
 * A chunk of CHUNK trials is QUEUES queues: queue q of the chunk starting at trial b holds
 * trials b + q, b + q + QUEUES, ... and draws them, one after another, from stream b + q.
 * Every Philox word is used (a trial drawing one word costs a quarter block), and a lane's
 * buffer refills at the same draw in every lane. The numbers of a trial depend on neither
 * work-group size, launch size nor lane count: a work-item of LANES lanes runs the QUEUES
 * queues in QUEUES / LANES groups.
 *
 * Knobs (-D), defaults here:
 *   LANES      queues computed together per work-item as OpenCL vectors (1, 4, 8, 16)
 *   REAL_IS_DOUBLE  0: REAL = float, 24-bit uniforms; 1: REAL = double, 53-bit uniforms
 *   RNG_BLOCKS Philox blocks computed per refill (1, 2, 4, ...): the same words whatever it is;
 *              several blocks are independent chains for the out-of-order core (4: 3-11 %)
 */
#ifndef MCH_RNG_H
#define MCH_RNG_H

#ifndef LANES
#define LANES 16
#endif
#ifndef REAL_IS_DOUBLE
#define REAL_IS_DOUBLE 0
#endif
#ifndef RNG_BLOCKS
#define RNG_BLOCKS 4
#endif

#if REAL_IS_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

#define MCH_PASTE_(a, b) a##b
#define MCH_PASTE(a, b) MCH_PASTE_(a, b)
#if LANES == 1
#define VEC(T) T
#else
#define VEC(T) MCH_PASTE(T, LANES)
#endif
#define CONVERT(T, x) MCH_PASTE(convert_, T)(x)
#define QUEUES 16

#define uintv VEC(uint)
#define ulongv VEC(ulong)
#define intv VEC(int)
#define longv VEC(long)
#define doublev VEC(double)
#if REAL_IS_DOUBLE
#define REAL double
#define REALV doublev
#define MASKV longv      /* what comparisons of REALV return */
#else
#define REAL float
#define REALV VEC(float)
#define MASKV intv
#endif

/* Comparisons give -1 in each true lane of a vector but 1 for scalars; TRUTH makes both -1,
 * so masks combine with & and ~ the same way at every width. */
#if LANES == 1
#define TRUTH(c) (-(c))
#else
#define TRUTH(c) (c)
#endif

/* any() of a mask by halving ORs: PoCL's own any() costs more than a whole sin here */
#define MCH_OR2(v) ((v).s0 | (v).s1)
#define MCH_OR4(v) MCH_OR2((v).lo | (v).hi)
#define MCH_OR8(v) MCH_OR4((v).lo | (v).hi)
#define MCH_OR16(v) MCH_OR8((v).lo | (v).hi)
#if LANES == 1
#define MCH_ANY(m) ((m) != 0)
#else
#define MCH_ANY(m) (MCH_PASTE(MCH_OR, LANES)(m) != 0)
#endif

#define PHILOX_M0 0xD2511F53u
#define PHILOX_M1 0xCD9E8D57u
#define PHILOX_W0 0x9E3779B9u
#define PHILOX_W1 0xBB67AE85u

/* mul_hi() is slow in PoCL (built from 16-bit products); a 64-bit product is not. */
typedef struct { uint v[4]; } philox4x32_10_block;
static inline philox4x32_10_block philox4x32_10(uint c0, uint c1, uint c2, uint c3, uint k0, uint k1) {
  for (int r = 0; r < 10; ++r) {
    ulong p0 = (ulong)c0 * PHILOX_M0, p1 = (ulong)c2 * PHILOX_M1;
    c0 = (uint)(p1 >> 32) ^ c1 ^ k0; c1 = (uint)p1;
    c2 = (uint)(p0 >> 32) ^ c3 ^ k1; c3 = (uint)p0;
    k0 += PHILOX_W0; k1 += PHILOX_W1;
  }
  philox4x32_10_block b; b.v[0] = c0; b.v[1] = c1; b.v[2] = c2; b.v[3] = c3;
  return b;
}

#if LANES > 1
/* The vector version splits each word vector into its even and odd lanes, each held in the low
 * halves of 64-bit lanes (the high halves are ignored). One 32x32->64 multiply (vpmuludq) of a
 * half then yields both the low word (in place) and the high word (a swap of halves), and XORs
 * need no cleaning: a round is about a dozen instructions instead of thirty. The swap is a
 * shuffle (vpshufd, port 5), not a shift (port 0, where the multiplies queue): 10 % on a walk.
 * clang's __builtin_shufflevector, because OpenCL's shuffle() is lowered lane by lane. */
#if LANES == 4
#define PHILOX_PAIRS 2
#elif LANES == 8
#define PHILOX_PAIRS 4
#else
#define PHILOX_PAIRS 8
#endif
#define ulongp MCH_PASTE(ulong, PHILOX_PAIRS)
#define AS_ULONGP(x) MCH_PASTE(as_ulong, PHILOX_PAIRS)(x)
#define AS_UINTV(x) MCH_PASTE(as_uint, LANES)(x)
#define PHILOX_LOW 0xFFFFFFFFul

typedef struct { uintv v[4]; } philox4x32_10v_block;
/* SWAP_HALVES: the 32-bit halves of each 64-bit lane swapped; LOW_WORDS: the low words of
 * even and odd lanes interleaved back into one word vector */
#if PHILOX_PAIRS == 2
#define SWAP_HALVES(x) AS_ULONGP(__builtin_shufflevector(AS_UINTV(x), AS_UINTV(x), 1, 0, 3, 2))
#define LOW_WORDS(e, o) __builtin_shufflevector(AS_UINTV(e), AS_UINTV(o), 0, 4, 2, 6)
#elif PHILOX_PAIRS == 4
#define SWAP_HALVES(x) AS_ULONGP(__builtin_shufflevector(AS_UINTV(x), AS_UINTV(x), 1, 0, 3, 2, 5, 4, 7, 6))
#define LOW_WORDS(e, o) __builtin_shufflevector(AS_UINTV(e), AS_UINTV(o), 0, 8, 2, 10, 4, 12, 6, 14)
#else
#define SWAP_HALVES(x) AS_ULONGP(__builtin_shufflevector(AS_UINTV(x), AS_UINTV(x), 1, 0, 3, 2, 5, 4, 7, 6, \
                                                         9, 8, 11, 10, 13, 12, 15, 14))
#define LOW_WORDS(e, o) __builtin_shufflevector(AS_UINTV(e), AS_UINTV(o), 0, 16, 2, 18, 4, 20, 6, 22, \
                                                8, 24, 10, 26, 12, 28, 14, 30)
#endif
static inline philox4x32_10v_block philox4x32_10v(uintv c0, uintv c1, uintv c2, uintv c3, uint k0, uint k1) {
  ulongp e0 = AS_ULONGP(c0), e1 = AS_ULONGP(c1), e2 = AS_ULONGP(c2), e3 = AS_ULONGP(c3);
  ulongp o0 = e0 >> 32, o1 = e1 >> 32, o2 = e2 >> 32, o3 = e3 >> 32;
#pragma unroll
  for (int r = 0; r < 10; ++r) {
    ulongp pe0 = (e0 & PHILOX_LOW) * (ulong)PHILOX_M0, po0 = (o0 & PHILOX_LOW) * (ulong)PHILOX_M0;
    ulongp pe2 = (e2 & PHILOX_LOW) * (ulong)PHILOX_M1, po2 = (o2 & PHILOX_LOW) * (ulong)PHILOX_M1;
    e0 = SWAP_HALVES(pe2) ^ e1 ^ (ulong)k0; o0 = SWAP_HALVES(po2) ^ o1 ^ (ulong)k0;
    e2 = SWAP_HALVES(pe0) ^ e3 ^ (ulong)k1; o2 = SWAP_HALVES(po0) ^ o3 ^ (ulong)k1;
    e1 = pe2; o1 = po2; e3 = pe0; o3 = po0;
    k0 += PHILOX_W0; k1 += PHILOX_W1;
  }
  philox4x32_10v_block b;
  b.v[0] = LOW_WORDS(e0, o0); b.v[1] = LOW_WORDS(e1, o1);
  b.v[2] = LOW_WORDS(e2, o2); b.v[3] = LOW_WORDS(e3, o3);
  return b;
}
#else
#define philox4x32_10v philox4x32_10
#define philox4x32_10v_block philox4x32_10_block
#endif

/* 24 high bits, lowest forced to 1: strictly inside (0,1), so log(u) and log(1-u) are finite. */
static inline float u01_float(uint x) { return convert_float((x >> 8) | 1u) * 0x1p-24f; }
#if LANES > 1
static inline VEC(float) u01_floatv(uintv x) { return CONVERT(VEC(float), (x >> 8) | 1u) * 0x1p-24f; }
#else
#define u01_floatv u01_float
#endif
#if REAL_IS_DOUBLE
/* 53 bits from two words, lowest forced to 1. */
static inline double u01_double(uint a, uint b) {
  return convert_double(((((ulong)a) << 21) | (b >> 11)) | 1ul) * 0x1p-53;
}
#if LANES > 1
static inline doublev u01_doublev(uintv a, uintv b) {
  return CONVERT(doublev, ((CONVERT(ulongv, a) << 21) | CONVERT(ulongv, b >> 11)) | 1ul) * 0x1p-53;
}
#else
#define u01_doublev u01_double
#endif
#endif

/* Lane l of a work-item's vector draws stream first + l. Draws are taken in the same order
 * in every lane, so the buffer index is one scalar for all lanes. */
#if LANES == 1
#define LANE_IOTA ((ulong)0)
#elif LANES == 4
#define LANE_IOTA ((ulong4)(0, 1, 2, 3))
#elif LANES == 8
#define LANE_IOTA ((ulong8)(0, 1, 2, 3, 4, 5, 6, 7))
#elif LANES == 16
#define LANE_IOTA ((ulong16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#else
#error "LANES must be 1, 4, 8 or 16"
#endif

typedef struct {
  uintv t0, t1;   /* stream index, low and high words */
  uint block;     /* next Philox block of this stream */
  uint case_key, k0, k1;
  uintv buf[4 * RNG_BLOCKS];   /* indexed by a scalar: one load, where selects from registers were a chain */
  uint used;      /* words of buf already consumed (4 · RNG_BLOCKS = empty) */
} rng_t;

static inline rng_t rng_init(ulong first_stream, uint case_key, ulong seed) {
  rng_t r;
  ulongv t = (ulongv)(first_stream) + LANE_IOTA;
  r.t0 = CONVERT(uintv, t);
  r.t1 = CONVERT(uintv, t >> 32);
  r.block = 0; r.case_key = case_key;
  r.k0 = (uint)seed; r.k1 = (uint)(seed >> 32);
  r.used = 4 * RNG_BLOCKS;
  return r;
}

/* The index of the next n words, refilling first if the buffer is empty. Where every draw of
 * a stream takes the same n words and n divides 4 · RNG_BLOCKS, the buffer empties exactly
 * between draws, so one test serves all n: the same words as n calls of next_u32, with one
 * refill site instead of n. Each site is RNG_BLOCKS Philox blocks inlined, or a call that spills
 * every live vector (the compiler's choice once there are two; walks.cl draws a step this way). */
static inline uint rng_take(rng_t *r, uint n) {
  if (r->used == 4 * RNG_BLOCKS) {
    for (uint b = 0; b < RNG_BLOCKS; ++b) {
      philox4x32_10v_block p = philox4x32_10v(r->t0, r->t1, (uintv)(r->block + b), (uintv)(r->case_key), r->k0, r->k1);
      for (int w = 0; w < 4; ++w) r->buf[4 * b + w] = p.v[w];
    }
    r->block += RNG_BLOCKS; r->used = 0;
  }
  uint i = r->used;
  r->used += n;
  return i;
}

static inline uintv next_u32(rng_t *r) { return r->buf[rng_take(r, 1)]; }

/* A REAL uniform in (0,1) from the words at buf[i]: one word in float, two in double. */
#if REAL_IS_DOUBLE
#define UNIFORM_WORDS 2
static inline REALV uniform_at(const rng_t *r, uint i) { return u01_doublev(r->buf[i], r->buf[i + 1]); }
#else
#define UNIFORM_WORDS 1
static inline REALV uniform_at(const rng_t *r, uint i) { return u01_floatv(r->buf[i]); }
#endif

/* The next REAL uniform. A double's two words are taken one at a time: a stream that also
 * draws single words (next_below) may have one word left before a refill. */
static inline REALV next_uniform(rng_t *r) {
#if REAL_IS_DOUBLE
  uintv a = next_u32(r);
  uintv b = next_u32(r);
  return u01_doublev(a, b);
#else
  return uniform_at(r, rng_take(r, 1));
#endif
}

/* An integer uniform in [0, n): the high word of a 64-bit product (bias <= n / 2^32). */
static inline uintv next_below(rng_t *r, uint n) {
  return CONVERT(uintv, (CONVERT(ulongv, next_u32(r)) * (ulong)n) >> 32);
}

#endif
