/* directions uniform in the solid angle of the triangle (AX..AZ, BX..BZ, CX..CZ) seen from
 * the origin: spherical.h's Arvo sampler. pdf 1/Ω inside, where "inside" allows SLACK (a few
 * rounding errors, relative to each edge's great circle) so that a sample on an edge is not out
 * by rounding. Twin knob: BY_AREA (uniform by area on the planar triangle, then normalised: the
 * Jacobian to solid angle left out). */
#include "transport/spherical.h"

#define SLACK 3e-7f

static void vertices(v3 *A, v3 *B, v3 *C) {
  *A = normalize3(splat3(AX, AY, AZ));
  *B = normalize3(splat3(BX, BY, BZ));
  *C = normalize3(splat3(CX, CY, CZ));
}

REAL3 sample(REAL2 u, REAL *density) {
  v3 A, B, C;
  vertices(&A, &B, &C);
  fv area;
#ifdef BY_AREA
  area = spherical_triangle_area(A, B, C);
  fv s = sqrt(u.x);
  v3 p = add3(scale3(splat3(AX, AY, AZ), 1.0f - s),
              add3(scale3(splat3(BX, BY, BZ), s * (1.0f - u.y)), scale3(splat3(CX, CY, CZ), s * u.y)));
  v3 w = normalize3(p);
#else
  v3 w = sample_spherical_triangle(A, B, C, u.x, u.y, &area);
#endif
  *density = 1.0f / area;
  return to_real3(w);
}

REAL pdf(REAL3 x) {
  v3 A, B, C;
  vertices(&A, &B, &C);
  return in_spherical_triangle(A, B, C, of_real3(x), SLACK) ? 1.0f / spherical_triangle_area(A, B, C) : 0.0f;
}
