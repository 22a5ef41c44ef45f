/* The functions of mathf.h, the builtins they replace and their native_ variants, at given
 * points, for the tests and the benchmark that measure their error against double. */
#include "rng.h"
#include "mathf.h"

#if LANES == 1
#define LOAD(p) (*(p))
#define STORE(v, p) (*(p) = (v))
#else
#define LOAD(p) MCH_PASTE(vload, LANES)(0, p)
#define STORE(v, p) MCH_PASTE(vstore, LANES)(v, 0, p)
#endif

#define EVAL(NAME, EXPR)                                                                          \
  __kernel void NAME(__global const float *x, __global const float *y, __global float *out) {    \
    size_t i = get_global_id(0) * LANES;                                                          \
    REALV a = LOAD(x + i), b = LOAD(y + i);                                                       \
    (void)b;                                                                                      \
    STORE(EXPR, out + i);                                                                         \
  }

EVAL(f_mch_sin, mch_sin(a))
EVAL(f_sin, sin(a))
EVAL(f_native_sin, native_sin(a))
EVAL(f_mch_cos, mch_cos(a))
EVAL(f_cos, cos(a))
EVAL(f_native_cos, native_cos(a))
EVAL(f_mch_tan, mch_tan(a))
EVAL(f_tan, tan(a))
EVAL(f_native_tan, native_tan(a))
EVAL(f_mch_pow, mch_pow(a, b))
EVAL(f_pow, pow(a, b))
EVAL(f_native_powr, native_powr(a, b))
EVAL(f_exp, exp(a))
EVAL(f_native_exp, native_exp(a))
EVAL(f_log, log(a))
EVAL(f_native_log, native_log(a))
EVAL(f_sqrt, sqrt(a))
EVAL(f_native_sqrt, native_sqrt(a))
