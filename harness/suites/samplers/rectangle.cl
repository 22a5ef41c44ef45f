/* directions uniform in the solid angle of the rectangle with corner (SX, SY, SZ) and
 * orthogonal edges (EXX, EXY, EXZ), (EYX, EYY, EYZ), seen from the origin: spherical.h's
 * Ureña–Fajardo–King sampler. pdf 1/Ω where the ray meets the rectangle, grown by SLACK of
 * its distance so that a sample on an edge is not out by rounding. Twin knob: BY_AREA (uniform
 * by area on the rectangle, then normalised, with the solid-angle pdf). */
#include "transport/spherical.h"

#define SLACK 3e-7f

static sph_rect_t rect(void) {
  return spherical_rectangle(splat3(0.0f, 0.0f, 0.0f), splat3(SX, SY, SZ), splat3(EXX, EXY, EXZ), splat3(EYX, EYY, EYZ));
}

REAL3 sample(REAL2 u, REAL *density) {
  sph_rect_t r = rect();
  *density = 1.0f / r.S;
#ifdef BY_AREA
  v3 p = add3(splat3(SX, SY, SZ), add3(scale3(splat3(EXX, EXY, EXZ), u.x), scale3(splat3(EYX, EYY, EYZ), u.y)));
  return to_real3(normalize3(p));
#else
  return to_real3(sample_spherical_rectangle(&r, u.x, u.y));
#endif
}

REAL pdf(REAL3 x) {
  sph_rect_t r = rect();
  return in_spherical_rectangle(&r, of_real3(x), SLACK) ? 1.0f / r.S : 0.0f;
}
