/* bdpt_subpath.h: BDPT's subpaths (bdpt.cl): the stored vertex, its area pdfs, how a subpath
 * grows a vertex (extend) and scatters from it (scatter), and what a vertex scatters towards
 * a connection (vertex_f, vertex_pdf). Included by bdpt.cl alone, after its NL. */
#ifndef MCH_TRANSPORT_BDPT_SUBPATH_H
#define MCH_TRANSPORT_BDPT_SUBPATH_H

/* what a connection's MIS sum reads of the two vertices behind its end (y[s-2], y[s-3]; z[t-2],
 * z[t-3]; bdpt_connect.h's light_tail, camera_tail): q, the first's reverse pdf (sampled from the
 * end) over its forward pdf; ok, 1 where neither is delta (a light end: plus its acc); delta, the
 * first's flag. Where every BSDF is diffuse or delta (REV_FIXED) the end's pdf towards the first
 * does not depend on where the connection arrives from: light vertices carry their tail, found
 * once as the subpath is traced, and a camera vertex's is found once for all its connections */
typedef struct { fv q, ok; mv delta; } tail_t;
#define REV_FIXED (!(HAS_ROUGH || HAS_MEDIUM))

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
#if REV_FIXED
  tail_t tail;          /* light vertices: light_tail, found once the subpath is traced */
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

#endif
