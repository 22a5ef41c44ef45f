/* phase.h: the phase function of media.h's media, on its own so that the samplers suite
 * (harness/suites/samplers/hg.cl) tests the renderer's Henyey–Greenstein. HAS_HG = 0: isotropic. */
#ifndef MCH_TRANSPORT_PHASE_H
#define MCH_TRANSPORT_PHASE_H

#include "lanes.h"
#include "sampling.h"

/* below this |g| the closed-form inversion cancels (its cos θ lies on a grid of step about
 * 1e-7/|g|): the same inversion as a rational function of 2u - 1, which has no division by g */
#define HG_SMALL_G 0.1f
#define HG_PEAKED_G 0.7f

/* the phase function at cos θ between the incoming and the outgoing direction, which is also
 * the pdf of sample_phase: Henyey–Greenstein with Mitsuba's sign (g > 0 forward), 1/(4π) at g = 0 */
static inline fv phase_eval(fv cos_t, fv g) {
#if HAS_HG
  fv den = 1.0f + g * g - 2.0f * g * cos_t;
  /* at a strong peak that sum cancels (in float HG then integrates to 1 - 9e-5 at |g| = 0.99):
   * (1 - |g|)² + 2|g|(1 ∓ cos θ) there, 1 ∓ cos θ exact near the peak (8e-7). Below
   * HG_PEAKED_G the sum loses little (1e-6), and keeps the renders' bits */
  mv forward = g > 0.0f, strong = fabs(g) >= HG_PEAKED_G;
  fv a = fabs(g), sc = select(-cos_t, cos_t, forward);
  den = select(den, (1.0f - a) * (1.0f - a) + 2.0f * a * (1.0f - sc), strong);
  return (1.0f - g * g) * (0.25f * INV_PI) / (den * sqrt(den));
#else
  return (fv)(0.25f * INV_PI);
#endif
}

/* a direction around d drawn exactly from the phase function (HG by inverting its cdf in cos θ) */
static inline v3 sample_phase(v3 d, fv g, fv u1, fv u2, fv *pdf) {
  fv ct = 1.0f - 2.0f * u1;
#if HAS_HG
  fv sq = (1.0f - g * g) / (1.0f - g + 2.0f * g * u1);
  fv closed = clamp((1.0f + g * g - sq * sq) / (2.0f * g), (fv)(-1.0f), (fv)(1.0f));
  fv s = 2.0f * u1 - 1.0f, q = 1.0f + g * s;
  fv small = clamp((2.0f * s + g * (3.0f - g * g + 2.0f * g * s + (1.0f + g * g) * s * s)) / (2.0f * q * q), (fv)(-1.0f), (fv)(1.0f));
  mv big = fabs(g) >= HG_SMALL_G, nonzero = g != 0.0f;
  ct = select(ct, select(small, closed, big), nonzero);
#endif
  fv st = sqrt(fmax((fv)(0.0f), 1.0f - ct * ct)), phi = 2.0f * PI_F * u2;
  *pdf = phase_eval(ct, g);
  return polar_about(d, ct, st, phi);
}

#endif
