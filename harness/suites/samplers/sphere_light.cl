/* a sphere light of radius RADIUS centred at distance DISTANCE along (AX, AY, AZ), sampled as
 * the renderer's next-event estimation samples it (path.cl): uniform in the cone of its visible
 * cap, sphere_cap_cos, sample_cone. pdf: cone_pdf where the ray meets the sphere (within
 * rounding), so the cap's cosine is checked against the geometry. Twin knob: SINE_FOR_COSINE
 * (the cap's half-angle cosine taken as r/d, its sine). */
#include "transport/sampling.h"

#ifndef AX
#define AX 0.0f
#define AY 0.0f
#define AZ 1.0f
#endif
#define SLACK 4e-7f

static v3 axis(void) { return normalize3(splat3(AX, AY, AZ)); }

static fv cap(void) {
  fv r = RADIUS, d = DISTANCE;
#ifdef SINE_FOR_COSINE
  return r / d;
#else
  return sphere_cap_cos(r, d * d);
#endif
}

REAL3 sample(REAL2 u, REAL *density) {
  fv c = cap();
  *density = cone_pdf(c);
  return to_real3(sample_cone(axis(), c, u.x, u.y));
}

REAL pdf(REAL3 w) {
  /* |w·o|² ≥ |o|² - r², relative to |o|²: the ray from the origin along w meets the sphere */
  fv b = dot3(of_real3(w), axis()), rr = (fv)(RADIUS) / (fv)(DISTANCE);
  return b > 0.0f && b * b >= 1.0f - rr * rr - SLACK ? cone_pdf(cap()) : 0.0f;
}
