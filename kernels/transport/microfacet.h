/* microfacet.h: GGX and Beckmann microfacet models and the rough conductor and rough dielectric
 * BSDFs, after Mitsuba 3 (include/mitsuba/render/microfacet.h, fresnel.h,
 * src/bsdfs/roughconductor.cpp, roughdielectric.cpp), for LANES lanes (1 included).
 *
 * Conventions (Mitsuba's): vectors in the local shading frame, normal = +z. wi points to where
 * the path came from (the camera side when tracing radiance: Mitsuba's si.wi), wo to where it
 * goes; both point away from the surface. Every *_eval returns f(wi, wo)·|cos θ_o| (Mitsuba's
 * eval), every *_pdf the density of wo per solid angle, every *_sample a wo, its pdf and its
 * weight f·|cos θ_o|/pdf computed as Mitsuba computes it (F·G1(wo) for the conductor, G1(wo)
 * times the lobe's factor for the dielectric). A sample that failed has pdf 0 and weight 0.
 * The dielectric's eta is η_int / η_ext (the normal points outside); `radiance` != 0 gives
 * radiance transport, whose refraction carries (η_wi/η_wo)², the path going from wi's medium
 * into wo's (Mitsuba's inv_eta² in eval, eta_ti² in sample); 0 gives importance, without it.
 * Reciprocity: conductor f(wi,wo) = f(wo,wi); dielectric, radiance f(wi,wo)/η_wi² = f(wo,wi)/η_wo²
 * (importance: /η_wo², /η_wi²), f without the cosine.
 *
 * Which Mitsuba function each mirrors:
 *   ggx_D, beckmann_D, microfacet_D     MicrofacetDistribution::eval
 *   smith_G1                            MicrofacetDistribution::smith_g1
 *   smith_G                             MicrofacetDistribution::G (separable G1·G1)
 *   sample_visible_normal               MicrofacetDistribution::sample (sample_visible = true,
 *                                       sample_visible_11: GGX by Heitz 2018's hemisphere warp,
 *                                       Beckmann by Mitsuba's numerical inversion with erfinv)
 *   visible_normal_pdf                  MicrofacetDistribution::pdf (sample_visible = true)
 *   fresnel_conductor                   fresnel_conductor (one channel)
 *   fresnel_interface                   fresnel (dielectric: F, cos θ_t, η_it, η_ti)
 *   roughconductor_eval/pdf/sample      RoughConductor::eval/pdf/sample (F per RGB channel;
 *                                       specular_reflectance is the caller's factor)
 *   roughdielectric_eval/pdf/sample     RoughDielectric::eval/pdf/sample (sample_visible; the
 *                                       specular_reflectance/_transmittance factors the caller's)
 * One departure: Beckmann's G1 is the exact 1/(1 + Λ) with Λ(a) = (erf a − 1)/2 + e^{−a²}/(2a√π),
 * where Mitsuba uses a rational fit (< 0.35 % off): with the fit, visible_normal_pdf is not the
 * density sample_visible_normal draws from. MICROFACET_BECKMANN_RATIONAL = 1 gives Mitsuba's fit.
 *
 * Knobs (-D) for broken twins, 0 (correct) by default:
 *   MICROFACET_G = 1          the height-correlated G2 = 1/(1 + Λ(wi) + Λ(wo)) in place of G1·G1
 *                             (eval, and the sample's weight G2/G1(wi))
 *   MICROFACET_JACOBIAN = 1   the dielectric's refraction term without its η² (eval)
 *   MICROFACET_FRESNEL_SIDE = 1  the dielectric's F taken as if wi were always outside
 * A mask from a comparison is -1 per true lane of a vector and 1 at LANES = 1: masks are
 * negated as `m == 0` or `a & ~b`, never a bare ~m.
 */
#ifndef MCH_TRANSPORT_MICROFACET_H
#define MCH_TRANSPORT_MICROFACET_H

#include "mathf.h"
#include "lanes.h"

#ifndef MICROFACET_G
#define MICROFACET_G 0
#endif
#ifndef MICROFACET_JACOBIAN
#define MICROFACET_JACOBIAN 0
#endif
#ifndef MICROFACET_FRESNEL_SIDE
#define MICROFACET_FRESNEL_SIDE 0
#endif
#ifndef MICROFACET_BECKMANN_RATIONAL
#define MICROFACET_BECKMANN_RATIONAL 0
#endif

#define INV_SQRT_PI 0.56418958354775628f

/* a comparison as a select() mask: scalar comparisons give int, which a double's select (long) refuses */
#if LANES == 1
#define MF_MASK(c) ((mv)(c))
#else
#define MF_MASK(c) (c)
#endif
#define MFC(x) ((fv)(x))     /* a constant in REAL's precision */

/* a distribution per lane: roughness along x and y of the frame (Mitsuba clamps both to ≥ 1e-4;
 * the caller does), GGX in lanes where ggx, Beckmann elsewhere */
typedef struct { fv alpha_u, alpha_v; mv ggx; } microfacet_t;

static inline fv sqr(fv x) { return x * x; }
static inline fv safe_sqrt(fv x) { return sqrt(fmax(x, MFC(0.0f))); }
static inline fv mulsign(fv x, fv s) { return select(x, -x, MF_MASK(s < 0.0f)); }
static inline v3 mulsign3(v3 a, fv s) { return V3(mulsign(a.x, s), mulsign(a.y, s), mulsign(a.z, s)); }
static inline v3 reflect_about(v3 wi, v3 m) { return sub3(scale3(m, 2.0f * dot3(wi, m)), wi); }

/* ---- distributions of normals D(m) ---- */
static inline fv ggx_D(v3 m, fv au, fv av) {
  fv r = 1.0f / (PI_F * au * av * sqr(sqr(m.x / au) + sqr(m.y / av) + sqr(m.z)));
  return select((fv)(0.0f), r, MF_MASK(r * m.z > 1e-20f));
}

static inline fv beckmann_D(v3 m, fv au, fv av) {
  fv c2 = sqr(m.z);
  fv r = exp(-(sqr(m.x / au) + sqr(m.y / av)) / c2) / (PI_F * au * av * sqr(c2));
  return select((fv)(0.0f), r, MF_MASK(r * m.z > 1e-20f));
}

static inline fv microfacet_D(microfacet_t d, v3 m) {
  fv r = (fv)(0.0f);
  if (ANY(d.ggx)) r = ggx_D(m, d.alpha_u, d.alpha_v);
  if (ANY(d.ggx == 0)) r = select(beckmann_D(m, d.alpha_u, d.alpha_v), r, d.ggx);
  return r;
}

/* ---- Smith's masking ---- */
/* α² tan²θ of v, projected onto its azimuth's roughness */
static inline fv tan2_alpha(microfacet_t d, v3 v) {
  return (sqr(d.alpha_u * v.x) + sqr(d.alpha_v * v.y)) / sqr(v.z);
}

static inline fv beckmann_lambda(fv t) {
  fv a = rsqrt(t);
  return 0.5f * (erf(a) - 1.0f) + exp(-a * a) / (2.0f * a) * INV_SQRT_PI;
}

/* Λ(v), for the height-correlated twin (0 where v is the normal) */
static inline fv smith_lambda(microfacet_t d, v3 v) {
  fv t = tan2_alpha(d, v), r = (fv)(0.0f);
  if (ANY(d.ggx)) r = 0.5f * (sqrt(1.0f + t) - 1.0f);
  if (ANY(d.ggx == 0)) r = select(beckmann_lambda(t), r, d.ggx);
  return select(r, (fv)(0.0f), MF_MASK(t == 0.0f));
}

/* G1(v, m), 0 where v sees the back of m from the front of the surface or the reverse */
static inline fv smith_G1(microfacet_t d, v3 v, v3 m) {
  fv xy = sqr(d.alpha_u * v.x) + sqr(d.alpha_v * v.y), t = xy / sqr(v.z), r = (fv)(0.0f);
  if (ANY(d.ggx)) r = 2.0f / (1.0f + sqrt(1.0f + t));
  if (ANY(d.ggx == 0)) {
#if MICROFACET_BECKMANN_RATIONAL
    fv a = rsqrt(t), a2 = a * a;
    fv b = select((3.535f * a + 2.181f * a2) / (1.0f + 2.276f * a + 2.577f * a2), (fv)(1.0f), a >= 1.6f);
#else
    fv b = 1.0f / (1.0f + beckmann_lambda(t));
#endif
    r = select(b, r, d.ggx);
  }
  r = select(r, (fv)(1.0f), MF_MASK(xy == 0.0f));
  return select(r, (fv)(0.0f), MF_MASK(dot3(v, m) * v.z <= 0.0f));
}

/* G2(wi, wo, m): Mitsuba's separable G1(wi)·G1(wo) (the twin: height-correlated) */
static inline fv smith_G(microfacet_t d, v3 wi, v3 wo, v3 m) {
#if MICROFACET_G == 1
  mv seen = (dot3(wi, m) * wi.z > 0.0f) & (dot3(wo, m) * wo.z > 0.0f);
  return select((fv)(0.0f), 1.0f / (1.0f + smith_lambda(d, wi) + smith_lambda(d, wo)), seen);
#else
  return smith_G1(d, wi, m) * smith_G1(d, wo, m);
#endif
}

/* the sample's G2/G1(wi) (m drawn from D_wi): G1(wo) where G is separable */
static inline fv sample_G_ratio(microfacet_t d, v3 wi, v3 wo, v3 m) {
#if MICROFACET_G == 1
  return smith_G(d, wi, wo, m) / smith_G1(d, wi, m);
#else
  return smith_G1(d, wo, m);
#endif
}

/* ---- visible normals ---- */
/* erf⁻¹ in single precision (Giles 2010, "Approximating the erfinv function") */
static inline fv erfinv_f(fv x) {
  fv w = -log((1.0f - x) * (1.0f + x));
  fv a = w - 2.5f;
  fv p = (fv)(2.81022636e-08f);
  p = fma(p, a, MFC(3.43273939e-07f)); p = fma(p, a, MFC(-3.5233877e-06f)); p = fma(p, a, MFC(-4.39150654e-06f));
  p = fma(p, a, MFC(0.00021858087f)); p = fma(p, a, MFC(-0.00125372503f)); p = fma(p, a, MFC(-0.00417768164f));
  p = fma(p, a, MFC(0.246640727f)); p = fma(p, a, MFC(1.50140941f));
  fv b = sqrt(w) - 3.0f;
  fv q = (fv)(-0.000200214257f);
  q = fma(q, b, MFC(0.000100950558f)); q = fma(q, b, MFC(0.00134934322f)); q = fma(q, b, MFC(-0.00367342844f));
  q = fma(q, b, MFC(0.00573950773f)); q = fma(q, b, MFC(-0.0076224613f)); q = fma(q, b, MFC(0.00943887047f));
  q = fma(q, b, MFC(1.00167406f)); q = fma(q, b, MFC(2.83297682f));
  return select(q, p, MF_MASK(w < 5.0f)) * x;
}

/* Shirley and Chiu's concentric map of [0,1)² onto the unit disk, as Mitsuba writes it */
static inline void square_to_disk_concentric(fv u0, fv u1, fv *px, fv *py) {
  fv x = fma((fv)(2.0f), u0, (fv)(-1.0f)), y = fma((fv)(2.0f), u1, (fv)(-1.0f));
  mv zero = (x == 0.0f) & (y == 0.0f), q13 = fabs(x) < fabs(y);
  fv r = select(x, y, q13), rp = select(y, x, q13);
  fv phi = 0.25f * PI_F * rp / r;
  phi = select(phi, 0.5f * PI_F - phi, q13);
  phi = select(phi, (fv)(0.0f), zero);
  *px = r * mch_cos(phi);
  *py = r * mch_sin(phi);
}

/* slopes of a visible normal of the unit-roughness distribution seen at cos θ_i = c
 * (Mitsuba's sample_visible_11) */
static inline void ggx_visible_slopes(fv c, fv u0, fv u1, fv *sx, fv *sy) {
  fv px, py;
  square_to_disk_concentric(u0, u1, &px, &py);
  fv s = 0.5f * (1.0f + c);
  fv a = safe_sqrt(1.0f - px * px);
  py = fma(py, s, a - a * s);                      /* lerp(a, py, s) */
  fv z = safe_sqrt(1.0f - px * px - py * py);
  fv si = safe_sqrt(1.0f - c * c);
  fv norm = 1.0f / fma(si, py, c * z);
  *sx = (c * py - si * z) * norm;
  *sy = px * norm;
}

static inline void beckmann_visible_slopes(fv c, fv u0, fv u1, fv *sx, fv *sy) {
  fv tan_i = safe_sqrt(1.0f - c * c) / c, cot_i = 1.0f / tan_i;
  fv maxval = erf(cot_i);
  u0 = fmax(fmin(u0, MFC(1.0f - 1e-6f)), MFC(1e-6f));
  u1 = fmax(fmin(u1, MFC(1.0f - 1e-6f)), MFC(1e-6f));
  fv x = maxval - (maxval + 1.0f) * erf(sqrt(-log(u0)));
  u0 *= 1.0f + maxval + INV_SQRT_PI * tan_i * exp(-cot_i * cot_i);
  for (int i = 0; i < 3; ++i) {
    fv slope = erfinv_f(x);
    fv value = 1.0f + x + INV_SQRT_PI * tan_i * exp(-slope * slope) - u0;
    x -= value / (1.0f - slope * tan_i);
  }
  *sx = erfinv_f(x);
  *sy = erfinv_f(fma((fv)(2.0f), u1, (fv)(-1.0f)));
}

/* D_wi(m) = G1(wi, m) max(0, wi·m) D(m) / cos θ_i, for wi.z > 0 */
static inline fv visible_normal_pdf(microfacet_t d, v3 wi, v3 m) {
  return microfacet_D(d, m) * smith_G1(d, wi, m) * fabs(dot3(wi, m)) / wi.z;
}

/* a normal m drawn from D_wi (wi.z > 0), *pdf its density D_wi(m) */
static inline v3 sample_visible_normal(microfacet_t d, v3 wi, fv u0, fv u1, fv *pdf) {
  v3 wp = normalize3(V3(d.alpha_u * wi.x, d.alpha_v * wi.y, wi.z));   /* the stretched wi */
  fv s2 = wp.x * wp.x + wp.y * wp.y, inv = rsqrt(s2);
  mv pole = fabs(s2) <= 4.0f * 0x1p-24f;
  fv cos_phi = select(clamp(wp.x * inv, MFC(-1.0f), MFC(1.0f)), (fv)(1.0f), pole);
  fv sin_phi = select(clamp(wp.y * inv, MFC(-1.0f), MFC(1.0f)), (fv)(0.0f), pole);
  fv sx = (fv)(0.0f), sy = (fv)(0.0f);
  if (ANY(d.ggx)) ggx_visible_slopes(wp.z, u0, u1, &sx, &sy);
  if (ANY(d.ggx == 0)) {
    fv bx, by;
    beckmann_visible_slopes(wp.z, u0, u1, &bx, &by);
    sx = select(bx, sx, d.ggx);
    sy = select(by, sy, d.ggx);
  }
  fv tx = (cos_phi * sx - sin_phi * sy) * d.alpha_u;         /* rotated back, unstretched */
  fv ty = (sin_phi * sx + cos_phi * sy) * d.alpha_v;
  v3 m = normalize3(V3(-tx, -ty, (fv)(1.0f)));
  *pdf = visible_normal_pdf(d, wi, m);
  return m;
}

/* ---- Fresnel ---- */
/* a conductor of complex index eta + i k seen at cos θ_i > 0 (Moeller's Optics, as Mitsuba) */
static inline fv fresnel_conductor(fv c, fv eta, fv k) {
  fv c2 = c * c, s2 = 1.0f - c2, s4 = s2 * s2;
  fv t1 = eta * eta - k * k - s2;
  fv a2b2 = safe_sqrt(t1 * t1 + 4.0f * k * k * eta * eta);
  fv a = safe_sqrt(0.5f * (a2b2 + t1));
  fv term1 = a2b2 + c2, term2 = 2.0f * c * a;
  fv rs = (term1 - term2) / (term1 + term2);
  fv term3 = a2b2 * c2 + s4, term4 = term2 * s2;
  fv rp = rs * (term3 - term4) / (term3 + term4);
  return 0.5f * (rs + rp);
}

static inline v3 fresnel_conductor3(fv c, v3 eta, v3 k) {
  return V3(fresnel_conductor(c, eta.x, k.x), fresnel_conductor(c, eta.y, k.y), fresnel_conductor(c, eta.z, k.z));
}

/* a dielectric interface of relative index eta (inside / outside) seen at cos θ_i = c (c < 0:
 * from inside): F, and *cos_t (signed: opposite c; 0 under total internal reflection),
 * *eta_it = η_t/η_i and *eta_ti = η_i/η_t along the direction of travel */
static inline fv fresnel_interface(fv c, fv eta, fv *cos_t, fv *eta_it, fv *eta_ti) {
  mv outside = c >= 0.0f;
  fv rcp_eta = 1.0f / eta;
  *eta_it = select(rcp_eta, eta, outside);
  *eta_ti = select(eta, rcp_eta, outside);
  fv ct2 = fma(-fma(-c, c, (fv)(1.0f)), *eta_ti * *eta_ti, (fv)(1.0f));
  fv ci = fabs(c), ct = safe_sqrt(ct2);
  mv matched = eta == 1.0f, special = matched | (ci == 0.0f);
  fv as = fma(-*eta_it, ct, ci) / fma(*eta_it, ct, ci);
  fv ap = fma(-*eta_it, ci, ct) / fma(*eta_it, ci, ct);
  fv r = 0.5f * (as * as + ap * ap);
  r = select(r, select((fv)(1.0f), (fv)(0.0f), matched), special);
  *cos_t = select(-ct, ct, MF_MASK(c < 0.0f));
  return r;
}

/* the dielectric's F at cos θ_i = c (the twin: as if from outside) */
static inline fv fresnel_rough(fv c, fv eta) {
  fv ct, eit, eti;
#if MICROFACET_FRESNEL_SIDE == 1
  c = fabs(c);
#endif
  return fresnel_interface(c, eta, &ct, &eit, &eti);
}

/* ---- rough conductor ---- */
static inline v3 roughconductor_eval(microfacet_t d, v3 eta, v3 k, v3 wi, v3 wo) {
  mv active = (wi.z > 0.0f) & (wo.z > 0.0f);
  v3 h = normalize3(add3(wo, wi));
  fv D = microfacet_D(d, h);
  active &= D != 0.0f;
  fv value = D * smith_G(d, wi, wo, h) / (4.0f * wi.z);
  v3 F = fresnel_conductor3(dot3(wi, h), eta, k);
  return sel3(splat3(0.0f, 0.0f, 0.0f), scale3(F, value), active);
}

static inline fv roughconductor_pdf(microfacet_t d, v3 wi, v3 wo) {
  v3 m = normalize3(add3(wo, wi));
  mv active = (wi.z > 0.0f) & (wo.z > 0.0f) & (dot3(wi, m) > 0.0f) & (dot3(wo, m) > 0.0f);
  fv r = microfacet_D(d, m) * smith_G1(d, wi, m) / (4.0f * wi.z);
  return select((fv)(0.0f), r, active);
}

static inline v3 roughconductor_sample(microfacet_t d, v3 eta, v3 k, v3 wi, fv u0, fv u1, v3 *wo, fv *pdf) {
  mv active = wi.z > 0.0f;
  fv p;
  v3 m = sample_visible_normal(d, wi, u0, u1, &p);
  *wo = reflect_about(wi, m);
  active &= (p != 0.0f) & (wo->z > 0.0f);
  fv weight = sample_G_ratio(d, wi, *wo, m);
  p /= 4.0f * dot3(*wo, m);
  v3 F = fresnel_conductor3(dot3(wi, m), eta, k);
  *pdf = select((fv)(0.0f), p, active);
  return sel3(splat3(0.0f, 0.0f, 0.0f), scale3(F, weight), active);
}

/* ---- rough dielectric ---- */
/* the generalised half vector of (wi, wo), on the side of the normal, with *reflect and the
 * relative index *e = η_wo / η_wi */
static inline v3 dielectric_half(fv eta, v3 wi, v3 wo, mv *reflect, fv *e) {
  *reflect = wi.z * wo.z > 0.0f;
  *e = select(1.0f / eta, eta, MF_MASK(wi.z > 0.0f));
  v3 m = normalize3(add3(wi, scale3(wo, select(*e, (fv)(1.0f), *reflect))));
  return mulsign3(m, m.z);
}

/* |dω_o/dm|: 1/(4 wo·m) for reflection, e² |wo·m| / (wi·m + e wo·m)² for refraction */
static inline fv dielectric_jacobian(mv reflect, fv e, fv cim, fv com) {
  return fabs(select(e * e * com / sqr(cim + e * com), 1.0f / (4.0f * com), reflect));
}

static inline fv roughdielectric_eval(microfacet_t d, fv eta, v3 wi, v3 wo, int radiance) {
  mv reflect;
  fv e;
  v3 m = dielectric_half(eta, wi, wo, &reflect, &e);
  fv D = microfacet_D(d, m), cim = dot3(wi, m), com = dot3(wo, m);
  fv F = fresnel_rough(cim, eta);
  fv G = smith_G(d, wi, wo, m);
  fv fr = F * D * G / (4.0f * fabs(wi.z));
  fv scale = radiance ? 1.0f / (e * e) : (fv)(1.0f);
#if MICROFACET_JACOBIAN == 1
  fv ft = fabs(scale * (1.0f - F) * D * G * cim * com / (wi.z * sqr(cim + e * com)));
#else
  fv ft = fabs(scale * (1.0f - F) * D * G * e * e * cim * com / (wi.z * sqr(cim + e * com)));
#endif
  return select((fv)(0.0f), select(ft, fr, reflect), MF_MASK(wi.z != 0.0f));
}

static inline fv roughdielectric_pdf(microfacet_t d, fv eta, v3 wi, v3 wo) {
  mv reflect;
  fv e;
  v3 m = dielectric_half(eta, wi, wo, &reflect, &e);
  fv cim = dot3(wi, m), com = dot3(wo, m);
  mv active = (wi.z != 0.0f) & (cim * wi.z > 0.0f) & (com * wo.z > 0.0f);
  fv prob = visible_normal_pdf(d, mulsign3(wi, wi.z), m);
  fv F = fresnel_rough(cim, eta);
  prob *= select(1.0f - F, F, reflect);
  return select((fv)(0.0f), prob * dielectric_jacobian(reflect, e, cim, com), active);
}

/* u0 chooses the lobe (reflection where u0 ≤ F), u1, u2 the normal; *reflect the lobe, *eta_ti
 * η_i/η_t along the path where it refracts (1 where it reflects) */
static inline fv roughdielectric_sample(microfacet_t d, fv eta, v3 wi, fv u0, fv u1, fv u2, int radiance,
                                        v3 *wo, fv *pdf, mv *reflect, fv *eta_ti) {
  mv active = wi.z != 0.0f;
  fv p;
  v3 m = sample_visible_normal(d, mulsign3(wi, wi.z), u1, u2, &p);
  active &= p != 0.0f;
  fv cos_t, eit, eti, cim = dot3(wi, m);
  fv F = fresnel_interface(cim, eta, &cos_t, &eit, &eti);
#if MICROFACET_FRESNEL_SIDE == 1
  F = fresnel_rough(cim, eta);
#endif
  mv r = u0 <= F;
  p *= select(1.0f - F, F, r);
  fv bs_eta = select(eit, (fv)(1.0f), r);
  v3 wt = sub3(scale3(m, fma(cim, eti, cos_t)), scale3(wi, eti));      /* Mitsuba's refract */
  *wo = sel3(wt, reflect_about(wi, m), r);
  fv com = dot3(*wo, m);
  fv weight = select(radiance ? eti * eti : (fv)(1.0f), (fv)(1.0f), r);
  weight *= sample_G_ratio(d, wi, *wo, m);
  p *= dielectric_jacobian(r, bs_eta, cim, com);
  /* a wo on the wrong side for its lobe has weight 0 (G1); call it failed, as pdf() would */
  active &= select(MF_MASK(wi.z * wo->z < 0.0f), MF_MASK(wi.z * wo->z > 0.0f), r) & (weight > 0.0f);
  *reflect = r;
  *eta_ti = select(eti, (fv)(1.0f), r);
  *pdf = select((fv)(0.0f), p, active);
  return select((fv)(0.0f), weight, active);
}

#endif
