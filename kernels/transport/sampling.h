/* sampling.h: directions drawn from uniform numbers. */
#ifndef MCH_TRANSPORT_SAMPLING_H
#define MCH_TRANSPORT_SAMPLING_H

#include "lanes.h"

static inline v3 sample_cosine_hemisphere(v3 n, fv u1, fv u2, fv *cos_t) {
  fv r = sqrt(u1), phi = 2.0f * PI_F * u2;
  v3 t, b;
  frame(n, &t, &b);
  fv z = sqrt(fmax(0.0f, 1.0f - u1));
  *cos_t = z;
  return normalize3(add3(add3(scale3(t, r * mch_cos(phi)), scale3(b, r * mch_sin(phi))), scale3(n, z)));
}

#endif
