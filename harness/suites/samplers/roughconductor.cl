/* microfacet.h's rough conductor (Mitsuba 3's roughconductor) lit from θ_i = THETA_I degrees
 * at azimuth PHI_I: GGX (GGX = 1) or Beckmann, roughness ALPHA (or ALPHA_U, ALPHA_V), one
 * channel of index ETA + i K. eval = f·cos θ_o, pdf and sample (visible normals) with the
 * sampler's own weight F·G1(wo). */
#include "transport/microfacet.h"

#ifndef ALPHA_U
#define ALPHA_U ALPHA
#define ALPHA_V ALPHA
#endif
#ifndef PHI_I
#define PHI_I 0
#endif

static microfacet_t dist(void) {
  microfacet_t d;
  d.alpha_u = (fv)(ALPHA_U);
  d.alpha_v = (fv)(ALPHA_V);
  d.ggx = (mv)(GGX);
  return d;
}

static v3 incident(void) {
  fv t = (fv)(THETA_I) * (PI_F / 180.0f), p = (fv)(PHI_I) * (PI_F / 180.0f);
  return V3(sin(t) * cos(p), sin(t) * sin(p), cos(t));
}

REAL eval(REAL3 x) { return roughconductor_eval(dist(), splat3(ETA, ETA, ETA), splat3(K, K, K), incident(), of_real3(x)).x; }

REAL pdf(REAL3 x) { return roughconductor_pdf(dist(), incident(), of_real3(x)); }

REAL3 sample(REAL2 u, REAL *density, REAL *weight) {
  v3 wo;
  fv p;
  v3 w = roughconductor_sample(dist(), splat3(ETA, ETA, ETA), splat3(K, K, K), incident(), u.x, u.y, &wo, &p);
  *density = p;
  *weight = w.x;
  return to_real3(wo);
}
