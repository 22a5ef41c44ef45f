/* bsdf.h: the surfaces' scattering: diffuse, mirror, dielectric (Fresnel), two-sided, and the
 * microfacet BSDFs of microfacet.h (HAS_ROUGH_CONDUCTOR, HAS_ROUGH_DIELECTRIC). */
#ifndef MCH_TRANSPORT_BSDF_H
#define MCH_TRANSPORT_BSDF_H

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
#include "sampling.h"

#if HAS_ROUGH_CONDUCTOR || HAS_ROUGH_DIELECTRIC
#define HAS_ROUGH 1
#if DEFECT == TDEFECT_MICROFACET_HEIGHT_CORRELATED_G
#define MICROFACET_G 1
#elif DEFECT == TDEFECT_ROUGH_JACOBIAN
#define MICROFACET_JACOBIAN 1
#elif DEFECT == TDEFECT_ROUGH_FRESNEL_SIDE
#define MICROFACET_FRESNEL_SIDE 1
#endif
#include "microfacet.h"

/* a rough surface at primitive prim: a conductor, or (lanes `dielectric`) a dielectric of
 * relative index ior = η_inside/η_outside; its parameters, specular_reflectance (refl) and the
 * shading frame (t, b, n) about its normal n, in which microfacet.h works: a conductor's normal
 * on the side it is seen from, a dielectric's the geometric one (its outside). The frame is
 * lanes.h's frame(n): α_u runs along t, which is not Mitsuba's dp/du (anisotropic scenes differ) */
typedef struct { microfacet_t d; v3 eta, k, refl, t, b, n; fv ior; mv dielectric; } rough_t;

static inline rough_t rough_at(intv prim, v3 n SCENE_PARAM) {
  rough_t r;
  fv ggx;
  GATHER(r.d.alpha_u, prim, PRIM(j, W_ALPHA));
  GATHER(r.d.alpha_v, prim, PRIM(j, W_ALPHA + 1));
  GATHER(ggx, prim, PRIM(j, W_GGX));
  r.d.ggx = ggx != 0.0f;
  r.dielectric = (mv)(0);
#if HAS_ROUGH_CONDUCTOR
  GATHER3(r.eta, prim, PRIM, W_COND_ETA);
  GATHER3(r.k, prim, PRIM, W_COND_K);
  GATHER3(r.refl, prim, PRIM, W_REFL);
#endif
#if HAS_ROUGH_DIELECTRIC
  fv bsdf;
  GATHER(bsdf, prim, PRIM(j, W_BSDF));
  GATHER(r.ior, prim, PRIM(j, W_ETA));
  r.dielectric = bsdf == (fv)(B_ROUGHDIELECTRIC);
#endif
  r.n = n;
  frame(n, &r.t, &r.b);
  return r;
}

static inline v3 rough_local(const rough_t *r, v3 w) { return V3(dot3(w, r->t), dot3(w, r->b), dot3(w, r->n)); }
static inline v3 rough_world(const rough_t *r, v3 w) { return madd3(r->t, w.x, madd3(r->b, w.y, scale3(r->n, w.z))); }

/* f·|cos θ_o| towards wo of light arriving from wi (both unit, pointing away from the surface):
 * a conductor's is the same either way, a dielectric's refraction carries (η_wi/η_wo)² when
 * `radiance` (camera paths), not for importance (light paths) */
static inline v3 rough_eval(const rough_t *r, v3 wi, v3 wo, int radiance) {
  v3 a = rough_local(r, wi), b = rough_local(r, wo), f = splat3(0.0f, 0.0f, 0.0f);
#if HAS_ROUGH_CONDUCTOR
  if (ANY(~r->dielectric)) f = mul3(r->refl, roughconductor_eval(r->d, r->eta, r->k, a, b));
#endif
#if HAS_ROUGH_DIELECTRIC
  if (ANY(r->dielectric)) {
    fv fd = roughdielectric_eval(r->d, r->ior, a, b, radiance);
    f = sel3(f, V3(fd, fd, fd), r->dielectric);
  }
#endif
  return f;
}

/* the pdf of sampling wo after arriving from wi */
static inline fv rough_pdf(const rough_t *r, v3 wi, v3 wo) {
  v3 a = rough_local(r, wi), b = rough_local(r, wo);
  fv p = (fv)(0.0f);
#if HAS_ROUGH_CONDUCTOR
  if (ANY(~r->dielectric)) p = roughconductor_pdf(r->d, a, b);
#endif
#if HAS_ROUGH_DIELECTRIC
  if (ANY(r->dielectric)) p = select(p, roughdielectric_pdf(r->d, r->ior, a, b), r->dielectric);
#endif
  return p;
}

/* a direction after arriving from wi, its pdf (0: failed) and weight f·|cos|/pdf (radiance as in
 * rough_eval); a dielectric chooses its lobe by ul, *refract where it refracts, *eta_ti = η_i/η_t
 * there (1 elsewhere) */
static inline v3 rough_sample(const rough_t *r, v3 wi, fv ul, fv u0, fv u1, int radiance, v3 *wo, fv *pdf,
                              mv *refract, fv *eta_ti) {
  v3 w = splat3(0.0f, 0.0f, 1.0f), wl = rough_local(r, wi), weight = splat3(0.0f, 0.0f, 0.0f);
  *pdf = (fv)(0.0f);
  *refract = (mv)(0);
  *eta_ti = (fv)(1.0f);
#if HAS_ROUGH_CONDUCTOR
  if (ANY(~r->dielectric)) weight = mul3(r->refl, roughconductor_sample(r->d, r->eta, r->k, wl, u0, u1, &w, pdf));
#endif
#if HAS_ROUGH_DIELECTRIC
  if (ANY(r->dielectric)) {
    v3 wd;
    fv pd, eti;
    mv refl;
    fv wt = roughdielectric_sample(r->d, r->ior, wl, ul, u0, u1, radiance, &wd, &pd, &refl, &eti);
    w = sel3(w, wd, r->dielectric);
    *pdf = select(*pdf, pd, r->dielectric);
    weight = sel3(weight, V3(wt, wt, wt), r->dielectric);
    *refract = r->dielectric & ~refl & (pd > 0.0f);
    *eta_ti = select((fv)(1.0f), eti, *refract);
  }
#endif
  /* unit to rounding, which a path's next directions would inherit and compound: the sphere's
   * chord (intersect.h) takes |d| = 1, and points drifting off it bias next-event estimation
   * (measured: -0.3 % in a rough furnace of albedo 0.8) */
  *wo = normalize3(rough_world(r, w));
  return weight;
}
#endif

/* scatter_surface's extra number: the rough dielectric's lobe choice */
#if HAS_ROUGH_DIELECTRIC
#define LOBE_PARAM , fv ul
#define LOBE_ARG(u) , (u)
#else
#define LOBE_PARAM
#define LOBE_ARG(u)
#endif

#if HAS_DIELECTRIC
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

/* the dielectric's Fresnel choice for direction d arriving at normal n (cos_o = -d·n; eta is
 * η_inside / η_outside): the reflected direction where *reflect, else the refracted one, and
 * *e = η_i / η_t. Weight 1 either way; radiance carries (η_i/η_t)² on refraction, importance not */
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

#if HAS_DISPERSION
/* lanes `diel` at a dispersive dielectric (η = a0 + cb/λ², η0 the hero's) made their Fresnel
 * choice by the hero: each wavelength's pdf of that choice over the hero's, which is also its
 * throughput's factor. A reflection goes the same way at every wavelength, chosen with
 * probability F(λ0): λk's ratio is F(λk)/F(λ0). A refraction bends every other wavelength
 * elsewhere: their ratio is 0, and λ0 carries the path alone */
static inline col dispersion_ratios(fv cos_o, fv a0, fv cb, fv eta0, col wl, mv diel, mv reflect) {
  fv ed, ci, ct;
  fv F0 = fresnel_dielectric(cos_o, eta0, &ed, &ci, &ct);
  mv bends = diel & ~reflect & (cb != 0.0f);
  col r = csplat(1.0f);
  for (int i = 1; i < NW; ++i) {
    fv Fi = fresnel_dielectric(cos_o, cauchy_eta(a0, cb, wl.c[i]), &ed, &ci, &ct);
    r.c[i] = select(select((fv)(1.0f), Fi / F0, diel & reflect & (cb != 0.0f)), (fv)(0.0f), bends);
  }
  return r;
}
#endif
#endif

/* the BSDF's sampled continuation at a surface hit, for lanes `go` (path.cl interleaves NEE
 * and media with these steps, so it keeps its own): the dielectric's Fresnel choice (by u0), the
 * mirror, or cosine sampling of the diffuse lobe (by u0, u1). n comes back turned where a
 * two-sided BSDF is seen from behind; lanes that cannot go on (a black BSDF, the back of a
 * one-sided one) leave go. weight is the throughput factor (refraction's (η_i/η_t)² left to the
 * caller: radiance has it, importance not), pdf_w the direction's pdf (1 for delta lobes). */
typedef struct {
  v3 dn, n;
  col weight;
#if HAS_DISPERSION
  col rw;               /* each wavelength's pdf of this choice over the hero's (dispersion_ratios) */
#endif
  fv pdf_w, e;
  mv go, diffuse, glossy, delta, refract, back;
} scatter_t;

static inline scatter_t scatter_surface(intv prim, v3 d, v3 n, fv cos_in, mv go, fv u0, fv u1 LOBE_PARAM WL_PARAM
                                        SCENE_PARAM) {
  scatter_t r;
  fv bsdf;
  col refl;
  GATHER(bsdf, prim, PRIM(j, W_BSDF));
  COLOUR_AT(refl, prim, PRIM, W_REFL);
  r.dn = d;
  r.weight = csplat(1.0f);
#if HAS_DISPERSION
  r.rw = csplat(1.0f);
#endif
  r.e = (fv)(1.0f);
  r.refract = (mv)(0);
  mv diel = (mv)(0);
#if HAS_DIELECTRIC
  diel = go & (bsdf == (fv)(B_DIELECTRIC));
  if (ANY(diel)) {
    fv eta;
    GATHER(eta, prim, PRIM(j, W_ETA));
#if HAS_DISPERSION
    fv cb, a0 = eta;
    GATHER(cb, prim, PRIM(j, W_CAUCHY_B));
    eta = cauchy_eta(a0, cb, wl.c[0]);             /* the hero's η picks the direction */
#endif
    mv reflect;
    r.dn = sel3(r.dn, sample_dielectric(d, n, cos_in, eta, u0, &reflect, &r.e), diel);
    r.refract = diel & ~reflect;
#if HAS_DISPERSION
    r.rw = dispersion_ratios(cos_in, a0, cb, eta, wl, diel, reflect);
    r.weight = r.rw;
#endif
  }
#endif
  mv through = diel;                               /* two-sided by nature */
#if HAS_ROUGH_DIELECTRIC
  through |= go & (bsdf == (fv)(B_ROUGHDIELECTRIC));
#endif
  mv back = go & ~through & (cos_in <= 0.0f);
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
  r.weight = csel(r.weight, refl, mirror);
#endif
  mv diffuse = go & (bsdf == (fv)(B_DIFFUSE)) & (cmax(refl) > 0.0f);
  fv c;
  v3 dd = sample_cosine_hemisphere(n, u0, u1, &c);
  r.dn = sel3(r.dn, dd, diffuse);
  r.weight = csel(r.weight, refl, diffuse);
  r.pdf_w = select(select((fv)(0.0f), c * INV_PI, diffuse), (fv)(1.0f), mirror | diel);
  mv glossy = (mv)(0), sampled = (mv)(0);
#if HAS_ROUGH
  /* a rough surface: every lane at one may connect (r.glossy), those whose sample succeeded go
   * on; the weight is importance's (refraction's (η_i/η_t)² in r.e, as for the smooth dielectric) */
#if HAS_ROUGH_CONDUCTOR
  glossy |= go & (bsdf == (fv)(B_ROUGHCONDUCTOR));
#endif
#if HAS_ROUGH_DIELECTRIC
  glossy |= go & (bsdf == (fv)(B_ROUGHDIELECTRIC));
#else
  fv ul = (fv)(0.0f);
#endif
  if (ANY(glossy)) {
    rough_t rs = rough_at(prim, n SCENE_ARG);
    v3 wo;
    fv pdf, eti;
    mv refr;
    v3 w = rough_sample(&rs, neg3(d), ul, u0, u1, 0, &wo, &pdf, &refr, &eti);
    sampled = glossy & (pdf > 0.0f);
    r.dn = sel3(r.dn, wo, sampled);
    r.weight = sel3(r.weight, w, sampled);
    r.pdf_w = select(r.pdf_w, pdf, sampled);
    r.refract |= sampled & refr;
    r.e = select(r.e, eti, sampled & refr);
  }
#endif
  r.glossy = glossy;
  r.go = diffuse | mirror | diel | sampled;
  r.diffuse = diffuse;
  r.delta = mirror | diel;
  r.n = n;
  return r;
}

#endif
