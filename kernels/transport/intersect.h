/* intersect.h: rays against the scene's primitives, shadow rays, and normals. */
#ifndef MCH_TRANSPORT_INTERSECT_H
#define MCH_TRANSPORT_INTERSECT_H

#include "lanes.h"
#include "scene.h"

#define SHADOW_EPS 1e-5f      /* a shadow ray ignores occluders in the last 1e-5 of its length */

/* ---- intersection: every lane against one primitive at a time ---- */

static inline fv planar_t(int i, v3 o, v3 d SCENE_PARAM) {
  float nx = PRIM(i, W_N), ny = PRIM(i, W_N + 1), nz = PRIM(i, W_N + 2);
  fv wx = PRIM(i, W_O) - o.x, wy = PRIM(i, W_O + 1) - o.y, wz = PRIM(i, W_O + 2) - o.z;
  fv t = (wx * nx + wy * ny + wz * nz) / (d.x * nx + d.y * ny + d.z * nz);
  fv qx = t * d.x - wx, qy = t * d.y - wy, qz = t * d.z - wz;     /* hit point - patch origin */
  fv u = qx * PRIM(i, W_A1) + qy * PRIM(i, W_A1 + 1) + qz * PRIM(i, W_A1 + 2);
  fv v = qx * PRIM(i, W_A2) + qy * PRIM(i, W_A2 + 1) + qz * PRIM(i, W_A2 + 2);
  int kind = (int)PRIM(i, W_KIND);
  mv in = (mv)(0);
#if HAS_RECTANGLE
  if (kind == K_RECTANGLE) in = (fabs(u) <= 1.0f) & (fabs(v) <= 1.0f);
#endif
#if HAS_DISK
  if (kind == K_DISK) in = u * u + v * v <= 1.0f;
#endif
#if HAS_TRIANGLE
  if (kind == K_TRIANGLE) in = (u >= 0.0f) & (v >= 0.0f) & (u + v <= 1.0f);
#endif
  return select((fv)(INFINITY), t, in & (t > 0.0f));
}

#if HAS_SPHERE
/* from outside or inside; from a point of the sphere itself (self), the chord */
static inline fv sphere_t(int i, v3 o, v3 d, mv self SCENE_PARAM) {
  v3 oc = sub3(o, splat3(PRIM(i, W_O), PRIM(i, W_O + 1), PRIM(i, W_O + 2)));
  float r = PRIM(i, W_RADIUS);
  fv b = dot3(oc, d), c = dot3(oc, oc) - r * r;
  fv disc = b * b - c;
  fv s = sqrt(fmax(disc, 0.0f));
  fv t = select(-b + s, -b - s, -b - s > 0.0f);
  t = select((fv)(INFINITY), t, (disc > 0.0f) & (t > 0.0f));
  fv chord = -2.0f * b;
  return select(t, select((fv)(INFINITY), chord, chord > 0.0f), self);
}
#endif

/* the nearest hit in (0, INFINITY) of rays leaving primitive `self` (-1: the camera), among
 * every primitive or (null_only) the null boundaries alone; planes cannot hit themselves, so
 * rays leave from the surface point itself, with no offset */
static inline fv nearest(v3 o, v3 d, intv self, intv *prim, int null_only SCENE_PARAM) {
  fv best = (fv)(INFINITY);
  intv which = (intv)(-1);
  for (int i = 0; i < N_PLANAR_; ++i) {
#if HAS_NULL
    if (null_only && PRIM(i, W_BSDF) != (float)B_NULL) continue;
#endif
    fv t = planar_t(i, o, d SCENE_ARG);
    mv closer = (t < best) & (self != i);
    best = select(best, t, closer);
    which = select(which, (intv)(i), closer);
  }
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i) {
#if HAS_NULL
    if (null_only && PRIM(i, W_BSDF) != (float)B_NULL) continue;
#endif
    fv t = sphere_t(i, o, d, self == i SCENE_ARG);
    mv closer = t < best;
    best = select(best, t, closer);
    which = select(which, (intv)(i), closer);
  }
#endif
  *prim = which;
  return best;
}

static inline fv intersect(v3 o, v3 d, intv self, intv *prim SCENE_PARAM) {
  return nearest(o, d, self, prim, 0 SCENE_ARG);
}

/* lanes where anything but the light primitive, `self` and null boundaries lies between o
 * and o + dist·d */
static inline mv occluded(v3 o, v3 d, fv dist, intv light, intv self, mv active SCENE_PARAM) {
  fv tmax = dist * (1.0f - SHADOW_EPS);
  mv hit = (mv)(0);
  for (int i = 0; i < N_PLANAR_; ++i) {
#if HAS_NULL
    if (PRIM(i, W_BSDF) == (float)B_NULL) continue;
#endif
    hit |= (planar_t(i, o, d SCENE_ARG) < tmax) & (light != i) & (self != i);
    if (!ANY(active & ~hit)) return hit;
  }
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i) {
#if HAS_NULL
    if (PRIM(i, W_BSDF) == (float)B_NULL) continue;
#endif
    hit |= (sphere_t(i, o, d, self == i SCENE_ARG) < tmax) & (light != i);
  }
#endif
  return hit;
}

/* the oriented normal at p of each lane's primitive: the side that reflects and emits */
static inline v3 normal_at(intv prim, v3 p SCENE_PARAM) {
  v3 n;
  GATHER3(n, prim, PRIM, W_N);
#if HAS_SPHERE
  fv sign, kind;
  v3 c;
  GATHER(kind, prim, PRIM(j, W_KIND));
  mv sph = kind == (fv)(K_SPHERE);
  if (ANY(sph)) {
    GATHER(sign, prim, PRIM(j, W_SIGN));
    GATHER3(c, prim, PRIM, W_O);
    n = sel3(n, scale3(normalize3(sub3(p, c)), sign), sph);
  }
#endif
  return n;
}

#endif
