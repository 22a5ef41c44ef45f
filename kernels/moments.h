/* moments.h: per-work-item accumulators of trial values, in double.
 *
 * Each work-item owns one chunk of CHUNK consecutive trials and writes MOMENT_WORDS
 * doubles: count of finite values, sums of d, d^2, d^3, d^4 with d = value - shift,
 * min and max of d, and the count of non-finite values. The shift (the expected mean)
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

typedef struct { doublev n, s1, s2, s3, s4, lo, hi, bad; } acc_t;

static inline acc_t acc_init(void) {
  acc_t a;
  a.n = a.s1 = a.s2 = a.s3 = a.s4 = a.bad = (doublev)(0.0);
  a.lo = (doublev)(INFINITY); a.hi = (doublev)(-INFINITY);
  return a;
}

/* Non-finite values are counted, never summed. */
/* Lanes where `take` is false add nothing (walks finish in different lanes at different times). */
static inline void acc_add_where(acc_t *a, REALV value, double shift, longv take) {
  doublev v = CONVERT(doublev, value);
  longv fin = CONVERT(longv, TRUTH(isfinite(v)));
  longv ok = fin & take;
  doublev d = select((doublev)(0.0), v - shift, ok);
  doublev d2 = d * d;
  doublev one = select((doublev)(0.0), (doublev)(1.0), ok);
  a->n += one; a->bad += select((doublev)(0.0), (doublev)(1.0), take & ~fin);
  a->s1 += d; a->s2 += d2; a->s3 += d2 * d; a->s4 += d2 * d2;
  a->lo = fmin(a->lo, select((doublev)(INFINITY), d, ok));
  a->hi = fmax(a->hi, select((doublev)(-INFINITY), d, ok));
}

static inline void acc_add(acc_t *a, REALV value, double shift) {
  doublev v = CONVERT(doublev, value);
  longv ok = CONVERT(longv, isfinite(v));
  doublev d = select((doublev)(0.0), v - shift, ok);
  doublev d2 = d * d;
  doublev one = select((doublev)(0.0), (doublev)(1.0), ok);
  a->n += one; a->bad += 1.0 - one;
  a->s1 += d; a->s2 += d2; a->s3 += d2 * d; a->s4 += d2 * d2;
  a->lo = fmin(a->lo, select((doublev)(INFINITY), d, ok));
  a->hi = fmax(a->hi, select((doublev)(-INFINITY), d, ok));
}

#if LANES == 1
#define HSUM(v) (v)
#define HMIN(v) (v)
#define HMAX(v) (v)
#else
#define MCH_H2(op, v) op((v).s0, (v).s1)
#define MCH_H4(op, v) MCH_H2(op, op((v).lo, (v).hi))
#define MCH_H8(op, v) MCH_H4(op, op((v).lo, (v).hi))
#define MCH_H16(op, v) MCH_H8(op, op((v).lo, (v).hi))
#define MCH_ADD(a, b) ((a) + (b))
#define HSUM(v) MCH_PASTE(MCH_H, LANES)(MCH_ADD, v)
#define HMIN(v) MCH_PASTE(MCH_H, LANES)(fmin, v)
#define HMAX(v) MCH_PASTE(MCH_H, LANES)(fmax, v)
#endif

static inline void acc_store(const acc_t *a, __global double *out) {
  out[0] = HSUM(a->n); out[1] = HSUM(a->s1); out[2] = HSUM(a->s2); out[3] = HSUM(a->s3);
  out[4] = HSUM(a->s4); out[5] = HMIN(a->lo); out[6] = HMAX(a->hi); out[7] = HSUM(a->bad);
}


#endif
