/* transport.cl: camera-side light transport (THEORY.md section 9): path tracing with BSDF
 * sampling (METHOD_PATH) or with next-event estimation and MIS (METHOD_PATH_NEE), Russian
 * roulette after RR_DEPTH segments, one path per sample and one pixel per work-item.
 *
 * The harness prepends the scene (transport/kernel.py): PRIM_WORDS floats per primitive
 * (layout below), the light list, the camera, and HAS_* feature knobs; only the features
 * a scene has are compiled in. With SCENE_IN_BUFFER = 1 the scene is read from the `scene`
 * argument instead of compiled-in constants: the generic kernel the benchmark compares with.
 *
 * Random numbers: rng.h with LANES = 1; the stream of (pixel, sample) is pixel · 2^32 +
 * sample, so every number is a function of (seed, case, pixel, sample, draw) alone. A
 * work-item sums its pixel's samples in sample order: the same bytes whatever the
 * work-group size or launch split. Units and conventions are Mitsuba 3's (scene.py).
 *
 * Knobs (-D), defaults here: METHOD, MIS, MAX_DEPTH (-1: unbounded), RR_DEPTH, DEFECT,
 * SAFETY_DEPTH, the HAS_* features, SCENE_IN_BUFFER.
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

#define METHOD_PATH 1
#define METHOD_PATH_NEE 2
#define MIS_NONE 0
#define MIS_BALANCE 1
#define MIS_POWER 2

#define TDEFECT_NONE 0
#define TDEFECT_NEE_NO_LIGHT_COSINE 1   /* the light sample's area-to-solid-angle pdf drops cos at the light */
#define TDEFECT_MIS_DOUBLE_COUNT 2      /* both strategies weighted 1 */
#define TDEFECT_RR_NO_DIVISION 3        /* roulette survivors not divided by the survival probability */
#define TDEFECT_LOSSY_MIRROR 4          /* the mirror multiplies by cos θ as if it were diffuse */
#define TDEFECT_PIXEL_OFFSET 5          /* the film is read one pixel to the right */

#ifndef METHOD
#define METHOD METHOD_PATH_NEE
#endif
#ifndef MIS
#define MIS MIS_POWER
#endif
#ifndef MAX_DEPTH
#define MAX_DEPTH -1
#endif
#ifndef RR_DEPTH
#define RR_DEPTH 5                      /* Mitsuba's default */
#endif
#ifndef DEFECT
#define DEFECT TDEFECT_NONE
#endif
#ifndef SAFETY_DEPTH
#define SAFETY_DEPTH 4096               /* a path this long is cut, counted, and fails the case */
#endif
#ifndef SCENE_IN_BUFFER
#define SCENE_IN_BUFFER 0
#endif

#define K_RECTANGLE 0
#define K_DISK 1
#define K_TRIANGLE 2
#define K_SPHERE 3
#define B_DIFFUSE 0
#define B_MIRROR 1
#define B_DIELECTRIC 2

/* primitive record: o e1 e2 a1 a2 n (3 each; a1, a2 the dual basis of e1, e2 in the plane),
 * radius, sign (spheres: +1 normals out), kind, bsdf, reflectance (3), ior ratio (in/out),
 * two_sided, radiance (3), light index (-1: none), 1/area */
#define PRIM_WORDS 32
#define W_O 0
#define W_E1 3
#define W_E2 6
#define W_A1 9
#define W_A2 12
#define W_N 15
#define W_RADIUS 18
#define W_SIGN 19
#define W_KIND 20
#define W_BSDF 21
#define W_REFL 22
#define W_ETA 25
#define W_TWO 26
#define W_LE 27
#define W_LIGHT 30
#define W_INV_AREA 31
/* light record: prim index (-1: point light), position (3), intensity (3) */
#define LIGHT_WORDS 8

/* Planar primitives come first (indices 0 .. N_PLANAR - 1) and are also stored field by field,
 * padded to N_PLANAR_PAD (a multiple of VW) with patches that are never hit: one ray is tested
 * against VW of them at once (AVX-512: 16), which is where a path spends its time. */
#define F_OX 0
#define F_NX 3
#define F_A1 6
#define F_A2 9
#define F_KIND 12
#define PLANAR_FIELDS 13

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene
#define SCENE_ARG , scene
#define N_PRIMS_ ((int)scene[0])
#define N_LIGHTS_ ((int)scene[1])
#define N_PLANAR_PAD_ ((int)scene[2])
#define N_PLANAR_ ((int)scene[3])
#define PRIM(i, w) scene[4 + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#define PLANAR_F(f) (scene + 4 + N_PRIMS_ * PRIM_WORDS + N_LIGHTS_ * LIGHT_WORDS + (f) * N_PLANAR_PAD_)
#else
#define SCENE_PARAM
#define SCENE_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_PAD_ N_PLANAR_PAD
#define N_PLANAR_ N_PLANAR
#define PRIM(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#define PLANAR_F(f) (PLANAR + (f) * N_PLANAR_PAD)
#endif
#define PRIM3(i, w) ((float3)(PRIM(i, w), PRIM(i, (w) + 1), PRIM(i, (w) + 2)))
#define LIGHT3(i, w) ((float3)(LIGHT(i, w), LIGHT(i, (w) + 1), LIGHT(i, (w) + 2)))

#ifndef VW
#define VW 16
#endif
#ifndef PRIM_SIMD
#define PRIM_SIMD 1
#endif
#define floatw MCH_PASTE(float, VW)
#define intw MCH_PASTE(int, VW)
#define VLOADW(p) MCH_PASTE(vload, VW)(0, p)
#if VW == 4
#define IOTA_W ((int4)(0, 1, 2, 3))
#elif VW == 8
#define IOTA_W ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#else
#define IOTA_W ((int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#endif
#define HW2(op, v) op((v).s0, (v).s1)
#define HW4(op, v) HW2(op, op((v).lo, (v).hi))
#define HW8(op, v) HW4(op, op((v).lo, (v).hi))
#define HW16(op, v) HW8(op, op((v).lo, (v).hi))
#define HREDUCE(op, v) MCH_PASTE(HW, VW)(op, v)
#define HOR(a, b) ((a) | (b))

#define INV_PI 0.31830988618379067f
#define PI_F 3.14159265358979323f
#define SHADOW_EPS 1e-5f      /* a shadow ray ignores occluders in the last 1e-5 of its length */

static inline float maxc(float3 v) { return fmax(v.x, fmax(v.y, v.z)); }
static inline float rnd(rng_t *r) { return next_uniform(r); }

typedef struct { float t; int prim; } hit_t;

/* t of the ray against VW planar primitives from j, +inf where missed, or where j + lane is
 * `skip` or `self` (the patch the ray leaves: a plane cannot be hit again, so rays leave from
 * the surface point itself, with no offset to bias the geometry) */
static inline floatw planar_t(int j, float3 o, float3 d, float tmax, int skip, int self SCENE_PARAM) {
  floatw nx = VLOADW(PLANAR_F(F_NX) + j), ny = VLOADW(PLANAR_F(F_NX + 1) + j), nz = VLOADW(PLANAR_F(F_NX + 2) + j);
  floatw wx = VLOADW(PLANAR_F(F_OX) + j) - o.x, wy = VLOADW(PLANAR_F(F_OX + 1) + j) - o.y,
         wz = VLOADW(PLANAR_F(F_OX + 2) + j) - o.z;
  floatw t = (wx * nx + wy * ny + wz * nz) / (d.x * nx + d.y * ny + d.z * nz);
  floatw qx = t * d.x - wx, qy = t * d.y - wy, qz = t * d.z - wz;     /* hit point - patch origin */
  floatw u = qx * VLOADW(PLANAR_F(F_A1) + j) + qy * VLOADW(PLANAR_F(F_A1 + 1) + j) + qz * VLOADW(PLANAR_F(F_A1 + 2) + j);
  floatw v = qx * VLOADW(PLANAR_F(F_A2) + j) + qy * VLOADW(PLANAR_F(F_A2 + 1) + j) + qz * VLOADW(PLANAR_F(F_A2 + 2) + j);
  floatw kind = VLOADW(PLANAR_F(F_KIND) + j);
  intw in = (intw)(0);
#if HAS_RECTANGLE
  in |= (kind == (floatw)(K_RECTANGLE)) & (fabs(u) <= 1.0f) & (fabs(v) <= 1.0f);
#endif
#if HAS_DISK
  in |= (kind == (floatw)(K_DISK)) & (u * u + v * v <= 1.0f);
#endif
#if HAS_TRIANGLE
  in |= (kind == (floatw)(K_TRIANGLE)) & (u >= 0.0f) & (v >= 0.0f) & (u + v <= 1.0f);
#endif
  in &= (t > 0.0f) & (t < tmax) & (IOTA_W + j != skip) & (IOTA_W + j != self);
  return select((floatw)(INFINITY), t, in);
}

/* the same test one primitive at a time, from the record (PRIM_SIMD = 0: few planar patches) */
static inline float planar_t1(int i, float3 o, float3 d SCENE_PARAM) {
  float3 n = PRIM3(i, W_N);
  float t = dot(PRIM3(i, W_O) - o, n) / dot(d, n);
  float3 q = o + t * d - PRIM3(i, W_O);
  float u = dot(q, PRIM3(i, W_A1)), v = dot(q, PRIM3(i, W_A2));
  int kind = (int)PRIM(i, W_KIND);
  bool in = false;
#if HAS_RECTANGLE
  in |= kind == K_RECTANGLE && fabs(u) <= 1.0f && fabs(v) <= 1.0f;
#endif
#if HAS_DISK
  in |= kind == K_DISK && u * u + v * v <= 1.0f;
#endif
#if HAS_TRIANGLE
  in |= kind == K_TRIANGLE && u >= 0.0f && v >= 0.0f && u + v <= 1.0f;
#endif
  return in && t > 0.0f ? t : INFINITY;
}

#if HAS_SPHERE
static inline float sphere_t(int i, float3 o, float3 d SCENE_PARAM) {
  float3 oc = o - PRIM3(i, W_O);
  float r = PRIM(i, W_RADIUS);
  float b = dot(oc, d), c = dot(oc, oc) - r * r;
  float disc = b * b - c;
  if (!(disc > 0.0f)) return INFINITY;
  float s = sqrt(disc);
  float t = -b - s;
  return t > 0.0f ? t : (-b + s > 0.0f ? -b + s : INFINITY);
}
#endif

#if HAS_SPHERE
/* a ray leaving a point of sphere i: inward it crosses the chord, outward it never returns */
static inline float sphere_chord(int i, float3 o, float3 d SCENE_PARAM) {
  float t = -2.0f * dot(o - PRIM3(i, W_O), d);
  return t > 0.0f ? t : INFINITY;
}

static inline float sphere_hit(int i, float3 o, float3 d, int self SCENE_PARAM) {
  return i == self ? sphere_chord(i, o, d SCENE_ARG) : sphere_t(i, o, d SCENE_ARG);
}
#endif

/* the nearest hit in (0, tmax) on any primitive but `skip`, for a ray leaving primitive
 * `self` (-1: the camera); prim = -1 if none */
static inline hit_t intersect(float3 o, float3 d, float tmax, int skip, int self SCENE_PARAM) {
  hit_t h; h.t = tmax; h.prim = -1;
  floatw best = (floatw)(INFINITY);
  intw which = (intw)(-1);
#if PRIM_SIMD
  for (int j = 0; j < N_PLANAR_PAD_; j += VW) {
    floatw t = planar_t(j, o, d, tmax, skip, self SCENE_ARG);
    which = select(which, IOTA_W + j, t < best);
    best = fmin(best, t);
  }
  if (N_PLANAR_PAD_ > 0) {
    float m = HREDUCE(fmin, best);
    if (m < h.t) { h.t = m; h.prim = HREDUCE(min, select((intw)(INT_MAX), which, best == (floatw)(m))); }
  }
#else
  for (int i = 0; i < N_PLANAR_; ++i) {
    float t = i == skip || i == self ? INFINITY : planar_t1(i, o, d SCENE_ARG);
    if (t < h.t) { h.t = t; h.prim = i; }
  }
#endif
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i) {
    if (i == skip) continue;
    float t = sphere_hit(i, o, d, self SCENE_ARG);
    if (t < h.t) { h.t = t; h.prim = i; }
  }
#endif
  return h;
}

/* whether anything but the light primitive `light` lies between o and o + dist·d: a light
 * cannot shadow its own sampled point (planes, and spheres seen from inside or by their cap) */
static inline bool occluded(float3 o, float3 d, float dist, int light, int self SCENE_PARAM) {
  float tmax = dist * (1.0f - SHADOW_EPS);
#if PRIM_SIMD
  for (int j = 0; j < N_PLANAR_PAD_; j += VW) {
    floatw t = planar_t(j, o, d, tmax, light, self SCENE_ARG);
    if (HREDUCE(HOR, t < (floatw)(INFINITY))) return true;
  }
#else
  for (int i = 0; i < N_PLANAR_; ++i)
    if (i != light && i != self && planar_t1(i, o, d SCENE_ARG) < tmax) return true;
#endif
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i)
    if (i != light && sphere_hit(i, o, d, self SCENE_ARG) < tmax) return true;
#endif
  return false;
}

/* the oriented normal at p on primitive i: the side that reflects and emits */
static inline float3 normal_at(int i, float3 p SCENE_PARAM) {
#if HAS_SPHERE
  if ((int)PRIM(i, W_KIND) == K_SPHERE) return PRIM(i, W_SIGN) * normalize(p - PRIM3(i, W_O));
#endif
  return PRIM3(i, W_N);
}

static inline float3 sample_cosine_hemisphere(float3 n, float u1, float u2, float *cos_t) {
  float r = sqrt(u1), phi = 2.0f * PI_F * u2;
  float3 t = fabs(n.x) > 0.5f ? (float3)(n.y, -n.x, 0.0f) : (float3)(0.0f, n.z, -n.y);
  t = normalize(t);
  float3 b = cross(n, t);
  float z = sqrt(fmax(0.0f, 1.0f - u1));
  *cos_t = z;
  return normalize(r * mch_cos(phi) * t + r * mch_sin(phi) * b + z * n);
}

static inline float mis_weight(float a, float b) {
#if DEFECT == TDEFECT_MIS_DOUBLE_COUNT
  return 1.0f;
#elif MIS == MIS_BALANCE
  return a / (a + b);
#else
  return a * a / (a * a + b * b);
#endif
}

#if HAS_SPHERE_LIGHT
/* sphere lights are sampled by the solid angle of their visible cap when p is outside */
static inline float sphere_cone_cos(int i, float3 p SCENE_PARAM) {
  float3 w = PRIM3(i, W_O) - p;
  float r = PRIM(i, W_RADIUS);
  float d2 = dot(w, w);
  /* -2: p inside, or on the sphere itself (a point of the furnace's wall): sampled by area */
  return d2 > r * r * (1.0f + 1e-4f) ? sqrt(fmax(0.0f, 1.0f - r * r / d2)) : -2.0f;
}
#endif

/* the solid-angle pdf with which next-event estimation at p picks the point y on light
 * primitive i (times the light selection probability), for MIS on BSDF-sampled hits */
static inline float light_pdf(int i, float3 p, float3 y, float3 ny SCENE_PARAM) {
#if HAS_SPHERE_LIGHT
  if ((int)PRIM(i, W_KIND) == K_SPHERE) {
    float c = sphere_cone_cos(i, p SCENE_ARG);
    if (c > -1.5f) return 1.0f / (2.0f * PI_F * (1.0f - c) * (float)N_LIGHTS_);
  }
#endif
  float3 w = y - p;
  float d2 = dot(w, w);
  float cl = fabs(dot(ny, w)) * rsqrt(d2);
  return PRIM(i, W_INV_AREA) * d2 / (cl * (float)N_LIGHTS_);
}

/* next-event estimation at p (normal n, diffuse reflectance refl): the light's contribution
 * over the selection, with its MIS weight against cosine sampling */
static inline float3 next_event(rng_t *rng, float3 p, float3 n, float3 refl, int self SCENE_PARAM) {
  float ul = rnd(rng), u1 = rnd(rng), u2 = rnd(rng);
  int l = min((int)(ul * (float)N_LIGHTS_), N_LIGHTS_ - 1);
  int i = (int)LIGHT(l, 0);
  float3 f = refl * INV_PI;
#if HAS_POINT_LIGHT
  if (i < 0) {
    float3 w = LIGHT3(l, 1) - p;
    float d2 = dot(w, w), dist = sqrt(d2);
    w /= dist;
    float c = dot(w, n);
    if (c <= 0.0f || occluded(p, w, dist, -1, self SCENE_ARG)) return (float3)(0.0f);
    return f * LIGHT3(l, 4) * (c / d2 * (float)N_LIGHTS_);
  }
#endif
  float3 y, w;
  float dist, pdf;
  int kind = (int)PRIM(i, W_KIND);
#if HAS_SPHERE_LIGHT
  float cone = kind == K_SPHERE ? sphere_cone_cos(i, p SCENE_ARG) : -2.0f;
  if (cone > -1.5f) {
    /* uniform in the cone of directions to the sphere */
    float3 axis = normalize(PRIM3(i, W_O) - p);
    float ct = 1.0f - u1 * (1.0f - cone), st = sqrt(fmax(0.0f, 1.0f - ct * ct)), phi = 2.0f * PI_F * u2;
    float3 t = normalize(fabs(axis.x) > 0.5f ? (float3)(axis.y, -axis.x, 0.0f) : (float3)(0.0f, axis.z, -axis.y));
    float3 b = cross(axis, t);
    w = normalize(st * mch_cos(phi) * t + st * mch_sin(phi) * b + ct * axis);
    float3 oc = p - PRIM3(i, W_O);
    float r = PRIM(i, W_RADIUS);
    float bb = dot(oc, w), cc = dot(oc, oc) - r * r;
    dist = -bb - sqrt(fmax(0.0f, bb * bb - cc));
    y = p + dist * w;
    pdf = 1.0f / (2.0f * PI_F * (1.0f - cone));
  } else
#endif
  {
    /* uniform by area */
#if HAS_SPHERE_LIGHT
    if (kind == K_SPHERE) {
      float z = 1.0f - 2.0f * u1, s = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 2.0f * PI_F * u2;
      y = PRIM3(i, W_O) + PRIM(i, W_RADIUS) * (float3)(s * mch_cos(phi), s * mch_sin(phi), z);
    } else
#endif
    {
      float a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
#if HAS_DISK
      if (kind == K_DISK) {       /* concentric map of the square onto the disk */
        float r, phi;
        if (a == 0.0f && b == 0.0f) { r = 0.0f; phi = 0.0f; }
        else if (fabs(a) > fabs(b)) { r = a; phi = (PI_F / 4.0f) * (b / a); }
        else { r = b; phi = PI_F / 2.0f - (PI_F / 4.0f) * (a / b); }
        a = r * mch_cos(phi); b = r * mch_sin(phi);
      }
#endif
#if HAS_TRIANGLE
      if (kind == K_TRIANGLE) { float s = sqrt(u1); a = 1.0f - s; b = u2 * s; }
#endif
      y = PRIM3(i, W_O) + a * PRIM3(i, W_E1) + b * PRIM3(i, W_E2);
    }
    w = y - p;
    float d2 = dot(w, w);
    dist = sqrt(d2);
    w /= dist;
    float3 ny = normal_at(i, y SCENE_ARG);
#if DEFECT == TDEFECT_NEE_NO_LIGHT_COSINE
    pdf = PRIM(i, W_INV_AREA) * d2;
#else
    pdf = PRIM(i, W_INV_AREA) * d2 / fabs(dot(ny, w));
#endif
  }
  float3 ny = normal_at(i, y SCENE_ARG);
  float c = dot(w, n);
  /* emitters are one-sided: light leaves on the normal's side */
  if (c <= 0.0f || dot(ny, w) >= 0.0f || !(pdf > 0.0f) || !isfinite(pdf)) return (float3)(0.0f);
  if (occluded(p, w, dist, i, self SCENE_ARG)) return (float3)(0.0f);
  pdf /= (float)N_LIGHTS_;
#if MIS == MIS_NONE
  float wt = 1.0f;
#else
  float wt = mis_weight(pdf, c * INV_PI);
#endif
  return f * PRIM3(i, W_LE) * (c * wt / pdf);
}

/* the film: a uniform position in pixel (px, py), a ray through it */
static inline float3 camera_ray(uint px, uint py, float a, float b) {
#if DEFECT == TDEFECT_PIXEL_OFFSET
  px += 1;
#endif
  float x = (2.0f * ((float)px + a) / (float)WIDTH - 1.0f) * CAM_HX;
  float y = (1.0f - 2.0f * ((float)py + b) / (float)HEIGHT) * CAM_HY;
  return normalize(x * CAM_RIGHT + y * CAM_UP + CAM_FORWARD);
}

/* one path's radiance; *segments counts traced segments, *capped the safety cut */
static inline float3 trace(rng_t *rng, uint px, uint py, uint *segments, uint *capped SCENE_PARAM) {
  float a = rnd(rng), b = rnd(rng);
  float3 o = CAM_ORIGIN, d = camera_ray(px, py, a, b);
  float3 L = (float3)(0.0f), beta = (float3)(1.0f);
  bool specular = true;              /* the last vertex was the camera or a delta BSDF */
  float3 prev = o, prev_n = (float3)(0.0f);   /* the last vertex and its shading normal */
  int self = -1;                                /* the primitive the ray leaves */
  float eta2 = 1.0f;                 /* Mitsuba's RR uses throughput · η² */
  for (int depth = 0;; ) {
    hit_t h = intersect(o, d, INFINITY, -1, self SCENE_ARG);
    if (h.prim < 0) break;
    ++*segments;
    int i = h.prim;
    float3 p = o + h.t * d;
    float3 n = normal_at(i, p SCENE_ARG);
    float cos_o = -dot(d, n);
#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
    if ((int)PRIM(i, W_LIGHT) >= 0 && cos_o > 0.0f) {
      float3 Le = PRIM3(i, W_LE);
#if METHOD == METHOD_PATH
      L += beta * Le;
#else
      if (specular) L += beta * Le;
#if MIS != MIS_NONE
      else {
        /* both pdfs of the segment prev -> p as next_event computes them, from the surface
         * points, so that the two strategies' weights sum to 1 */
        float3 w = normalize(p - prev);
        L += beta * Le * mis_weight(fmax(dot(w, prev_n), 0.0f) * INV_PI, light_pdf(i, prev, p, n SCENE_ARG));
      }
#endif
#endif
    }
#endif
    ++depth;
    if (MAX_DEPTH >= 0 && depth >= MAX_DEPTH) break;
    if (depth >= SAFETY_DEPTH) { ++*capped; break; }
    int bsdf = (int)PRIM(i, W_BSDF);
    float3 refl = PRIM3(i, W_REFL);
#if HAS_DIELECTRIC
    if (bsdf == B_DIELECTRIC) {
      /* Fresnel reflection or refraction, chosen by the Fresnel term: weight 1, and in
       * radiance units (η_i/η_t)² on refraction, as Mitsuba's dielectric */
      float eta = PRIM(i, W_ETA);                        /* η_inside / η_outside */
      bool entering = cos_o > 0.0f;
      float ci = fabs(cos_o);
      float e = entering ? 1.0f / eta : eta;             /* η_i / η_t */
      float s2 = e * e * (1.0f - ci * ci);
      float F = 1.0f, ct = 0.0f;
      if (s2 < 1.0f) {
        ct = sqrt(1.0f - s2);
        float rs = (e * ci - ct) / (e * ci + ct), rp = (ci - e * ct) / (ci + e * ct);
        F = 0.5f * (rs * rs + rp * rp);
      }
      float3 nf = entering ? n : -n;                     /* on the side of wo */
      if (rnd(rng) < F) {
        d = d + 2.0f * ci * nf;
      } else {
        d = normalize(e * d + (e * ci - ct) * nf);
        beta *= e * e;
        eta2 /= e * e;
      }
      specular = true;
      prev = p; o = p; self = i;
    } else
#endif
    {
      if (cos_o <= 0.0f) {
#if HAS_TWO_SIDED
        if (PRIM(i, W_TWO) != 0.0f) { n = -n; cos_o = -cos_o; } else
#endif
        break;                                             /* the black back of a one-sided BSDF */
      }
#if HAS_MIRROR
      if (bsdf == B_MIRROR) {
        d = d + 2.0f * cos_o * n;
#if DEFECT == TDEFECT_LOSSY_MIRROR
        beta *= refl * cos_o;
#else
        beta *= refl;
#endif
        specular = true;
      } else
#endif
      {
        if (maxc(refl) <= 0.0f) break;
#if METHOD == METHOD_PATH_NEE
        if (MAX_DEPTH < 0 || depth + 1 <= MAX_DEPTH) L += beta * next_event(rng, p, n, refl, i SCENE_ARG);
#endif
        float u1 = rnd(rng), u2 = rnd(rng), c;
        d = sample_cosine_hemisphere(n, u1, u2, &c);
        prev_n = n;
        beta *= refl;
        specular = false;
      }
      prev = p; o = p; self = i;
    }
    if (depth >= RR_DEPTH) {
      float q = fmin(maxc(beta) * eta2, 0.95f);
      if (!(rnd(rng) < q)) break;
#if DEFECT != TDEFECT_RR_NO_DIVISION
      beta /= q;
#endif
    }
  }
  return L;
}

/* output per pixel: Σ, Σ², Σ³ of each channel over its finite samples, then the counts of
 * non-finite samples, of capped paths, and of segments traced */
#define PIXEL_WORDS 12

__kernel void render(ulong seed, uint case_key, uint first_pixel, uint n_pixels, uint spp,
                     __global double *out SCENE_PARAM) {
  uint gid = get_global_id(0);
  if (gid >= n_pixels) return;
  uint pixel = first_pixel + gid;
  uint px = pixel % WIDTH, py = pixel / WIDTH;
  double3 s1 = (double3)(0.0), s2 = (double3)(0.0), s3 = (double3)(0.0);
  uint bad = 0, capped = 0, segments = 0;
  for (uint s = 0; s < spp; ++s) {
    rng_t rng = rng_init(((ulong)pixel << 32) | s, case_key, seed);
    float3 L = trace(&rng, px, py, &segments, &capped SCENE_ARG);
    if (!(isfinite(L.x) && isfinite(L.y) && isfinite(L.z))) { ++bad; continue; }
    double3 x = convert_double3(L), x2 = x * x;
    s1 += x; s2 += x2; s3 += x2 * x;
  }
  __global double *o = out + (size_t)gid * PIXEL_WORDS;
  o[0] = s1.x; o[1] = s1.y; o[2] = s1.z;
  o[3] = s2.x; o[4] = s2.y; o[5] = s2.z;
  o[6] = s3.x; o[7] = s3.y; o[8] = s3.z;
  o[9] = (double)bad; o[10] = (double)capped; o[11] = (double)segments;
}
