/* Appending the lanes that hold a value (a walk that ended) to a chunk's list of values, in
 * lane order: AVX-512's compress, AVX2's permute by a table, or plain C. */
#ifndef CREF_APPEND_H
#define CREF_APPEND_H
#include "lanes.h"

#if !defined(__AVX512F__) && defined(__AVX2__)
/* left_pack[m]: the byte indices of mask m's set bits, lowest first (main() fills it) */
static uint64_t left_pack[256];
static void left_pack_init(void) {
  for (unsigned m = 0; m < 256; ++m) {
    uint64_t t = 0;
    for (unsigned b = 0, k = 0; b < 8; ++b)
      if (m >> b & 1) t |= (uint64_t)b << (8 * k++);
    left_pack[m] = t;
  }
}
#else
static void left_pack_init(void) {}
#endif

/* the lanes' values where take[l] is nonzero, appended to out[*n...] in lane order */
static inline void append_where(float *restrict out, int *n, const float *restrict v, const int32_t *restrict take) {
#ifdef __AVX512F__
  __mmask16 m = _mm512_test_epi32_mask(_mm512_load_si512(take), _mm512_set1_epi32(-1));
  _mm512_storeu_ps(out + *n, _mm512_maskz_compress_ps(m, _mm512_load_ps(v)));
  *n += __builtin_popcount(m);
#elif defined(__AVX2__)
  /* AVX2 has no compress: 8 lanes at a time, permuted by a table of the 256 masks' left-packs */
  const __m256i zero = _mm256_setzero_si256();
  for (int h = 0; h < L; h += 8) {
    __m256i t = _mm256_cmpeq_epi32(_mm256_load_si256((const __m256i *)(take + h)), zero);
    unsigned m = ~(unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(t)) & 0xFFu;
    __m256i perm = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)&left_pack[m]));
    _mm256_storeu_ps(out + *n, _mm256_permutevar8x32_ps(_mm256_load_ps(v + h), perm));
    *n += __builtin_popcount(m);
  }
#else
  for (int l = 0; l < L; ++l) if (take[l]) out[(*n)++] = v[l];
#endif
}

#endif
