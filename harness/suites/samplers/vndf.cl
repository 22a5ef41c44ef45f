/* visible normals of a GGX (GGX = 1) or Beckmann (GGX = 0) distribution of roughness ALPHA
 * (or ALPHA_U along x, ALPHA_V along y) seen from θ_i = THETA_I degrees at azimuth PHI_I
 * degrees: microfacet.h's sample_visible_normal, a normal m with density D_wi(m) =
 * G1(wi, m) max(0, wi·m) D(m) / cos θ_i per steradian of m, and visible_normal_pdf.
 * Twin knob: NO_G1 (the pdf, and so the density the sample carries, without G1: it integrates
 * to 1/G1(wi) > 1). */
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

REAL pdf(REAL3 x) {
  v3 m = of_real3(x), wi = incident();
#ifdef NO_G1
  return microfacet_D(dist(), m) * fmax(0.0f, dot3(wi, m)) / wi.z;
#else
  return visible_normal_pdf(dist(), wi, m);
#endif
}

REAL3 sample(REAL2 u, REAL *density) {
  fv p;
  v3 m = sample_visible_normal(dist(), incident(), u.x, u.y, &p);
  REAL3 x = to_real3(m);
#ifdef NO_G1
  p = pdf(x);
#endif
  *density = p;
  return x;
}
