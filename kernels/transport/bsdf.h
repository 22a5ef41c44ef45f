/* bsdf.h: the surfaces' scattering: diffuse, mirror, dielectric (Fresnel), two-sided. */
#ifndef MCH_TRANSPORT_BSDF_H
#define MCH_TRANSPORT_BSDF_H

#include "lanes.h"
#include "scene.h"
#include "sampling.h"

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
#endif

/* the BSDF's sampled continuation at a surface hit, for lanes `go` (path.cl interleaves NEE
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

#endif
