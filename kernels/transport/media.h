/* media.h: homogeneous participating media (HAS_MEDIUM): transmittance, free flights,
 * null boundaries; the phase function is phase.h's. */
#ifndef MCH_TRANSPORT_MEDIA_H
#define MCH_TRANSPORT_MEDIA_H

#include "lanes.h"
#include "scene.h"
#include "intersect.h"
#include "sampling.h"
#include "phase.h"

#if HAS_MEDIUM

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
  GATHER(in, prim, PMED(j, PM_INTERIOR));
  GATHER(ex, prim, PMED(j, PM_EXTERIOR));
  return CONVERT(intv, select(in, ex, dot3(d, n) > 0.0f));
}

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

/* a free flight of lanes `inside` (each in its medium med) along a ray whose surface hit is *t
 * away, for path.cl and light.cl alike (importance and radiance attenuate the same): the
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

#endif

#endif
