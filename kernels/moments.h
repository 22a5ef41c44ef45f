/* moments.h: per-work-item accumulators of trial values, in double.
 *
 * Each work-item owns one chunk of CHUNK consecutive trials and writes MOMENT_WORDS
 * doubles: count of finite values, sums of d, d^2, d^3, d^4 with d = value - shift,
 * min and max of d, and the count of non-finite values. (HSUM of a uint count: a chunk
 * holds far fewer than 2^32 trials.) The shift (the expected mean)
 * keeps the power sums of a 4096-trial chunk free of cancellation; the host turns them
 * into central moments and merges chunks (Pebay) in a fixed order.
 */
#ifndef MCH_MOMENTS_H
#define MCH_MOMENTS_H

#ifndef CHUNK
#define CHUNK 4096
#endif
#define MOMENT_WORDS 8

#pragma OPENCL EXTENSION cl_khr_fp64 : enable

/* Counts in integers and extremes in REAL (the min of values is exact in their own type):
 * only the four power sums need double, and they are what a walk step or a cheap trial pays. */
typedef struct { doublev s1, s2, s3, s4; uintv n, bad; REALV lo, hi; } acc_t;

static inline acc_t acc_init(void) {
  acc_t a;
  a.s1 = a.s2 = a.s3 = a.s4 = (doublev)(0.0);
  a.n = a.bad = (uintv)(0);
  a.lo = (REALV)(INFINITY); a.hi = (REALV)(-INFINITY);
  return a;
}

/* Lanes where `take` is false add nothing (walks finish in different lanes at different times).
 * Non-finite values are counted, never summed. */
static inline void acc_add_where(acc_t *a, REALV value, double shift, MASKV take) {
  MASKV fin = TRUTH(isfinite(value));
  MASKV ok = fin & take;
  doublev d = select((doublev)(0.0), CONVERT(doublev, value) - shift, CONVERT(longv, ok));
  doublev d2 = d * d;
  a->n -= CONVERT(uintv, ok);               /* masks are -1 where true */
  a->bad -= CONVERT(uintv, take & ~fin);
  a->s1 += d; a->s2 += d2; a->s3 += d2 * d; a->s4 += d2 * d2;
  a->lo = ok ? fmin(a->lo, value) : a->lo;
  a->hi = ok ? fmax(a->hi, value) : a->hi;
}

static inline void acc_add(acc_t *a, REALV value, double shift) {
  acc_add_where(a, value, shift, (MASKV)(-1));
}

#if LANES == 1
#define VLOADR(i, p) ((p)[i])
#define VSTORER(v, i, p) ((p)[i] = (v))
#else
#define VLOADR(i, p) MCH_PASTE(vload, LANES)(i, p)
#define VSTORER(v, i, p) MCH_PASTE(vstore, LANES)(v, i, p)
#endif

/* n vectors of values at v[0 .. n·LANES), each lane's in order: the same sums as n acc_add calls.
 * Values held back and added after the trials leave the trial loop short (the out-of-order core
 * overlaps more trials: 10-16 % on one-sample estimators), and when all are finite (the rule)
 * the power sums need no masks. */
static inline void acc_add_all(acc_t *a, const REAL *v, uint n, double shift) {
  MASKV fin = (MASKV)(-1);
  REALV lo = a->lo, hi = a->hi;
  for (uint i = 0; i < n; ++i) {
    REALV x = VLOADR(i, v);
    fin &= TRUTH(isfinite(x));
    lo = fmin(lo, x); hi = fmax(hi, x);
  }
  if (MCH_ANY(~fin)) {
    for (uint i = 0; i < n; ++i) acc_add(a, VLOADR(i, v), shift);
    return;
  }
  doublev s1 = a->s1, s2 = a->s2, s3 = a->s3, s4 = a->s4;
  for (uint i = 0; i < n; ++i) {
    doublev d = CONVERT(doublev, VLOADR(i, v)) - shift, d2 = d * d;
    s1 += d; s2 += d2; s3 += d2 * d; s4 += d2 * d2;
  }
  a->s1 = s1; a->s2 = s2; a->s3 = s3; a->s4 = s4;
  a->n += n; a->lo = lo; a->hi = hi;
}

/* MCH_COMPRESS: appending the lanes of a vector where a mask is true to a buffer, in lane order,
 * as the C reference does. PoCL compiles for the host CPU, and the mode is what it has:
 *   1: AVX-512 (F and DQ, a full 512-bit lane vector): append_where(buf, n, v, m), one
 *      vcompressps; buf has LANES spare words at its end, and the new n is returned;
 *   2: AVX2 with 16 float lanes: left_pack8(m, &count), the lanes to PERMUTE8 8 lanes by, from a
 *      table of the 256 masks' left-packs (walks.cl appends three vectors with one);
 *   0: none; no portable form is as cheap, so walks accumulate as they go.
 * -DMCH_COMPRESS=0 forces the accumulate path (tests compare the two). */
#if defined(__AVX512F__) && defined(__AVX512DQ__) && LANES == (REAL_IS_DOUBLE ? 8 : 16)
#define MCH_CAN_COMPRESS 1
#elif defined(__AVX2__) && !REAL_IS_DOUBLE && LANES == 16
#define MCH_CAN_COMPRESS 2
#else
#define MCH_CAN_COMPRESS 0
#endif
#ifndef MCH_COMPRESS
#define MCH_COMPRESS MCH_CAN_COMPRESS
#endif
#if MCH_COMPRESS && MCH_COMPRESS != MCH_CAN_COMPRESS
#error "MCH_COMPRESS: 1 needs AVX-512 (F and DQ) and a full 512-bit lane vector, 2 AVX2 and 16 float lanes; 0 always builds"
#endif
#if MCH_COMPRESS == 1 && REAL_IS_DOUBLE
static inline uint append_where(REAL *buf, uint n, REALV v, MASKV m) {
  uchar k = (uchar)__builtin_ia32_cvtq2mask512(m);
  VSTORER(__builtin_ia32_compressdf512_mask(v, (REALV)(0), k), 0, buf + n);
  return n + popcount((uint)k);
}
#elif MCH_COMPRESS == 1
static inline uint append_where(REAL *buf, uint n, REALV v, MASKV m) {
  ushort k = (ushort)__builtin_ia32_cvtd2mask512(m);
  VSTORER(__builtin_ia32_compresssf512_mask(v, (REALV)(0), k), 0, buf + n);
  return n + popcount((uint)k);
}
#elif MCH_COMPRESS == 2
/* mch_left_pack[k]: the lanes of mask k's set bits, lowest first, 3 bits each; built by the
 * preprocessor from its definition (a lane b goes to the place of the set bits below it) */
#define MCH_B(k, b) (((k) >> (b)) & 1u)
#define MCH_POPC8(x) (MCH_B(x, 0) + MCH_B(x, 1) + MCH_B(x, 2) + MCH_B(x, 3) + MCH_B(x, 4) + MCH_B(x, 5) + \
                      MCH_B(x, 6) + MCH_B(x, 7))
#define MCH_LP_LANE(k, b) (MCH_B(k, b) * ((uint)(b) << (3u * MCH_POPC8((k) & ((1u << (b)) - 1u)))))
#define MCH_LP(k) (MCH_LP_LANE(k, 0) | MCH_LP_LANE(k, 1) | MCH_LP_LANE(k, 2) | MCH_LP_LANE(k, 3) | \
                   MCH_LP_LANE(k, 4) | MCH_LP_LANE(k, 5) | MCH_LP_LANE(k, 6) | MCH_LP_LANE(k, 7))
#define MCH_LP4(k) MCH_LP(k), MCH_LP((k) + 1u), MCH_LP((k) + 2u), MCH_LP((k) + 3u)
#define MCH_LP16(k) MCH_LP4(k), MCH_LP4((k) + 4u), MCH_LP4((k) + 8u), MCH_LP4((k) + 12u)
#define MCH_LP64(k) MCH_LP16(k), MCH_LP16((k) + 16u), MCH_LP16((k) + 32u), MCH_LP16((k) + 48u)
__constant uint mch_left_pack[256] = {MCH_LP64(0u), MCH_LP64(64u), MCH_LP64(128u), MCH_LP64(192u)};

/* the lanes of m's true lanes, lowest first, and in *count how many (the other lanes are junk) */
static inline int8 left_pack8(int8 m, uint *count) {
  uint k = (uint)__builtin_ia32_movmskps256(as_float8(m));
  *count = popcount(k);
  return ((int8)((int)mch_left_pack[k]) >> (int8)(0, 3, 6, 9, 12, 15, 18, 21)) & 7;
}
#define PERMUTE8(v, lanes) __builtin_ia32_permvarsf256((v), (lanes))

#endif

#if LANES == 1
#define HSUM(v) (v)
#define HMIN(v) (v)
#define HMAX(v) (v)
#define HMAXU(v) (v)
#else
#define MCH_H2(op, v) op((v).s0, (v).s1)
#define MCH_H4(op, v) MCH_H2(op, op((v).lo, (v).hi))
#define MCH_H8(op, v) MCH_H4(op, op((v).lo, (v).hi))
#define MCH_H16(op, v) MCH_H8(op, op((v).lo, (v).hi))
#define MCH_ADD(a, b) ((a) + (b))
#define HSUM(v) MCH_PASTE(MCH_H, LANES)(MCH_ADD, v)
#define HMIN(v) MCH_PASTE(MCH_H, LANES)(fmin, v)
#define HMAX(v) MCH_PASTE(MCH_H, LANES)(fmax, v)
#define HMAXU(v) MCH_PASTE(MCH_H, LANES)(max, v)
#endif

static inline void acc_store(const acc_t *a, double shift, __global double *out) {
  out[0] = (double)HSUM(a->n); out[1] = HSUM(a->s1); out[2] = HSUM(a->s2); out[3] = HSUM(a->s3);
  out[4] = HSUM(a->s4); out[7] = (double)HSUM(a->bad);
  /* extremes of d = value - shift; an empty chunk keeps its infinities */
  out[5] = (double)HMIN(a->lo) - shift; out[6] = (double)HMAX(a->hi) - shift;
}


#endif
