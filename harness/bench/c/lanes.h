/* The C ceiling's lanes (ref.c, built by harness/bench/cref.py): a chunk's QUEUES = 16 queues
 * are 16 SIMD lanes, arrays of 16 and `#pragma omp simd` loops (one 512-bit vector each), as
 * kernels/rng.h's LANES = 16. */
#ifndef CREF_LANES_H
#define CREF_LANES_H
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

#define L 16                     /* the QUEUES of a chunk, one SIMD lane each */
#define CHUNK 4096
#define PER_LANE (CHUNK / L)     /* trials (or walks) of each queue */
#define EACH _Pragma("omp simd") for (int l = 0; l < L; ++l)
#define A64 __attribute__((aligned(64)))

#endif
