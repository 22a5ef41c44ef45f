/* Henyey–Greenstein about the propagation direction (AX, AY, AZ), asymmetry G (Mitsuba's sign,
 * g > 0 forward): the renderer's phase_eval and sample_phase (phase.h), with their density.
 * Twin knobs: NO_ZERO_CASE (the closed-form inversion at every g, g = 0 included: 0/0),
 * FLIPPED_SIGN (samples drawn with -g, the other renderers' sign, the pdf with g). */
#define HAS_HG 1
#include "transport/phase.h"

#ifndef AX
#define AX 0.0f
#define AY 0.0f
#define AZ 1.0f
#endif

static v3 axis(void) { return normalize3(splat3(AX, AY, AZ)); }

REAL3 sample(REAL2 u, REAL *density) {
  fv g = G;
#if defined(NO_ZERO_CASE)
  fv sq = (1.0f - g * g) / (1.0f - g + 2.0f * g * u.x);
  fv ct = (1.0f + g * g - sq * sq) / (2.0f * g);
  *density = phase_eval(ct, g);
  return to_real3(polar_about(axis(), ct, sqrt(fmax(0.0f, 1.0f - ct * ct)), 2.0f * PI_F * u.y));
#elif defined(FLIPPED_SIGN)
  return to_real3(sample_phase(axis(), -g, u.x, u.y, density));
#else
  return to_real3(sample_phase(axis(), g, u.x, u.y, density));
#endif
}

REAL pdf(REAL3 w) { return phase_eval(dot3(of_real3(w), axis()), (fv)(G)); }
