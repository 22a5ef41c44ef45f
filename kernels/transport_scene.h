/* transport_scene.h: the scene as transport kernels see it (transport.cl, light.cl, bdpt.cl): primitive
 * and light records, intersection and visibility, normals, direction and light-point
 * sampling, and the pinhole camera's film. Every function works on LANES lanes at once
 * (structure of arrays); the scene is compiled-in constants or, with SCENE_IN_BUFFER, the
 * `scene` argument (transport/kernel.py writes both).
 */
#ifndef MCH_TRANSPORT_SCENE_H
#define MCH_TRANSPORT_SCENE_H

/* broken twins of the transport kernels (DEFECT), one list for all of them */
#define TDEFECT_NONE 0
#define TDEFECT_NEE_NO_LIGHT_COSINE 1   /* the light sample's area-to-solid-angle pdf drops cos at the light */
#define TDEFECT_MIS_DOUBLE_COUNT 2      /* both strategies weighted 1 */
#define TDEFECT_RR_NO_DIVISION 3        /* roulette survivors not divided by the survival probability */
#define TDEFECT_LOSSY_MIRROR 4          /* the mirror multiplies by cos θ as if it were diffuse */
#define TDEFECT_PIXEL_OFFSET 5          /* the film is read one pixel to the right */
#define TDEFECT_LIGHT_NO_COS3 6         /* the camera's importance without 1/cos³ θ_c */
#define TDEFECT_BDPT_CAMERA_WEIGHTS_ONLY 7   /* MIS sums over the camera side's strategies only: weights do not sum to 1 */
#define TDEFECT_BDPT_NO_VISIBILITY 8    /* connections without the shadow ray */
#define TDEFECT_FREE_FLIGHT_PDF 9       /* distances drawn with σt, weighted as if drawn with 0.9·σt */
#define TDEFECT_LIGHT_MEDIUM_NO_TRANSMITTANCE 10  /* light tracing: medium vertices reach the camera unattenuated */
#define TDEFECT_CMF_NO_NORMALISATION 11 /* the host's matching functions lack 1/∫ȳ (the kernel is unchanged) */
#define TDEFECT_HERO_PDF 12             /* hero wavelengths weighted NW/Σp: each as if it alone were sampled */
#define TDEFECT_DISPERSION_KEEPS_SECONDARIES 13  /* after a dispersive refraction the other wavelengths keep their
                                                  * throughput along the hero's direction */

#define K_RECTANGLE 0
#define K_DISK 1
#define K_TRIANGLE 2
#define K_SPHERE 3
#define B_DIFFUSE 0
#define B_MIRROR 1
#define B_DIELECTRIC 2
#define B_NULL 3                /* an index-matched boundary of a medium: rays pass straight through */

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
#define W_CAUCHY_B 23           /* spectral scenes: η(λ) = W_ETA + W_CAUCHY_B/λ² (nm), Cauchy's dispersion */
#define W_TWO 26
#define W_LE 27
#define W_LIGHT 30
#define W_INV_AREA 31
/* light record: prim index (-1: point light), position (3), intensity (3), a point light's medium (-1: none) */
#define LIGHT_WORDS 8
/* medium record (HAS_MEDIUM): σt (3), σs (3), g (Henyey–Greenstein; 0: isotropic), a pad; and per
 * primitive the media against its normal (interior) and on its side (exterior), -1: none */
#define MEDIUM_WORDS 8
#define M_SIGMA_T 0
#define M_SIGMA_S 3
#define M_G 6

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene
#define SCENE_ARG , scene
#define N_PRIMS_ ((int)scene[0])
#define N_LIGHTS_ ((int)scene[1])
#define N_PLANAR_ ((int)scene[2])
#define PRIM(i, w) scene[4 + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#define PMED(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + N_LIGHTS_ * LIGHT_WORDS + (i) * 2 + (w)]
#define MED(i, w) scene[4 + N_PRIMS_ * (PRIM_WORDS + 2) + N_LIGHTS_ * LIGHT_WORDS + (i) * MEDIUM_WORDS + (w)]
#else
#define SCENE_PARAM
#define SCENE_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_ N_PLANAR
#define PRIM(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#define PMED(i, w) PRIM_MEDIA[(i) * 2 + (w)]
#define MED(i, w) MEDIA[(i) * MEDIUM_WORDS + (w)]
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

/* ---- colour: RGB channels, or (HAS_SPECTRAL) a path's radiance at its NW wavelengths ----
 * Spectral scenes store spectra on a 1 nm grid of SPECTRUM_KNOTS knots from 360 nm
 * (SPECTRA, one row per spectrum; records hold a row index where RGB scenes hold a triple),
 * linear between knots, and the sRGB matching functions M·(x̄, ȳ, z̄)/∫ȳ on the same grid
 * (CMF_RGB): transport/spectral.py writes both from colour-science's data. A path's
 * wavelengths are kept as grid positions x = (λ − 360 nm)/1 nm. Wavelength-independent
 * sampling throughout (no dispersion, no spectral media): the NW wavelengths' path pdfs are
 * equal, so the balance heuristic over them weighs each by 1/NW. */
#ifndef HAS_SPECTRAL
#define HAS_SPECTRAL 0
#endif
#ifndef HAS_DISPERSION
#define HAS_DISPERSION 0        /* spectral scenes whose glass has η(λ) */
#endif
#if HAS_SPECTRAL
#ifndef NW
#define NW 4
#endif
#define SPECTRUM_SPAN ((float)(SPECTRUM_KNOTS - 1))
typedef struct { fv c[NW]; } col;
static inline col csplat(float x) { col r; for (int i = 0; i < NW; ++i) r.c[i] = (fv)(x); return r; }
static inline col cmul(col a, col b) { for (int i = 0; i < NW; ++i) a.c[i] *= b.c[i]; return a; }
static inline col cscale(col a, fv s) { for (int i = 0; i < NW; ++i) a.c[i] *= s; return a; }
static inline col cadd(col a, col b) { for (int i = 0; i < NW; ++i) a.c[i] += b.c[i]; return a; }
static inline col cmadd(col a, fv s, col b) { for (int i = 0; i < NW; ++i) a.c[i] = fma(a.c[i], s, b.c[i]); return a; }
static inline col csel(col a, col b, mv m) { for (int i = 0; i < NW; ++i) a.c[i] = select(a.c[i], b.c[i], m); return a; }
static inline fv cmax(col a) { fv m = a.c[0]; for (int i = 1; i < NW; ++i) m = fmax(m, a.c[i]); return m; }
#define WL_PARAM , col wl
#define WL_ARG , wl

/* the first wavelength's pdf per unit grid position (1 nm): uniform, or (WL_VISIBLE) Mitsuba's
 * visible pdf C/cosh²(A(x − CENTRE)), whose CDF is a tanh */
static inline fv wavelength_pdf(fv x) {
#if WL_VISIBLE
  fv c = cosh(WL_A * (x - WL_CENTRE));
  return WL_C / (c * c);
#else
  return (fv)(1.0f / SPECTRUM_SPAN);
#endif
}

/* a lane's NW wavelengths from one uniform number: λ0 by wavelength_pdf, λk = λ0 + kΛ/NW
 * wrapped, so λk has pdf p(λk − kΛ/NW); *norm = 1/Σ_j p(λj), the balance heuristic's weight
 * over the NW wavelengths divided by each one's pdf (the same for all of them: they form one
 * rotated set), Wilkie et al. 2014 */
static inline col wavelengths(fv u, fv *norm) {
  col x;
#if WL_VISIBLE
  fv x0 = WL_CENTRE + atanh(WL_T0 + u * (WL_T1 - WL_T0)) / WL_A;
  x0 = clamp(x0, (fv)(0.0f), (fv)(SPECTRUM_SPAN * 0.99999994f));
#else
  fv x0 = u * SPECTRUM_SPAN;
#endif
  fv p = (fv)(0.0f);
  for (int i = 0; i < NW; ++i) {
    fv xi = x0 + (float)i * (SPECTRUM_SPAN / (float)NW);
    x.c[i] = select(xi, xi - SPECTRUM_SPAN, xi >= SPECTRUM_SPAN);
    p += wavelength_pdf(x.c[i]);
  }
#if DEFECT == TDEFECT_HERO_PDF
  *norm = (float)NW / p;
#else
  *norm = 1.0f / p;
#endif
  return x;
}

/* each lane's spectrum (its row of SPECTRA) at its NW grid positions, linearly; one pass over
 * the lanes for all wavelengths */
static inline col spectrum_at(fv row, col wl) {
  float r_[LANES], x_[NW][LANES], o_[NW][LANES];
  MCH_PASTE(vstore, LANES)(row, 0, r_);
  for (int i = 0; i < NW; ++i) MCH_PASTE(vstore, LANES)(wl.c[i], 0, x_[i]);
  for (int l_ = 0; l_ < LANES; ++l_) {
    __constant const float *t = SPECTRA + (int)r_[l_] * SPECTRUM_KNOTS;
    for (int i = 0; i < NW; ++i) {
      int k = min((int)x_[i][l_], SPECTRUM_KNOTS - 2);
      float f = x_[i][l_] - (float)k;
      o_[i][l_] = fma(f, t[k + 1] - t[k], t[k]);
    }
  }
  col r;
  for (int i = 0; i < NW; ++i) r.c[i] = MCH_PASTE(vload, LANES)(0, o_[i]);
  return r;
}
#define COLOUR_AT(out, idx, REC, w) do { fv row_; GATHER(row_, idx, REC(j, w)); out = spectrum_at(row_, wl); } while (0)

/* dispersion: η at wavelength grid position x of a record's Cauchy coefficients */
static inline fv cauchy_eta(fv a, fv b, fv x) {
  fv lam = x + (float)SPECTRUM_LAMBDA_MIN;
  return a + b / (lam * lam);
}

/* the path's linear sRGB: Σ_k L(λk) c̄(λk) / Σ_j p(λj) (norm, from wavelengths) */
static inline v3 to_rgb(col L, col wl, fv norm) {
  float x_[NW][LANES], L_[NW][LANES], o_[3][LANES];
  for (int i = 0; i < NW; ++i) {
    MCH_PASTE(vstore, LANES)(wl.c[i], 0, x_[i]);
    MCH_PASTE(vstore, LANES)(L.c[i], 0, L_[i]);
  }
  for (int l_ = 0; l_ < LANES; ++l_) {
    float r = 0.0f, g = 0.0f, b = 0.0f;
    for (int i = 0; i < NW; ++i) {
      int k = min((int)x_[i][l_], SPECTRUM_KNOTS - 2);
      float f = x_[i][l_] - (float)k, v = L_[i][l_];
      __constant const float *t = CMF_RGB + 3 * k;
      r = fma(v, fma(f, t[3] - t[0], t[0]), r);
      g = fma(v, fma(f, t[4] - t[1], t[1]), g);
      b = fma(v, fma(f, t[5] - t[2], t[2]), b);
    }
    o_[0][l_] = r; o_[1][l_] = g; o_[2][l_] = b;
  }
  return scale3(V3(MCH_PASTE(vload, LANES)(0, o_[0]), MCH_PASTE(vload, LANES)(0, o_[1]),
                   MCH_PASTE(vload, LANES)(0, o_[2])), norm);
}
#else
typedef v3 col;
#define csplat(x) splat3(x, x, x)
#define cmul mul3
#define cscale scale3
#define cadd add3
#define cmadd madd3
#define csel sel3
#define cmax maxc3
#define WL_PARAM
#define WL_ARG
#define COLOUR_AT(out, idx, REC, w) GATHER3(out, idx, REC, w)
#define to_rgb(L, wl, norm) (L)
#endif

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

#if HAS_MEDIUM
/* ---- homogeneous media ---- */

/* field w (M_SIGMA_T, M_SIGMA_S) of each lane's medium, 0 where it is in none */
static inline v3 medium_sigma(intv med, int w SCENE_PARAM) {
  v3 s;
  GATHER3(s, med, MED, w);
  return sel3(s, splat3(0.0f, 0.0f, 0.0f), med < 0);
}

/* e^{-σ s} per channel; a channel with σ = 0 passes any length, infinite ones too */
static inline fv tr1(fv sigma, fv s) { return mch_exp(-select(sigma * s, (fv)(0.0f), sigma == 0.0f)); }
static inline v3 tr3(v3 sigma, fv s) { return V3(tr1(sigma.x, s), tr1(sigma.y, s), tr1(sigma.z, s)); }

/* the medium a ray along d enters through primitive prim (normal n), as Mitsuba's
 * target_medium: the exterior on the normal's side, else the interior */
static inline intv medium_beyond(intv prim, v3 n, v3 d SCENE_PARAM) {
  fv in, ex;
  GATHER(in, prim, PMED(j, 0));
  GATHER(ex, prim, PMED(j, 1));
  return CONVERT(intv, select(in, ex, dot3(d, n) > 0.0f));
}
#endif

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

#if HAS_MEDIUM
/* the transmittance from o (on `self`, in medium med) to o + dist·d, through null boundaries:
 * the caller's occluded() has found whatever else is in the way */
static inline v3 transmittance(v3 o, v3 d, fv dist, intv self, intv med, mv on SCENE_PARAM) {
  v3 T = splat3(1.0f, 1.0f, 1.0f);
  fv t0 = (fv)(0.0f);
#if HAS_NULL
  for (int c = 0; c < 2 * N_PRIMS_ && ANY(on); ++c) {
    intv prim;
    v3 x = madd3(d, t0, o);
    fv t = nearest(x, d, self, &prim, 1 SCENE_ARG);
    mv cross = on & (prim >= 0) & (t0 + t < dist);
    if (!ANY(cross)) break;
    T = sel3(T, mul3(T, tr3(medium_sigma(med, M_SIGMA_T SCENE_ARG), t)), cross);
    v3 n = normal_at(prim, madd3(d, t, x) SCENE_ARG);
    med = select(med, medium_beyond(prim, n, d SCENE_ARG), cross);
    self = select(self, prim, cross);
    t0 = select(t0, t0 + t, cross);
    on = cross;
  }
#endif
  return mul3(T, tr3(medium_sigma(med, M_SIGMA_T SCENE_ARG), dist - t0));
}

/* the phase function at cos θ between the incoming and the outgoing direction, which is also
 * the pdf of sample_phase: Henyey–Greenstein with Mitsuba's sign (g > 0 forward), 1/(4π) at g = 0 */
static inline fv phase_eval(fv cos_t, fv g) {
#if HAS_HG
  fv den = 1.0f + g * g - 2.0f * g * cos_t;
  return (1.0f - g * g) * (0.25f * INV_PI) / (den * sqrt(den));
#else
  return (fv)(0.25f * INV_PI);
#endif
}

/* a free flight of lanes `inside` (each in its medium med) along a ray whose surface hit is *t
 * away, for transport.cl and light.cl alike (importance and radiance attenuate the same): the
 * distance drawn from the path's hero channel (drawn by u_channel at its first flight), and the
 * lanes that scatter before the surface come back, *t moved to their vertex. *beta gains the
 * transmittance (times σs at a scattering) over the growth of the path's pdf averaged over the
 * channels; *rel keeps the channels' path pdfs relative to their largest. */
static inline mv free_flight(intv med, mv inside, fv u_channel, fv u_dist, fv *t, intv *hero, v3 *beta, v3 *rel
                             SCENE_PARAM) {
  v3 st = medium_sigma(med, M_SIGMA_T SCENE_ARG), ss = medium_sigma(med, M_SIGMA_S SCENE_ARG);
  *hero = select(*hero, min(CONVERT(intv, 3.0f * u_channel), (intv)(2)), inside & (*hero < 0));
  mv h1 = *hero == 1, h2 = *hero == 2;
  fv sc = select(select(st.x, st.y, h1), st.z, h2);
  fv ts = -mch_log(u_dist) / sc;                     /* infinite where the channel's σt is 0 */
  mv vol = inside & (ts < *t);
  *t = select(*t, ts, vol);
#if DEFECT == TDEFECT_FREE_FLIGHT_PDF
  v3 sp = scale3(st, 0.9f);
#else
  v3 sp = st;
#endif
  /* each channel's pdf of what happened: σt e^{-σt t} for a scattering, e^{-σt t} for passing */
  v3 tp = tr3(sp, *t), tr = tr3(st, *t);
  v3 pc = mul3(*rel, sel3(tp, mul3(sp, tp), vol));
  fv before = rel->x + rel->y + rel->z, after = pc.x + pc.y + pc.z, top = maxc3(pc);
  v3 wgt = sel3(tr, mul3(ss, tr), vol);
  *beta = sel3(*beta, scale3(mul3(*beta, wgt), select((fv)(0.0f), before / after, after > 0.0f)), inside);
  *rel = sel3(*rel, scale3(pc, 1.0f / top), inside & (top > 0.0f));
  return vol;
}

#define MEDIUM_BLOCK 0x80000000u        /* the medium's Philox block of iteration k, 2^31 + k */

/* the free flight of iteration k of every active lane in a medium, Philox stream (c0, c1) of the
 * kernel's: block 2^31 + k into *C (0 the channel, 1 the distance; 2, 3 are the phase sample's),
 * then free_flight; the lanes that scatter come back, and leave *hit */
static inline mv medium_flight(uintv c0, uintv c1, uintv k, uint case_key, uint k0, uint k1, intv med, mv active,
                               fv *t, mv *hit, intv *hero, v3 *beta, v3 *rel, philox4x32_10v_block *C SCENE_PARAM) {
  mv vol = (mv)(0);
  mv inside = active & (med >= 0);
  if (ANY(inside)) {
    *C = philox4x32_10v(c0, c1, MEDIUM_BLOCK | k, (uintv)(case_key), k0, k1);
    vol = free_flight(med, inside, u01_floatv(C->v[0]), u01_floatv(C->v[1]), t, hero, beta, rel SCENE_ARG);
    *hit &= ~vol;
  }
  return vol;
}

#define NULL_EDGE_STEP 1e-5f    /* how far a ray caught on an edge of null faces steps past it */

/* lanes whose hit is a null boundary: the ray passes on, with no vertex and no depth */
static inline mv null_crossing(intv prim, mv hit SCENE_PARAM) {
#if HAS_NULL
  fv b0;
  GATHER(b0, prim, PRIM(j, W_BSDF));
  return hit & (b0 == (fv)(B_NULL));
#else
  return (mv)(0);
#endif
}

/* a direction around d drawn exactly from the phase function (HG by inverting its cdf in cos θ) */
static inline v3 sample_phase(v3 d, fv g, fv u1, fv u2, fv *pdf) {
  fv ct = 1.0f - 2.0f * u1;
#if HAS_HG
  fv sq = (1.0f - g * g) / (1.0f - g + 2.0f * g * u1);
  ct = select(ct, clamp((1.0f + g * g - sq * sq) / (2.0f * g), -1.0f, 1.0f), g != 0.0f);
#endif
  fv st = sqrt(fmax(0.0f, 1.0f - ct * ct)), phi = 2.0f * PI_F * u2;
  v3 t, b;
  frame(d, &t, &b);
  *pdf = phase_eval(ct, g);
  return normalize3(add3(add3(scale3(t, st * mch_cos(phi)), scale3(b, st * mch_sin(phi))), scale3(d, ct)));
}
#endif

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

/* a point y on light primitive li (of kind `kind`) uniform by area: the square, disk
 * (concentric map) or triangle of a planar primitive, or the whole sphere */
static inline v3 sample_light_area(intv li, fv kind, fv u1, fv u2 SCENE_PARAM) {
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
  v3 y = madd3(e2, b, madd3(e1, a, o));
#if HAS_SPHERE_LIGHT
  mv sph = kind == (fv)(K_SPHERE);
  if (ANY(sph)) {
    fv r;
    GATHER(r, li, PRIM(j, W_RADIUS));
    fv z = 1.0f - 2.0f * u1, st = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 2.0f * PI_F * u2;
    y = sel3(y, madd3(V3(st * mch_cos(phi), st * mch_sin(phi), z), r, o), sph);
  }
#endif
  return y;
}

/* light l of the scene's lights, picked uniformly by us in [0, 1); its primitive (-1: a point light) */
static inline intv pick_light(fv us, intv *l SCENE_PARAM) {
  *l = min(CONVERT(intv, us * (float)N_LIGHTS_), (intv)(N_LIGHTS_ - 1));
  fv lif;
  GATHER(lif, *l, LIGHT(j, 0));
  return CONVERT(intv, lif);
}

#if HAS_DIELECTRIC
/* the dielectric's Fresnel choice for direction d arriving at normal n (cos_o = -d·n; eta is
 * η_inside / η_outside): the reflected direction where *reflect, else the refracted one, and
 * *e = η_i / η_t. Weight 1 either way; radiance carries (η_i/η_t)² on refraction, importance not */
/* the dielectric's Fresnel reflectance for cos_o = -d·n and eta = η_inside / η_outside, with
 * *e = η_i / η_t, *ci = |cos θ_i| and *ct = cos θ_t (0 under total internal reflection) */
static inline fv fresnel_dielectric(fv cos_o, fv eta, fv *e, fv *ci, fv *ct) {
  *ci = fabs(cos_o);
  *e = select(eta, 1.0f / eta, cos_o > 0.0f);
  fv s2 = *e * *e * (1.0f - *ci * *ci);
  *ct = sqrt(fmax(0.0f, 1.0f - s2));
  fv rs = (*e * *ci - *ct) / (*e * *ci + *ct), rp = (*ci - *e * *ct) / (*ci + *e * *ct);
  return select((fv)(1.0f), 0.5f * (rs * rs + rp * rp), s2 < 1.0f);
}

static inline v3 sample_dielectric(v3 d, v3 n, fv cos_o, fv eta, fv u, mv *reflect, fv *e) {
  mv entering = cos_o > 0.0f;
  fv ci, ct;
  fv F = fresnel_dielectric(cos_o, eta, e, &ci, &ct);
  v3 nf = sel3(neg3(n), n, entering);            /* on the side of wo */
  *reflect = u < F;
  v3 dr = madd3(nf, 2.0f * ci, d);
  v3 dt = normalize3(add3(scale3(d, *e), scale3(nf, *e * ci - ct)));
  return sel3(dt, dr, *reflect);
}
#endif

/* the BSDF's sampled continuation at a surface hit, for lanes `go` (transport.cl interleaves NEE
 * and media with these steps, so it keeps its own): the dielectric's Fresnel choice (by u0), the
 * mirror, or cosine sampling of the diffuse lobe (by u0, u1). n comes back turned where a
 * two-sided BSDF is seen from behind; lanes that cannot go on (a black BSDF, the back of a
 * one-sided one) leave go. weight is the throughput factor (refraction's (η_i/η_t)² left to the
 * caller: radiance has it, importance not), pdf_w the direction's pdf (1 for delta lobes). */
typedef struct { v3 dn, weight, n; fv pdf_w, e; mv go, diffuse, delta, refract, back; } scatter_t;

static inline scatter_t scatter_surface(intv prim, v3 d, v3 n, fv cos_in, mv go, fv u0, fv u1 SCENE_PARAM) {
  scatter_t r;
  fv bsdf;
  v3 refl;
  GATHER(bsdf, prim, PRIM(j, W_BSDF));
  GATHER3(refl, prim, PRIM, W_REFL);
  r.dn = d;
  r.weight = splat3(1.0f, 1.0f, 1.0f);
  r.e = (fv)(1.0f);
  r.refract = (mv)(0);
  mv diel = (mv)(0);
#if HAS_DIELECTRIC
  diel = go & (bsdf == (fv)(B_DIELECTRIC));
  if (ANY(diel)) {
    fv eta;
    GATHER(eta, prim, PRIM(j, W_ETA));
    mv reflect;
    r.dn = sel3(r.dn, sample_dielectric(d, n, cos_in, eta, u0, &reflect, &r.e), diel);
    r.refract = diel & ~reflect;
  }
#endif
  mv back = go & ~diel & (cos_in <= 0.0f);
#if HAS_TWO_SIDED
  fv two;
  GATHER(two, prim, PRIM(j, W_TWO));
  mv turn = back & (two != 0.0f);
  n = sel3(n, neg3(n), turn);
  back &= ~turn;
#endif
  go &= ~back;
  r.back = back;
  mv mirror = (mv)(0);
#if HAS_MIRROR
  mirror = go & (bsdf == (fv)(B_MIRROR));
  r.dn = sel3(r.dn, madd3(n, 2.0f * fabs(cos_in), d), mirror);
  r.weight = sel3(r.weight, refl, mirror);
#endif
  mv diffuse = go & (bsdf == (fv)(B_DIFFUSE)) & (maxc3(refl) > 0.0f);
  fv c;
  v3 dd = sample_cosine_hemisphere(n, u0, u1, &c);
  r.dn = sel3(r.dn, dd, diffuse);
  r.weight = sel3(r.weight, refl, diffuse);
  r.pdf_w = select(select((fv)(0.0f), c * INV_PI, diffuse), (fv)(1.0f), mirror | diel);
  r.go = diffuse | mirror | diel;
  r.diffuse = diffuse;
  r.delta = mirror | diel;
  r.n = n;
  return r;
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
    GATHER3(pos, e.l, LIGHT, 1);
    GATHER3(I, e.l, LIGHT, 4);
    fv z = 1.0f - 2.0f * u3, st = sqrt(fmax(0.0f, 1.0f - z * z)), phi = 2.0f * PI_F * u4;
    e.y = sel3(e.y, pos, e.point);
    e.ny = sel3(e.ny, splat3(0.0f, 0.0f, 0.0f), e.point);
    e.w = sel3(e.w, V3(st * mch_cos(phi), st * mch_sin(phi), z), e.point);
    e.Le = sel3(e.Le, I, e.point);
    e.cos_w = select(e.cos_w, (fv)(1.0f), e.point);
    e.pdf_w = select(e.pdf_w, (fv)(0.25f * INV_PI), e.point);
  }
#endif
  return e;
}

/* the film: rays through film positions (fx, fy) in pixels, per lane */
static inline v3 camera_ray(fv fx, fv fy) {
  fv x = (2.0f * fx / (float)WIDTH - 1.0f) * CAM_HX;
  fv y = (1.0f - 2.0f * fy / (float)HEIGHT) * CAM_HY;
  float3 r = CAM_RIGHT, u = CAM_UP, f = CAM_FORWARD;
  return normalize3(V3(x * r.x + y * u.x + f.x, x * r.y + y * u.y + f.y, x * r.z + y * u.z + f.z));
}

#define FILM_AREA (4.0f * CAM_HX * CAM_HY)     /* at distance 1 */

/* the connection of lanes `on` at x (normal n on the side light leaves) to the camera: the pixel
 * (-1: none) and the factor 1/(d² A_pix cos³ θ_c), the camera's importance 1/(A_pix cos⁴ θ_c)
 * times cos θ_c / d²; x's cosine towards the camera in *cos_x and the camera's direction pdf
 * 1/(A_film cos³ θ_c) in *pdf_cam */
static inline intv camera_connection(v3 x, v3 n, intv self, mv on, fv *factor, fv *cos_x, fv *pdf_cam SCENE_PARAM) {
  const float3 c = CAM_ORIGIN, r = CAM_RIGHT, u = CAM_UP, f = CAM_FORWARD;
  v3 w = sub3(splat3(c.x, c.y, c.z), x);
  fv d2 = dot3(w, w), dist = sqrt(d2);
  w = scale3(w, 1.0f / dist);                       /* x -> camera */
  fv ct = -(w.x * f.x + w.y * f.y + w.z * f.z);     /* cos θ_c */
  fv sx = -(w.x * r.x + w.y * r.y + w.z * r.z) / ct, sy = -(w.x * u.x + w.y * u.y + w.z * u.z) / ct;
  fv fx = (sx / CAM_HX + 1.0f) * (0.5f * (float)WIDTH), fy = (1.0f - sy / CAM_HY) * (0.5f * (float)HEIGHT);
  *cos_x = dot3(w, n);
  mv ok = on & (ct > 0.0f) & (*cos_x > 0.0f) & (fx >= 0.0f) & (fx < (float)WIDTH) & (fy >= 0.0f) &
          (fy < (float)HEIGHT);
  if (ANY(ok)) ok &= ~occluded(x, w, dist, (intv)(-1), self, ok SCENE_ARG);
  fv c3 = ct * ct * ct;
#if DEFECT == TDEFECT_LIGHT_NO_COS3
  *factor = (float)(WIDTH * HEIGHT) / (d2 * FILM_AREA);
#else
  *factor = (float)(WIDTH * HEIGHT) / (d2 * FILM_AREA * c3);
#endif
  *pdf_cam = 1.0f / (FILM_AREA * c3);
  intv px = min(CONVERT(intv, fx), (intv)(WIDTH - 1)), py = min(CONVERT(intv, fy), (intv)(HEIGHT - 1));
  return select((intv)(-1), py * (int)WIDTH + px, ok);
}

#if HAS_MEDIUM
/* the transmittance from x (on `self`, in medium med) to the camera, for lanes `on`: what a
 * camera connection (camera_connection has found the occluders) multiplies by in a medium */
static inline v3 camera_transmittance(v3 x, intv self, intv med, mv on SCENE_PARAM) {
  const float3 c = CAM_ORIGIN;
  v3 w = sub3(splat3(c.x, c.y, c.z), x);
  fv dist = sqrt(dot3(w, w));
  return transmittance(x, scale3(w, 1.0f / dist), dist, self, med, on SCENE_ARG);
}
#endif

/* add each lane's contribution to its pixel (-1: none) of a batch image that only this work-item
 * writes, lanes in order; non-finite contributions are dropped and counted */
static inline void splat(__global double *img, intv pixel, v3 c, uintv *bad) {
  mv fin = isfinite(c.x) & isfinite(c.y) & isfinite(c.z);
  *bad -= CONVERT(uintv, (pixel >= 0) & ~fin);
  intv where = select((intv)(-1), pixel, fin);
  if (!ANY(where >= 0)) return;
  int p_[LANES];
  float x_[LANES], y_[LANES], z_[LANES];
  MCH_PASTE(vstore, LANES)(where, 0, p_);
  MCH_PASTE(vstore, LANES)(c.x, 0, x_);
  MCH_PASTE(vstore, LANES)(c.y, 0, y_);
  MCH_PASTE(vstore, LANES)(c.z, 0, z_);
  for (int l = 0; l < LANES; ++l)
    if (p_[l] >= 0) {
      __global double *q = img + 3 * (size_t)p_[l];
      q[0] += (double)x_[l]; q[1] += (double)y_[l]; q[2] += (double)z_[l];
    }
}

#endif
