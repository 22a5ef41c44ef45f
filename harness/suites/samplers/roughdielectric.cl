/* microfacet.h's rough dielectric (Mitsuba 3's roughdielectric) of relative index ETA (inside
 * over outside) lit from θ_i = THETA_I degrees (above 90: from inside), GGX (GGX = 1) or
 * Beckmann, roughness ALPHA; RADIANCE = 1 for radiance transport (refraction carries
 * (η_wi/η_wo)²), 0 for importance. eval = f·|cos θ_o| over both hemispheres, pdf, and sample with
 * its weight. The family draws two uniforms: the lobe's third is a hash of both (48 bits mixed,
 * independent of the pair for all χ² can see). */
#include "transport/microfacet.h"

#ifndef RADIANCE
#define RADIANCE 1
#endif

static microfacet_t dist(void) {
  microfacet_t d;
  d.alpha_u = (fv)(ALPHA);
  d.alpha_v = (fv)(ALPHA);
  d.ggx = (mv)(GGX);
  return d;
}

static v3 incident(void) {
  fv t = (fv)(THETA_I) * (PI_F / 180.0f);
  return V3(sin(t), (fv)(0.0f), cos(t));
}

/* a third uniform in (0, 1) from the two: a 32-bit finaliser (Wellons' lowbias32) of both words */
static REAL hash_uniform(REAL2 u) {
  uint h = as_uint((float)u.x) * 0x9E3779B9u ^ as_uint((float)u.y);
  h ^= h >> 16; h *= 0x7feb352du; h ^= h >> 15; h *= 0x846ca68bu; h ^= h >> 16;
  return ((h >> 8) | 1u) * 0x1p-24f;
}

REAL eval(REAL3 x) { return roughdielectric_eval(dist(), (fv)(ETA), incident(), of_real3(x), RADIANCE); }

REAL pdf(REAL3 x) { return roughdielectric_pdf(dist(), (fv)(ETA), incident(), of_real3(x)); }

REAL3 sample(REAL2 u, REAL *density, REAL *weight) {
  v3 wo;
  fv p, eta_ti;
  mv reflect;
  *weight = roughdielectric_sample(dist(), (fv)(ETA), incident(), hash_uniform(u), u.x, u.y, RADIANCE, &wo, &p,
                                   &reflect, &eta_ti);
  *density = p;
  return to_real3(wo);
}
