/* lights.h: picking a light, points on it, their pdfs, and where light paths start. */
#ifndef MCH_TRANSPORT_LIGHTS_H
#define MCH_TRANSPORT_LIGHTS_H

#include "lanes.h"
#include "scene.h"
#include "intersect.h"
#include "sampling.h"

#if HAS_SPHERE_LIGHT
/* sphere lights are sampled by the solid angle of their visible cap from outside: the cap's
 * cosine, or -2 where p is inside or on the sphere (sampled by area) */
static inline fv sphere_cone_cos(intv li, v3 p SCENE_PARAM) {
  v3 c;
  fv r;
  GATHER3(c, li, PRIM, W_O);
  GATHER(r, li, PRIM(j, W_RADIUS));
  v3 w = sub3(c, p);
  fv d2 = dot3(w, w);
  return select((fv)(-2.0f), sphere_cap_cos(r, d2), d2 > r * r * (1.0f + 1e-4f));
}
#endif

/* the solid-angle pdf with which next-event estimation at p picks the point y on light
 * primitive li (times the light selection probability), for MIS on BSDF-sampled hits */
static inline fv light_pdf(intv li, v3 p, v3 y, v3 ny SCENE_PARAM) {
  v3 w = sub3(y, p);
  fv d2 = dot3(w, w);
  fv cl = fabs(dot3(ny, w)) * rsqrt(d2);
  fv inv_area;
  GATHER(inv_area, li, PRIM(j, W_INV_AREA));
  fv pdf = inv_area * d2 / cl;
#if HAS_SPHERE_LIGHT
  fv c = sphere_cone_cos(li, p SCENE_ARG);
  fv kind;
  GATHER(kind, li, PRIM(j, W_KIND));
  pdf = select(pdf, cone_pdf(c), (kind == (fv)(K_SPHERE)) & (c > -1.5f));
#endif
  return pdf / (float)N_LIGHTS_;
}

/* a point y on light primitive li (of kind `kind`) uniform by area: the square, disk
 * (concentric map) or triangle of a planar primitive, or the whole sphere */
static inline v3 sample_light_area(intv li, fv kind, fv u1, fv u2 SCENE_PARAM) {
  fv a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
#if HAS_DISK
  mv disk = kind == (fv)(K_DISK);
  if (ANY(disk)) {
    fv x, y;
    concentric_disk(a, b, &x, &y);
    a = select(a, x, disk);
    b = select(b, y, disk);
  }
#endif
#if HAS_TRIANGLE
  mv tri = kind == (fv)(K_TRIANGLE);
  fv s = sqrt(u1);
  a = select(a, 1.0f - s, tri);
  b = select(b, u2 * s, tri);
#endif
  v3 o, e1, e2;
  GATHER3(o, li, PRIM, W_O);
  GATHER3(e1, li, PRIM, W_E1);
  GATHER3(e2, li, PRIM, W_E2);
  v3 y = madd3(e2, b, madd3(e1, a, o));
#if HAS_SPHERE_LIGHT
  mv sph = kind == (fv)(K_SPHERE);
  if (ANY(sph)) {
    fv r;
    GATHER(r, li, PRIM(j, W_RADIUS));
    y = sel3(y, madd3(sample_uniform_sphere(u1, u2), r, o), sph);
  }
#endif
  return y;
}

/* light l of the scene's lights, picked uniformly by us in [0, 1); its primitive (-1: a point light) */
static inline intv pick_light(fv us, intv *l SCENE_PARAM) {
  *l = min(CONVERT(intv, us * (float)N_LIGHTS_), (intv)(N_LIGHTS_ - 1));
  fv lif;
  GATHER(lif, *l, LIGHT(j, LW_PRIM));
  return CONVERT(intv, lif);
}

/* where a light path starts: a light picked uniformly (by u0), a point on it uniform by area
 * (u1, u2) and a direction leaving it (u3, u4), cosine-distributed about its emitting normal,
 * or uniform over the sphere for a point light (whose ny is 0 and cos_w 1). Le is the
 * radiance, or a point light's intensity. */
typedef struct { intv l, li; v3 y, ny, Le, w; fv inv_area, cos_w, pdf_w; mv point; } emission_t;

static inline emission_t sample_emission(fv u0, fv u1, fv u2, fv u3, fv u4 SCENE_PARAM) {
  emission_t e;
  e.li = pick_light(u0, &e.l SCENE_ARG);
  fv kind;
  GATHER(kind, e.li, PRIM(j, W_KIND));
  GATHER(e.inv_area, e.li, PRIM(j, W_INV_AREA));
  GATHER3(e.Le, e.li, PRIM, W_LE);
  e.y = sample_light_area(e.li, kind, u1, u2 SCENE_ARG);
  e.ny = normal_at(e.li, e.y SCENE_ARG);
  e.w = sample_cosine_hemisphere(e.ny, u3, u4, &e.cos_w);
  e.pdf_w = e.cos_w * INV_PI;
  e.point = (mv)(0);
#if HAS_POINT_LIGHT
  e.point = e.li < 0;
  if (ANY(e.point)) {
    v3 pos, I;
    GATHER3(pos, e.l, LIGHT, LW_POSITION);
    GATHER3(I, e.l, LIGHT, LW_INTENSITY);
    e.y = sel3(e.y, pos, e.point);
    e.ny = sel3(e.ny, splat3(0.0f, 0.0f, 0.0f), e.point);
    e.w = sel3(e.w, sample_uniform_sphere(u3, u4), e.point);
    e.Le = sel3(e.Le, I, e.point);
    e.cos_w = select(e.cos_w, (fv)(1.0f), e.point);
    e.pdf_w = select(e.pdf_w, (fv)(0.25f * INV_PI), e.point);
  }
#endif
  return e;
}

#endif
