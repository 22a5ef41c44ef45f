/* Known-answer test: one Philox block per work-item, through every width of the generator. */
#include "rng.h"

__kernel void philox_kat(__global const uint *c, __global const uint *k, __global uint *out) {
  size_t i = get_global_id(0);
  philox4x32_10_block b1 = philox4x32_10(c[4*i], c[4*i+1], c[4*i+2], c[4*i+3], k[2*i], k[2*i+1]);
  philox4x32_10v_block bv = philox4x32_10v((uintv)(c[4*i]), (uintv)(c[4*i+1]), (uintv)(c[4*i+2]),
                                           (uintv)(c[4*i+3]), k[2*i], k[2*i+1]);
  for (int w = 0; w < 4; ++w) {
    out[8*i + w] = b1.v[w];
#if LANES == 1
    out[8*i + 4 + w] = bv.v[w];
#else
    out[8*i + 4 + w] = bv.v[w].s0;
#endif
  }
}

/* The uniform conversions at given 32-bit inputs. */
__kernel void u01_edges(__global const uint *x, __global float *f, __global double *d) {
  size_t i = get_global_id(0);
  f[i] = u01_float(x[i]);
  d[i] = u01_double(x[i], x[i]);
}

/* Words 0..draws-1 of trials first..first+n-1, as a kernel of LANES lanes sees them,
 * stored by trial, so tests can compare lane layouts against the scalar definition. */
__kernel void stream_words(ulong seed, uint case_key, ulong first, uint draws, __global uint *out) {
  ulong base = first + get_global_id(0) * (ulong)LANES;
  rng_t r = rng_init(base, case_key, seed);
  for (uint d = 0; d < draws; ++d) {
    uintv w = next_u32(&r);
#if LANES == 1
    out[(base - first) * draws + d] = w;
#else
    uint tmp[LANES];
    MCH_PASTE(vstore, LANES)(w, 0, tmp);
    for (int l = 0; l < LANES; ++l) {
      out[(base + l - first) * draws + d] = tmp[l];
    }
#endif
  }
}
