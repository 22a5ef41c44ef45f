/* bdpt.cl: bidirectional path tracing (Veach and Guibas 1995; Veach 1997, chapter 10; docs/theory.md
 * §9). Each sample traces a camera subpath z0 (the pinhole) z1 ... and a light subpath
 * y0 (on an emitter) y1 ..., and combines every strategy (s, t) of s light and t camera vertices
 * with s + t - 1 <= MAX_DEPTH segments: s = 0 (the camera path hits an emitter), s = 1 (the
 * camera vertex connected to the light subpath's origin), t = 1 (a light vertex connected to
 * the camera, splatted), and every connection between. MIS weights (balance or power) come
 * from Veach's ratio recurrence over the vertices' forward and reverse area pdfs, as pbrt's
 * MISWeight computes them; delta BSDFs and point lights take no part in connections and are
 * skipped in the sum. STRATEGY_ON(s, t) scores a chosen set of strategies alone, weighted or
 * not (MIS_NONE).
 *
 * Subpaths are stored per lane (structure of arrays) up to MAX_DEPTH + 1 vertices, so
 * MAX_DEPTH is required and small; there is no roulette. The camera subpath carries radiance
 * (refraction scales by (η_i/η_t)²), the light subpath importance (it does not).
 *
 * Work-item b owns batch image b, as in light.cl: its sample i is sample i / (pixels) of pixel
 * i mod (pixels), one lane each, so every batch covers every pixel alike and each pixel's
 * standard error comes from the batches. Camera-side contributions go to the sample's pixel
 * and t = 1 contributions to the pixel they hit, lanes in order.
 *
 * Random numbers: sample i of batch b draws Philox blocks of stream b · 2^32 + i: block 2k the
 * camera side at vertex k (k = 0: words 0, 1 the film position, 2 the emitted direction's
 * second number; k >= 1: words 0, 1 the BSDF sample, 0 the dielectric's choice), block 2k + 1
 * the light side at vertex k (k = 0: words 0 the light, 1, 2 the point on it, 3 the emitted
 * direction's first number; k >= 1 as the camera's).
 *
 * With STRATEGY_IMAGES each strategy's weighted contribution also goes to an image of its own
 * (Veach's triangle of images: which strategy carries which light).
 *
 * Knobs (-D, defaults in abi.h): MAX_DEPTH, MIS, STRATEGY_ON, STRATEGY_IMAGES, DEFECT, the HAS_* features, SCENE_IN_BUFFER.
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

/* strategy (s, t) of a path of k = s + t - 1 segments: its image's index, k by k, s by s */
#define STRATEGY_INDEX(s, t) (((s) + (t) - 2) * ((s) + (t) + 1) / 2 + (s))
#define SLOTS (1 + STRATEGY_IMAGES * (MAX_DEPTH * (MAX_DEPTH + 3) / 2))

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
#include "intersect.h"
#include "sampling.h"
#include "media.h"
#include "lights.h"
#include "bsdf.h"
#include "camera.h"

#define NV (MAX_DEPTH + 1)          /* vertices of the longest path, the camera's included */

typedef struct {
  v3 p, n, beta;        /* n: the normal on the side the subpath arrived from (emitters: their emitting side) */
  fv fwd, rev;          /* area pdfs of this vertex from its subpath's predecessor, and from its successor */
  mv delta;             /* a delta BSDF here (a point light at y0) */
  mv front;             /* arrived on the normal's side: an emitter here shines back along the subpath */
  intv prim;
#if HAS_ROUGH
  v3 wi;                /* towards the subpath's previous vertex: a rough BSDF depends on it */
#endif
} vertex;

/* a pdf of 0 (a vertex no strategy could generate that way) counts as 1 in the ratios */
static inline fv remap0(fv p) { return select(p, (fv)(1.0f), p == 0.0f); }

/* area pdf at q of a direction from p sampled with solid-angle pdf pdf_w, q's normal nq */
static inline fv to_area(fv pdf_w, v3 p, v3 q, v3 nq) {
  v3 w = sub3(q, p);
  fv d2 = dot3(w, w);
  return pdf_w * fabs(dot3(w, nq)) * rsqrt(d2) / d2;
}

/* the diffuse BSDF's sampling pdf at vertex v towards q (cosine on v's side) */
static inline fv diffuse_pdf(vertex v, v3 q) {
  return fmax(dot3(normalize3(sub3(q, v.p)), v.n), 0.0f) * INV_PI;
}

/* the BSDF's sampling pdf at surface vertex v towards q, reached from direction wi (unit, away
 * from v): the diffuse lobe's, or a rough conductor's */
static inline fv scatter_pdf(vertex v, v3 wi, v3 q SCENE_PARAM) {
  fv p = diffuse_pdf(v, q);
#if HAS_ROUGH
  fv bsdf;
  GATHER(bsdf, v.prim, PRIM(j, W_BSDF));
  mv glossy = (v.prim >= 0) & ((bsdf == (fv)(B_ROUGHCONDUCTOR)) | (bsdf == (fv)(B_ROUGHDIELECTRIC)));
  if (ANY(glossy)) {
    rough_t rs = rough_at(v.prim, v.n SCENE_ARG);
    p = select(p, rough_pdf(&rs, wi, normalize3(sub3(q, v.p))), glossy);
  }
#endif
  return p;
}

/* the same towards q from `from` (a reverse pdf: v reached from `from` instead) */
static inline fv scatter_pdf_from(vertex v, v3 from, v3 q SCENE_PARAM) {
#if HAS_ROUGH
  return scatter_pdf(v, normalize3(sub3(from, v.p)), q SCENE_ARG);
#else
  return diffuse_pdf(v, q);
#endif
}

/* extends v[first..] from v[first - 1] along d, with throughput beta and direction pdf pdf_w,
 * until the subpath leaves the scene, ends on a surface it cannot leave, or has NV vertices;
 * `block` draws the randomness of vertex k. Returns each lane's vertex count. */
static inline intv walk(vertex *v, int most, v3 d, v3 beta, fv pdf_w, intv count, int radiance,
                        uintv sample, uint batch, uint side, uint case_key, uint k0, uint k1 SCENE_PARAM) {
  mv alive = count > 0;
  for (int k = 1; k < most; ++k) {
    if (!ANY(alive)) break;
    intv prim;
    fv t = intersect(v[k - 1].p, d, v[k - 1].prim, &prim SCENE_ARG);
    alive &= prim >= 0;
    v3 p = madd3(d, t, v[k - 1].p);
    v3 n = normal_at(prim, p SCENE_ARG);
    fv cos_in = -dot3(d, n);
    count += CONVERT(intv, alive) & 1;
    v[k].p = p;
    v[k].beta = beta;
    v[k].prim = prim;
    v[k].fwd = pdf_w * fabs(cos_in) / (t * t);
    v[k].rev = (fv)(0.0f);
    v[k].front = cos_in > 0.0f;
    v[k].delta = (mv)(0);
    v[k].n = n;
#if HAS_ROUGH
    v[k].wi = neg3(d);
#endif
    if (k == most - 1) break;
    philox4x32_10v_block R = philox4x32_10v(sample, (uintv)(batch), 2u * (uint)k + side, (uintv)(case_key), k0, k1);
    scatter_t sc = scatter_surface(prim, d, n, cos_in, alive, u01_floatv(R.v[0]), u01_floatv(R.v[1])
                                   LOBE_ARG(u01_floatv(R.v[2])) SCENE_ARG);
    v[k].n = sel3(sc.n, splat3(0.0f, 0.0f, 0.0f), sc.back);     /* the black back: nothing connects here */
    v[k].delta = sc.delta;
    beta = sel3(beta, mul3(beta, sc.weight), sc.go);
    if (radiance) beta = sel3(beta, scale3(beta, sc.e * sc.e), sc.refract);
    /* the reverse pdf of the vertex before: sampled from here, cosine about n. A delta BSDF's
     * pdf counts as 1 per steradian, and still converts to area at the vertex it reaches: the
     * δ factors are the same in every strategy's path pdf and cancel in the ratios, but the
     * geometry factors do not (pbrt's remap of 0 to 1 drops them, which keeps the weights
     * summing to 1 but misjudges strategies across specular chains, e.g. caustics) */
    fv rev_w = select(fabs(cos_in) * INV_PI, (fv)(1.0f), sc.delta);
#if HAS_ROUGH
    /* a rough conductor's reverse pdf: towards v[k - 1] after arriving from the direction it sampled */
    if (ANY(sc.glossy)) {
      rough_t rs = rough_at(prim, sc.n SCENE_ARG);
      rev_w = select(rev_w, rough_pdf(&rs, sc.dn, neg3(d)), sc.glossy);
    }
#endif
    v[k - 1].rev = select((fv)(0.0f), to_area(rev_w, p, v[k - 1].p, v[k - 1].n), sc.go);
    pdf_w = sc.pdf_w;
    mv go = sc.go;
    v3 dn = sc.dn;
    alive = go;
    d = dn;
  }
  return count;
}

#if HAS_ROUGH_DIELECTRIC && HAS_SPHERE
/* whether the segment from p (off a's primitive) along unit w meets a's sphere before reaching a
 * at dist: occluded() leaves a's own primitive out, which a plane meets once but a sphere may
 * meet on its near side first. Opaque vertices never connect from their far side; a rough
 * dielectric's do */
static inline mv behind_own_sphere(vertex a, v3 p, v3 w, fv dist SCENE_PARAM) {
  fv kind;
  GATHER(kind, a.prim, PRIM(j, W_KIND));
  mv sph = (a.prim >= 0) & (kind == (fv)(K_SPHERE));
  if (!ANY(sph)) return (mv)(0);
  v3 o;
  fv r;
  GATHER3(o, a.prim, PRIM, W_O);
  GATHER(r, a.prim, PRIM(j, W_RADIUS));
  v3 oc = sub3(p, o);
  fv bq = dot3(oc, w), cq = dot3(oc, oc) - r * r, disc = bq * bq - cq;
  fv t0 = -bq - sqrt(fmax(disc, 0.0f));             /* the near intersection, from outside */
  return sph & (cq > 0.0f) & (disc > 0.0f) & (t0 > 0.0f) & (t0 < dist * (1.0f - 1e-3f));
}
#endif

/* the MIS weight of strategy (s, t) of a path from light subpath y and camera subpath z, given
 * the reverse pdfs the connection changes: zr1, zr2 of z[t-1], z[t-2] and yr1, yr2 of y[s-1],
 * y[s-2]. The connection's two endpoints count as non-delta. */
static inline fv mis_weight(const vertex *y, const vertex *z, int s, int t, fv zr1, fv zr2, fv yr1, fv yr2) {
#if MIS == MIS_NONE
  return (fv)(1.0f);
#else
  fv sum = (fv)(0.0f), r = (fv)(1.0f);
  for (int i = t - 1; i >= 1; --i) {
    fv rev = i == t - 1 ? zr1 : i == t - 2 ? zr2 : z[i].rev;
    r *= remap0(rev) / remap0(z[i].fwd);
    mv ok = (i == t - 1 ? (mv)(-1) : ~z[i].delta) & ~z[i - 1].delta;
#if MIS == MIS_POWER
    sum += select((fv)(0.0f), r * r, ok);
#else
    sum += select((fv)(0.0f), r, ok);
#endif
  }
#if DEFECT != TDEFECT_BDPT_CAMERA_WEIGHTS_ONLY
  r = (fv)(1.0f);
  for (int i = s - 1; i >= 0; --i) {
    fv rev = i == s - 1 ? yr1 : i == s - 2 ? yr2 : y[i].rev;
    r *= remap0(rev) / remap0(y[i].fwd);
    /* y[0].delta is a point light: it rules out s = 0 (i = 0) but not a connection to y[0] (i = 1) */
    mv ok = (i == s - 1 ? (mv)(-1) : ~y[i].delta) & (i > 1 ? ~y[i - 1].delta : i == 1 ? (mv)(-1) : ~y[0].delta);
#if MIS == MIS_POWER
    sum += select((fv)(0.0f), r * r, ok);
#else
    sum += select((fv)(0.0f), r, ok);
#endif
  }
#endif
  return 1.0f / (1.0f + sum);
#endif
}

/* the scattering factor at vertex v (s-th light or t-th camera vertex) towards q, as a number
 * times *refl: the diffuse BSDF on v's side (1/π times its reflectance), a rough surface's f
 * (1 times f: radiance's on the camera subpath, importance's on the light one), or at a light's
 * origin its emission side (Le is already in beta) */
static inline fv vertex_f(vertex v, v3 q, int origin, int radiance, v3 *refl SCENE_PARAM) {
  v3 w = sub3(q, v.p);
  mv side = dot3(w, v.n) > 0.0f;
  if (origin) {
    *refl = splat3(1.0f, 1.0f, 1.0f);
    return select((fv)(0.0f), (fv)(1.0f), side | v.delta);     /* a point light shines every way */
  }
  GATHER3(*refl, v.prim, PRIM, W_REFL);
  fv bsdf;
  GATHER(bsdf, v.prim, PRIM(j, W_BSDF));
  fv f = select((fv)(0.0f), (fv)(INV_PI), side & ~v.delta & (bsdf == (fv)(B_DIFFUSE)));
#if HAS_ROUGH
  mv glossy = ~v.delta & ((side & (bsdf == (fv)(B_ROUGHCONDUCTOR))) | (bsdf == (fv)(B_ROUGHDIELECTRIC)));
  if (ANY(glossy)) {
    rough_t rs = rough_at(v.prim, v.n SCENE_ARG);
    v3 wo = normalize3(w);
    v3 fc = rough_eval(&rs, v.wi, wo, radiance);     /* f·|cos θ_o| */
    fv co = fabs(dot3(wo, v.n));
    mv some = glossy & (maxc3(fc) > 0.0f);
    *refl = sel3(*refl, scale3(fc, 1.0f / co), some);
    f = select(f, (fv)(1.0f), some);
  }
#endif
  return f;
}

/* the pdf with which vertex v, reached from its own subpath, samples the direction to q: its
 * BSDF's, or at a light's origin its emission (cosine, or uniform for a point light) */
static inline fv vertex_pdf(vertex v, v3 q, int origin SCENE_PARAM) {
  if (origin) return select(diffuse_pdf(v, q), (fv)(0.25f * INV_PI), v.delta);
#if HAS_ROUGH
  return scatter_pdf(v, v.wi, q SCENE_ARG);
#else
  return diffuse_pdf(v, q);
#endif
}

__kernel void splat_paths(ulong seed, uint case_key, uint n_batches, uint first, uint count,
                          __global double *images, __global double *stats SCENE_PARAM) {
  const uint batch = get_global_id(0);
  if (batch >= n_batches) return;
  const uint n_pix = WIDTH * HEIGHT;
  __global double *img = images + (size_t)batch * (SLOTS * 3 * n_pix);
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32);
  const float3 cam = CAM_ORIGIN;
  uintv bad = (uintv)(0), segments = (uintv)(0);
  vertex z[NV], y[NV];

  for (uint base = first; base < first + count; base += LANES) {
    uintv sample = (uintv)(base) + CONVERT(uintv, LANE_IOTA);
    mv live = CONVERT(MASKV, sample < first + count);
    intv pixel = CONVERT(intv, sample % n_pix);
    philox4x32_10v_block C0 = philox4x32_10v(sample, (uintv)(batch), 0u, (uintv)(case_key), k0, k1);
    philox4x32_10v_block L0 = philox4x32_10v(sample, (uintv)(batch), 1u, (uintv)(case_key), k0, k1);

    /* vertices a lane's subpaths do not reach are read (masked) by every strategy: keep them harmless */
    for (int k = 0; k < NV; ++k) {
      z[k].p = z[k].n = z[k].beta = y[k].p = y[k].n = y[k].beta = splat3(0.0f, 0.0f, 0.0f);
      z[k].fwd = z[k].rev = y[k].fwd = y[k].rev = (fv)(0.0f);
      z[k].delta = z[k].front = y[k].delta = y[k].front = (mv)(0);
      z[k].prim = y[k].prim = (intv)(-1);
#if HAS_ROUGH
      z[k].wi = y[k].wi = splat3(0.0f, 0.0f, 0.0f);
#endif
    }
    /* the camera subpath */
    fv fx = CONVERT(REALV, pixel % (int)WIDTH) + u01_floatv(C0.v[0]);
    fv fy = CONVERT(REALV, pixel / (int)WIDTH) + u01_floatv(C0.v[1]);
    v3 dc = camera_ray(fx, fy);
    const float3 fw = CAM_FORWARD;
    fv ct = dc.x * fw.x + dc.y * fw.y + dc.z * fw.z;
    z[0].p = splat3(cam.x, cam.y, cam.z);
    z[0].n = splat3(fw.x, fw.y, fw.z);
    z[0].beta = splat3(1.0f, 1.0f, 1.0f);
    z[0].fwd = (fv)(1.0f);
    z[0].rev = (fv)(0.0f);
    z[0].delta = (mv)(0);
    z[0].front = (mv)(-1);
    z[0].prim = (intv)(-1);
    intv nz = walk(z, NV, dc, z[0].beta, 1.0f / (FILM_AREA * ct * ct * ct), select((intv)(0), (intv)(1), live), 1,
                   sample, batch, 0u, case_key, k0, k1 SCENE_ARG);

    /* the light subpath */
    emission_t e = sample_emission(u01_floatv(L0.v[0]), u01_floatv(L0.v[1]), u01_floatv(L0.v[2]), u01_floatv(L0.v[3]),
                                   u01_floatv(C0.v[2]) SCENE_ARG);
    y[0].p = e.y;
    y[0].n = e.ny;
    y[0].fwd = select(e.inv_area, (fv)(1.0f), e.point) / (float)N_LIGHTS_;    /* a point light: by selection alone */
    y[0].delta = e.point;
    y[0].beta = scale3(e.Le, 1.0f / y[0].fwd);
    y[0].rev = (fv)(0.0f);
    y[0].front = (mv)(-1);
    y[0].prim = e.li;
    intv ny_ = walk(y, MAX_DEPTH, e.w, scale3(y[0].beta, e.cos_w / e.pdf_w), e.pdf_w,
                    select((intv)(0), (intv)(1), live), 0, sample, batch, 1u, case_key, k0, k1 SCENE_ARG);
    segments += CONVERT(uintv, max(nz - 1, (intv)(0)) + max(ny_ - 1, (intv)(0)));

    v3 L = splat3(0.0f, 0.0f, 0.0f);
    /* s = 0: camera vertices on an emitter, seen from their front */
#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
    for (int t = 2; t <= NV; ++t) {
      if (!STRATEGY_ON(0, t)) continue;
      vertex e = z[t - 1];
      fv lidx;
      GATHER(lidx, e.prim, PRIM(j, W_LIGHT));
      mv on = (nz >= t) & (lidx >= 0.0f) & e.front;
      if (!ANY(on)) continue;
      v3 Le_e;
      GATHER3(Le_e, e.prim, PRIM, W_LE);
      fv ia = area_pdf(e.prim SCENE_ARG);
      /* the emitter's normal as the light sees it (the vertex's n may be turned for a two-sided BSDF) */
      v3 en = normal_at(e.prim, e.p SCENE_ARG);
      vertex ev = e;
      ev.n = en;
      fv zr1 = ia / (float)N_LIGHTS_;
      fv zr2 = t >= 3 ? to_area(diffuse_pdf(ev, z[t - 2].p), e.p, z[t - 2].p, z[t - 2].n) : (fv)(0.0f);
      fv wt = mis_weight(y, z, 0, t, zr1, zr2, (fv)(0.0f), (fv)(0.0f));
      v3 c = sel3(splat3(0.0f, 0.0f, 0.0f), scale3(mul3(e.beta, Le_e), wt), on);
      L = add3(L, c);
#if STRATEGY_IMAGES
      splat(img + (size_t)(1 + STRATEGY_INDEX(0, t)) * 3 * n_pix, select((intv)(-1), pixel, on), scale3(c, (float)n_pix),
            &bad);
#endif
    }
#endif
    /* s >= 1, t >= 2: connect light vertex y[s-1] and camera vertex z[t-1] */
    for (int t = 2; t <= NV; ++t)
      for (int s = 1; s + t - 1 <= MAX_DEPTH; ++s) {
        if (!STRATEGY_ON(s, t)) continue;
        vertex a = y[s - 1], b = z[t - 1];
        mv on = (ny_ >= s) & (nz >= t) & ~b.delta & (s == 1 ? (mv)(-1) : ~a.delta);
        if (!ANY(on)) continue;
        v3 ra, rb;
        fv fa = vertex_f(a, b.p, s == 1, 0, &ra SCENE_ARG), fb = vertex_f(b, a.p, 0, 1, &rb SCENE_ARG);
        v3 wv = sub3(a.p, b.p);
        fv d2 = dot3(wv, wv), dist = sqrt(d2);
        wv = scale3(wv, 1.0f / dist);
        fv ca = select(fabs(dot3(wv, a.n)), (fv)(1.0f), s == 1 ? a.delta : (mv)(0)), cb = fabs(dot3(wv, b.n));
        on &= (fa > 0.0f) & (fb > 0.0f);
        if (!ANY(on)) continue;
#if DEFECT != TDEFECT_BDPT_NO_VISIBILITY
        on &= ~occluded(b.p, wv, dist, a.prim, b.prim, on SCENE_ARG);
#if HAS_ROUGH_DIELECTRIC && HAS_SPHERE
        on &= ~behind_own_sphere(a, b.p, wv, dist SCENE_ARG);
#endif
#endif
        fv G = ca * cb / d2;
        /* the reverse pdfs this connection sets */
        fv pa = vertex_pdf(a, b.p, s == 1 SCENE_ARG), pb = vertex_pdf(b, a.p, 0 SCENE_ARG);
        fv zr1 = pa * cb / d2;
        fv zr2 = t >= 3 ? to_area(scatter_pdf_from(b, a.p, z[t - 2].p SCENE_ARG), b.p, z[t - 2].p, z[t - 2].n)
                        : (fv)(0.0f);
        fv yr1 = pb * ca / d2;
        fv yr2 = s >= 2 ? to_area(scatter_pdf_from(a, b.p, y[s - 2].p SCENE_ARG), a.p, y[s - 2].p, y[s - 2].n)
                        : (fv)(0.0f);
        fv wt = mis_weight(y, z, s, t, zr1, zr2, yr1, yr2);
        v3 c = sel3(splat3(0.0f, 0.0f, 0.0f), scale3(mul3(mul3(a.beta, ra), mul3(rb, b.beta)), fa * fb * G * wt), on);
        L = add3(L, c);
#if STRATEGY_IMAGES
        splat(img + (size_t)(1 + STRATEGY_INDEX(s, t)) * 3 * n_pix, select((intv)(-1), pixel, on),
              scale3(c, (float)n_pix), &bad);
#endif
      }
    /* camera contributions: this sample's pixel; the host divides by the batch's samples, of
     * which each pixel has 1 / n_pix */
    splat(img, select((intv)(-1), pixel, live), scale3(L, (float)n_pix), &bad);

    /* t = 1: light vertex y[s-1] connected to the camera, splatted where it lands */
    for (int s = 1; s <= MAX_DEPTH; ++s) {
      if (!STRATEGY_ON(s, 1)) continue;
      vertex a = y[s - 1];
      mv on = (ny_ >= s) & ~a.delta;          /* a point light is never seen; delta vertices cannot connect */
      if (!ANY(on)) continue;
      v3 ra;
      const float3 cp = CAM_ORIGIN;
      fv fa = vertex_f(a, splat3(cp.x, cp.y, cp.z), s == 1, 0, &ra SCENE_ARG);
      fv g, cx, pc;
      v3 an = a.n;
#if HAS_ROUGH_DIELECTRIC
      /* a rough dielectric connects to a camera on either side */
      fv ab;
      GATHER(ab, a.prim, PRIM(j, W_BSDF));
      an = sel3(an, neg3(an), (a.prim >= 0) & (ab == (fv)(B_ROUGHDIELECTRIC)) &
                              (dot3(sub3(splat3(cp.x, cp.y, cp.z), a.p), an) < 0.0f));
#endif
      intv pix = camera_connection(a.p, an, a.prim, on & (fa > 0.0f), &g, &cx, &pc SCENE_ARG);
      if (!ANY(pix >= 0)) continue;
      v3 wc = sub3(splat3(cp.x, cp.y, cp.z), a.p);
      fv d2 = dot3(wc, wc);
      fv yr1 = pc * cx / d2;
      fv yr2 = s >= 2 ? to_area(scatter_pdf_from(a, splat3(cp.x, cp.y, cp.z), y[s - 2].p SCENE_ARG), a.p, y[s - 2].p,
                                y[s - 2].n) : (fv)(0.0f);
      fv wt = mis_weight(y, z, s, 1, (fv)(0.0f), (fv)(0.0f), yr1, yr2);
      splat(img, pix, scale3(mul3(a.beta, ra), fa * cx * g * wt), &bad);
#if STRATEGY_IMAGES
      splat(img + (size_t)(1 + STRATEGY_INDEX(s, 1)) * 3 * n_pix, pix, scale3(mul3(a.beta, ra), fa * cx * g * wt), &bad);
#endif
    }
  }
  __global double *st = stats + (size_t)batch * STAT_WORDS;
  st[ST_NON_FINITE] += (double)HSUM(bad); st[ST_SEGMENTS] += (double)HSUM(segments);
}
