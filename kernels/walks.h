/* walks.h: the knobs of walks.cl (-D), defaults here, and what follows from them. Included
 * before rng.h, so that a walk can size the RNG's buffer by what a step draws. */
#ifndef MCH_WALKS_H
#define MCH_WALKS_H
#include "abi.h"                /* the M_ and WDEFECT_ numbers, the WALK_ words, from harness/estimators/abi.py */

#ifndef METHOD
#define METHOD M_ROULETTE
#endif
#ifndef DEPTH
#define DEPTH 1
#endif
#ifndef MAX_STEPS
#define MAX_STEPS WALK_MAX_STEPS        /* a safety cap: counted, reported, and it fails the case */
#endif
#ifndef DEFECT
#define DEFECT WDEFECT_NONE
#endif
#ifndef NEEDS_DIRECTION
#define NEEDS_DIRECTION 1
#endif
#ifndef ACC_WHEN_ENDED
#define ACC_WHEN_ENDED 0                /* with MCH_COMPRESS = 0 (moments.h), 1: skip the accumulators on
                                           steps where no lane's walk ended.
                                           Same numbers (they would add zeros); faster for long walks
                                           (+30 % at 100 steps), slower for short ones (-10 % at 10) */
#endif
/* Uniforms drawn every step, in this order. Where their words divide the RNG buffer, the step
 * takes them with one refill test (rng.h's rng_take): the same words as one draw at a time,
 * and one copy of the refill in the loop instead of one per draw */
#define DRAWS_ROULETTE (METHOD != M_TRUNCATED)
#define DRAWS_POINT (METHOD == M_NEXT_EVENT || (METHOD == M_COLLISION && DEFECT == WDEFECT_SKIPS_LAST_VERTEX))
#define STEP_DRAWS (DRAWS_ROULETTE + NEEDS_DIRECTION + DRAWS_POINT)
#define STEP_WORDS (STEP_DRAWS * (1 + REAL_IS_DOUBLE))   /* rng.h's UNIFORM_WORDS: this header comes first */
#define STEP_TAKE (STEP_WORDS > 0 && (4 * RNG_BLOCKS) % STEP_WORDS == 0)
/* A refill holding a whole number of steps' words: then each step takes its words with one test.
 * Measured on AVX2 (2-word steps, 2 blocks: +0-7 %; 3-word next-event steps, 6 blocks: +10 %,
 * 3 blocks: +6 %); otherwise rng.h's 4 */
#ifndef RNG_BLOCKS
#if STEP_WORDS > 0 && STEP_WORDS % 3 == 0
#define RNG_BLOCKS 6
#elif STEP_WORDS == 2
#define RNG_BLOCKS 2
#endif
#endif

#endif
