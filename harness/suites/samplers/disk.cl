/* the renderer's concentric map of the square onto the disk (lights.h: points on a disk
 * light), as a map of [0,1)² onto its inscribed disk: density 4/π there, 0 outside. pdf within
 * SLACK of the rim. Twin knob: POLAR (r = u1, φ = 2π u2: the radius's Jacobian left out). */
#include "transport/sampling.h"

#define SLACK 3e-7f

REAL2 sample(REAL2 u, REAL *density) {
  fv a, b;
#ifdef POLAR
  a = u.x * cos(2.0f * PI_F * u.y);
  b = u.x * sin(2.0f * PI_F * u.y);
#else
  concentric_disk(2.0f * u.x - 1.0f, 2.0f * u.y - 1.0f, &a, &b);
#endif
  *density = 4.0f * INV_PI;
  return (REAL2)(0.5f + 0.5f * a, 0.5f + 0.5f * b);
}

REAL pdf(REAL2 x) {
  REAL2 d = x - 0.5f;
  return dot(d, d) <= 0.25f + SLACK ? 4.0f * INV_PI : 0.0f;
}
