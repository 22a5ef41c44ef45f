/* a two-lobe scattering function as a renderer's BSDF: a diffuse lobe of albedo KD about +z and
 * a Henyey–Greenstein lobe of weight KS (asymmetry G, about the mirror direction of an incident
 * one at cos θ_i = COS_I), eval = KD cos⁺/π + KS·HG. A lobe is picked with probability
 * proportional to its weight, the density is the mixture's and the weight eval/density, as a
 * one-sample MIS renderer computes them. Twin knobs: PICK_DIFFUSE (the lobe picked with this
 * probability, but density, pdf and weight by the lobes' weights), WEIGHT_OF_LOBE (weight
 * eval / the picked lobe's own density, the mixture forgotten). */
#define HAS_HG 1
#include "transport/phase.h"

static v3 mirror(void) { return V3((fv)(sqrt(1.0f - COS_I * COS_I)), (fv)(0.0f), (fv)(COS_I)); }
static fv p_diffuse(void) { return (fv)(KD) / (fv)(KD + KS); }

static fv pdf_diffuse(v3 w) { return fmax(0.0f, w.z) * INV_PI; }
static fv pdf_lobe(v3 w) { return phase_eval(dot3(w, mirror()), (fv)(G)); }

REAL eval(REAL3 x) {
  v3 w = of_real3(x);
  return (fv)(KD) * pdf_diffuse(w) + (fv)(KS) * pdf_lobe(w);
}

REAL pdf(REAL3 x) {
  v3 w = of_real3(x);
  return p_diffuse() * pdf_diffuse(w) + (1.0f - p_diffuse()) * pdf_lobe(w);
}

REAL3 sample(REAL2 u, REAL *density, REAL *weight) {
#ifdef PICK_DIFFUSE
  fv pick = PICK_DIFFUSE;
#else
  fv pick = p_diffuse();
#endif
  mv diffuse = u.x < pick;
  fv c, ph;
  v3 w = diffuse ? sample_cosine_hemisphere(splat3(0.0f, 0.0f, 1.0f), u.x / pick, u.y, &c)
                 : sample_phase(mirror(), (fv)(G), (u.x - pick) / (1.0f - pick), u.y, &ph);
  REAL3 x = to_real3(w);
  *density = pdf(x);
#ifdef WEIGHT_OF_LOBE
  *weight = eval(x) / (diffuse ? pdf_diffuse(w) : pdf_lobe(w));
#else
  *weight = eval(x) / *density;
#endif
  return x;
}
