/* path.cl: camera-side light transport (docs/theory.md §9): path tracing with BSDF
 * sampling (METHOD_PATH) or with next-event estimation and MIS (METHOD_PATH_NEE), Russian
 * roulette from RR_DEPTH segments on.
 *
 * A work-item renders one pixel with LANES (16) paths at once, one per vector lane, each
 * lane taking samples lane, lane + LANES, ... and starting its next sample as soon as its
 * path ends, so lanes stay busy whatever the path lengths. Every ray is tested against one
 * primitive at a time in all lanes: the scene's data is the same for every lane.
 *
 * The scene's geometry, sampling and camera are the headers' beside it, shared with light.cl
 * and bdpt.cl.
 * The harness prepends the scene (transport/kernel.py): PRIM_WORDS floats per primitive,
 * LIGHT_WORDS per light, the camera, and HAS_* feature knobs; only the features a scene has
 * are compiled in. With SCENE_IN_BUFFER = 1 the scene is read from the `scene` argument
 * instead of compiled-in constants: the generic kernel the benchmark compares with.
 *
 * Random numbers: iteration k of the path of sample s in pixel p draws Philox blocks 2k and
 * 2k + 1 of stream p · 2^32 + s (rng.h's counter layout): a function of (seed, case, pixel,
 * sample, draw) alone. Words: 0, 1 the film position (k = 0), 2, 3 the BSDF sample, 4 light
 * selection (or the dielectric's choice), 5, 6 the point on the light, 7 roulette. A lane in a
 * medium also draws block 2^31 + k (below 2k for any k a path reaches, so scenes without media
 * draw what they drew before): 0 the channel, 1 the free-flight distance, 2, 3 the phase
 * direction; a medium vertex takes its light sample and roulette from words 4 to 7. Each lane
 * sums its samples in order and the lanes are summed in lane order: the same bytes whatever
 * the work-group size or launch split. Units and conventions are Mitsuba 3's (scene.py).
 *
 * Media (HAS_MEDIUM): each lane knows the medium its ray is in (-1: none), switching it where it
 * crosses a null boundary or refracts, by the side of the normal. Distances are drawn from one
 * channel's σt, the path's hero channel (uniform, drawn at its first free flight), and the path
 * is weighted by the average over channels of its pdf (the balance heuristic over channels, as
 * pbrt-v4's spectral MIS): each lane carries the channels' path pdfs relative to each other, so
 * the spectral weight of a whole path stays below 3, where the balance taken per free flight
 * multiplies factors up to 3 along long paths (heavy tails). Homogeneous media have each
 * channel's transmittance in closed form: no null collisions, whose chains the max-σt scheme
 * would spend on the less dense channels.
 * Null crossings do not count as depth; next-event rays multiply by the transmittance along
 * them (through null boundaries, anything else occludes); MIS weighs phase against light
 * sampling at medium vertices as BSDF against light sampling at surfaces.
 *
 * Spectral scenes (HAS_SPECTRAL): a lane's path carries its radiance at NW wavelengths (4: hero
 * wavelength sampling; 1: a single wavelength), drawn from word 0 of block WAVELENGTH_BLOCK
 * when the sample starts; reflectances and emission are looked up at them, and the path's
 * radiance becomes linear sRGB when it ends (spectrum.h).
 *
 * Knobs (-D), defaults in abi.h: METHOD, MIS, MAX_DEPTH (-1: unbounded), RR_DEPTH, DEFECT,
 * SAFETY_DEPTH, the HAS_* features, NW, SCENE_IN_BUFFER.
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
#include "intersect.h"
#include "sampling.h"
#include "media.h"
#include "lights.h"
#include "bsdf.h"
#include "camera.h"

/* next-event estimation at a rough surface: its lanes and parameters (bsdf.h) */
#if HAS_ROUGH
#define ROUGH_PARAM , mv glossy, const rough_t *rs
#define ROUGH_ARG(g, r) , g, r
#else
#define ROUGH_PARAM
#define ROUGH_ARG(g, r)
#endif

static inline fv mis_weight(fv a, fv b) {
#if DEFECT == TDEFECT_MIS_DOUBLE_COUNT
  return (fv)(1.0f);
#elif MIS == MIS_BALANCE
  return a / (a + b);
#else
  return a * a / (a * a + b * b);
#endif
}

/* next-event estimation at p (normal n, diffuse reflectance refl) in lanes `on`: each lane's
 * light contribution over the selection, with its MIS weight against cosine sampling; in lanes
 * `vol` p is a medium vertex (ray direction wi, phase asymmetry hg), and med the lane's medium;
 * in lanes `glossy` (HAS_ROUGH) a rough surface rs, reached along wi, with its BSDF's eval
 * (radiance's) and pdf */
static inline col next_event(fv us, fv u1, fv u2, v3 p, v3 n, col refl, intv self, mv on, mv vol, v3 wi, fv hg,
                             intv med ROUGH_PARAM WL_PARAM SCENE_PARAM) {
  fv ut;
  intv l, li = pick_light(us, &l, &ut SCENE_ARG);
  col f = cscale(refl, (fv)(INV_PI));
  v3 y, ny;
  col Le;
  fv pdf;
  mv delta = (mv)(0);
  fv kind;
  GATHER(kind, li, PRIM(j, W_KIND));
  {
    /* planar lights (and spheres from inside) by area */
    y = sample_light_area(&li, kind, ut, u1, u2 SCENE_ARG);
#if HAS_SPHERE_LIGHT
    mv by_cone = (mv)(0);
    fv cone = (fv)(-2.0f);
    if (ANY(kind == (fv)(K_SPHERE))) {
      cone = sphere_cone_cos(li, p SCENE_ARG);
      by_cone = (kind == (fv)(K_SPHERE)) & (cone > -1.5f);
      if (ANY(by_cone)) {
        /* uniform in the cone of directions to the sphere, and the near intersection */
        v3 o;
        fv r;
        GATHER3(o, li, PRIM, W_O);
        GATHER(r, li, PRIM(j, W_RADIUS));
        v3 w = sample_cone(normalize3(sub3(o, p)), cone, u1, u2);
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
    pdf = area_pdf(li SCENE_ARG) * d2 / cl;
#if HAS_SPHERE_LIGHT
    pdf = select(pdf, cone_pdf(cone), by_cone);
#endif
    COLOUR_AT(Le, li, PRIM, W_LE);
  }
#if HAS_POINT_LIGHT
  delta = li < 0;
  if (ANY(delta)) {
    v3 pos;
    col I;
    GATHER3(pos, l, LIGHT, LW_POSITION);
    COLOUR_AT(I, l, LIGHT, LW_INTENSITY);
    y = sel3(y, pos, delta);
    Le = csel(Le, I, delta);
  }
#endif
  v3 w = sub3(y, p);
  fv d2 = dot3(w, w), dist = sqrt(d2);
  w = scale3(w, 1.0f / dist);
  fv c = dot3(w, n);
  mv facing = c > 0.0f;
#if MIS != MIS_NONE
  fv bpdf = c * INV_PI;
#endif
#if HAS_ROUGH
  if (ANY(glossy)) {
    /* f·cos in place of refl/π · cos; a dielectric's light may lie on either side */
    col fr = rough_eval(rs, neg3(wi), w, 1);
    f = csel(f, fr, glossy);
    c = select(c, (fv)(1.0f), glossy);
    facing = select(facing, cmax(fr) > 0.0f, glossy);
#if MIS != MIS_NONE
    bpdf = select(bpdf, rough_pdf(rs, neg3(wi), w), glossy);
#endif
  }
#endif
#if HAS_MEDIUM
  /* at a medium vertex the phase function takes the place of f·cos, and is its own pdf */
  if (ANY(vol)) {
    fv ph = phase_eval(dot3(wi, w), hg);
    c = select(c, ph, vol);
    f = csel(f, csplat(1.0f), vol);
    facing |= vol;
#if MIS != MIS_NONE
    bpdf = select(bpdf, ph, vol);
#endif
  }
#endif
  /* emitters are one-sided: light leaves on the normal's side */
  mv ok = on & facing & (delta | ((dot3(ny, w) < 0.0f) & (pdf > 0.0f) & isfinite(pdf)));
  if (!ANY(ok)) return csplat(0.0f);
  ok &= ~occluded(p, w, dist, li, self, ok SCENE_ARG);
  pdf /= (float)N_LIGHTS_;
#if DEFECT == TDEFECT_GENERIC_LIGHT_COUNT && SCENE_IN_BUFFER
  pdf *= (float)N_LIGHTS_ / (float)N_PRIMS_;
#endif
#if MIS == MIS_NONE
  fv wt = (fv)(1.0f);
#else
  fv wt = mis_weight(pdf, bpdf);
#endif
  fv g = select(c * wt / pdf, c / d2 * (float)N_LIGHTS_, delta);    /* a point light: I cos/d² */
  col r = cscale(cmul(f, Le), select((fv)(0.0f), g, ok));
#if HAS_MEDIUM
  v3 T = transmittance(p, w, dist, self, med, ok SCENE_ARG);
#if DEFECT == TDEFECT_POINT_LIGHT_NO_TRANSMITTANCE
  T = sel3(T, splat3(1.0f, 1.0f, 1.0f), delta);
#endif
  r = mul3(r, T);
#endif
  return r;
}

/* ---- the camera path's iteration, step by step (render's loop calls them in this order) ---- */

/* each lane's path: where its ray is, what it carries, and what MIS and media need of its last
 * vertex */
typedef struct {
  v3 o, d, prev, prev_n;        /* the ray; the last vertex and its shading normal */
  col beta, L;                  /* throughput and radiance gathered */
#if HAS_SPECTRAL
  col wl;                       /* the lane's wavelengths, as grid positions ... */
  fv wnorm;                     /* ... and 1/Σ of their pdfs */
#if HAS_DISPERSION
  col rw;                       /* each wavelength's path pdf over the hero's */
#endif
#endif
  intv self, depth, crossings;  /* the primitive the ray leaves (-1: none); vertices; null crossings */
  mv specular;                  /* the last vertex was a delta one (or the camera) */
  fv eta2;                      /* Π (η_t/η_i)² of the refractions: roulette weighs radiance without it */
#if HAS_ROUGH
  mv prev_glossy;               /* the last surface vertex was a rough one ... */
  fv prev_bpdf;                 /* ... and sampled its direction with this pdf */
#endif
#if HAS_MEDIUM
  intv med;                     /* the medium the ray is in */
  mv prev_vol;                  /* the last vertex scattered in a medium ... */
  fv prev_pdf;                  /* ... and drew its direction with this pdf */
  intv hero;                    /* the channel free flights are drawn with */
  v3 rel;                       /* the channels' path pdfs, over their largest */
#endif
} path_t;

/* what one iteration's segment found: the hit (or the medium vertex before it) */
typedef struct {
  intv prim;
  fv t;
  v3 p, n;
  fv cos_o;
  mv hit, vol, pass;            /* a surface hit; a medium vertex; a null boundary crossed */
} segment_t;

#if HAS_SPECTRAL
#define PATH_WAVELENGTHS(P) const col wl = (P)->wl     /* COLOUR_AT and WL_ARG read `wl` */
#else
#define PATH_WAVELENGTHS(P)
#endif

/* lanes `fresh` start a sample: a camera ray through the pixel (film position from words 0, 1
 * of A) and, spectral, the sample's wavelengths */
static inline void start_paths(path_t *P, mv fresh, philox4x32_10v_block A, uintv sample, uint pixel, uint px,
                               uint py, uint case_key, uint k0, uint k1) {
  const float3 cam = CAM_ORIGIN;
  v3 dc = camera_ray((float)(px + (DEFECT == TDEFECT_PIXEL_OFFSET)) + u01_floatv(A.v[0]),
                     (float)py + u01_floatv(A.v[1]));
  P->o = sel3(P->o, splat3(cam.x, cam.y, cam.z), fresh);
  P->d = sel3(P->d, dc, fresh);
  P->beta = csel(P->beta, csplat(1.0f), fresh);
  P->L = csel(P->L, csplat(0.0f), fresh);
#if HAS_SPECTRAL
  start_wavelengths(&P->wl, &P->wnorm, fresh, sample, (uintv)(pixel), case_key, k0, k1);
#if HAS_DISPERSION
  P->rw = csel(P->rw, csplat(1.0f), fresh);
#endif
#endif
  P->prev = sel3(P->prev, P->o, fresh);
  P->self = select(P->self, (intv)(-1), fresh);
  P->depth = select(P->depth, (intv)(0), fresh);
  P->crossings = select(P->crossings, (intv)(0), fresh);
  P->specular |= fresh;
  P->eta2 = select(P->eta2, (fv)(1.0f), fresh);
#if HAS_ROUGH
  P->prev_glossy &= ~fresh;
#endif
#if HAS_MEDIUM
  P->med = select(P->med, (intv)(CAM_MEDIUM), fresh);
  P->prev_vol &= ~fresh;
  P->hero = select(P->hero, (intv)(-1), fresh);
  P->rel = sel3(P->rel, splat3(1.0f, 1.0f, 1.0f), fresh);
#endif
}

/* the ray's next segment in lanes `active`: the nearest surface, or (a lane in a medium) the
 * free flight's vertex before it, drawn from block C; counts the segments */
static inline segment_t trace_segment(path_t *P, mv active, uintv sample, uint pixel, uintv k, uint case_key,
                                      uint k0, uint k1, philox4x32_10v_block *C, uintv *segments SCENE_PARAM) {
  segment_t s;
  s.t = intersect(P->o, P->d, P->self, &s.prim SCENE_ARG);
  s.hit = active & (s.prim >= 0);
#if HAS_MEDIUM
  /* free flight: scatter at ts < t (lanes vol), or reach the surface (or escape) */
  s.vol = medium_flight(sample, (uintv)(pixel), k, case_key, k0, k1, P->med, active, &s.t, &s.hit, &P->hero, &P->beta,
                        &P->rel, C SCENE_ARG);
  *segments -= CONVERT(uintv, s.hit | s.vol);
#else
  s.vol = (mv)(0);
  *segments -= CONVERT(uintv, s.hit);
#endif
  s.pass = (mv)(0);
  s.p = madd3(P->d, s.t, P->o);
  s.n = normal_at(s.prim, s.p SCENE_ARG);
  s.cos_o = -dot3(P->d, s.n);
  return s;
}

#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
/* emitters the segment hits from their front add their radiance, weighted against next-event
 * estimation's sample of the same point (path tracing alone: weight 1) */
static inline void add_emission(path_t *P, const segment_t *s SCENE_PARAM) {
  PATH_WAVELENGTHS(P);
  fv lidx;
  GATHER(lidx, s->prim, PRIM(j, W_LIGHT));
  mv glow = s->hit & (lidx >= 0.0f) & (s->cos_o > 0.0f);
  if (ANY(glow)) {
    col Le;
    COLOUR_AT(Le, s->prim, PRIM, W_LE);
#if METHOD == METHOD_PATH
    fv wt = (fv)(1.0f);
#elif MIS == MIS_NONE
    fv wt = select((fv)(0.0f), (fv)(1.0f), P->specular);
#else
    /* both pdfs of the segment prev -> p as next_event computes them, from the surface
     * points, so that the two strategies' weights sum to 1 */
    v3 w = normalize3(sub3(s->p, P->prev));
    fv bpdf = fmax(dot3(w, P->prev_n), 0.0f) * INV_PI;
#if HAS_ROUGH
    bpdf = select(bpdf, P->prev_bpdf, P->prev_glossy);
#endif
#if HAS_MEDIUM
    bpdf = select(bpdf, P->prev_pdf, P->prev_vol);
#endif
    fv wb = mis_weight(bpdf, light_pdf(s->prim, P->prev, s->p, s->n SCENE_ARG));
    fv wt = select(wb, (fv)(1.0f), P->specular);
#endif
    P->L = cmadd(cmul(P->beta, Le), select((fv)(0.0f), wt, glow), P->L);
  }
}
#endif

/* what the segment's end is: a vertex (of depth), a null crossing (s->pass, none), or the path's
 * end (*end: an escape, MAX_DEPTH, or the safety caps, counted in *capped); returns the lanes
 * going on from a surface vertex, s->vol and s->pass those going on from the others */
static inline mv classify_vertex(path_t *P, segment_t *s, mv active, mv *end, uintv *capped SCENE_PARAM) {
#if HAS_MEDIUM
  *end &= ~s->vol;
  s->pass = null_crossing(s->prim, s->hit SCENE_ARG);   /* through a null boundary: no vertex */
  mv real = (s->hit & ~s->pass) | s->vol;
#else
  mv real = s->hit;
#endif
  P->depth += CONVERT(intv, real) & 1;
  if (MAX_DEPTH >= 0) *end |= real & (P->depth >= MAX_DEPTH);
  mv cap = real & ~*end & (P->depth >= SAFETY_DEPTH);
#if HAS_MEDIUM
  /* null crossings add no depth: a ray caught between two null faces at an edge would loop
   * forever, so they have their own cap, counted like the depth's */
  P->crossings += CONVERT(intv, s->pass) & 1;
  cap |= s->pass & ~*end & (P->crossings >= SAFETY_DEPTH);
#endif
  *capped -= CONVERT(uintv, cap);
  *end |= cap;
  mv go = active & ~*end;
#if HAS_MEDIUM
  s->pass &= go;
  s->vol &= go;
  go &= ~(s->pass | s->vol);                         /* go: the lanes at surface vertices */
#endif
  return go;
}

#if HAS_DIELECTRIC
/* lanes `diel` on glass: the Fresnel choice (word 0 of B) of reflection or refraction into *dn;
 * weight 1, and in radiance units (η_i/η_t)² on refraction, as Mitsuba's dielectric */
static inline void dielectric_vertex(path_t *P, const segment_t *s, mv diel, philox4x32_10v_block B, v3 *dn
                                     SCENE_PARAM) {
  fv eta, e;
  GATHER(eta, s->prim, PRIM(j, W_ETA));             /* η_inside / η_outside */
#if HAS_DISPERSION
  /* the hero wavelength's η picks the direction; the others' throughput and path pdf (relative
   * to λ0's) take dispersion_ratios (bsdf.h) */
  fv cb, a0 = eta;
  GATHER(cb, s->prim, PRIM(j, W_CAUCHY_B));
  eta = cauchy_eta(a0, cb, P->wl.c[0]);
#endif
  mv reflect;
  *dn = sel3(*dn, sample_dielectric(P->d, s->n, s->cos_o, eta, u01_floatv(B.v[0]), &reflect, &e), diel);
  mv refract = diel & ~reflect;
#if HAS_DISPERSION
  col ratio = dispersion_ratios(s->cos_o, a0, cb, eta, P->wl, diel, reflect);
  mv bends = refract & (cb != 0.0f);
  fv before = wavelength_pdf(P->wl.c[0]), after = before;
  for (int i = 1; i < NW; ++i) {
    before += wavelength_pdf(P->wl.c[i]) * P->rw.c[i];
    P->rw.c[i] *= ratio.c[i];
    after += wavelength_pdf(P->wl.c[i]) * P->rw.c[i];
#if DEFECT == TDEFECT_DISPERSION_KEEPS_SECONDARIES
    P->beta.c[i] *= select(ratio.c[i], (fv)(1.0f), bends);
#else
    P->beta.c[i] *= ratio.c[i];
#endif
  }
  /* the balance heuristic over the wavelengths' path pdfs is 1/Σ_j p(λj)·rw_j, and to_rgb
   * divides by Σ_j p(λj): what the path adds from here on carries their ratio */
  P->beta = csel(P->beta, cscale(P->beta, before / after), diel);
#endif
  P->beta = csel(P->beta, cscale(P->beta, e * e), refract);
  P->eta2 = select(P->eta2, P->eta2 / (e * e), refract);
#if HAS_MEDIUM
  P->med = select(P->med, medium_beyond(s->prim, s->n, *dn SCENE_ARG), refract);
#endif
}
#endif

/* next-event estimation from lanes `at` (a surface vertex, or with `vol` a medium one of phase
 * asymmetry hg), words 0-2 of B, unless the light's segment would pass MAX_DEPTH */
static inline void next_event_at(path_t *P, const segment_t *s, mv at, mv vol, intv self, col refl, fv hg, intv med,
                                 philox4x32_10v_block B ROUGH_PARAM SCENE_PARAM) {
#if METHOD == METHOD_PATH_NEE
  PATH_WAVELENGTHS(P);
  mv room = at;
  if (MAX_DEPTH >= 0) room &= P->depth + 1 <= MAX_DEPTH;
  if (ANY(room)) {
    col Ld = next_event(u01_floatv(B.v[0]), u01_floatv(B.v[1]), u01_floatv(B.v[2]), s->p, s->n, refl, self, room,
                        vol & room, P->d, hg, med ROUGH_ARG(glossy & room, rs) WL_ARG SCENE_ARG);
    P->L = cadd(P->L, csel(csplat(0.0f), cmul(P->beta, Ld), room));
  }
#endif
}

/* the BSDF at surface vertices *go: glass, the black back of a one-sided BSDF (leaves *go and
 * ends the path; two-sided diffuse turns around), the mirror, or the diffuse lobe with next-event
 * estimation and cosine sampling (words 2, 3 of A), or a rough conductor's with next-event
 * estimation and its visible-normal sampling (the same words). The next direction into *dn;
 * returns the non-delta lanes */
static inline mv surface_vertex(path_t *P, segment_t *s, mv *go, mv *end, v3 *dn, philox4x32_10v_block A,
                                philox4x32_10v_block B SCENE_PARAM) {
  PATH_WAVELENGTHS(P);
  fv bsdf, two;
  col refl;
  GATHER(bsdf, s->prim, PRIM(j, W_BSDF));
  COLOUR_AT(refl, s->prim, PRIM, W_REFL);
  mv diel = (mv)(0);
#if HAS_DIELECTRIC
  diel = *go & (bsdf == (fv)(B_DIELECTRIC));
  if (ANY(diel)) dielectric_vertex(P, s, diel, B, dn SCENE_ARG);
#endif
  mv through = diel;                               /* two-sided by nature */
#if HAS_ROUGH_DIELECTRIC
  through |= *go & (bsdf == (fv)(B_ROUGHDIELECTRIC));
#endif
  mv back = *go & ~through & (s->cos_o <= 0.0f);
#if HAS_TWO_SIDED
  GATHER(two, s->prim, PRIM(j, W_TWO));
  mv turn = back & (two != 0.0f);
  s->n = sel3(s->n, neg3(s->n), turn);
  s->cos_o = select(s->cos_o, -s->cos_o, turn);
  back &= ~turn;
#endif
  *end |= back;
  *go &= ~back;
  mv diffuse = *go & (bsdf == (fv)(B_DIFFUSE));
#if HAS_MIRROR
  mv mirror = *go & (bsdf == (fv)(B_MIRROR));
  if (ANY(mirror)) {
    *dn = sel3(*dn, madd3(s->n, 2.0f * s->cos_o, P->d), mirror);
#if DEFECT == TDEFECT_LOSSY_MIRROR
    P->beta = csel(P->beta, cscale(cmul(P->beta, refl), s->cos_o), mirror);
#else
    P->beta = csel(P->beta, cmul(P->beta, refl), mirror);
#endif
  }
#endif
  mv black = diffuse & (cmax(refl) <= 0.0f);
  *end |= black;
  diffuse &= ~black;
  mv glossy = (mv)(0);
#if HAS_ROUGH
#if HAS_ROUGH_CONDUCTOR
  glossy |= *go & (bsdf == (fv)(B_ROUGHCONDUCTOR));
#endif
#if HAS_ROUGH_DIELECTRIC
  glossy |= *go & (bsdf == (fv)(B_ROUGHDIELECTRIC));
#endif
  rough_t rs;
  if (ANY(glossy)) rs = rough_at(s->prim, s->n SCENE_ARG);
#endif
  if (ANY(diffuse | glossy)) {
#if HAS_MEDIUM
    intv lmed = P->med;
#else
    intv lmed = (intv)(-1);
#endif
    next_event_at(P, s, diffuse | glossy, (mv)(0), s->prim, refl, (fv)(0.0f), lmed, B ROUGH_ARG(glossy, &rs)
                  SCENE_ARG);
    fv c;
    v3 dd = sample_cosine_hemisphere(s->n, u01_floatv(A.v[2]), u01_floatv(A.v[3]), &c);
    *dn = sel3(*dn, dd, diffuse);
    P->beta = csel(P->beta, cmul(P->beta, refl), diffuse);
    P->prev_n = sel3(P->prev_n, s->n, diffuse);
  }
#if HAS_ROUGH
  if (ANY(glossy)) {
    v3 wo;
    fv pdf, eti;
    mv refr;
    /* a dielectric's lobe by word 0 of B, which next-event estimation used for its light: the two
     * estimates are added, so each stays unbiased */
    v3 w = rough_sample(&rs, neg3(P->d), u01_floatv(B.v[0]), u01_floatv(A.v[2]), u01_floatv(A.v[3]), 1, &wo, &pdf,
                        &refr, &eti);
    *dn = sel3(*dn, wo, glossy);
    P->beta = csel(P->beta, cmul(P->beta, w), glossy);
    P->eta2 = select(P->eta2, P->eta2 / (eti * eti), glossy & refr);
    P->prev_bpdf = select(P->prev_bpdf, pdf, glossy);
    *end |= glossy & ~(pdf > 0.0f);              /* the sample failed (weight 0) */
  }
  P->prev_glossy = select(P->prev_glossy, glossy, diffuse | glossy);
#endif
  return diffuse | glossy;
}

#if HAS_MEDIUM
/* medium vertices s->vol: next-event estimation and a phase-sampled direction (words 2, 3 of C)
 * into *dn; null crossings s->pass keep their direction and change medium. Returns the lanes
 * going on */
static inline mv medium_vertex(path_t *P, const segment_t *s, mv go, v3 *dn, philox4x32_10v_block B,
                               philox4x32_10v_block C SCENE_PARAM) {
  if (ANY(s->vol)) {
    fv hg;
    GATHER(hg, P->med, MED(j, M_G));
    next_event_at(P, s, s->vol, s->vol, (intv)(-1), csplat(0.0f), hg, P->med, B ROUGH_ARG((mv)(0), 0) SCENE_ARG);
    fv ppdf;
    v3 dv = sample_phase(P->d, hg, u01_floatv(C.v[2]), u01_floatv(C.v[3]), &ppdf);
    *dn = sel3(*dn, dv, s->vol);
    P->prev_pdf = select(P->prev_pdf, ppdf, s->vol);
  }
  P->prev_vol = select(P->prev_vol, s->vol, go | s->vol);
  go |= s->vol;
  *dn = sel3(*dn, P->d, s->pass);
  P->med = select(P->med, medium_beyond(s->prim, s->n, P->d SCENE_ARG), s->pass);
  return go;
}
#endif

/* Russian roulette from RR_DEPTH vertices on (word 3 of B), by the throughput in radiance units;
 * survivors divided by the survival probability. Returns the lanes going on */
static inline mv roulette(path_t *P, mv go, mv *end, philox4x32_10v_block B) {
  mv rr = go & (P->depth >= RR_DEPTH);
  if (ANY(rr)) {
    fv q = fmin(cmax(P->beta) * P->eta2, 0.95f);
    mv die = rr & ~(u01_floatv(B.v[3]) < q);
#if DEFECT != TDEFECT_RR_NO_DIVISION
    P->beta = csel(P->beta, cscale(P->beta, 1.0f / q), rr & ~die);
#endif
    *end |= die;
    go &= ~die;
  }
  return go;
}

/* lanes `go` move their ray to the segment's end, in direction dn; null crossings pass on */
static inline void advance(path_t *P, const segment_t *s, mv go, v3 dn) {
  P->prev = sel3(P->prev, s->p, go);
#if HAS_MEDIUM
  P->self = select(P->self, select(s->prim, (intv)(-1), s->vol), go | s->pass);
  go |= s->pass;
#else
  P->self = select(P->self, s->prim, go);
#endif
  P->o = sel3(P->o, s->p, go);
#if HAS_MEDIUM
  /* a null face met again at (almost) no distance: the ray is on an edge between two null faces,
   * which would take turns as `self` forever; step past the edge (the step is far below what
   * any test resolves) */
  P->o = sel3(P->o, madd3(P->d, (fv)(NULL_EDGE_STEP), s->p), s->pass & (s->t < NULL_EDGE_STEP));
#endif
  P->d = sel3(P->d, dn, go);
}

/* Σ, Σ², Σ³ per channel of a pixel's finite samples, per lane */
typedef struct { doublev s1r, s1g, s1b, s2r, s2g, s2b, s3r, s3g, s3b; } pixel_sums;

/* lanes `done` score their path's radiance (as linear sRGB); non-finite ones are counted in *bad */
static inline void score(pixel_sums *S, const path_t *P, mv done, uintv *bad) {
  v3 Lc = to_rgb(P->L, P->wl, P->wnorm);
  mv fin = isfinite(Lc.x) & isfinite(Lc.y) & isfinite(Lc.z);
  mv take = done & fin;
  *bad -= CONVERT(uintv, done & ~fin);
  doublev r = CONVERT(doublev, select((fv)(0.0f), Lc.x, take)), g = CONVERT(doublev, select((fv)(0.0f), Lc.y, take)),
          bl = CONVERT(doublev, select((fv)(0.0f), Lc.z, take));
  S->s1r += r; S->s1g += g; S->s1b += bl;
  doublev r2 = r * r, g2 = g * g, b2 = bl * bl;
  S->s2r += r2; S->s2g += g2; S->s2b += b2;
  S->s3r += r2 * r; S->s3g += g2 * g; S->s3b += b2 * bl;
}

/* output per pixel (abi.h's PX_ words): Σ, Σ², Σ³ of each channel over its finite samples,
 * then the counts of non-finite samples, of capped paths, and of segments traced */
__kernel void render(ulong seed, uint case_key, uint first_pixel, uint n_pixels, uint sample0, uint spp,
                     __global double *out SCENE_PARAM) {
  uint gid = get_global_id(0);
  if (gid >= n_pixels) return;
  const uint pixel = first_pixel + gid;
  const uint px = pixel % WIDTH, py = pixel / WIDTH;
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32);
  const float3 cam = CAM_ORIGIN;

  pixel_sums S;
  S.s1r = S.s1g = S.s1b = S.s2r = S.s2g = S.s2b = S.s3r = S.s3g = S.s3b = 0.0;
  uintv bad = (uintv)(0), capped = (uintv)(0), segments = (uintv)(0);

  /* samples [sample0, sample0 + spp): lane l takes sample0 + l, + LANES, ... (a sequential run's
     looks render the next range) */
  const uint sample_end = sample0 + spp;
  uintv sample = (uintv)(sample0) + CONVERT(uintv, LANE_IOTA);
  mv active = CONVERT(MASKV, sample < sample_end);
  uintv k = (uintv)(0);                             /* iteration of each lane's path */
  path_t P;
  P.o = splat3(cam.x, cam.y, cam.z);
  P.d = P.o;
  P.prev = P.o;
  P.prev_n = P.o;
  P.beta = csplat(1.0f);
  P.L = csplat(0.0f);
#if HAS_SPECTRAL
  P.wl = csplat(0.0f);
  P.wnorm = (fv)(0.0f);
#if HAS_DISPERSION
  P.rw = csplat(1.0f);
#endif
#endif
  P.self = (intv)(-1);
  P.depth = (intv)(0);
  P.crossings = (intv)(0);
  P.specular = (mv)(-1);
  P.eta2 = (fv)(1.0f);
#if HAS_ROUGH
  P.prev_glossy = (mv)(0);
  P.prev_bpdf = (fv)(0.0f);
#endif
#if HAS_MEDIUM
  P.med = (intv)(CAM_MEDIUM);
  P.prev_vol = (mv)(0);
  P.prev_pdf = (fv)(0.0f);
  P.hero = (intv)(-1);
  P.rel = splat3(1.0f, 1.0f, 1.0f);
#endif

  while (ANY(active)) {
    philox4x32_10v_block A = philox4x32_10v(sample, (uintv)(pixel), 2u * k, (uintv)(case_key), k0, k1);
    philox4x32_10v_block B = philox4x32_10v(sample, (uintv)(pixel), 2u * k + 1u, (uintv)(case_key), k0, k1);
    mv fresh = CONVERT(MASKV, k == 0u);
    if (ANY(fresh)) start_paths(&P, fresh, A, sample, pixel, px, py, case_key, k0, k1);
    philox4x32_10v_block C;
    segment_t s = trace_segment(&P, active, sample, pixel, k, case_key, k0, k1, &C, &segments SCENE_ARG);
    mv end = ~s.hit;
#if HAS_AREA_LIGHT || HAS_SPHERE_LIGHT
    add_emission(&P, &s SCENE_ARG);
#endif
    mv go = classify_vertex(&P, &s, active, &end, &capped SCENE_ARG);
    v3 dn = P.d;                                     /* the next direction */
    mv diffuse = surface_vertex(&P, &s, &go, &end, &dn, A, B SCENE_ARG);
#if HAS_MEDIUM
    go = medium_vertex(&P, &s, go, &dn, B, C SCENE_ARG);
#endif
    go &= ~end;
    P.specular = select(P.specular, ~diffuse, go);
#if HAS_MEDIUM
    P.specular &= ~s.vol;
#endif
    go = roulette(&P, go, &end, B);
    advance(&P, &s, go, dn);
#if HAS_MEDIUM
    go |= s.pass;
#endif
    k += CONVERT(uintv, go) & 1u;

    /* lanes whose path ended: score it, and start the lane's next sample */
    mv done = active & ~go;
    if (ANY(done)) {
      score(&S, &P, done, &bad);
      sample = select(sample, sample + (uint)LANES, CONVERT(uintv, done));
      k = select(k, (uintv)(0u), CONVERT(uintv, done));
      active &= ~(done & CONVERT(MASKV, sample >= sample_end));
    }
  }
  __global double *w = out + (size_t)gid * PIXEL_WORDS;
  w[PX_S1] = HSUM(S.s1r); w[PX_S1 + 1] = HSUM(S.s1g); w[PX_S1 + 2] = HSUM(S.s1b);
  w[PX_S2] = HSUM(S.s2r); w[PX_S2 + 1] = HSUM(S.s2g); w[PX_S2 + 2] = HSUM(S.s2b);
  w[PX_S3] = HSUM(S.s3r); w[PX_S3 + 1] = HSUM(S.s3g); w[PX_S3 + 2] = HSUM(S.s3b);
  w[PX_NON_FINITE] = (double)HSUM(bad); w[PX_CAPPED] = (double)HSUM(capped); w[PX_SEGMENTS] = (double)HSUM(segments);
}
