/* mathf.h: sin, cos, tan and pow for the REALV of rng.h, accurate and vectorised.
 *
 * PoCL's accurate float sin/cos/tan run at about a seventh of its exp here (its argument
 * reduction handles every float); pow at a twentieth. These keep the accuracy and lose the
 * cost: expressions call mch_sin, mch_cos, mch_tan, mch_pow (expr.py), and tests measure the
 * error in ulps against double over wide ranges (tests/core/test_mathf.py).
 *   sin, cos, tan: a three-part Cody-Waite reduction by pi/2 with fma, Cephes' minimax
 *     polynomials on [-pi/4, pi/4]; lanes with |x| > MCH_TRIG_MAX (or inf, NaN) take the
 *     builtin, behind a branch that costs nothing when no lane needs it.
 *   pow: exp(y log x) in double, rounded once to float; lanes with x <= 0 or a NaN take the builtin.
 * exp, log and sqrt are PoCL's (fast enough); all go by mch_ names so that MATH_NATIVE = 1 (a
 * case's math = "native") swaps in native_ versions, whose error the benchmark measures.
 * In double precision these are the builtins.
 */
#ifndef MCH_MATHF_H
#define MCH_MATHF_H

#ifndef MATH_NATIVE
#define MATH_NATIVE 0
#endif

#if REAL_IS_DOUBLE
#define mch_sin sin
#define mch_cos cos
#define mch_tan tan
#define mch_pow pow
#define mch_exp exp
#define mch_log log
#define mch_sqrt sqrt
#elif MATH_NATIVE
#define mch_sin native_sin
#define mch_cos native_cos
#define mch_tan native_tan
#define mch_pow pow         /* native_powr differs for x < 0 */
#define mch_exp native_exp
#define mch_log native_log
#define mch_sqrt native_sqrt
#else
#define mch_exp exp
#define mch_log log
#define mch_sqrt sqrt
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

#ifndef MCH_TRIG_MAX
#define MCH_TRIG_MAX 65536.0f
#endif

/* x = q pi/2 + r with |r| <= pi/4 (plus rounding); the three parts of pi/2 sum to it within 2^-75 */
static inline REALV mch_reduce(REALV x, intv *q) {
  /* round to nearest by the 1.5·2^23 trick (exact for |x·2/pi| < 2^22, which MCH_TRIG_MAX keeps);
     PoCL's rint costs a third of the whole function */
  REALV big = x * 0x1.45f306p-1f + 0x1.8p23f;
  REALV k = big - 0x1.8p23f;
  *q = MCH_PASTE(as_, intv)(big);
  REALV r = fma(k, -0x1.921fb6p+0f, x);
  r = fma(k, 0x1.777a5cp-25f, r);
  return fma(k, 0x1.ee59dap-50f, r);
}

static inline REALV mch_sin_poly(REALV r) {
  REALV z = r * r;
  return fma(fma(fma(z, -1.9515295891e-4f, 8.3321608736e-3f), z, -1.6666654611e-1f) * z, r, r);
}

static inline REALV mch_cos_poly(REALV r) {
  REALV z = r * r;
  return fma(fma(fma(z, 2.443315711809948e-5f, -1.388731625493765e-3f), z, 4.166664568298827e-2f) * z, z,
             fma(z, -0.5f, 1.0f));
}

#define MCH_BIG(x) TRUTH(!(fabs(x) <= MCH_TRIG_MAX))

/* sin for quadrant offset 0, cos for 1 */
static inline REALV mch_sincos(REALV x, int offset) {
  intv q;
  REALV r = mch_reduce(x, &q);
  q += offset;
  REALV s = mch_sin_poly(r), c = mch_cos_poly(r);
  REALV v = CONVERT(MASKV, TRUTH((q & 1) != 0)) ? c : s;
  v = CONVERT(MASKV, TRUTH((q & 2) != 0)) ? -v : v;
  MASKV big = MCH_BIG(x);
  if (MCH_ANY(big)) v = big ? (offset ? cos(x) : sin(x)) : v;
  return v;
}

static inline REALV mch_sin(REALV x) { return mch_sincos(x, 0); }
static inline REALV mch_cos(REALV x) { return mch_sincos(x, 1); }

static inline REALV mch_tan(REALV x) {
  intv q;
  REALV r = mch_reduce(x, &q);
  REALV s = mch_sin_poly(r), c = mch_cos_poly(r);
  REALV v = CONVERT(MASKV, TRUTH((q & 1) != 0)) ? -c / s : s / c;
  MASKV big = MCH_BIG(x);
  if (MCH_ANY(big)) v = big ? tan(x) : v;
  return v;
}

static inline REALV mch_pow(REALV x, REALV y) {
  REALV v = CONVERT(REALV, exp(CONVERT(doublev, y) * log(CONVERT(doublev, x))));
  MASKV odd = TRUTH(!(x > 0.0f)) | TRUTH(isnan(v));   /* x <= 0, and the special cases (0·inf, pow(1, NaN)) */
  if (MCH_ANY(odd)) v = odd ? pow(x, y) : v;
  return v;
}

#endif
#endif
