/* bdpt.cl: bidirectional path tracing (Veach and Guibas 1995; Veach 1997, chapter 10; docs/theory.md
 * §9). Each sample traces a camera subpath z0 (the pinhole) z1 ... and a light subpath
 * y0 (on an emitter) y1 ..., and combines every strategy (s, t) of s light and t camera vertices
 * (with s + t - 1 <= MAX_DEPTH segments if the depth is bounded): s = 0 (the camera path hits an emitter), s = 1 (the
 * camera vertex connected to the light subpath's origin), t = 1 (a light vertex connected to
 * the camera, splatted), and every connection between. MIS weights (balance or power) come
 * from Veach's ratio recurrence over the vertices' forward and reverse area pdfs, as pbrt's
 * MISWeight computes them; delta BSDFs and point lights take no part in connections and are
 * skipped in the sum. STRATEGY_ON(s, t) scores a chosen set of strategies alone, weighted or
 * not (MIS_NONE).
 *
 * Depth is unbounded (MAX_DEPTH = -1) or bounded; both subpaths end by Russian roulette from
 * RR_DEPTH vertices on (Mitsuba's rule, as path.cl and light.cl). The light subpath is stored
 * per lane up to NL vertices (a bounded depth's all; else BDPT_LIGHT_CAP, where it stops); the
 * camera subpath is connected vertex by vertex as it is traced and keeps only its last two
 * vertices, so the private memory does not grow with depth. The lanes' subpaths end at different
 * lengths, so at each camera vertex (and the camera itself, t = 1) the connections of all lanes
 * are packed LANES to a vector (lane_permute moves each slot's vertices in) rather than looped
 * over s with most lanes idle, where that saves BDPT_PACK_GAIN times the vectors. The MIS weights are kept as running
 * sums (O(1) per strategy) and sum to 1 over the strategies that exist: those with at most NL
 * light vertices (docs/theory.md §9). The camera subpath carries radiance (refraction scales by
 * (η_i/η_t)²), the light subpath importance (it does not).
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
 * direction's first number; k >= 1 as the camera's); word 3 of block 2k (2k + 1) is the camera
 * (light) side's roulette at vertex k >= 1.
 *
 * Media (HAS_MEDIUM): both subpaths fly freely as path.cl's and light.cl's (media.h's
 * free_flight: the hero channel, the balance over channels), the camera's from CAM_MEDIUM, the
 * light's from its emitter's exterior (a point light: its own); null boundaries pass them on
 * without a vertex (their own cap). A medium vertex scatters by the phase function (words 0, 1
 * of its block) and connects with it in place of f·|cos|; every connection, t = 1 and s = 1
 * included, multiplies by the transmittance along it. MIS works in Veach's volumetric measure:
 * an area pdf carries the segment's transmittance and σt at a medium vertex in place of |cos|,
 * both as the channels' mean (any function of the path keeps the weights summing to 1). Flight
 * n of the camera (light) side draws medium block 2^31 + 2n (2n + 1): 0 the channel, 1 the distance.
 *
 * Spectral scenes (HAS_SPECTRAL): a sample draws NW wavelengths (spectrum.h, as path.cl's) that
 * both subpaths carry; reflectances and emission are read at them, and contributions become
 * linear sRGB where they are splatted. Sampling does not depend on the wavelength but at a
 * dispersive dielectric, which the hero's η decides: each vertex carries its subpath's pdf
 * ratios over the hero's (rw), and a path joined from both subpaths takes the balance heuristic
 * over the wavelengths from their product (spectral_balance). The strategies' weights are the
 * hero's: a dispersive vertex is a delta one, which every strategy samples alike, so the
 * strategies' pdf ratios are the same at every wavelength.
 *
 * With STRATEGY_IMAGES each strategy's weighted contribution also goes to an image of its own
 * (Veach's triangle of images: which strategy carries which light).
 *
 * Knobs (-D, defaults in abi.h): MAX_DEPTH (-1: unbounded), RR_DEPTH, BDPT_LIGHT_CAP, SAFETY_DEPTH, MIS, STRATEGY_ON, STRATEGY_IMAGES, DEFECT, the HAS_* features, SCENE_IN_BUFFER.
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

/* strategy (s, t) of a path of k = s + t - 1 segments: its image's index, k by k, s by s */
#define STRATEGY_INDEX(s, t) (((s) + (t) - 2) * ((s) + (t) + 1) / 2 + (s))
#define IMAGE_DEPTH (MAX_DEPTH > 0 ? MAX_DEPTH : 0)     /* strategy images: a bounded depth's triangle */
#define SLOTS (1 + STRATEGY_IMAGES * (IMAGE_DEPTH * (IMAGE_DEPTH + 3) / 2))

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
#include "intersect.h"
#include "sampling.h"
#include "media.h"
#include "lights.h"
#include "bsdf.h"
#include "camera.h"

#ifndef BDPT_PACK_GAIN
#define BDPT_PACK_GAIN 1.5f  /* connections are packed across lanes where that makes this many times fewer vectors */
#endif

/* light vertices stored per lane: a bounded depth's all, else BDPT_LIGHT_CAP (the subpath stops there) */
#define NL (MAX_DEPTH >= 1 && MAX_DEPTH < BDPT_LIGHT_CAP ? MAX_DEPTH : BDPT_LIGHT_CAP)

/* in the order a packed connection reads them (HEAD_ROWS, END_ROWS): what it needs of the
 * vertices next to its ends first, then what it needs of its ends */
typedef struct {
  v3 p, n;              /* n: the normal on the side the subpath arrived from (emitters: their emitting side) */
  fv fwd;               /* the area pdf of this vertex from its subpath's predecessor */
  mv delta;             /* a delta BSDF here (a point light at y0) */
#if HAS_MEDIUM
  mv vol;               /* a medium vertex: the phase function scatters, n is 0 */
  fv sig;               /* a medium vertex's σt, the channels' mean: its area pdfs' factor in place of |cos| */
#endif
  col beta;
#if HAS_DISPERSION
  col rw;               /* each wavelength's pdf of the subpath to here over the hero's (spectrum.h) */
#endif
  fv acc;               /* light vertices: the MIS sum over y[0..k-2] (light_side) */
  intv prim;
  col refl;             /* prim's reflectance and BSDF kind, read once here rather than at every connection */
  fv bsdf;
#if HAS_ROUGH || HAS_MEDIUM
  v3 wi;                /* towards the subpath's previous vertex: a rough BSDF and the phase function depend on it */
#endif
#if HAS_MEDIUM
  intv med;             /* the medium the subpath's ray was in on arrival (a point light: its own) */
  fv tseg;              /* the channels' mean transmittance of the segment from the subpath's predecessor */
#endif
  fv rev;               /* the area pdf of this vertex from its successor */
  mv front;             /* arrived on the normal's side: an emitter here shines back along the subpath */
} vertex;

/* a pdf of 0 (a vertex no strategy could generate that way) counts as 1 in the ratios */
static inline fv remap0(fv p) { return select(p, (fv)(1.0f), p == 0.0f); }

/* area pdf at q of a direction from p sampled with solid-angle pdf pdf_w, q's normal nq */
static inline fv to_area(fv pdf_w, v3 p, v3 q, v3 nq) {
  v3 w = sub3(q, p);
  fv d2 = dot3(w, w);
  return pdf_w * fabs(dot3(w, nq)) * rsqrt(d2) / d2;
}

/* the area pdf at vertex q of a direction from p sampled with solid-angle pdf pdf_w across a
 * segment of (mean) transmittance T: Veach's volumetric measure, |cos| at a surface and σt at a
 * medium vertex (pbrt-v3's ConvertDensity leaves both σt and T out; here T stays in, so the
 * strategies that sample a segment and the one that connects it are told apart) */
static inline fv to_area_at(fv pdf_w, v3 p, vertex q, fv T) {
#if HAS_MEDIUM
  v3 w = sub3(q.p, p);
  fv d2 = dot3(w, w);
  return pdf_w * T * select(fabs(dot3(w, q.n)) * rsqrt(d2), q.sig, q.vol) / d2;
#else
  return to_area(pdf_w, p, q.p, q.n);
#endif
}

#if HAS_MEDIUM
#define TSEG(v) ((v).tseg)
#else
#define TSEG(v) ((fv)(1.0f))
#endif

#if HAS_MEDIUM
static inline fv mean3(v3 a) { return (a.x + a.y + a.z) * (1.0f / 3.0f); }

/* the phase function at medium vertex v (reached along -v.wi) towards q, which is also its pdf */
static inline fv vertex_phase(vertex v, v3 q SCENE_PARAM) {
  fv hg;
  GATHER(hg, v.med, MED(j, M_G));
  return phase_eval(dot3(neg3(v.wi), normalize3(sub3(q, v.p))), hg);
}

/* the medium a connection from vertex v along w starts in: a medium vertex's (or a point
 * light's) own, else the one on w's side of the surface */
static inline intv connection_medium(vertex v, v3 w SCENE_PARAM) {
  return select(medium_beyond(v.prim, normal_at(v.prim, v.p SCENE_ARG), w SCENE_ARG), v.med, v.vol | (v.prim < 0));
}
#endif

/* the diffuse BSDF's sampling pdf at vertex v towards q (cosine on v's side) */
static inline fv diffuse_pdf(vertex v, v3 q) {
  return fmax(dot3(normalize3(sub3(q, v.p)), v.n), 0.0f) * INV_PI;
}

/* the BSDF's sampling pdf at surface vertex v towards q, reached from direction wi (unit, away
 * from v): the diffuse lobe's, or a rough conductor's */
static inline fv scatter_pdf(vertex v, v3 wi, v3 q SCENE_PARAM) {
  fv p = diffuse_pdf(v, q);
#if HAS_ROUGH
  mv glossy = (v.prim >= 0) & ((v.bsdf == (fv)(B_ROUGHCONDUCTOR)) | (v.bsdf == (fv)(B_ROUGHDIELECTRIC)));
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
  fv p = scatter_pdf(v, normalize3(sub3(from, v.p)), q SCENE_ARG);
#else
  fv p = diffuse_pdf(v, q);
#endif
#if HAS_MEDIUM
  if (ANY(v.vol)) {
    vertex u = v;
    u.wi = normalize3(sub3(from, v.p));
    p = select(p, vertex_phase(u, q SCENE_ARG), v.vol);
  }
#endif
  return p;
}

/* a subpath's next ray: direction, throughput, the direction's pdf; eta2 = Π (η_t/η_i)² of its
 * refractions (roulette weighs radiance without them) */
typedef struct {
  v3 d;
  col beta;
#if HAS_DISPERSION
  col rw;
#endif
  fv pdf_w, eta2;
  mv alive;
#if HAS_MEDIUM
  intv med, hero;       /* the medium the ray is in; the channel its free flights are drawn with */
  v3 rel;               /* the channels' path pdfs, over their largest (media.h's free_flight) */
  uintv flights;        /* free flights so far: flight n of side `side` draws medium block 2n + side */
#endif
} ray_t;

/* the vertex the subpath's ray r reaches from `from`; lanes whose ray leaves the scene drop out
 * of r->alive. The normal is the surface's until scatter() turns it. In media (HAS_MEDIUM) the
 * ray flies freely (media.h's free_flight, as path.cl and light.cl: the hero channel and the
 * balance over channels in r) and may stop at a medium vertex; null boundaries pass it on, with
 * their own cap (lanes past SAFETY_DEPTH crossings are counted in *capped and dropped) */
static inline vertex extend(vertex from, ray_t *r, uint side, uintv sample, uint batch, uint case_key, uint k0,
                            uint k1, uintv *capped WL_PARAM SCENE_PARAM) {
  vertex v;
  intv prim;
#if HAS_MEDIUM
  v3 o = from.p, p = o, T = splat3(1.0f, 1.0f, 1.0f);
  intv self = from.prim;
  fv t = (fv)(0.0f), run = (fv)(0.0f);
  mv going = r->alive, vol = (mv)(0);
  prim = (intv)(-1);
  for (int c = 0; ANY(going); ++c) {
    intv pr;
    fv tt = intersect(o, r->d, self, &pr SCENE_ARG);
    mv hit = going & (pr >= 0);
    philox4x32_10v_block C;
    mv vv = medium_flight(sample, (uintv)(batch), 2u * r->flights + side, case_key, k0, k1, r->med, going, &tt, &hit,
                          &r->hero, &r->beta, &r->rel, &C SCENE_ARG);
    r->flights += CONVERT(uintv, going) & 1u;
    T = sel3(T, mul3(T, tr3(medium_sigma(r->med, M_SIGMA_T SCENE_ARG), tt)), going & (hit | vv));
    mv pass = null_crossing(pr, hit SCENE_ARG);
    mv stop = going & ~pass;
    v3 x = madd3(r->d, tt, o);
    p = sel3(p, x, stop);
    t = select(t, run + tt, stop);
    prim = select(prim, select(pr, (intv)(-1), vv), stop);
    vol |= stop & vv;
    r->alive &= ~stop | hit | vv;
    /* a null boundary: the medium beyond it, and on */
    v3 nn = normal_at(pr, x SCENE_ARG);
    r->med = select(r->med, medium_beyond(pr, nn, r->d SCENE_ARG), pass);
    self = select(self, pr, pass);
    /* a null face met again at (almost) no distance: an edge between two null faces (light.cl) */
    o = sel3(o, sel3(x, madd3(r->d, (fv)(NULL_EDGE_STEP), x), tt < NULL_EDGE_STEP), pass);
    run = select(run, run + tt, pass);
    going = pass;
    if (c + 1 >= SAFETY_DEPTH) {            /* cut, counted: the case fails */
      *capped += CONVERT(uintv, going) & 1u;
      r->alive &= ~going;
      break;
    }
  }
  v.p = p;
  v.vol = vol & r->alive;
  v.n = sel3(normal_at(prim, p SCENE_ARG), splat3(0.0f, 0.0f, 0.0f), vol);
  fv cos_in = -dot3(r->d, v.n);
  v.med = r->med;
  v3 st = medium_sigma(r->med, M_SIGMA_T SCENE_ARG);
  v.sig = select((fv)(0.0f), mean3(st), vol);
  v.tseg = mean3(T);
  v.fwd = r->pdf_w * v.tseg * select(fabs(cos_in), v.sig, vol) / (t * t);
#else
  fv t = intersect(from.p, r->d, from.prim, &prim SCENE_ARG);
  r->alive &= prim >= 0;
  v.p = madd3(r->d, t, from.p);
  v.n = normal_at(prim, v.p SCENE_ARG);
  fv cos_in = -dot3(r->d, v.n);
  v.fwd = r->pdf_w * fabs(cos_in) / (t * t);
#endif
  v.beta = r->beta;
#if HAS_DISPERSION
  v.rw = r->rw;
#endif
  v.prim = select((intv)(-1), prim, r->alive);
  COLOUR_AT(v.refl, v.prim, PRIM, W_REFL);
  GATHER(v.bsdf, v.prim, PRIM(j, W_BSDF));
  v.rev = (fv)(0.0f);
  v.acc = (fv)(0.0f);
  v.front = cos_in > 0.0f;
  v.delta = (mv)(0);
#if HAS_ROUGH || HAS_MEDIUM
  v.wi = neg3(r->d);
#endif
  return v;
}

/* samples the direction on from vertex k (v, reached along r->d from prev): v's BSDF side
 * (its normal turned, or zeroed on a black back) and delta flag, prev's reverse pdf, the next
 * ray; from RR_DEPTH vertices on, Russian roulette by the throughput relative to beta0 (word 3
 * of the vertex's block), survivors divided by the survival probability (Mitsuba's rule, as
 * path.cl). `block` is 2k + side. */
static inline void scatter(vertex *v, vertex *prev, ray_t *r, int k, int radiance, fv beta0, uintv sample,
                           uint batch, uint side, uint case_key, uint k0, uint k1 WL_PARAM SCENE_PARAM) {
  philox4x32_10v_block R = philox4x32_10v(sample, (uintv)(batch), 2u * (uint)k + side, (uintv)(case_key), k0, k1);
  v3 d = r->d;
  fv cos_in = -dot3(d, v->n);
#if HAS_MEDIUM
  mv surf = r->alive & ~v->vol;
  v3 ng = v->n;
#else
  mv surf = r->alive;
#endif
  scatter_t sc = scatter_surface(v->prim, d, v->n, cos_in, surf, u01_floatv(R.v[0]), u01_floatv(R.v[1])
                                 LOBE_ARG(u01_floatv(R.v[2])) WL_ARG SCENE_ARG);
  v->n = sel3(sc.n, splat3(0.0f, 0.0f, 0.0f), sc.back);     /* the black back: nothing connects here */
#if HAS_MEDIUM
  /* refraction enters the medium on the far side */
  r->med = select(r->med, medium_beyond(v->prim, ng, sc.dn SCENE_ARG), sc.go & sc.refract);
  mv vol = r->alive & v->vol;
  fv ppdf = (fv)(1.0f);
  if (ANY(vol)) {
    /* a medium vertex: a direction drawn exactly from the phase function (words 0, 1), whose
     * weight is 1 (σs came with the free flight); its reverse pdf is the same phase value */
    fv hg;
    GATHER(hg, v->med, MED(j, M_G));
    v3 dv = sample_phase(d, hg, u01_floatv(R.v[0]), u01_floatv(R.v[1]), &ppdf);
    sc.dn = sel3(sc.dn, dv, vol);
    sc.pdf_w = select(sc.pdf_w, ppdf, vol);
    sc.weight = sel3(sc.weight, splat3(1.0f, 1.0f, 1.0f), vol);
    sc.go |= vol;
    sc.delta &= ~vol;
    sc.refract &= ~vol;
    v->n = sel3(v->n, splat3(0.0f, 0.0f, 0.0f), vol);
  }
#endif
  v->delta = sc.delta;
  r->beta = csel(r->beta, cmul(r->beta, sc.weight), sc.go);
#if HAS_DISPERSION
  r->rw = csel(r->rw, cmul(r->rw, sc.rw), sc.go);
#endif
  if (radiance) {
    r->beta = csel(r->beta, cscale(r->beta, sc.e * sc.e), sc.refract);
    r->eta2 = select(r->eta2, r->eta2 / (sc.e * sc.e), sc.refract);
  }
  /* the reverse pdf of the vertex before: sampled from here, cosine about n. A delta BSDF's
   * pdf counts as 1 per steradian, and still converts to area at the vertex it reaches: the
   * δ factors are the same in every strategy's path pdf and cancel in the ratios, but the
   * geometry factors do not (pbrt's remap of 0 to 1 drops them, which keeps the weights
   * summing to 1 but misjudges strategies across specular chains, e.g. caustics) */
  fv rev_w = select(fabs(cos_in) * INV_PI, (fv)(1.0f), sc.delta);
#if HAS_ROUGH
  /* a rough conductor's reverse pdf: towards prev after arriving from the direction it sampled */
  if (ANY(sc.glossy)) {
    rough_t rs = rough_at(v->prim, sc.n SCENE_ARG);
    rev_w = select(rev_w, rough_pdf(&rs, sc.dn, neg3(d)), sc.glossy);
  }
#endif
#if HAS_MEDIUM
  rev_w = select(rev_w, ppdf, vol);
  prev->rev = select((fv)(0.0f), to_area_at(rev_w, v->p, *prev, v->tseg), sc.go);
#else
  prev->rev = select((fv)(0.0f), to_area(rev_w, v->p, prev->p, prev->n), sc.go);
#endif
  r->pdf_w = sc.pdf_w;
  r->d = sc.dn;
  r->alive = sc.go;
  if (k >= RR_DEPTH) {
    fv q = fmin(cmax(r->beta) * r->eta2 / beta0, 0.95f);
    mv die = r->alive & ~(u01_floatv(R.v[3]) < q);
#if DEFECT != TDEFECT_BDPT_RR_NO_DIVISION
    r->beta = csel(r->beta, cscale(r->beta, 1.0f / q), r->alive & ~die);
#endif
    r->alive &= ~die;
  }
}

#if HAS_ROUGH_DIELECTRIC && HAS_SPHERE
/* whether the segment from p (off a's primitive) along unit w meets a's sphere before reaching a
 * at dist: occluded() leaves a's own primitive out, which a plane meets once but a sphere may
 * meet on its near side first. Opaque vertices never connect from their far side; a rough
 * dielectric's do. A chord (p on a's own sphere, p_prim) meets it nowhere between: p's own
 * |p − o|² − r² rounds either way, and taken as outside it hid ~1 % of rough-glass's light */
static inline mv behind_own_sphere(vertex a, v3 p, intv p_prim, v3 w, fv dist SCENE_PARAM) {
  fv kind;
  GATHER(kind, a.prim, PRIM(j, W_KIND));
  mv sph = (a.prim >= 0) & (kind == (fv)(K_SPHERE)) & (p_prim != a.prim);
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

/* MIS (docs/theory.md §9): strategy (s, t)'s weight is 1 / (1 + Σ over the other strategies of
 * (p_other / p_this)^β), each ratio a running product of reverse over forward area pdfs along one
 * subpath (Veach's recurrence, pbrt's MISWeight). The products are kept as they are made, so a
 * weight costs O(1), not O(depth): each light vertex y[k] carries in `acc` its light side's sum
 * over i <= k - 2 (fixed once y[k] exists), and the camera walk carries W[j], the sum over the
 * last j camera vertices before the two a connection changes. Strategies with more than NL
 * light vertices do not exist (the light subpath stops there): the camera side sums only the
 * strategies that move at most NL - s vertices over, so the weights sum to 1 over the strategies
 * that can make the path. Roulette is left out of every pdf (as pbrt-v3/v4's BDPT, which has
 * none): the weights are still a partition of unity over the strategies with nonzero density. */

/* one step of the ratio product, as the heuristic weighs it */
static inline fv ratio(fv rev, fv fwd) {
  fv r = remap0(rev) / remap0(fwd);
#if MIS == MIS_POWER
  return r * r;
#else
  return r;
#endif
}

static inline fv one_if(mv m) { return select((fv)(0.0f), (fv)(1.0f), m); }

/* the light side's sum for strategy (s, ·), s per lane: a = y[s-1], a2 = y[s-2] (s >= 2) and d3,
 * y[s-3] is delta (s >= 4), given the reverse pdfs yr1 of a and yr2 of a2 the connection sets.
 * y[0].delta is a point light: it rules out s = 0 but not a connection to y[0]. The terms a lane's
 * s leaves out are added as exact zeros (fma(0, 0, x) is x), so the sums are those of a uniform s */
static inline fv light_side(vertex a, vertex a2, mv d3, intv s, fv yr1, fv yr2) {
#if DEFECT == TDEFECT_BDPT_CAMERA_WEIGHTS_ONLY
  return (fv)(0.0f);
#else
  fv p1 = ratio(yr1, a.fwd);
  fv sum = select((fv)(0.0f), p1, (s == 2) | select(~a2.delta, ~a.delta, s == 1));
  mv two = s >= 2, ok = ~a2.delta & ((s <= 3) | ~d3);
  return fma(select((fv)(0.0f), p1 * ratio(yr2, a2.fwd), two), select((fv)(0.0f), one_if(ok) + a.acc, two), sum);
#endif
}

/* the camera side's strategies (s + j, t - j), j = 1..m, that exist, for a path of t camera vertices */
#if DEFECT == TDEFECT_BDPT_CAP_NOT_RENORMALISED
#define CAMERA_WINDOW(s, t) min((t) - 1, NL)          /* strategies with more than NL light vertices counted too */
#else
#define CAMERA_WINDOW(s, t) min(NL - (s), (t) - 1)
#endif

/* the camera side's sum for strategy (s, t) at cur = z[t-1], prev = z[t-2] (pdelta: z[t-3] is
 * delta), m = CAMERA_WINDOW(s, t) per lane, given the reverse pdfs zr1 of cur and zr2 of prev;
 * Wm: the camera walk's window sum W[m - 2] (m >= 3) */
static inline fv camera_side(vertex cur, vertex prev, mv pdelta, fv Wm, intv m, fv zr1, fv zr2) {
  fv r1 = ratio(zr1, cur.fwd);
  fv sum = select((fv)(0.0f), r1, ~prev.delta);
  mv two = m >= 2;
  sum = fma(select((fv)(0.0f), r1 * ratio(zr2, prev.fwd), two),
            select((fv)(0.0f), one_if(~prev.delta & ~pdelta) + select((fv)(0.0f), Wm, m >= 3), two), sum);
  return select(sum, (fv)(0.0f), m < 1);
}

static inline fv mis_weight(fv camera_sum, fv light_sum) {
#if MIS == MIS_NONE
  return (fv)(1.0f);
#else
  return 1.0f / (1.0f + camera_sum + light_sum);
#endif
}

/* the scattering factor at vertex v (s-th light or t-th camera vertex) towards q, as a number
 * times *refl: the diffuse BSDF on v's side (1/π times its reflectance), a rough surface's f
 * (1 times f: radiance's on the camera subpath, importance's on the light one), or at a light's
 * origin its emission side (Le is already in beta) */
static inline fv vertex_f(vertex v, v3 q, mv origin, int radiance, col *refl SCENE_PARAM) {
  v3 w = sub3(q, v.p);
  mv side = dot3(w, v.n) > 0.0f;
  *refl = v.refl;
  fv f = select((fv)(0.0f), (fv)(INV_PI), side & ~v.delta & (v.bsdf == (fv)(B_DIFFUSE)));
#if HAS_ROUGH
  mv glossy = ~origin & ~v.delta & ((side & (v.bsdf == (fv)(B_ROUGHCONDUCTOR))) | (v.bsdf == (fv)(B_ROUGHDIELECTRIC)));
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
#if HAS_MEDIUM
  if (ANY(v.vol)) {          /* a medium vertex: the phase function (times 1) */
    *refl = sel3(*refl, splat3(1.0f, 1.0f, 1.0f), v.vol);
    f = select(f, vertex_phase(v, q SCENE_ARG), v.vol);
  }
#endif
  *refl = csel(*refl, csplat(1.0f), origin);
  return select(f, select((fv)(0.0f), (fv)(1.0f), side | v.delta), origin);     /* a point light shines every way */
}

/* the pdf with which vertex v, reached from its own subpath, samples the direction to q: its
 * BSDF's, or at a light's origin its emission (cosine, or uniform for a point light) */
static inline fv vertex_pdf(vertex v, v3 q, mv origin SCENE_PARAM) {
#if HAS_ROUGH
  fv p = scatter_pdf(v, v.wi, q SCENE_ARG);
#else
  fv p = diffuse_pdf(v, q);
#endif
#if HAS_MEDIUM
  if (ANY(v.vol)) p = select(p, vertex_phase(v, q SCENE_ARG), v.vol);
#endif
  return select(p, select(diffuse_pdf(v, q), (fv)(0.25f * INV_PI), v.delta), origin);
}

/* lanes moved between lanes: lanes `take` of the n rows at dst take their rows from lane
 * lane[k] of src's (a struct of lane vectors is ROWS_OF(it) rows of LANES 32-bit words) */
#define ROWS_OF(T) ((int)(sizeof(T) / sizeof(fv)))
#define ROW_OF(field) ((int)(__builtin_offsetof(vertex, field) / sizeof(fv)))
#define HEAD_ROWS ROW_OF(beta)
#define END_ROWS ROW_OF(rev)
typedef char permute_rows_needs_32_bit_lanes[sizeof(fv) == 4 * LANES && sizeof(mv) == sizeof(fv) ? 1 : -1];
static inline void copy_rows(void *dst, const void *src, int n) {
  for (int r = 0; r < n; ++r) ((uintv *)dst)[r] = ((const uintv *)src)[r];
}

static inline void permute_rows(void *dst, const void *src, uintv lane, mv take, int n) {
  uintv *o = (uintv *)dst;
  const uintv *x = (const uintv *)src;
  uintv m = CONVERT(uintv, take);        /* blended as bits */
  if (!MCH_ANY(~take))
    for (int r = 0; r < n; ++r) o[r] = lane_permute(x[r], lane);
  else
    for (int r = 0; r < n; ++r) o[r] = (o[r] & ~m) | (lane_permute(x[r], lane) & m);
}

/* the connections to camera vertex z[t-1] (t = 1: the camera) of lanes `cam`: per value of s that
 * has any (*n_s of them, in s_list), the lanes that connect (masks); their number. Delta light
 * vertices do not connect, nor (t = 1) a point light's origin, which no camera ray sees */
static inline int connection_masks(const vertex *y, intv ny, mv cam, int t, mv *masks, int *s_list, int *n_s) {
  int n = 0;
  *n_s = 0;
  for (int s = 1; s <= NL; ++s) {
    if (MAX_DEPTH >= 0 && s + t - 1 > MAX_DEPTH) break;
    mv reach = cam & (ny >= s);
    if (!ANY(reach)) break;
    if (!STRATEGY_ON(s, t)) continue;
    mv on = reach & (s == 1 && t >= 2 ? (mv)(-1) : ~y[s - 1].delta);
    int k = -HSUM(on);
    masks[*n_s] = on;
    s_list[*n_s] = s;
    *n_s += k > 0;
    n += k;
  }
  return n;
}

/* the connections as pairs s · LANES + lane, in order of s, then of lanes */
static inline void connection_pairs(const mv *masks, const int *s_list, int n_s, int *pairs) {
  int n = 0;
  for (int i = 0; i < n_s; ++i) {
    int on_[LANES];
    LANE_STORE(masks[i], on_);
    for (int l = 0; l < LANES; ++l) {
      pairs[n] = s_list[i] * LANES + l;
      n -= on_[l];
    }
  }
}

/* whether the n connections of connection_masks, n_s values of s, are packed: where that saves
 * enough vectors to pay for the lane moves; else a vector per value of s, each lane in its own slot */
static inline int packs(int n, int n_s) { return (float)((n + LANES - 1) / LANES) * BDPT_PACK_GAIN <= (float)n_s; }
static inline int vectors_of(int packed, int n, int n_s) { return packed ? (n + LANES - 1) / LANES : n_s; }

/* vector `chunk` of the connections to z[t-1] (connection_masks: n of them, their values of s in
 * s_list, their lanes in masks; packed, as connection_pairs, or not): the slots' s, lanes and
 * whether they are on (spare slots: off, as (1, lane 0)); and what the connections read of the
 * light subpath: a = y[s-1], the head of a2 = y[s-2] and d3 = y[s-3].delta (s >= 2, 4), each
 * slot its lane's */
static inline void light_pair(const vertex *y, const mv *masks, const int *pairs, const int *s_list,
                              int packed, int chunk, int n, int *s_, int *l_, intv *s, uintv *lane, mv *on,
                              vertex *a, vertex *a2, mv *d3) {
  if (!packed) {
    int sv = s_list[chunk];
    for (int k = 0; k < LANES; ++k) {
      s_[k] = sv;
      l_[k] = k;
    }
    *s = (intv)(sv);
    *lane = CONVERT(uintv, LANE_LOAD(l_));
    *on = masks[chunk];
    copy_rows(a, &y[sv - 1], END_ROWS);
    copy_rows(a2, &y[max(sv - 2, 0)], HEAD_ROWS);
    *d3 = y[max(sv - 3, 0)].delta;
    return;
  }
  int first = chunk * LANES, in_[LANES];
  for (int k = 0; k < LANES; ++k) {
    int q = first + k < n ? pairs[first + k] : LANES;
    s_[k] = q / LANES;
    l_[k] = q % LANES;
    in_[k] = first + k < n ? -1 : 0;
  }
  *s = LANE_LOAD(s_);
  *lane = CONVERT(uintv, LANE_LOAD(l_));
  *on = LANE_LOAD(in_);
  /* a vector's pairs are in order of s: it holds few values of s. The first value to read each
   * fills every slot; a2 and d3 are read where they count (light_side: s >= 2, s >= 4) */
  int lo = s_[0], hi = s_[min(LANES, n - first) - 1];
  for (int sv = lo; sv <= hi; ++sv) {
    mv this_s = *s == sv, all = (mv)(-1);
    permute_rows(a, &y[sv - 1], *lane, sv == lo ? all : this_s, END_ROWS);
    if (sv >= 2) permute_rows(a2, &y[sv - 2], *lane, sv == max(lo, 2) ? all : this_s, HEAD_ROWS);
    if (sv >= 4) permute_rows(d3, &y[sv - 3].delta, *lane, sv == max(lo, 4) ? all : this_s, 1);
  }
  if (hi < 2) copy_rows(a2, a, HEAD_ROWS);     /* read by no slot: defined all the same */
  if (hi < 4) *d3 = (mv)(0);
}

#if HAS_SPECTRAL
/* the wavelengths of a vector's slots (light_pair: packed, each its own lane's) and 1/Σ of their pdfs */
static inline void slot_wavelengths(col wl, fv wnorm, uintv lane, int packed, col *swl, fv *snorm) {
  *swl = wl;
  *snorm = wnorm;
  if (packed) {
    permute_rows(swl, &wl, lane, (mv)(-1), ROWS_OF(col));
    permute_rows(snorm, &wnorm, lane, (mv)(-1), 1);
  }
}
#endif

__kernel void splat_paths(ulong seed, uint case_key, uint n_batches, uint first, uint count,
                          __global double *images, __global double *stats SCENE_PARAM) {
  const uint batch = get_global_id(0);
  if (batch >= n_batches) return;
#if STRATEGY_IMAGES && IMAGE_DEPTH == 0
  return;          /* unbounded: no triangle of strategy images to draw (the host asks for none) */
#endif
  const uint n_pix = WIDTH * HEIGHT;
  __global double *img = images + (size_t)batch * (SLOTS * 3 * n_pix);
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32);
  const float3 cam = CAM_ORIGIN;
  uintv bad = (uintv)(0), segments = (uintv)(0), capped = (uintv)(0);
  vertex y[NL];

  for (uint base = first; base < first + count; base += LANES) {
    uintv sample = (uintv)(base) + CONVERT(uintv, LANE_IOTA);
    mv live = CONVERT(MASKV, sample < first + count);
    intv pixel = CONVERT(intv, sample % n_pix);
    philox4x32_10v_block C0 = philox4x32_10v(sample, (uintv)(batch), 0u, (uintv)(case_key), k0, k1);
    philox4x32_10v_block L0 = philox4x32_10v(sample, (uintv)(batch), 1u, (uintv)(case_key), k0, k1);

    /* light vertices a lane's subpath does not reach are read (masked) by every strategy: keep them harmless */
    for (int k = 0; k < NL; ++k) {
      y[k].p = y[k].n = splat3(0.0f, 0.0f, 0.0f);
      y[k].beta = y[k].refl = csplat(0.0f);
#if HAS_DISPERSION
      y[k].rw = csplat(1.0f);
#endif
      y[k].fwd = y[k].rev = y[k].acc = (fv)(0.0f);
      y[k].delta = y[k].front = (mv)(0);
      y[k].prim = (intv)(-1);
      y[k].bsdf = (fv)(0.0f);
#if HAS_ROUGH || HAS_MEDIUM
      y[k].wi = splat3(0.0f, 0.0f, 0.0f);
#endif
#if HAS_MEDIUM
      y[k].vol = (mv)(0);
      y[k].med = (intv)(-1);
      y[k].sig = (fv)(0.0f);
      y[k].tseg = (fv)(1.0f);
#endif
    }

#if HAS_SPECTRAL
    /* the sample's wavelengths, shared by both subpaths */
    col wl = csplat(0.0f);
    fv wnorm = (fv)(1.0f);
    start_wavelengths(&wl, &wnorm, (mv)(-1), sample, (uintv)(batch), case_key, k0, k1);
#endif

    /* the light subpath, stored: up to NL vertices */
    emission_t e = sample_emission(u01_floatv(L0.v[0]), u01_floatv(L0.v[1]), u01_floatv(L0.v[2]), u01_floatv(L0.v[3]),
                                   u01_floatv(C0.v[2]) WL_ARG SCENE_ARG);
    y[0].p = e.y;
    y[0].n = e.ny;
    y[0].fwd = select(e.inv_area, (fv)(1.0f), e.point) / (float)N_LIGHTS_;    /* a point light: by selection alone */
    y[0].delta = e.point;
    y[0].beta = cscale(e.Le, 1.0f / y[0].fwd);
    y[0].front = (mv)(-1);
    y[0].prim = e.li;
    ray_t rl;
    rl.d = e.w;
    rl.beta = cscale(y[0].beta, e.cos_w / e.pdf_w);
#if HAS_DISPERSION
    rl.rw = csplat(1.0f);
#endif
    rl.pdf_w = e.pdf_w;
    rl.eta2 = (fv)(1.0f);
    rl.alive = live;
#if HAS_MEDIUM
    {
      intv m0 = emission_medium(e SCENE_ARG);
      y[0].med = m0;
      rl.med = m0;
    }
    rl.hero = (intv)(-1);
    rl.rel = splat3(1.0f, 1.0f, 1.0f);
    rl.flights = (uintv)(0u);
#endif
    const fv beta0 = cmax(rl.beta);       /* roulette compares the importance with its start, as light.cl */
    intv ny = select((intv)(0), (intv)(1), live);
    for (int k = 1; k < NL; ++k) {
      if (!ANY(rl.alive)) break;
      y[k] = extend(y[k - 1], &rl, 1u, sample, batch, case_key, k0, k1, &capped WL_ARG SCENE_ARG);
      ny += CONVERT(intv, rl.alive) & 1;
      segments += CONVERT(uintv, rl.alive) & 1u;
      scatter(&y[k], &y[k - 1], &rl, k, 0, beta0, sample, batch, 1u, case_key, k0, k1 WL_ARG SCENE_ARG);
    }
    /* each light vertex's share of the MIS sums that no connection changes (y[k - 2].rev is set) */
    {
      fv acc = (fv)(0.0f);
      for (int k = 2; k < NL; ++k) {
        int i = k - 2;
        mv ok = i == 0 ? ~y[0].delta : i == 1 ? ~y[1].delta : ~y[i].delta & ~y[i - 1].delta;
        acc = ratio(y[i].rev, y[i].fwd) * (one_if(ok) + acc);
        y[k].acc = acc;
      }
    }

    /* t = 1: light vertex y[s-1] connected to the camera, splatted where it lands. The splats
     * wait (in order) until the camera subpath is done, their pixels fetched meanwhile: random
     * pixels of a batch image are cache misses */
    int t1_pix[NL][LANES];
    float t1_c[NL][3][LANES];
    int n_t1 = 0;
    {
      int pairs_[LANES * NL + LANES];
      int s_list[NL], n_s;
      mv masks[NL];
      int n_pairs = connection_masks(y, ny, (mv)(-1), 1, masks, s_list, &n_s);
      const int packed = packs(n_pairs, n_s);
      if (packed) connection_pairs(masks, s_list, n_s, pairs_);
      for (int chunk = 0; chunk < vectors_of(packed, n_pairs, n_s); ++chunk, ++n_t1) {
        int s_[LANES], l_[LANES];
        intv s;
        uintv lane;
        mv on, d3;
        vertex a, a2;
        light_pair(y, masks, pairs_, s_list, packed, chunk, n_pairs, s_, l_, &s, &lane, &on, &a, &a2, &d3);
        LANE_STORE((intv)(-1), t1_pix[n_t1]);
        col ra;
        const float3 cp = CAM_ORIGIN;
        fv fa = vertex_f(a, splat3(cp.x, cp.y, cp.z), s == 1, 0, &ra SCENE_ARG);
        fv g, cx, pc;
        v3 an = a.n;
#if HAS_MEDIUM
        /* a medium vertex: the connection's normal is the camera's direction, so its cosine is 1 (light.cl) */
        an = sel3(an, normalize3(sub3(splat3(cp.x, cp.y, cp.z), a.p)), a.vol);
#endif
#if HAS_ROUGH_DIELECTRIC
        /* a rough dielectric connects to a camera on either side */
        an = sel3(an, neg3(an), (a.prim >= 0) & (a.bsdf == (fv)(B_ROUGHDIELECTRIC)) &
                                (dot3(sub3(splat3(cp.x, cp.y, cp.z), a.p), an) < 0.0f));
#endif
        intv pix = camera_connection(a.p, an, a.prim, on & (fa > 0.0f), &g, &cx, &pc SCENE_ARG);
        if (!ANY(pix >= 0)) continue;
        v3 wc = sub3(splat3(cp.x, cp.y, cp.z), a.p);
        fv d2 = dot3(wc, wc);
#if HAS_MEDIUM
        /* the transmittance to the camera, and its mean in the pdf the camera would have sampled a with */
        v3 T = camera_transmittance(a.p, a.prim, connection_medium(a, scale3(wc, rsqrt(d2)) SCENE_ARG), pix >= 0
                                    SCENE_ARG);
#if DEFECT == TDEFECT_BDPT_MEDIUM_NO_TRANSMITTANCE
        T = splat3(1.0f, 1.0f, 1.0f);
#endif
        fv yr1 = pc * mean3(T) * select(cx, a.sig, a.vol) / d2;
#else
        fv yr1 = pc * cx / d2;
#endif
        fv yr2 = select((fv)(0.0f), to_area_at(scatter_pdf_from(a, splat3(cp.x, cp.y, cp.z), a2.p SCENE_ARG), a.p, a2,
                                               TSEG(a)), s >= 2);
        fv wt = mis_weight((fv)(0.0f), light_side(a, a2, d3, s, yr1, yr2));
        col ca = cscale(cmul(a.beta, ra), fa * cx * g * wt);
#if HAS_MEDIUM
        ca = mul3(ca, T);
#endif
#if HAS_SPECTRAL
        /* linear sRGB at the slot's own lane's wavelengths */
        col swl;
        fv snorm;
        slot_wavelengths(wl, wnorm, lane, packed, &swl, &snorm);
#if HAS_DISPERSION && DEFECT != TDEFECT_BDPT_DISPERSION_NO_BALANCE
        ca = cscale(ca, spectral_balance(swl, a.rw));
#endif
        v3 c = to_rgb(ca, swl, snorm);
#else
        v3 c = ca;
#endif
        LANE_STORE(pix, t1_pix[n_t1]);
        LANE_STORE(c.x, t1_c[n_t1][0]);
        LANE_STORE(c.y, t1_c[n_t1][1]);
        LANE_STORE(c.z, t1_c[n_t1][2]);
        for (int k = 0; k < LANES; ++k)
          if (t1_pix[n_t1][k] >= 0) __builtin_prefetch(img + 3 * (size_t)t1_pix[n_t1][k], 1, 3);
#if STRATEGY_IMAGES
        splat(img + 3 * (size_t)n_pix, select((intv)(-1), pix + STRATEGY_INDEX(s, 1) * (int)n_pix,
                                                  (pix >= 0) & (s <= IMAGE_DEPTH)),
              c, &bad);
#endif
      }
    }

    /* the camera subpath, connected vertex by vertex as it goes: only its last two vertices
     * and the window sums are kept */
    fv fx = CONVERT(REALV, pixel % (int)WIDTH) + u01_floatv(C0.v[0]);
    fv fy = CONVERT(REALV, pixel / (int)WIDTH) + u01_floatv(C0.v[1]);
    const float3 fw = CAM_FORWARD;
    ray_t rc;
    rc.d = camera_ray(fx, fy);
    fv ct = dot3(rc.d, splat3(fw.x, fw.y, fw.z));
    rc.beta = csplat(1.0f);
#if HAS_DISPERSION
    rc.rw = csplat(1.0f);
#endif
    rc.pdf_w = 1.0f / (FILM_AREA * ct * ct * ct);
    rc.eta2 = (fv)(1.0f);
    rc.alive = live;
#if HAS_MEDIUM
    rc.med = (intv)(CAM_MEDIUM);
    rc.hero = (intv)(-1);
    rc.rel = splat3(1.0f, 1.0f, 1.0f);
    rc.flights = (uintv)(0u);
#endif
    vertex prev, cur;                      /* z[t-2] and z[t-1] */
    prev.p = splat3(cam.x, cam.y, cam.z);
    prev.n = splat3(fw.x, fw.y, fw.z);
    prev.beta = rc.beta;
#if HAS_DISPERSION
    prev.rw = rc.rw;
#endif
    prev.fwd = (fv)(1.0f);
    prev.rev = prev.acc = (fv)(0.0f);
    prev.delta = (mv)(0);
    prev.front = (mv)(-1);
    prev.prim = (intv)(-1);
    prev.refl = csplat(0.0f);
    prev.bsdf = (fv)(0.0f);
#if HAS_ROUGH || HAS_MEDIUM
    prev.wi = splat3(0.0f, 0.0f, 0.0f);
#endif
#if HAS_MEDIUM
    prev.vol = (mv)(0);
    prev.med = (intv)(CAM_MEDIUM);
    prev.sig = (fv)(0.0f);
    prev.tseg = (fv)(1.0f);
#endif
    mv pdelta = (mv)(0);                   /* z[t-3] is a delta vertex */
    fv W[NL > 2 ? NL - 1 : 1];             /* W[j]: the camera side's sum over z[t-2-j] .. z[t-3] */
    for (int j = 0; j < (NL > 2 ? NL - 1 : 1); ++j) W[j] = (fv)(0.0f);
    col L = csplat(0.0f);
    for (int t = 2; MAX_DEPTH < 0 || t - 1 <= MAX_DEPTH; ++t) {
      if (!ANY(rc.alive)) break;
      cur = extend(prev, &rc, 0u, sample, batch, case_key, k0, k1, &capped WL_ARG SCENE_ARG);
      mv here = rc.alive;
      segments += CONVERT(uintv, here) & 1u;
      scatter(&cur, &prev, &rc, t - 1, 1, (fv)(1.0f), sample, batch, 0u, case_key, k0, k1 WL_ARG SCENE_ARG);
      if (MAX_DEPTH < 0 && t - 1 >= SAFETY_DEPTH) {      /* cut, counted: the case fails */
        capped += CONVERT(uintv, rc.alive) & 1u;
        rc.alive = (mv)(0);
      }

      /* s = 0: the camera vertex on an emitter, seen from its front */
#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
      if (STRATEGY_ON(0, t)) {
        fv lidx;
        GATHER(lidx, cur.prim, PRIM(j, W_LIGHT));
        mv on = here & (lidx >= 0.0f) & cur.front;
#if HAS_MEDIUM
        on &= ~cur.vol;                  /* a medium vertex's prim (-1) reads record 0 */
#endif
        if (ANY(on)) {
          col Le_e;
          COLOUR_AT(Le_e, cur.prim, PRIM, W_LE);
          fv ia = area_pdf(cur.prim SCENE_ARG);
          /* the emitter's normal as the light sees it (the vertex's n may be turned for a two-sided BSDF) */
          vertex ev = cur;
          ev.n = normal_at(cur.prim, cur.p SCENE_ARG);
          fv zr1 = ia / (float)N_LIGHTS_;
          fv zr2 = t >= 3 ? to_area_at(diffuse_pdf(ev, prev.p), cur.p, prev, TSEG(cur)) : (fv)(0.0f);
          int m = CAMERA_WINDOW(0, t);
          fv wt = mis_weight(camera_side(cur, prev, pdelta, W[max(m - 2, 0)], (intv)(m), zr1, zr2), (fv)(0.0f));
          col c = csel(csplat(0.0f), cscale(cmul(cur.beta, Le_e), wt), on);
#if HAS_DISPERSION && DEFECT != TDEFECT_BDPT_DISPERSION_NO_BALANCE
          c = cscale(c, spectral_balance(wl, cur.rw));
#endif
          L = cadd(L, c);
#if STRATEGY_IMAGES
          if (t - 1 <= IMAGE_DEPTH)
            splat(img + (size_t)(1 + STRATEGY_INDEX(0, t)) * 3 * n_pix, select((intv)(-1), pixel, on),
                  to_rgb(cscale(c, (float)n_pix), wl, wnorm), &bad);
#endif
        }
      }
#endif
      /* s >= 1: connect light vertex y[s-1] and camera vertex z[t-1]. The lanes' subpaths end
       * at different lengths, so a loop over s would leave most lanes idle: the pairs (s, lane)
       * are packed LANES to a vector, s by s, each slot reading its lane's vertices and adding to
       * its lane's sum, a lane's in order of s (the same sums as that loop) */
      mv cam_ok = here & ~cur.delta;
      if (ANY(cam_ok)) {
        int pairs_[LANES * NL + LANES], s_list[NL], n_s;
        mv masks[NL];
        int n_pairs = connection_masks(y, ny, cam_ok, t, masks, s_list, &n_s);
        const int packed = packs(n_pairs, n_s);
        if (packed) connection_pairs(masks, s_list, n_s, pairs_);
        float Lc[CHANNELS][LANES];
        if (packed)
          for (int i = 0; i < CHANNELS; ++i) LANE_STORE(CHANNEL(L, i), Lc[i]);
        for (int chunk = 0; chunk < vectors_of(packed, n_pairs, n_s); ++chunk) {
          int s_[LANES], l_[LANES];
          intv s, m;
          uintv lane;
          mv on, all = (mv)(-1);
          vertex a, a2, b, pv;                 /* y[s-1], y[s-2], z[t-1], z[t-2] */
          mv d3, pd;                           /* y[s-3] and z[t-3] are delta */
          fv Wm;
          light_pair(y, masks, pairs_, s_list, packed, chunk, n_pairs, s_, l_, &s, &lane, &on, &a, &a2, &d3);
          if (packed) {
            m = CAMERA_WINDOW(s, t);
            permute_rows(&b, &cur, lane, all, END_ROWS);
            permute_rows(&pv, &prev, lane, all, HEAD_ROWS);
            permute_rows(&pd, &pdelta, lane, all, 1);
            for (int sv = s_[0]; sv <= s_[min(LANES, n_pairs - chunk * LANES) - 1]; ++sv)
              permute_rows(&Wm, &W[max(CAMERA_WINDOW(sv, t) - 2, 0)], lane, sv == s_[0] ? all : s == sv, 1);
          } else {
            int sv = s_[0];
            copy_rows(&b, &cur, END_ROWS);
            copy_rows(&pv, &prev, HEAD_ROWS);
            pd = pdelta;
            m = (intv)(CAMERA_WINDOW(sv, t));
            Wm = W[max(CAMERA_WINDOW(sv, t) - 2, 0)];
          }
          mv s1 = s == 1;
          col ra, rb;
          fv fa = vertex_f(a, b.p, s1, 0, &ra SCENE_ARG), fb = vertex_f(b, a.p, (mv)(0), 1, &rb SCENE_ARG);
          v3 wv = sub3(a.p, b.p);
          fv d2 = dot3(wv, wv), dist = sqrt(d2);
          wv = scale3(wv, 1.0f / dist);
          fv ca = select(fabs(dot3(wv, a.n)), (fv)(1.0f), s1 & a.delta), cb = fabs(dot3(wv, b.n));
#if HAS_MEDIUM
          ca = select(ca, (fv)(1.0f), a.vol);       /* a medium vertex has no cosine */
          cb = select(cb, (fv)(1.0f), b.vol);
#endif
          on &= (fa > 0.0f) & (fb > 0.0f);
          if (!ANY(on)) continue;
#if DEFECT != TDEFECT_BDPT_NO_VISIBILITY
          on &= ~occluded(b.p, wv, dist, a.prim, b.prim, on SCENE_ARG);
#if HAS_ROUGH_DIELECTRIC && HAS_SPHERE
          on &= ~behind_own_sphere(a, b.p, b.prim, wv, dist SCENE_ARG);
#endif
#endif
          fv G = ca * cb / d2;
          /* the reverse pdfs this connection sets */
          fv pa = vertex_pdf(a, b.p, s1 SCENE_ARG), pb = vertex_pdf(b, a.p, (mv)(0) SCENE_ARG);
#if HAS_MEDIUM
          /* the transmittance along the connection (through null boundaries), and the reverse
           * pdfs across it in the volumetric measure: T times σt at a medium end, |cos| at a surface */
          v3 T = transmittance(b.p, wv, dist, b.prim, connection_medium(b, wv SCENE_ARG), on SCENE_ARG);
#if DEFECT == TDEFECT_BDPT_MEDIUM_NO_TRANSMITTANCE
          T = splat3(1.0f, 1.0f, 1.0f);
#endif
          fv Tm = mean3(T);
          fv zr1 = pa * Tm * select(cb, b.sig, b.vol) / d2;
          fv yr1 = pb * Tm * select(ca, a.sig, a.vol) / d2;
#else
          fv zr1 = pa * cb / d2;
          fv yr1 = pb * ca / d2;
#endif
          fv zr2 = t >= 3 ? to_area_at(scatter_pdf_from(b, a.p, pv.p SCENE_ARG), b.p, pv, TSEG(b)) : (fv)(0.0f);
          fv yr2 = select((fv)(0.0f), to_area_at(scatter_pdf_from(a, b.p, a2.p SCENE_ARG), a.p, a2, TSEG(a)), s >= 2);
          fv wt = mis_weight(camera_side(b, pv, pd, Wm, m, zr1, zr2), light_side(a, a2, d3, s, yr1, yr2));
          col c = csel(csplat(0.0f), cscale(cmul(cmul(a.beta, ra), cmul(rb, b.beta)), fa * fb * G * wt), on);
#if HAS_MEDIUM
          c = mul3(c, T);
#endif
#if HAS_SPECTRAL
          col swl;                             /* the slot's lane's wavelengths */
          fv snorm;
          slot_wavelengths(wl, wnorm, lane, packed, &swl, &snorm);
#if HAS_DISPERSION && DEFECT != TDEFECT_BDPT_DISPERSION_NO_BALANCE
          c = cscale(c, spectral_balance(swl, cmul(a.rw, b.rw)));
#endif
#endif
          if (packed) {
            for (int i = 0; i < CHANNELS; ++i) {
              float c_[LANES];
              LANE_STORE(CHANNEL(c, i), c_);
              for (int k = 0; k < LANES; ++k) Lc[i][l_[k]] += c_[k];   /* c is 0 where off: L += c for every lane, as a loop over s */
            }
          } else {
            L = cadd(L, c);
          }
#if STRATEGY_IMAGES
          {
            /* the slot's lane's pixel in strategy (s, t)'s image */
            int px_[LANES], sp_[LANES];
            LANE_STORE(pixel, px_);
            for (int k = 0; k < LANES; ++k) sp_[k] = px_[l_[k]];
            intv where = LANE_LOAD(sp_) + STRATEGY_INDEX(s, t) * (int)n_pix;
            splat(img + 3 * (size_t)n_pix, select((intv)(-1), where, on & (s + t - 1 <= IMAGE_DEPTH)),
                  to_rgb(cscale(c, (float)n_pix), swl, snorm), &bad);
          }
#endif
        }
        if (packed)
          for (int i = 0; i < CHANNELS; ++i) CHANNEL(L, i) = LANE_LOAD(Lc[i]);
      }

      /* the window sums move on by z[t-2], whose reverse pdf scatter() has just set */
      if (t >= 3) {
        fv rho = ratio(prev.rev, prev.fwd), ok = one_if(~prev.delta & ~pdelta);
        for (int j = NL - 2; j >= 1; --j) W[j] = rho * (ok + (j >= 2 ? W[j - 1] : (fv)(0.0f)));
      }
      pdelta = prev.delta;
      prev = cur;
    }
    for (int i = 0; i < n_t1; ++i)
      splat(img, LANE_LOAD(t1_pix[i]), V3(LANE_LOAD(t1_c[i][0]), LANE_LOAD(t1_c[i][1]), LANE_LOAD(t1_c[i][2])), &bad);
    /* camera contributions: this sample's pixel; the host divides by the batch's samples, of
     * which each pixel has 1 / n_pix */
    splat(img, select((intv)(-1), pixel, live), to_rgb(cscale(L, (float)n_pix), wl, wnorm), &bad);
  }
  __global double *st = stats + (size_t)batch * STAT_WORDS;
  st[ST_NON_FINITE] += (double)HSUM(bad); st[ST_CAPPED] += (double)HSUM(capped);
  st[ST_SEGMENTS] += (double)HSUM(segments);
}
