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

#include "abi.h"                /* MOMENT_WORDS, the MOM_ words, CHUNK's default */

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
/* mch_left_pack[k]: the lanes of mask k's set bits, lowest first, 3 bits each (lane b of k goes
 * to the place of k's set bits below b; tests/estimators/test_kernels.py checks every entry against that) */
__constant uint mch_left_pack[256] = {
  0x000000, 0x000000, 0x000001, 0x000008, 0x000002, 0x000010, 0x000011, 0x000088,
  0x000003, 0x000018, 0x000019, 0x0000c8, 0x00001a, 0x0000d0, 0x0000d1, 0x000688,
  0x000004, 0x000020, 0x000021, 0x000108, 0x000022, 0x000110, 0x000111, 0x000888,
  0x000023, 0x000118, 0x000119, 0x0008c8, 0x00011a, 0x0008d0, 0x0008d1, 0x004688,
  0x000005, 0x000028, 0x000029, 0x000148, 0x00002a, 0x000150, 0x000151, 0x000a88,
  0x00002b, 0x000158, 0x000159, 0x000ac8, 0x00015a, 0x000ad0, 0x000ad1, 0x005688,
  0x00002c, 0x000160, 0x000161, 0x000b08, 0x000162, 0x000b10, 0x000b11, 0x005888,
  0x000163, 0x000b18, 0x000b19, 0x0058c8, 0x000b1a, 0x0058d0, 0x0058d1, 0x02c688,
  0x000006, 0x000030, 0x000031, 0x000188, 0x000032, 0x000190, 0x000191, 0x000c88,
  0x000033, 0x000198, 0x000199, 0x000cc8, 0x00019a, 0x000cd0, 0x000cd1, 0x006688,
  0x000034, 0x0001a0, 0x0001a1, 0x000d08, 0x0001a2, 0x000d10, 0x000d11, 0x006888,
  0x0001a3, 0x000d18, 0x000d19, 0x0068c8, 0x000d1a, 0x0068d0, 0x0068d1, 0x034688,
  0x000035, 0x0001a8, 0x0001a9, 0x000d48, 0x0001aa, 0x000d50, 0x000d51, 0x006a88,
  0x0001ab, 0x000d58, 0x000d59, 0x006ac8, 0x000d5a, 0x006ad0, 0x006ad1, 0x035688,
  0x0001ac, 0x000d60, 0x000d61, 0x006b08, 0x000d62, 0x006b10, 0x006b11, 0x035888,
  0x000d63, 0x006b18, 0x006b19, 0x0358c8, 0x006b1a, 0x0358d0, 0x0358d1, 0x1ac688,
  0x000007, 0x000038, 0x000039, 0x0001c8, 0x00003a, 0x0001d0, 0x0001d1, 0x000e88,
  0x00003b, 0x0001d8, 0x0001d9, 0x000ec8, 0x0001da, 0x000ed0, 0x000ed1, 0x007688,
  0x00003c, 0x0001e0, 0x0001e1, 0x000f08, 0x0001e2, 0x000f10, 0x000f11, 0x007888,
  0x0001e3, 0x000f18, 0x000f19, 0x0078c8, 0x000f1a, 0x0078d0, 0x0078d1, 0x03c688,
  0x00003d, 0x0001e8, 0x0001e9, 0x000f48, 0x0001ea, 0x000f50, 0x000f51, 0x007a88,
  0x0001eb, 0x000f58, 0x000f59, 0x007ac8, 0x000f5a, 0x007ad0, 0x007ad1, 0x03d688,
  0x0001ec, 0x000f60, 0x000f61, 0x007b08, 0x000f62, 0x007b10, 0x007b11, 0x03d888,
  0x000f63, 0x007b18, 0x007b19, 0x03d8c8, 0x007b1a, 0x03d8d0, 0x03d8d1, 0x1ec688,
  0x00003e, 0x0001f0, 0x0001f1, 0x000f88, 0x0001f2, 0x000f90, 0x000f91, 0x007c88,
  0x0001f3, 0x000f98, 0x000f99, 0x007cc8, 0x000f9a, 0x007cd0, 0x007cd1, 0x03e688,
  0x0001f4, 0x000fa0, 0x000fa1, 0x007d08, 0x000fa2, 0x007d10, 0x007d11, 0x03e888,
  0x000fa3, 0x007d18, 0x007d19, 0x03e8c8, 0x007d1a, 0x03e8d0, 0x03e8d1, 0x1f4688,
  0x0001f5, 0x000fa8, 0x000fa9, 0x007d48, 0x000faa, 0x007d50, 0x007d51, 0x03ea88,
  0x000fab, 0x007d58, 0x007d59, 0x03eac8, 0x007d5a, 0x03ead0, 0x03ead1, 0x1f5688,
  0x000fac, 0x007d60, 0x007d61, 0x03eb08, 0x007d62, 0x03eb10, 0x03eb11, 0x1f5888,
  0x007d63, 0x03eb18, 0x03eb19, 0x1f58c8, 0x03eb1a, 0x1f58d0, 0x1f58d1, 0xfac688
};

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
  out[MOM_N] = (double)HSUM(a->n); out[MOM_S1] = HSUM(a->s1); out[MOM_S2] = HSUM(a->s2); out[MOM_S3] = HSUM(a->s3);
  out[MOM_S4] = HSUM(a->s4); out[MOM_BAD] = (double)HSUM(a->bad);
  /* extremes of d = value - shift; an empty chunk keeps its infinities */
  out[MOM_LO] = (double)HMIN(a->lo) - shift; out[MOM_HI] = (double)HMAX(a->hi) - shift;
}


#endif
