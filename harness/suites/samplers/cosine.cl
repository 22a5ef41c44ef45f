/* cosine-weighted directions about the normal (NX, NY, NZ), default +z: the renderer's diffuse
 * lobe (bsdf.h) and emission (lights.h). Twin knobs: FAIL_ABOVE (samples with u1 above it fail,
 * which the pdf does not admit), NAIVE_FRAME (a frame from n × z, undefined at the pole),
 * HALF_TURN (φ over [0, π)), PDF_SCALE (density and pdf both times it: not normalised). */
#include "transport/sampling.h"

#ifndef NX
#define NX 0.0f
#define NY 0.0f
#define NZ 1.0f
#endif

#ifndef PDF_SCALE
#define PDF_SCALE 1
#endif

static v3 normal(void) { return normalize3(splat3(NX, NY, NZ)); }

REAL3 sample(REAL2 u, REAL *density) {
  v3 n = normal();
  fv c;
#if defined(NAIVE_FRAME)
  v3 t = normalize3(cross3(n, splat3(0.0f, 0.0f, 1.0f))), b = cross3(n, t);
  fv r = sqrt(u.x), phi = 2.0f * PI_F * u.y;
  c = sqrt(fmax(0.0f, 1.0f - u.x));
  v3 w = normalize3(add3(add3(scale3(t, r * cos(phi)), scale3(b, r * sin(phi))), scale3(n, c)));
#elif defined(HALF_TURN)
  v3 w = sample_cosine_hemisphere(n, u.x, 0.5f * u.y, &c);
#else
  v3 w = sample_cosine_hemisphere(n, u.x, u.y, &c);
#endif
  *density = c * (INV_PI * PDF_SCALE);
#ifdef FAIL_ABOVE
  if (u.x > FAIL_ABOVE) *density = 0.0f;
#endif
  return to_real3(w);
}

REAL pdf(REAL3 w) { return fmax(0.0f, dot3(of_real3(w), normal())) * (INV_PI * PDF_SCALE); }
