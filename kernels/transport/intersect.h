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

#if HAS_MESH
/* ---- mesh triangles through the BVH: one lane at a time (rays of a bounce go every way, so a
 * packet would visit the union of their nodes) ---- */

/* Möller–Trumbore: the distance along d to triangle k (a tris index), or INFINITY */
static inline float triangle_t(int k, float3 o, float3 d SCENE_PARAM) {
  __global const float *r = tris + k * TRI_WORDS;
  float3 e1 = vload3(0, r + TR_E1), e2 = vload3(0, r + TR_E2);
  float3 p = cross(d, e2);
  float inv = 1.0f / dot(e1, p);
  float3 s = o - vload3(0, r + TR_V0);
  float u = dot(s, p) * inv;
  float3 q = cross(s, e1);
  float v = dot(d, q) * inv;
  float t = dot(e2, q) * inv;
  return (u >= 0.0f && v >= 0.0f && u + v <= 1.0f && t > 0.0f) ? t : INFINITY;
}

/* the nearest mesh triangle along (o, d) closer than *t, skipping the ids skip_a and skip_b
 * (the triangle the ray leaves, the light it aims at); with any_hit, the first found (a shadow
 * ray); updates *t and *id, returns whether it hit. A node's four children's boxes are tested
 * at once (lanes of a float4): leaves met are intersected there, the nearest interior child is
 * entered and the others stacked, nearest on top, with their entry distances, so a popped node
 * beyond the nearest hit found since is dropped unread. */
static inline int mesh_trace(float3 o, float3 d, int skip_a, int skip_b, int any_hit, float *t, int *id SCENE_PARAM) {
  /* a zero direction component would make 0·inf a NaN: a tiny one keeps the slabs finite */
  float3 dd = select(d, copysign((float3)(1e-30f), d), isless(fabs(d), (float3)(1e-30f)));
  float3 inv = 1.0f / dd, oi = o * inv;
  int stack[BVH_STACK];
  float stack_t[BVH_STACK];
  int sp = 0, node = 0, found = 0;
  for (;;) {
    __global const float *b = nodes + BVH_HEAD_WORDS + node * NODE_WORDS;
    float4 x0 = fma(vload4(0, b + ND_LO_X), inv.x, -oi.x), x1 = fma(vload4(0, b + ND_HI_X), inv.x, -oi.x);
    float4 y0 = fma(vload4(0, b + ND_LO_Y), inv.y, -oi.y), y1 = fma(vload4(0, b + ND_HI_Y), inv.y, -oi.y);
    float4 z0 = fma(vload4(0, b + ND_LO_Z), inv.z, -oi.z), z1 = fma(vload4(0, b + ND_HI_Z), inv.z, -oi.z);
    float4 tin = fmax(fmax(fmin(x0, x1), fmin(y0, y1)), fmax(fmin(z0, z1), (float4)(0.0f)));
    float4 tout = fmin(fmin(fmax(x0, x1), fmax(y0, y1)), fmax(z0, z1));
    int4 count = as_int4(vload4(0, b + ND_COUNT));
    int4 enter = (tin <= tout) & (tin < *t) & (count >= 0);
    float tc[4];
    int ec[4];
    vstore4(tin, 0, tc);
    vstore4(enter, 0, ec);
    /* the interior children entered, nearest first (an insertion sort of at most four) */
    int next[4], n_next = 0;
    float t_next[4];
    for (int c = 0; c < 4; ++c) {
      if (!ec[c]) continue;
      int ref = as_int(b[ND_REF + c]), n = as_int(b[ND_COUNT + c]);
      if (n == 0) {
        int i = n_next++;
        for (; i > 0 && t_next[i - 1] > tc[c]; --i) {
          next[i] = next[i - 1];
          t_next[i] = t_next[i - 1];
        }
        next[i] = ref;
        t_next[i] = tc[c];
        continue;
      }
      for (int k = ref; k < ref + n; ++k) {
        float tk = triangle_t(k, o, d SCENE_ARG);
        if (tk < *t && k + TRI_BASE_ != skip_a && k + TRI_BASE_ != skip_b) {
          *t = tk;
          *id = k + TRI_BASE_;
          found = 1;
          if (any_hit) return 1;
        }
      }
    }
#if DEFECT == TDEFECT_BVH_SKIPS_FAR_CHILD
    n_next = min(n_next, 1);
#endif
    for (int i = n_next - 1; i > 0; --i) {
      stack[sp] = next[i];
      stack_t[sp++] = t_next[i];
    }
    if (n_next > 0 && t_next[0] < *t) {
      node = next[0];
      continue;
    }
    /* pop, dropping nodes that now lie beyond the nearest hit */
    for (;;) {
      if (sp == 0) return found;
      --sp;
      if (stack_t[sp] < *t) break;
    }
    node = stack[sp];
  }
}

/* the lanes whose ray enters the whole mesh's box before tmax, all lanes at once: most rays of
 * a scene where a mesh is one object among others never reach the per-lane traversal */
static inline mv mesh_box_mask(v3 o, v3 d, fv tmax SCENE_PARAM) {
  fv tin = (fv)(0.0f), tout = tmax;
#define MCH_SLAB(c, k) { \
    fv inv = 1.0f / select(d.c, copysign((fv)(1e-30f), d.c), fabs(d.c) < 1e-30f); \
    fv t0 = (nodes[BH_LO + k] - o.c) * inv, t1 = (nodes[BH_HI + k] - o.c) * inv; \
    tin = fmax(tin, fmin(t0, t1)); tout = fmin(tout, fmax(t0, t1)); }
  MCH_SLAB(x, 0) MCH_SLAB(y, 1) MCH_SLAB(z, 2)
#undef MCH_SLAB
  return tin <= tout;
}

/* per lane `on`: mesh_trace of the lane's ray, its *t and *id updated; the lanes that hit */
static inline mv mesh_lanes(v3 o, v3 d, intv skip_a, intv skip_b, int any_hit, mv on, fv *t, intv *id SCENE_PARAM) {
  on &= mesh_box_mask(o, d, *t SCENE_ARG);
  if (!ANY(on)) return (mv)(0);
  float ox[LANES], oy[LANES], oz[LANES], dx[LANES], dy[LANES], dz[LANES], tl[LANES];
  int sa[LANES], sb[LANES], il[LANES], act[LANES], hit[LANES];
  LANE_STORE(o.x, ox); LANE_STORE(o.y, oy); LANE_STORE(o.z, oz); LANE_STORE(d.x, dx); LANE_STORE(d.y, dy); LANE_STORE(d.z, dz);
  LANE_STORE(*t, tl); LANE_STORE(*id, il); LANE_STORE(skip_a, sa); LANE_STORE(skip_b, sb); LANE_STORE(on, act);
  for (int l = 0; l < LANES; ++l)
    hit[l] = act[l] && mesh_trace((float3)(ox[l], oy[l], oz[l]), (float3)(dx[l], dy[l], dz[l]), sa[l], sb[l], any_hit,
                                  &tl[l], &il[l] SCENE_ARG) ? -1 : 0;
  *t = LANE_LOAD(tl);
  *id = LANE_LOAD(il);
  return LANE_LOAD(hit);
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
#if HAS_MESH
  if (!null_only) mesh_lanes(o, d, self, (intv)(-1), 0, (mv)(-1), &best, &which SCENE_ARG);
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
  /* the nearest planar occluder's distance, the light and self left out: one blend and a min a
   * primitive (masks combined per primitive cost more than the test); done once every active
   * lane is occluded, checked every 4 */
  fv near = (fv)(INFINITY);
  for (int i = 0; i < N_PLANAR_; ++i) {
#if HAS_NULL
    if (PRIM(i, W_BSDF) == (float)B_NULL) continue;
#endif
    if (PRIM(i, W_HULL) != 0.0f) continue;      /* the scene lies on one side: nothing crosses it */
    fv t = planar_t(i, o, d SCENE_ARG);
    near = fmin(near, select(t, (fv)(INFINITY), (light == i) | (self == i)));
    if ((i & 3) == 3 && !ANY(active & ~(near < tmax))) return near < tmax;
  }
  mv hit = near < tmax;
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i) {
#if HAS_NULL
    if (PRIM(i, W_BSDF) == (float)B_NULL) continue;
#endif
    hit |= (sphere_t(i, o, d, self == i SCENE_ARG) < tmax) & (light != i);
  }
#endif
#if HAS_MESH
  if (ANY(active & ~hit)) {
    /* the light's triangle and self are skipped; the first hit closer than tmax is enough */
    fv t = tmax;
    intv id = (intv)(-1);
    hit |= mesh_lanes(o, d, self, light, 1, active & ~hit, &t, &id SCENE_ARG);
  }
#endif
  return hit;
}

/* the oriented normal at p of each lane's primitive: the side that reflects and emits */
static inline v3 normal_at(intv prim, v3 p SCENE_PARAM) {
  v3 n;
  GATHER3(n, prim, PRIM, W_N);
#if HAS_MESH
  mv tri = prim >= TRI_BASE_;
  if (ANY(tri)) {
    /* flat shading: the face normal, cross(e1, e2), Mitsuba's front */
    v3 e1, e2;
    fv sign;
    GATHER3(e1, prim, TRI, TR_E1);
    GATHER3(e2, prim, TRI, TR_E2);
    GATHER(sign, prim, PRIM(j, W_SIGN));
#if DEFECT == TDEFECT_TRIANGLE_WINDING
    v3 c = cross3(e2, e1);
#else
    v3 c = cross3(e1, e2);
#endif
    n = sel3(n, scale3(normalize3(c), sign), tri);
  }
#endif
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
