/* The C ceiling's RNG: Philox4x32-10 over the 16 lanes and NB blocks at once (2·NB independent
 * chains for the out-of-order core; AVX-512 or AVX2 intrinsics where gcc's own code is slow,
 * plain C elsewhere) into a buffer of 4·NB words per lane that every lane consumes at the same
 * draw, so lane q draws stream c·4096 + q word by word: the kernel's stream, whatever NB is. */
#ifndef CREF_RNG_H
#define CREF_RNG_H
#include "lanes.h"

#define NB 2                     /* Philox blocks per lane per refill */

/* ---- rng.h's stream: word d of stream s is word d % 4 of Philox4x32-10 at
 * counter (s_lo, s_hi, d / 4, case_key), key (seed_lo, seed_hi) */
typedef struct {
  uint32_t w[4 * NB][L] A64;     /* the buffer: w[k][l] is lane l's k-th word of the refill */
  uint32_t t0[L] A64, t1[L] A64; /* each lane's stream */
  uint32_t block, ckey, k0, k1, used;
} rng_t;

static inline void rng_init(rng_t *r, uint64_t first_stream, uint32_t ckey, uint64_t seed) {
  EACH { uint64_t t = first_stream + (uint64_t)l; r->t0[l] = (uint32_t)t; r->t1[l] = (uint32_t)(t >> 32); }
  r->block = 0; r->ckey = ckey; r->k0 = (uint32_t)seed; r->k1 = (uint32_t)(seed >> 32);
  r->used = 4 * NB;
}

/* NB blocks of every lane, as independent Philox chains for the out-of-order core (2·NB vectors
 * with AVX-512, 4·NB with AVX2) */
static void __attribute__((noinline)) rng_refill(rng_t *r) {
#if defined(__AVX512F__) || defined(__AVX2__)
  /* VW lanes a vector, each lane's word in the low half of a 64-bit element, so vpmuludq
   * gives the whole 32x32->64 product (gcc 12 makes slow vpmullq of the plain C below);
   * the high halves move down by a shuffle (port 5) rather than a shift (port 0, with the products) */
#ifdef __AVX512F__
  typedef __m512i V;
#define VW 8
#define LOADW(p) _mm512_cvtepu32_epi64(_mm256_load_si256((const __m256i *)(p)))
#define SET1 _mm512_set1_epi64
#define MULU _mm512_mul_epu32
#define SWAP(x) _mm512_shuffle_epi32((x), _MM_PERM_CDAB)
#define XOR3(a, b, c) _mm512_ternarylogic_epi64((a), (b), (c), 0x96)
#define STOREW(p, x) _mm256_store_si256((__m256i *)(p), _mm512_cvtepi64_epi32(x))
#else
  /* AVX2 has no 64 -> 32 bit narrowing: the low halves are gathered back into words by a permute */
  typedef __m256i V;
#define VW 4
  const __m256i low = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
#define LOADW(p) _mm256_cvtepu32_epi64(_mm_load_si128((const __m128i *)(p)))
#define SET1 _mm256_set1_epi64x
#define MULU _mm256_mul_epu32
#define SWAP(x) _mm256_shuffle_epi32((x), 0xB1)
#define XOR3(a, b, c) _mm256_xor_si256(_mm256_xor_si256((a), (b)), (c))
#define STOREW(p, x) _mm_store_si128((__m128i *)(p), _mm256_castsi256_si128(_mm256_permutevar8x32_epi32((x), low)))
#endif
#define PER (L / VW)             /* vectors per block of the 16 lanes: 2 * NB or 4 * NB chains */
  V c0[PER * NB], c1[PER * NB], c2[PER * NB], c3[PER * NB];
  for (int j = 0; j < PER * NB; ++j) {
    int b = j / PER, h = j % PER;
    c0[j] = LOADW(r->t0 + VW * h);
    c1[j] = LOADW(r->t1 + VW * h);
    c2[j] = SET1(r->block + (uint32_t)b);
    c3[j] = SET1(r->ckey);
  }
  const V m0 = SET1(0xD2511F53u), m1 = SET1(0xCD9E8D57u);
  uint32_t k0 = r->k0, k1 = r->k1;
  for (int i = 0; i < 10; ++i) {
    const V K0 = SET1(k0), K1 = SET1(k1);
    for (int j = 0; j < PER * NB; ++j) {
      V p0 = MULU(c0[j], m0), p1 = MULU(c2[j], m1);
      c0[j] = XOR3(SWAP(p1), c1[j], K0);
      c2[j] = XOR3(SWAP(p0), c3[j], K1);
      c1[j] = p1; c3[j] = p0;     /* the high halves are junk the next products ignore */
    }
    k0 += 0x9E3779B9u; k1 += 0xBB67AE85u;
  }
  for (int j = 0; j < PER * NB; ++j) {
    int b = j / PER, h = j % PER;
    STOREW(r->w[4 * b] + VW * h, c0[j]);
    STOREW(r->w[4 * b + 1] + VW * h, c1[j]);
    STOREW(r->w[4 * b + 2] + VW * h, c2[j]);
    STOREW(r->w[4 * b + 3] + VW * h, c3[j]);
  }
#undef VW
#undef LOADW
#undef SET1
#undef MULU
#undef SWAP
#undef XOR3
#undef STOREW
#undef PER
#else
  for (int b = 0; b < NB; ++b)
    EACH {
      uint32_t c0 = r->t0[l], c1 = r->t1[l], c2 = r->block + (uint32_t)b, c3 = r->ckey, k0 = r->k0, k1 = r->k1;
      for (int i = 0; i < 10; ++i) {
        uint64_t p0 = (uint64_t)c0 * 0xD2511F53u, p1 = (uint64_t)c2 * 0xCD9E8D57u;
        uint32_t n0 = (uint32_t)(p1 >> 32) ^ c1 ^ k0, n2 = (uint32_t)(p0 >> 32) ^ c3 ^ k1;
        c1 = (uint32_t)p1; c3 = (uint32_t)p0; c0 = n0; c2 = n2;
        k0 += 0x9E3779B9u; k1 += 0xBB67AE85u;
      }
      r->w[4 * b][l] = c0; r->w[4 * b + 1][l] = c1; r->w[4 * b + 2][l] = c2; r->w[4 * b + 3][l] = c3;
    }
#endif
  r->block += NB; r->used = 0;
}

/* the next uniform of every lane: 24 high bits, lowest forced to 1, so strictly inside (0,1) */
static inline void next_uniform(rng_t *r, float *restrict u) {
  if (r->used == 4 * NB) rng_refill(r);
  const uint32_t *w = r->w[r->used++];
  EACH u[l] = (float)(int32_t)((w[l] >> 8) | 1u) * 0x1p-24f;
}

#endif
