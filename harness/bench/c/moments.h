/* The C ceiling's moments: a chunk's values go to a buffer, then one pass computes
 * kernels/moments.h's eight words; one record of WORDS per chunk, summed in chunk order by
 * ref.c's main, so every run prints the same sums. */
#ifndef CREF_MOMENTS_H
#define CREF_MOMENTS_H
#include <math.h>

/* a chunk's record: the 8 moment words, then Σ steps, Σ steps², max steps, capped walks */
#define WORDS 12

/* ---- moments.h's eight words of n values: count of finite values, Σd, Σd², Σd³, Σd⁴ in
 * double for d = value - shift, min d, max d, count of non-finite values. Counts and
 * extremes in a first pass in float; the power sums skip the finiteness masks when all are. */
static void moments(const float *restrict v, int n, double shift, double *out) {
  int cnt = 0;
  float lo = INFINITY, hi = -INFINITY;
#pragma omp simd reduction(+:cnt) reduction(min:lo) reduction(max:hi)
  for (int i = 0; i < n; ++i) {
    float x = v[i];
    int ok = __builtin_isfinite(x);
    float xl = ok ? x : INFINITY, xh = ok ? x : -INFINITY;
    cnt += ok;
    lo = xl < lo ? xl : lo;
    hi = xh > hi ? xh : hi;
  }
  double s1 = 0, s2 = 0, s3 = 0, s4 = 0;
  if (cnt == n) {
#pragma omp simd reduction(+:s1,s2,s3,s4)
    for (int i = 0; i < n; ++i) {
      double d = (double)v[i] - shift, d2 = d * d;
      s1 += d; s2 += d2; s3 += d2 * d; s4 += d2 * d2;
    }
  } else {
    for (int i = 0; i < n; ++i)          /* non-finite values are counted, never summed */
      if (__builtin_isfinite(v[i])) {
        double d = (double)v[i] - shift, d2 = d * d;
        s1 += d; s2 += d2; s3 += d2 * d; s4 += d2 * d2;
      }
  }
  out[0] = cnt; out[1] = s1; out[2] = s2; out[3] = s3; out[4] = s4;
  out[5] = (double)lo - shift; out[6] = (double)hi - shift; out[7] = n - cnt;
}

#endif
