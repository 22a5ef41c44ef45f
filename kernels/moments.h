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
