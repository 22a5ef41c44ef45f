/* lights.h: picking a light, points on it, their pdfs, and where light paths start. */
#ifndef MCH_TRANSPORT_LIGHTS_H
#define MCH_TRANSPORT_LIGHTS_H

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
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

/* the area density with which a light's sample lands on primitive li: 1/area, or on a mesh
 * triangle its mesh's pick of it over its area */
static inline fv area_pdf(intv li SCENE_PARAM) {
  fv p;
  GATHER(p, li, PRIM(j, W_INV_AREA));
#if HAS_MESH_LIGHT
  mv tri = li >= TRI_BASE_;
  if (ANY(tri)) {
    fv q;
    GATHER(q, li, TRI(j, TR_PDF));
    p = select(p, q, tri);
  }
#endif
  return p;
}

/* the solid-angle pdf with which next-event estimation at p picks the point y on light
 * primitive li (times the light selection probability), for MIS on BSDF-sampled hits */
static inline fv light_pdf(intv li, v3 p, v3 y, v3 ny SCENE_PARAM) {
  v3 w = sub3(y, p);
  fv d2 = dot3(w, w);
  fv cl = fabs(dot3(ny, w)) * rsqrt(d2);
  fv pdf = area_pdf(li SCENE_ARG) * d2 / cl;
#if DEFECT == TDEFECT_MIS_AREA_MEASURE
  pdf = area_pdf(li SCENE_ARG);
#endif
#if HAS_SPHERE_LIGHT
  fv c = sphere_cone_cos(li, p SCENE_ARG);
  fv kind;
  GATHER(kind, li, PRIM(j, W_KIND));
  pdf = select(pdf, cone_pdf(c), (kind == (fv)(K_SPHERE)) & (c > -1.5f));
#endif
  return pdf / (float)N_LIGHTS_;
}

#if HAS_MESH_LIGHT
/* per lane `on`: the triangle (its id) that mesh record rec's CDF puts u in, by bisection: the
 * triangles' areas decide, so the mesh is sampled by area */
static inline intv pick_triangle(intv rec, fv u, mv on SCENE_PARAM) {
  int r[LANES], m[LANES];
  float us[LANES];
  LANE_STORE(rec, r); LANE_STORE(u, us); LANE_STORE(on, m);
  for (int l = 0; l < LANES; ++l) {
    if (!m[l]) continue;
    int off = (int)PRIM_RECORD(r[l], W_TRIS), n = (int)PRIM_RECORD(r[l], W_TRIS + 1);
    __global const float *cdf = mesh_lights + off;
    int lo = 0, hi = n;            /* cdf[lo] <= u < cdf[hi] */
    while (hi - lo > 1) {
      int mid = (lo + hi) >> 1;
      if (cdf[mid] <= us[l]) lo = mid; else hi = mid;
    }
    r[l] = as_int(cdf[n + 1 + lo]) + TRI_BASE_;
  }
  return LANE_LOAD(r);
}
#endif

/* a point y on light primitive *li (of kind `kind`) uniform by area: the square, disk
 * (concentric map) or triangle of a planar primitive, or the whole sphere; on a mesh, a
 * triangle picked by ut in proportion to its area (*li becomes its id), then a point on it */
static inline v3 sample_light_area(intv *li, fv kind, fv ut, fv u1, fv u2 SCENE_PARAM) {
  fv a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
#if HAS_MESH_LIGHT
  mv mesh = kind == (fv)(K_MESH);
  if (ANY(mesh)) *li = select(*li, pick_triangle(*li, ut, mesh SCENE_ARG), mesh);
#endif
#if HAS_DISK
  mv disk = kind == (fv)(K_DISK);
  if (ANY(disk)) {
    fv x, y;
    concentric_disk(a, b, &x, &y);
    a = select(a, x, disk);
    b = select(b, y, disk);
  }
#endif
#if HAS_TRIANGLE || HAS_MESH_LIGHT
  mv tri = kind == (fv)(K_TRIANGLE);
#if HAS_MESH_LIGHT
  tri |= mesh;
#endif
  fv s = sqrt(u1);
  a = select(a, 1.0f - s, tri);
  b = select(b, u2 * s, tri);
#endif
  v3 o, e1, e2;
  GATHER3(o, *li, PRIM, W_O);
  GATHER3(e1, *li, PRIM, W_E1);
  GATHER3(e2, *li, PRIM, W_E2);
#if HAS_MESH_LIGHT
  if (ANY(mesh)) {
    v3 to, te1, te2;
    GATHER3(to, *li, TRI, TR_V0);
    GATHER3(te1, *li, TRI, TR_E1);
    GATHER3(te2, *li, TRI, TR_E2);
    o = sel3(o, to, mesh);
    e1 = sel3(e1, te1, mesh);
    e2 = sel3(e2, te2, mesh);
  }
#endif
  v3 y = madd3(e2, b, madd3(e1, a, o));
#if HAS_SPHERE_LIGHT
  mv sph = kind == (fv)(K_SPHERE);
  if (ANY(sph)) {
    fv r;
    GATHER(r, *li, PRIM(j, W_RADIUS));
    y = sel3(y, madd3(sample_uniform_sphere(u1, u2), r, o), sph);
  }
#endif
  return y;
}

/* light l of the scene's lights, picked uniformly by us in [0, 1); its primitive (-1: a point
 * light); *ut: what is left of us, uniform in [0, 1) given l (a mesh light picks its triangle by it) */
static inline intv pick_light(fv us, intv *l, fv *ut SCENE_PARAM) {
  *l = min(CONVERT(intv, us * (float)N_LIGHTS_), (intv)(N_LIGHTS_ - 1));
  *ut = fmin(us * (float)N_LIGHTS_ - CONVERT(REALV, *l), 0x1.fffffep-1f);
  fv lif;
  GATHER(lif, *l, LIGHT(j, LW_PRIM));
  return CONVERT(intv, lif);
}

/* where a light path starts: a light picked uniformly (by u0), a point on it uniform by area
 * (u1, u2) and a direction leaving it (u3, u4), cosine-distributed about its emitting normal,
 * or uniform over the sphere for a point light (whose ny is 0 and cos_w 1). Le is the
 * radiance, or a point light's intensity. */
typedef struct { intv l, li; v3 y, ny, w; col Le; fv inv_area, cos_w, pdf_w; mv point; } emission_t;

static inline emission_t sample_emission(fv u0, fv u1, fv u2, fv u3, fv u4 WL_PARAM SCENE_PARAM) {
  emission_t e;
  fv ut, kind;
  e.li = pick_light(u0, &e.l, &ut SCENE_ARG);
  GATHER(kind, e.li, PRIM(j, W_KIND));
  COLOUR_AT(e.Le, e.li, PRIM, W_LE);
  e.y = sample_light_area(&e.li, kind, ut, u1, u2 SCENE_ARG);
  e.inv_area = area_pdf(e.li SCENE_ARG);
  e.ny = normal_at(e.li, e.y SCENE_ARG);
  e.w = sample_cosine_hemisphere(e.ny, u3, u4, &e.cos_w);
  e.pdf_w = e.cos_w * INV_PI;
  e.point = (mv)(0);
#if HAS_POINT_LIGHT
  e.point = e.li < 0;
  if (ANY(e.point)) {
    v3 pos;
    col I;
    GATHER3(pos, e.l, LIGHT, LW_POSITION);
    COLOUR_AT(I, e.l, LIGHT, LW_INTENSITY);
    e.y = sel3(e.y, pos, e.point);
    e.ny = sel3(e.ny, splat3(0.0f, 0.0f, 0.0f), e.point);
    e.w = sel3(e.w, sample_uniform_sphere(u3, u4), e.point);
    e.Le = csel(e.Le, I, e.point);
    e.cos_w = select(e.cos_w, (fv)(1.0f), e.point);
    e.pdf_w = select(e.pdf_w, (fv)(0.25f * INV_PI), e.point);
  }
#endif
  return e;
}

#if HAS_MEDIUM
/* the medium light leaves into: an area emitter's exterior (emitters are opaque), a point
 * light's own (its light record's last word) */
static inline intv emission_medium(emission_t e SCENE_PARAM) {
  fv ex;
  GATHER(ex, e.li, PMED(j, PM_EXTERIOR));
  intv m0 = CONVERT(intv, ex);
#if HAS_POINT_LIGHT
  fv lm;
  GATHER(lm, e.l, LIGHT(j, LW_MEDIUM));
  m0 = select(m0, CONVERT(intv, lm), e.point);
#endif
  return m0;
}
#endif

#endif
