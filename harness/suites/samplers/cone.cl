/* directions uniform in the cone of half-angle HALF_ANGLE (radians) about (AX, AY, AZ): the
 * renderer's sample_cone, with which next-event estimation samples a sphere light (path.cl).
 * pdf: inside where cos θ ≥ cos(HALF_ANGLE) - SLACK (a few rounding errors of a unit vector's
 * dot product, so that a sample on the rim is not outside by rounding). Twin knob:
 * UNIFORM_THETA (θ uniform in [0, HALF_ANGLE], the cos θ Jacobian left out). */
#include "transport/sampling.h"

#ifndef AX
#define AX 0.0f
#define AY 0.0f
#define AZ 1.0f
#endif
#define SLACK 2.4e-7f

static v3 axis(void) { return normalize3(splat3(AX, AY, AZ)); }

REAL3 sample(REAL2 u, REAL *density) {
  fv c = cos((fv)(HALF_ANGLE));
  *density = cone_pdf(c);
#ifdef UNIFORM_THETA
  fv th = u.x * (fv)(HALF_ANGLE);
  return to_real3(polar_about(axis(), cos(th), sin(th), 2.0f * PI_F * u.y));
#else
  return to_real3(sample_cone(axis(), c, u.x, u.y));
#endif
}

REAL pdf(REAL3 w) {
  fv c = cos((fv)(HALF_ANGLE));
  return dot3(of_real3(w), axis()) >= c - SLACK ? cone_pdf(c) : 0.0f;
}
