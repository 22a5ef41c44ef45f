/* uniform directions over the sphere: the renderer's (lights.h: points on a sphere light, a
 * point light's emission). Twin knob: HEMISPHERE_PDF claims the hemisphere's 1/(2π). */
#include "transport/sampling.h"

#ifdef HEMISPHERE_PDF
#define DENSITY (0.5f * INV_PI)
#else
#define DENSITY (0.25f * INV_PI)
#endif

REAL3 sample(REAL2 u, REAL *density) {
  *density = DENSITY;
  return to_real3(sample_uniform_sphere(u.x, u.y));
}

REAL pdf(REAL3 w) { return DENSITY; }
