/* sampling.h: directions (and disk points) drawn from uniform numbers, with their densities.
 * The renderer's kernels and the samplers suite (harness/suites/samplers/) call the same
 * functions, so what the renderer samples with is what the χ² tests. Lane-generic: correct at
 * LANES = 1, where comparisons give 1, and in double (literals cast to fv, masks held in mv). */
#ifndef MCH_TRANSPORT_SAMPLING_H
#define MCH_TRANSPORT_SAMPLING_H

#include "lanes.h"

/* the unit direction at polar cosine ct (sine st) and azimuth phi about unit n */
static inline v3 polar_about(v3 n, fv ct, fv st, fv phi) {
  v3 t, b;
  frame(n, &t, &b);
  return normalize3(add3(add3(scale3(t, st * mch_cos(phi)), scale3(b, st * mch_sin(phi))), scale3(n, ct)));
}

/* uniform over the sphere (z = cos θ uniform in [-1, 1]): density 1/(4π) */
static inline v3 sample_uniform_sphere(fv u1, fv u2) {
  fv z = 1.0f - 2.0f * u1, st = sqrt(fmax((fv)(0.0f), 1.0f - z * z)), phi = 2.0f * PI_F * u2;
  return V3(st * mch_cos(phi), st * mch_sin(phi), z);
}

/* cosine-distributed about n: density cos θ / π, *cos_t = cos θ */
static inline v3 sample_cosine_hemisphere(v3 n, fv u1, fv u2, fv *cos_t) {
  fv r = sqrt(u1), phi = 2.0f * PI_F * u2;
  fv z = sqrt(fmax((fv)(0.0f), 1.0f - u1));
  *cos_t = z;
  return polar_about(n, z, r, phi);
}

/* uniform directions in the cone about unit axis of half-angle cosine c: density cone_pdf(c)
 * inside (cos θ ≥ c), 0 outside */
static inline fv cone_pdf(fv c) { return 1.0f / (2.0f * PI_F * (1.0f - c)); }

static inline v3 sample_cone(v3 axis, fv c, fv u1, fv u2) {
  fv ct = 1.0f - u1 * (1.0f - c), sn = sqrt(fmax((fv)(0.0f), 1.0f - ct * ct));
  return polar_about(axis, ct, sn, 2.0f * PI_F * u2);
}

/* the half-angle cosine of the cone a sphere of radius r subtends from distance² d2 > r² */
static inline fv sphere_cap_cos(fv r, fv d2) { return sqrt(fmax((fv)(0.0f), 1.0f - r * r / d2)); }

/* Shirley and Chiu's concentric map of (a, b) ∈ [-1, 1]² onto the unit disk, area-preserving
 * up to the factor π/4: density 1/π on the disk for uniform (a, b) */
static inline void concentric_disk(fv a, fv b, fv *x, fv *y) {
  mv wide = fabs(a) > fabs(b);
  fv r = select(b, a, wide);
  fv phi = select(PI_F / 2.0f - (PI_F / 4.0f) * (a / b), (PI_F / 4.0f) * (b / a), wide);
  mv centre = (a == 0.0f) & (b == 0.0f);
  r = select(r, (fv)(0.0f), centre);
  phi = select(phi, (fv)(0.0f), centre);
  *x = r * mch_cos(phi);
  *y = r * mch_sin(phi);
}

#endif
