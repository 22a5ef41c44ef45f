/* transport.cl: camera-side light transport (THEORY.md section 9): path tracing with BSDF
 * sampling (METHOD_PATH) or with next-event estimation and MIS (METHOD_PATH_NEE), Russian
 * roulette from RR_DEPTH segments on.
 *
 * A work-item renders one pixel with LANES (16) paths at once, one per vector lane, each
 * lane taking samples lane, lane + LANES, ... and starting its next sample as soon as its
 * path ends, so lanes stay busy whatever the path lengths. Every ray is tested against one
 * primitive at a time in all lanes: the scene's data is the same for every lane.
 *
 * The harness prepends the scene (transport/kernel.py): PRIM_WORDS floats per primitive,
 * LIGHT_WORDS per light, the camera, and HAS_* feature knobs; only the features a scene has
 * are compiled in. With SCENE_IN_BUFFER = 1 the scene is read from the `scene` argument
 * instead of compiled-in constants: the generic kernel the benchmark compares with.
 *
 * Random numbers: iteration k of the path of sample s in pixel p draws Philox blocks 2k and
 * 2k + 1 of stream p · 2^32 + s (rng.h's counter layout): a function of (seed, case, pixel,
 * sample, draw) alone. Words: 0, 1 the film position (k = 0), 2, 3 the BSDF sample, 4 light
 * selection (or the dielectric's choice), 5, 6 the point on the light, 7 roulette. Each lane
 * sums its samples in order and the lanes are summed in lane order: the same bytes whatever
 * the work-group size or launch split. Units and conventions are Mitsuba 3's (scene.py).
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
 * two_sided, radiance (3), light index (-1: none), 1/area. Planar primitives come first. */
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

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene
#define SCENE_ARG , scene
#define N_PRIMS_ ((int)scene[0])
#define N_LIGHTS_ ((int)scene[1])
#define N_PLANAR_ ((int)scene[2])
#define PRIM(i, w) scene[4 + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#else
#define SCENE_PARAM
#define SCENE_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_ N_PLANAR
#define PRIM(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#endif

#define INV_PI 0.31830988618379067f
#define PI_F 3.14159265358979323f
#define SHADOW_EPS 1e-5f      /* a shadow ray ignores occluders in the last 1e-5 of its length */

/* ---- lanes of 3-vectors (structure of arrays) ---- */
typedef REALV fv;
typedef MASKV mv;
typedef struct { fv x, y, z; } v3;

static inline v3 V3(fv x, fv y, fv z) { v3 r; r.x = x; r.y = y; r.z = z; return r; }
static inline v3 splat3(float x, float y, float z) { return V3((fv)(x), (fv)(y), (fv)(z)); }
static inline v3 add3(v3 a, v3 b) { return V3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline v3 sub3(v3 a, v3 b) { return V3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline v3 mul3(v3 a, v3 b) { return V3(a.x * b.x, a.y * b.y, a.z * b.z); }
static inline v3 scale3(v3 a, fv s) { return V3(a.x * s, a.y * s, a.z * s); }
static inline v3 madd3(v3 a, fv s, v3 b) { return V3(fma(a.x, s, b.x), fma(a.y, s, b.y), fma(a.z, s, b.z)); }
static inline fv dot3(v3 a, v3 b) { return fma(a.x, b.x, fma(a.y, b.y, a.z * b.z)); }
static inline v3 cross3(v3 a, v3 b) {
  return V3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline v3 normalize3(v3 a) { return scale3(a, rsqrt(dot3(a, a))); }
static inline v3 neg3(v3 a) { return V3(-a.x, -a.y, -a.z); }
static inline v3 sel3(v3 a, v3 b, mv m) { return V3(select(a.x, b.x, m), select(a.y, b.y, m), select(a.z, b.z, m)); }
static inline fv maxc3(v3 a) { return fmax(a.x, fmax(a.y, a.z)); }

/* per-lane reads of primitive (or light) fields: one read where every lane wants the same
 * record (a scene with one light, say), else a gather through a private array */
#define UNIFORM(idx) (!MCH_ANY((idx) != (intv)((idx).s0)))
#define GATHER(out, idx, expr_of_j) do { \
    if (UNIFORM(idx)) { int j = max((idx).s0, 0); out = (fv)(expr_of_j); break; } \
    float g_[LANES]; int i_[LANES]; MCH_PASTE(vstore, LANES)(idx, 0, i_); \
    for (int l_ = 0; l_ < LANES; ++l_) { int j = max(i_[l_], 0); g_[l_] = (expr_of_j); } \
    out = MCH_PASTE(vload, LANES)(0, g_); } while (0)
#define GATHER3(out, idx, expr_w, w0) do { \
    if (UNIFORM(idx)) { int j = max((idx).s0, 0); \
      out = splat3(expr_w(j, (w0)), expr_w(j, (w0) + 1), expr_w(j, (w0) + 2)); break; } \
    float gx_[LANES], gy_[LANES], gz_[LANES]; int i_[LANES]; MCH_PASTE(vstore, LANES)(idx, 0, i_); \
    for (int l_ = 0; l_ < LANES; ++l_) { int j = max(i_[l_], 0); \
      gx_[l_] = expr_w(j, (w0)); gy_[l_] = expr_w(j, (w0) + 1); gz_[l_] = expr_w(j, (w0) + 2); } \
    out = V3(MCH_PASTE(vload, LANES)(0, gx_), MCH_PASTE(vload, LANES)(0, gy_), MCH_PASTE(vload, LANES)(0, gz_)); \
  } while (0)

#define ANY(m) MCH_ANY(m)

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

/* the nearest hit in (0, INFINITY) of rays leaving primitive `self` (-1: the camera); planes
 * cannot hit themselves, so rays leave from the surface point itself, with no offset */
static inline fv intersect(v3 o, v3 d, intv self, intv *prim SCENE_PARAM) {
  fv best = (fv)(INFINITY);
  intv which = (intv)(-1);
  for (int i = 0; i < N_PLANAR_; ++i) {
    fv t = planar_t(i, o, d SCENE_ARG);
    mv closer = (t < best) & (self != i);
    best = select(best, t, closer);
    which = select(which, (intv)(i), closer);
  }
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i) {
    fv t = sphere_t(i, o, d, self == i SCENE_ARG);
    mv closer = t < best;
    best = select(best, t, closer);
    which = select(which, (intv)(i), closer);
  }
#endif
  *prim = which;
  return best;
}

/* lanes where anything but the light primitive and `self` lies between o and o + dist·d */
static inline mv occluded(v3 o, v3 d, fv dist, intv light, intv self, mv active SCENE_PARAM) {
  fv tmax = dist * (1.0f - SHADOW_EPS);
  mv hit = (mv)(0);
  for (int i = 0; i < N_PLANAR_; ++i) {
    hit |= (planar_t(i, o, d SCENE_ARG) < tmax) & (light != i) & (self != i);
    if (!ANY(active & ~hit)) return hit;
  }
#if HAS_SPHERE
  for (int i = N_PLANAR_; i < N_PRIMS_; ++i)
    hit |= (sphere_t(i, o, d, self == i SCENE_ARG) < tmax) & (light != i);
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

/* a frame around unit n: (t, b) */
static inline void frame(v3 n, v3 *t, v3 *b) {
  mv big = fabs(n.x) > 0.5f;
  v3 a = sel3(V3((fv)(0.0f), n.z, -n.y), V3(n.y, -n.x, (fv)(0.0f)), big);
  *t = normalize3(a);
  *b = cross3(n, *t);
}

static inline v3 sample_cosine_hemisphere(v3 n, fv u1, fv u2, fv *cos_t) {
  fv r = sqrt(u1), phi = 2.0f * PI_F * u2;
  v3 t, b;
  frame(n, &t, &b);
  fv z = sqrt(fmax(0.0f, 1.0f - u1));
  *cos_t = z;
  return normalize3(add3(add3(scale3(t, r * mch_cos(phi)), scale3(b, r * mch_sin(phi))), scale3(n, z)));
}

static inline fv mis_weight(fv a, fv b) {
#if DEFECT == TDEFECT_MIS_DOUBLE_COUNT
  return (fv)(1.0f);
#elif MIS == MIS_BALANCE
  return a / (a + b);
#else
  return a * a / (a * a + b * b);
#endif
}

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
  return select((fv)(-2.0f), sqrt(fmax(0.0f, 1.0f - r * r / d2)), d2 > r * r * (1.0f + 1e-4f));
}

/* uniform directions in a cone of half-angle cosine c */
static inline fv cone_pdf(fv c) { return 1.0f / (2.0f * PI_F * (1.0f - c)); }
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

/* next-event estimation at p (normal n, diffuse reflectance refl) in lanes `on`: each lane's
 * light contribution over the selection, with its MIS weight against cosine sampling */
static inline v3 next_event(fv us, fv u1, fv u2, v3 p, v3 n, v3 refl, intv self, mv on SCENE_PARAM) {
  intv l = min(CONVERT(intv, us * (float)N_LIGHTS_), (intv)(N_LIGHTS_ - 1));
  fv lif;
  GATHER(lif, l, LIGHT(j, 0));
  intv li = CONVERT(intv, lif);
  v3 f = scale3(refl, (fv)(INV_PI));
  v3 y, ny, Le;
  fv pdf;
  mv delta = (mv)(0);
  fv kind;
  GATHER(kind, li, PRIM(j, W_KIND));
  {
    /* planar lights (and spheres from inside) by area */
    fv a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
#if HAS_DISK
    mv disk = kind == (fv)(K_DISK);
    if (ANY(disk)) {               /* concentric map of the square onto the disk */
      mv wide = fabs(a) > fabs(b);
      fv r = select(b, a, wide);
      fv phi = select(PI_F / 2.0f - (PI_F / 4.0f) * (a / b), (PI_F / 4.0f) * (b / a), wide);
      r = select(r, (fv)(0.0f), (a == 0.0f) & (b == 0.0f));
      phi = select(phi, (fv)(0.0f), (a == 0.0f) & (b == 0.0f));
      a = select(a, r * mch_cos(phi), disk);
      b = select(b, r * mch_sin(phi), disk);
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
    y = madd3(e2, b, madd3(e1, a, o));
#if HAS_SPHERE_LIGHT
    mv sph = kind == (fv)(K_SPHERE), by_cone = (mv)(0);
    fv cone = (fv)(-2.0f);
    if (ANY(sph)) {
      fv r;
      GATHER(r, li, PRIM(j, W_RADIUS));
      cone = sphere_cone_cos(li, p SCENE_ARG);
      by_cone = sph & (cone > -1.5f);
      /* by area: uniform on the sphere */
      fv z = 1.0f - 2.0f * u1, st = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 2.0f * PI_F * u2;
      fv cphi = mch_cos(phi), sphi = mch_sin(phi);
      y = sel3(y, madd3(V3(st * cphi, st * sphi, z), r, o), sph);
      if (ANY(by_cone)) {
        /* uniform in the cone of directions to the sphere, and the near intersection */
        v3 axis = normalize3(sub3(o, p)), t, bb;
        frame(axis, &t, &bb);
        fv ct = 1.0f - u1 * (1.0f - cone), sn = sqrt(fmax(0.0f, 1.0f - ct * ct));
        v3 w = normalize3(add3(add3(scale3(t, sn * cphi), scale3(bb, sn * sphi)), scale3(axis, ct)));
        v3 oc = sub3(p, o);
        fv b2 = dot3(oc, w), c2 = dot3(oc, oc) - r * r;
        fv dist = -b2 - sqrt(fmax(0.0f, b2 * b2 - c2));
        y = sel3(y, madd3(w, dist, p), by_cone);
      }
    }
#endif
    ny = normal_at(li, y SCENE_ARG);
    v3 w = sub3(y, p);
    fv d2 = dot3(w, w);
#if DEFECT == TDEFECT_NEE_NO_LIGHT_COSINE
    fv cl = (fv)(1.0f);
#else
    fv cl = fabs(dot3(ny, w)) * rsqrt(d2);
#endif
    fv inv_area;
    GATHER(inv_area, li, PRIM(j, W_INV_AREA));
    pdf = inv_area * d2 / cl;
#if HAS_SPHERE_LIGHT
    pdf = select(pdf, cone_pdf(cone), by_cone);
#endif
    GATHER3(Le, li, PRIM, W_LE);
  }
#if HAS_POINT_LIGHT
  delta = li < 0;
  if (ANY(delta)) {
    v3 pos, I;
    GATHER3(pos, l, LIGHT, 1);
    GATHER3(I, l, LIGHT, 4);
    y = sel3(y, pos, delta);
    Le = sel3(Le, I, delta);
  }
#endif
  v3 w = sub3(y, p);
  fv d2 = dot3(w, w), dist = sqrt(d2);
  w = scale3(w, 1.0f / dist);
  fv c = dot3(w, n);
  /* emitters are one-sided: light leaves on the normal's side */
  mv ok = on & (c > 0.0f) & (delta | ((dot3(ny, w) < 0.0f) & (pdf > 0.0f) & isfinite(pdf)));
  if (!ANY(ok)) return splat3(0.0f, 0.0f, 0.0f);
  ok &= ~occluded(p, w, dist, li, self, ok SCENE_ARG);
  pdf /= (float)N_LIGHTS_;
#if MIS == MIS_NONE
  fv wt = (fv)(1.0f);
#else
  fv wt = mis_weight(pdf, c * INV_PI);
#endif
  fv g = select(c * wt / pdf, c / d2 * (float)N_LIGHTS_, delta);    /* a point light: I cos/d² */
  return scale3(mul3(f, Le), select((fv)(0.0f), g, ok));
}

/* the film: a uniform position in pixel (px, py) per lane, rays through it */
static inline v3 camera_ray(uint px, uint py, fv a, fv b) {
#if DEFECT == TDEFECT_PIXEL_OFFSET
  px += 1;
#endif
  fv x = (2.0f * ((float)px + a) / (float)WIDTH - 1.0f) * CAM_HX;
  fv y = (1.0f - 2.0f * ((float)py + b) / (float)HEIGHT) * CAM_HY;
  float3 r = CAM_RIGHT, u = CAM_UP, f = CAM_FORWARD;
  return normalize3(V3(x * r.x + y * u.x + f.x, x * r.y + y * u.y + f.y, x * r.z + y * u.z + f.z));
}

/* output per pixel: Σ, Σ², Σ³ of each channel over its finite samples, then the counts of
 * non-finite samples, of capped paths, and of segments traced */
#define PIXEL_WORDS 12

__kernel void render(ulong seed, uint case_key, uint first_pixel, uint n_pixels, uint spp,
                     __global double *out SCENE_PARAM) {
  uint gid = get_global_id(0);
  if (gid >= n_pixels) return;
  const uint pixel = first_pixel + gid;
  const uint px = pixel % WIDTH, py = pixel / WIDTH;
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32);
  const float3 cam = CAM_ORIGIN;

  doublev s1r = 0.0, s1g = 0.0, s1b = 0.0, s2r = 0.0, s2g = 0.0, s2b = 0.0, s3r = 0.0, s3g = 0.0, s3b = 0.0;
  uintv bad = (uintv)(0), capped = (uintv)(0), segments = (uintv)(0);

  uintv sample = CONVERT(uintv, LANE_IOTA);         /* lane l: samples l, l + LANES, ... */
  mv active = CONVERT(MASKV, sample < spp);
  uintv k = (uintv)(0);                             /* iteration of each lane's path */
  v3 o = splat3(cam.x, cam.y, cam.z), d = o, beta = o, L = o, prev = o, prev_n = o;
  intv self = (intv)(-1), depth = (intv)(0);
  mv specular = (mv)(-1);
  fv eta2 = (fv)(1.0f);

  while (ANY(active)) {
    philox4x32_10v_block A = philox4x32_10v(sample, (uintv)(pixel), 2u * k, (uintv)(case_key), k0, k1);
    philox4x32_10v_block B = philox4x32_10v(sample, (uintv)(pixel), 2u * k + 1u, (uintv)(case_key), k0, k1);
    mv fresh = CONVERT(MASKV, k == 0u);
    if (ANY(fresh)) {
      v3 dc = camera_ray(px, py, u01_floatv(A.v[0]), u01_floatv(A.v[1]));
      o = sel3(o, splat3(cam.x, cam.y, cam.z), fresh);
      d = sel3(d, dc, fresh);
      beta = sel3(beta, splat3(1.0f, 1.0f, 1.0f), fresh);
      L = sel3(L, splat3(0.0f, 0.0f, 0.0f), fresh);
      prev = sel3(prev, o, fresh);
      self = select(self, (intv)(-1), fresh);
      depth = select(depth, (intv)(0), fresh);
      specular |= fresh;
      eta2 = select(eta2, (fv)(1.0f), fresh);
    }
    intv prim;
    fv t = intersect(o, d, self, &prim SCENE_ARG);
    mv hit = active & (prim >= 0);
    segments -= CONVERT(uintv, hit);
    v3 p = madd3(d, t, o);
    v3 n = normal_at(prim, p SCENE_ARG);
    fv cos_o = -dot3(d, n);
    mv end = ~hit;
#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
    {
      fv lidx;
      GATHER(lidx, prim, PRIM(j, W_LIGHT));
      mv glow = hit & (lidx >= 0.0f) & (cos_o > 0.0f);
      if (ANY(glow)) {
        v3 Le;
        GATHER3(Le, prim, PRIM, W_LE);
#if METHOD == METHOD_PATH
        fv wt = (fv)(1.0f);
#elif MIS == MIS_NONE
        fv wt = select((fv)(0.0f), (fv)(1.0f), specular);
#else
        /* both pdfs of the segment prev -> p as next_event computes them, from the surface
         * points, so that the two strategies' weights sum to 1 */
        v3 w = normalize3(sub3(p, prev));
        fv wb = mis_weight(fmax(dot3(w, prev_n), 0.0f) * INV_PI, light_pdf(prim, prev, p, n SCENE_ARG));
        fv wt = select(wb, (fv)(1.0f), specular);
#endif
        L = madd3(mul3(beta, Le), select((fv)(0.0f), wt, glow), L);
      }
    }
#endif
    depth += CONVERT(intv, hit) & 1;
    if (MAX_DEPTH >= 0) end |= depth >= MAX_DEPTH;
    mv cap = hit & ~end & (depth >= SAFETY_DEPTH);
    capped -= CONVERT(uintv, cap);
    end |= cap;
    mv go = active & ~end;

    fv bsdf, two;
    v3 refl;
    GATHER(bsdf, prim, PRIM(j, W_BSDF));
    GATHER3(refl, prim, PRIM, W_REFL);
    mv diel = (mv)(0);
    v3 dn = d;                                       /* the next direction */
#if HAS_DIELECTRIC
    diel = go & (bsdf == (fv)(B_DIELECTRIC));
    if (ANY(diel)) {
      /* Fresnel reflection or refraction, chosen by the Fresnel term: weight 1, and in
       * radiance units (η_i/η_t)² on refraction, as Mitsuba's dielectric */
      fv eta;
      GATHER(eta, prim, PRIM(j, W_ETA));             /* η_inside / η_outside */
      mv entering = cos_o > 0.0f;
      fv ci = fabs(cos_o);
      fv e = select(eta, 1.0f / eta, entering);      /* η_i / η_t */
      fv s2 = e * e * (1.0f - ci * ci);
      fv ct = sqrt(fmax(0.0f, 1.0f - s2));
      fv rs = (e * ci - ct) / (e * ci + ct), rp = (ci - e * ct) / (ci + e * ct);
      fv F = select((fv)(1.0f), 0.5f * (rs * rs + rp * rp), s2 < 1.0f);
      v3 nf = sel3(neg3(n), n, entering);            /* on the side of wo */
      mv reflect = u01_floatv(B.v[0]) < F;
      v3 dr = madd3(nf, 2.0f * ci, d);
      v3 dt = normalize3(add3(scale3(d, e), scale3(nf, e * ci - ct)));
      dn = sel3(dn, sel3(dt, dr, reflect), diel);
      mv refract = diel & ~reflect;
      beta = sel3(beta, scale3(beta, e * e), refract);
      eta2 = select(eta2, eta2 / (e * e), refract);
    }
#endif
    /* the black back of a one-sided BSDF ends the path; two-sided diffuse turns around */
    mv back = go & ~diel & (cos_o <= 0.0f);
#if HAS_TWO_SIDED
    GATHER(two, prim, PRIM(j, W_TWO));
    mv turn = back & (two != 0.0f);
    n = sel3(n, neg3(n), turn);
    cos_o = select(cos_o, -cos_o, turn);
    back &= ~turn;
#endif
    end |= back;
    go &= ~back;
    mv diffuse = go & (bsdf == (fv)(B_DIFFUSE));
#if HAS_MIRROR
    mv mirror = go & (bsdf == (fv)(B_MIRROR));
    if (ANY(mirror)) {
      dn = sel3(dn, madd3(n, 2.0f * cos_o, d), mirror);
#if DEFECT == TDEFECT_LOSSY_MIRROR
      beta = sel3(beta, scale3(mul3(beta, refl), cos_o), mirror);
#else
      beta = sel3(beta, mul3(beta, refl), mirror);
#endif
    }
#endif
    mv black = diffuse & (maxc3(refl) <= 0.0f);
    end |= black;
    diffuse &= ~black;
    if (ANY(diffuse)) {
#if METHOD == METHOD_PATH_NEE
      mv room = diffuse;
      if (MAX_DEPTH >= 0) room &= depth + 1 <= MAX_DEPTH;
      if (ANY(room)) {
        v3 Ld = next_event(u01_floatv(B.v[0]), u01_floatv(B.v[1]), u01_floatv(B.v[2]), p, n, refl, prim, room
                           SCENE_ARG);
        L = add3(L, sel3(splat3(0.0f, 0.0f, 0.0f), mul3(beta, Ld), room));
      }
#endif
      fv c;
      v3 dd = sample_cosine_hemisphere(n, u01_floatv(A.v[2]), u01_floatv(A.v[3]), &c);
      dn = sel3(dn, dd, diffuse);
      beta = sel3(beta, mul3(beta, refl), diffuse);
      prev_n = sel3(prev_n, n, diffuse);
    }
    go &= ~end;
    specular = select(specular, ~diffuse, go);
    mv rr = go & (depth >= RR_DEPTH);
    if (ANY(rr)) {
      fv q = fmin(maxc3(beta) * eta2, 0.95f);
      mv die = rr & ~(u01_floatv(B.v[3]) < q);
#if DEFECT != TDEFECT_RR_NO_DIVISION
      beta = sel3(beta, scale3(beta, 1.0f / q), rr & ~die);
#endif
      end |= die;
      go &= ~die;
    }
    prev = sel3(prev, p, go);
    o = sel3(o, p, go);
    d = sel3(d, dn, go);
    self = select(self, prim, go);
    k += CONVERT(uintv, go) & 1u;

    /* lanes whose path ended: score it, and start the lane's next sample */
    mv done = active & ~go;
    if (ANY(done)) {
      mv fin = isfinite(L.x) & isfinite(L.y) & isfinite(L.z);
      mv take = done & fin;
      bad -= CONVERT(uintv, done & ~fin);
      doublev r = CONVERT(doublev, select((fv)(0.0f), L.x, take)), g = CONVERT(doublev, select((fv)(0.0f), L.y, take)),
              bl = CONVERT(doublev, select((fv)(0.0f), L.z, take));
      s1r += r; s1g += g; s1b += bl;
      doublev r2 = r * r, g2 = g * g, b2 = bl * bl;
      s2r += r2; s2g += g2; s2b += b2;
      s3r += r2 * r; s3g += g2 * g; s3b += b2 * bl;
      sample = select(sample, sample + (uint)LANES, CONVERT(uintv, done));
      k = select(k, (uintv)(0u), CONVERT(uintv, done));
      active &= ~(done & CONVERT(MASKV, sample >= spp));
    }
  }
  __global double *w = out + (size_t)gid * PIXEL_WORDS;
  w[0] = HSUM(s1r); w[1] = HSUM(s1g); w[2] = HSUM(s1b);
  w[3] = HSUM(s2r); w[4] = HSUM(s2g); w[5] = HSUM(s2b);
  w[6] = HSUM(s3r); w[7] = HSUM(s3g); w[8] = HSUM(s3b);
  w[9] = (double)HSUM(bad); w[10] = (double)HSUM(capped); w[11] = (double)HSUM(segments);
}
