/* spherical.h: directions uniform in the solid angle of a triangle (Arvo 1995) or a
 * rectangle (Ureña, Fajardo and King 2013) seen from a point: density 1/Ω inside, 0 outside.
 * Lane-generic, as sampling.h. */
#ifndef MCH_TRANSPORT_SPHERICAL_H
#define MCH_TRANSPORT_SPHERICAL_H

#include "lanes.h"

static inline fv len3(v3 a) { return sqrt(dot3(a, a)); }

/* the part of b orthogonal to unit a, normalised */
static inline v3 orth3(v3 b, v3 a) { return normalize3(madd3(a, -dot3(b, a), b)); }

/* ---- spherical triangle of unit vertices A, B, C ---- */

/* its solid angle (Van Oosterom and Strackee 1983: no sum of angles less π to cancel) */
static inline fv spherical_triangle_area(v3 A, v3 B, v3 C) {
  fv det = fabs(dot3(A, cross3(B, C)));
  return 2.0f * atan2(det, 1.0f + dot3(A, B) + dot3(B, C) + dot3(C, A));
}

/* a direction uniform in its solid angle; *area = Ω. Arvo: u1 picks the sub-triangle A B C'
 * of area u1·Ω (C' on the arc AC), u2 the point on the arc B C' by the cosine to B */
static inline v3 sample_spherical_triangle(v3 A, v3 B, v3 C, fv u1, fv u2, fv *area) {
  fv det = fabs(dot3(A, cross3(B, C)));
  fv ab = dot3(A, B), bc = dot3(B, C), ca = dot3(C, A);
  /* the angle at A between the arcs AB and AC: (A×B)·(A×C) = B·C - (A·B)(A·C), |(A×B)×(A×C)| = |det| */
  fv alpha = atan2(det, bc - ab * ca);
  fv omega = 2.0f * atan2(det, 1.0f + ab + bc + ca);
  *area = omega;
  fv sa = mch_sin(alpha), cosa = mch_cos(alpha);
  /* Arvo's s, t = sin, cos(Â - α) for the sub-area Â = u1·Ω, and u = t - cos α, q's numerator
   * (v t - u s) cos α - v with t cos α - 1 = -(sin²(Â/2 - α) + sin²(Â/2)): written as products
   * of sines, since both differences cancel on thin triangles (Â, α ≪ 1) */
  fv h = 0.5f * u1 * omega, sh = mch_sin(h), sd = mch_sin(h - alpha);
  fv s = mch_sin(2.0f * h - alpha), t = mch_cos(2.0f * h - alpha);
  fv u = -2.0f * sh * sd, v = s + sa * ab;
  fv q = (-v * (sd * sd + sh * sh) - u * s * cosa) / ((v * s + u * t) * sa);     /* cos of the arc A C' */
  q = clamp(q, (fv)(-1.0f), (fv)(1.0f));
  v3 Cp = madd3(orth3(C, A), sqrt(fmax((fv)(0.0f), 1.0f - q * q)), scale3(A, q));
  fv z = 1.0f - u2 * (1.0f - dot3(Cp, B));
  return normalize3(madd3(orth3(Cp, B), sqrt(fmax((fv)(0.0f), 1.0f - z * z)), scale3(B, z)));
}

/* where w is inside the triangle's cone: on the inner side of its three great circles, or
 * within slack of one (relative to the circle's unit normal: a direction on an edge is not
 * outside by rounding) */
static inline mv in_spherical_triangle(v3 A, v3 B, v3 C, v3 w, fv slack) {
  mv flip = dot3(A, cross3(B, C)) < 0.0f;
  fv o = select((fv)(1.0f), (fv)(-1.0f), flip);
  v3 ab = cross3(A, B), bc = cross3(B, C), ca = cross3(C, A);
  return (o * dot3(w, ab) >= -slack * len3(ab)) & (o * dot3(w, bc) >= -slack * len3(bc)) &
         (o * dot3(w, ca) >= -slack * len3(ca));
}

/* ---- spherical rectangle: corner s, orthogonal edges ex, ey, seen from o ---- */
typedef struct {
  v3 o, x, y, z;              /* the rectangle's frame, z away from it (so z0 < 0) */
  fv x0, y0, x1, y1, z0;      /* its extent in that frame, from o */
  fv b0, b1, k, S;            /* Ureña et al.'s constants; S the solid angle */
} sph_rect_t;

static inline sph_rect_t spherical_rectangle(v3 o, v3 s, v3 ex, v3 ey) {
  sph_rect_t r;
  fv exl = len3(ex), eyl = len3(ey);
  r.o = o;
  r.x = scale3(ex, 1.0f / exl);
  r.y = scale3(ey, 1.0f / eyl);
  r.z = cross3(r.x, r.y);
  v3 d = sub3(s, o);
  r.z0 = dot3(d, r.z);
  mv flip = r.z0 > 0.0f;
  r.z = sel3(r.z, neg3(r.z), flip);
  r.z0 = select(r.z0, -r.z0, flip);
  r.x0 = dot3(d, r.x);
  r.y0 = dot3(d, r.y);
  r.x1 = r.x0 + exl;
  r.y1 = r.y0 + eyl;
  /* the normals of the four planes through o and an edge, in the local frame */
  v3 n0 = normalize3(V3((fv)(0.0f), r.z0, -r.y0)), n1 = normalize3(V3(-r.z0, (fv)(0.0f), r.x1));
  v3 n2 = normalize3(V3((fv)(0.0f), -r.z0, r.y1)), n3 = normalize3(V3(r.z0, (fv)(0.0f), -r.x0));
  fv g0 = acos(clamp(-dot3(n0, n1), (fv)(-1.0f), (fv)(1.0f))), g1 = acos(clamp(-dot3(n1, n2), (fv)(-1.0f), (fv)(1.0f)));
  fv g2 = acos(clamp(-dot3(n2, n3), (fv)(-1.0f), (fv)(1.0f))), g3 = acos(clamp(-dot3(n3, n0), (fv)(-1.0f), (fv)(1.0f)));
  r.b0 = n0.z;
  r.b1 = n2.z;
  r.k = 2.0f * PI_F - g2 - g3;
  r.S = g0 + g1 - r.k;
  return r;
}

/* a direction uniform in the rectangle's solid angle r.S: u1 picks the x of the point by the
 * solid angle left of it, u2 its y by the cosine along that column */
static inline v3 sample_spherical_rectangle(const sph_rect_t *r, fv u1, fv u2) {
  fv au = u1 * r->S + r->k;
  fv fu = (mch_cos(au) * r->b0 - r->b1) / mch_sin(au);
  mv up = fu > 0.0f;
  fv cu = clamp(select((fv)(-1.0f), (fv)(1.0f), up) * rsqrt(fu * fu + r->b0 * r->b0), (fv)(-1.0f), (fv)(1.0f));
  fv xu = clamp(-(cu * r->z0) * rsqrt(fmax(1.0f - cu * cu, (fv)(1e-30f))), r->x0, r->x1);
  fv d2 = xu * xu + r->z0 * r->z0, d = sqrt(d2);
  fv h0 = r->y0 * rsqrt(d2 + r->y0 * r->y0), h1 = r->y1 * rsqrt(d2 + r->y1 * r->y1);
  fv hv = h0 + u2 * (h1 - h0), hv2 = hv * hv;
  mv upper = hv > 0.0f, inner = hv2 < 1.0f - 1e-6f;
  fv yv = select(select(r->y0, r->y1, upper), hv * d * rsqrt(1.0f - hv2), inner);
  return normalize3(madd3(r->z, r->z0, madd3(r->y, yv, scale3(r->x, xu))));
}

/* where the ray from r->o along w meets the rectangle, grown by slack times the distance */
static inline mv in_spherical_rectangle(const sph_rect_t *r, v3 w, fv slack) {
  fv wz = dot3(w, r->z), t = r->z0 / wz, e = slack * t;
  fv px = t * dot3(w, r->x), py = t * dot3(w, r->y);
  return (wz < 0.0f) & (px >= r->x0 - e) & (px <= r->x1 + e) & (py >= r->y0 - e) & (py <= r->y1 + e);
}

#endif
