/* Float maths for the case's expressions (the generated case.h): gcc vectorises them with
 * glibc's vector maths (libmvec, 16-lane AVX-512 variants) where it links (cref.py builds
 * with -lmvec), scalar libm with -DNO_MVEC. */
#ifndef CREF_MATHS_H
#define CREF_MATHS_H
/* ---- the case's expressions: float maths, vector versions from libmvec */
typedef float REAL;
typedef float REALV;
#ifndef NO_MVEC
#pragma omp declare simd notinbranch
float sinf(float);
#pragma omp declare simd notinbranch
float cosf(float);
#pragma omp declare simd notinbranch
float tanf(float);
#pragma omp declare simd notinbranch
float expf(float);
#pragma omp declare simd notinbranch
float logf(float);
#pragma omp declare simd notinbranch
float powf(float, float);
#endif
/* fmin/fmax as C defines them (a NaN argument loses), in a form that vectorises: gcc does
 * not vectorise fminf/fmaxf without -ffinite-math-only */
static inline float mch_fminf(float a, float b) { return (a < b || b != b) ? a : b; }
static inline float mch_fmaxf(float a, float b) { return (a > b || b != b) ? a : b; }
#define sin sinf
#define cos cosf
#define tan tanf
#define exp expf
#define log logf
#define pow powf
#define sqrt sqrtf
#define fabs fabsf
#define fmin mch_fminf
#define fmax mch_fmaxf

#endif
