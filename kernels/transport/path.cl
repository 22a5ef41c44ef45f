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

#define WAVELENGTH_BLOCK 0xffffffffu     /* above every block a path's iterations or media draw */

#include "lanes.h"
#include "scene.h"
#include "spectrum.h"
#include "intersect.h"
#include "sampling.h"
#include "media.h"
#include "lights.h"
#include "bsdf.h"
#include "camera.h"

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
 * `vol` p is a medium vertex (ray direction wi, phase asymmetry hg), and med the lane's medium */
static inline col next_event(fv us, fv u1, fv u2, v3 p, v3 n, col refl, intv self, mv on, mv vol, v3 wi, fv hg,
                             intv med WL_PARAM SCENE_PARAM) {
  intv l, li = pick_light(us, &l SCENE_ARG);
  col f = cscale(refl, (fv)(INV_PI));
  v3 y, ny;
  col Le;
  fv pdf;
  mv delta = (mv)(0);
  fv kind;
  GATHER(kind, li, PRIM(j, W_KIND));
  {
    /* planar lights (and spheres from inside) by area */
    y = sample_light_area(li, kind, u1, u2 SCENE_ARG);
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
        fv phi = 2.0f * PI_F * u2, cphi = mch_cos(phi), sphi = mch_sin(phi);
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
#if MIS == MIS_NONE
  fv wt = (fv)(1.0f);
#else
  fv wt = mis_weight(pdf, bpdf);
#endif
  fv g = select(c * wt / pdf, c / d2 * (float)N_LIGHTS_, delta);    /* a point light: I cos/d² */
  col r = cscale(cmul(f, Le), select((fv)(0.0f), g, ok));
#if HAS_MEDIUM
  r = mul3(r, transmittance(p, w, dist, self, med, ok SCENE_ARG));
#endif
  return r;
}

/* output per pixel (abi.h's PX_ words): Σ, Σ², Σ³ of each channel over its finite samples,
 * then the counts of non-finite samples, of capped paths, and of segments traced */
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
  v3 o = splat3(cam.x, cam.y, cam.z), d = o, prev = o, prev_n = o;
  col beta = csplat(1.0f), L = csplat(0.0f);
#if HAS_SPECTRAL
  col wl = csplat(0.0f);                            /* each lane's wavelengths, as grid positions ... */
  fv wnorm = (fv)(0.0f);                            /* ... and 1/Σ of their pdfs */
#if HAS_DISPERSION
  col rw = csplat(1.0f);                            /* each wavelength's path pdf over the hero's */
#endif
#endif
  intv self = (intv)(-1), depth = (intv)(0), crossings = (intv)(0);
  mv specular = (mv)(-1);
  fv eta2 = (fv)(1.0f);
#if HAS_MEDIUM
  intv med = (intv)(CAM_MEDIUM);                    /* the medium each lane's ray is in */
  mv prev_vol = (mv)(0);                            /* the last vertex scattered in a medium ... */
  fv prev_pdf = (fv)(0.0f);                         /* ... and drew its direction with this pdf */
  intv hero = (intv)(-1);                           /* the channel free flights are drawn with */
  v3 rel = splat3(1.0f, 1.0f, 1.0f);                /* the channels' path pdfs, over their largest */
#endif

  while (ANY(active)) {
    philox4x32_10v_block A = philox4x32_10v(sample, (uintv)(pixel), 2u * k, (uintv)(case_key), k0, k1);
    philox4x32_10v_block B = philox4x32_10v(sample, (uintv)(pixel), 2u * k + 1u, (uintv)(case_key), k0, k1);
    mv fresh = CONVERT(MASKV, k == 0u);
    if (ANY(fresh)) {
      v3 dc = camera_ray((float)(px + (DEFECT == TDEFECT_PIXEL_OFFSET)) + u01_floatv(A.v[0]),
                         (float)py + u01_floatv(A.v[1]));
      o = sel3(o, splat3(cam.x, cam.y, cam.z), fresh);
      d = sel3(d, dc, fresh);
      beta = csel(beta, csplat(1.0f), fresh);
      L = csel(L, csplat(0.0f), fresh);
#if HAS_SPECTRAL
      philox4x32_10v_block W = philox4x32_10v(sample, (uintv)(pixel), (uintv)(WAVELENGTH_BLOCK), (uintv)(case_key),
                                              k0, k1);
      fv wn;
      wl = csel(wl, wavelengths(u01_floatv(W.v[0]), &wn), fresh);
      wnorm = select(wnorm, wn, fresh);
#if HAS_DISPERSION
      rw = csel(rw, csplat(1.0f), fresh);
#endif
#endif
      prev = sel3(prev, o, fresh);
      self = select(self, (intv)(-1), fresh);
      depth = select(depth, (intv)(0), fresh);
      crossings = select(crossings, (intv)(0), fresh);
      specular |= fresh;
      eta2 = select(eta2, (fv)(1.0f), fresh);
#if HAS_MEDIUM
      med = select(med, (intv)(CAM_MEDIUM), fresh);
      prev_vol &= ~fresh;
      hero = select(hero, (intv)(-1), fresh);
      rel = sel3(rel, splat3(1.0f, 1.0f, 1.0f), fresh);
#endif
    }
    intv prim;
    fv t = intersect(o, d, self, &prim SCENE_ARG);
    mv hit = active & (prim >= 0);
#if HAS_MEDIUM
    /* free flight: scatter at ts < t (lanes vol), or reach the surface (or escape) */
    philox4x32_10v_block C;
    mv vol = medium_flight(sample, (uintv)(pixel), k, case_key, k0, k1, med, active, &t, &hit, &hero, &beta, &rel, &C
                           SCENE_ARG);
    segments -= CONVERT(uintv, hit | vol);
#else
    segments -= CONVERT(uintv, hit);
#endif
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
        col Le;
        COLOUR_AT(Le, prim, PRIM, W_LE);
#if METHOD == METHOD_PATH
        fv wt = (fv)(1.0f);
#elif MIS == MIS_NONE
        fv wt = select((fv)(0.0f), (fv)(1.0f), specular);
#else
        /* both pdfs of the segment prev -> p as next_event computes them, from the surface
         * points, so that the two strategies' weights sum to 1 */
        v3 w = normalize3(sub3(p, prev));
        fv bpdf = fmax(dot3(w, prev_n), 0.0f) * INV_PI;
#if HAS_MEDIUM
        bpdf = select(bpdf, prev_pdf, prev_vol);
#endif
        fv wb = mis_weight(bpdf, light_pdf(prim, prev, p, n SCENE_ARG));
        fv wt = select(wb, (fv)(1.0f), specular);
#endif
        L = cmadd(cmul(beta, Le), select((fv)(0.0f), wt, glow), L);
      }
    }
#endif
#if HAS_MEDIUM
    end &= ~vol;
    mv pass = null_crossing(prim, hit SCENE_ARG);   /* through a null boundary: no vertex */
    mv real = (hit & ~pass) | vol;
#else
    mv real = hit;
#endif
    depth += CONVERT(intv, real) & 1;
    if (MAX_DEPTH >= 0) end |= real & (depth >= MAX_DEPTH);
    mv cap = real & ~end & (depth >= SAFETY_DEPTH);
#if HAS_MEDIUM
    /* null crossings add no depth: a ray caught between two null faces at an edge would loop
     * forever, so they have their own cap, counted like the depth's */
    crossings += CONVERT(intv, pass) & 1;
    cap |= pass & ~end & (crossings >= SAFETY_DEPTH);
#endif
    capped -= CONVERT(uintv, cap);
    end |= cap;
    mv go = active & ~end;
#if HAS_MEDIUM
    pass &= go;
    vol &= go;
    go &= ~(pass | vol);                             /* go: the lanes at surface vertices */
#endif

    fv bsdf, two;
    col refl;
    GATHER(bsdf, prim, PRIM(j, W_BSDF));
    COLOUR_AT(refl, prim, PRIM, W_REFL);
    mv diel = (mv)(0);
    v3 dn = d;                                       /* the next direction */
#if HAS_DIELECTRIC
    diel = go & (bsdf == (fv)(B_DIELECTRIC));
    if (ANY(diel)) {
      /* weight 1, and in radiance units (η_i/η_t)² on refraction, as Mitsuba's dielectric */
      fv eta, e;
      GATHER(eta, prim, PRIM(j, W_ETA));             /* η_inside / η_outside */
#if HAS_DISPERSION
      /* the hero wavelength's η picks the direction. Reflection is the same direction at every
       * wavelength, chosen with probability F(λ0): λk's throughput and path pdf (relative to
       * λ0's) take F(λk)/F(λ0). A dispersive refraction bends every other wavelength elsewhere:
       * their throughput and pdf of this path are 0, and λ0 carries the path alone */
      fv cb, a0 = eta;
      GATHER(cb, prim, PRIM(j, W_CAUCHY_B));
      eta = cauchy_eta(a0, cb, wl.c[0]);
      fv ed, ci, ct;
      fv F0 = fresnel_dielectric(cos_o, eta, &ed, &ci, &ct);
#endif
      mv reflect;
      dn = sel3(dn, sample_dielectric(d, n, cos_o, eta, u01_floatv(B.v[0]), &reflect, &e), diel);
      mv refract = diel & ~reflect;
#if HAS_DISPERSION
      mv bends = refract & (cb != 0.0f);
      fv before = wavelength_pdf(wl.c[0]), after = before;
      for (int i = 1; i < NW; ++i) {
        fv Fi = fresnel_dielectric(cos_o, cauchy_eta(a0, cb, wl.c[i]), &ed, &ci, &ct);
        fv ratio = select((fv)(1.0f), Fi / F0, diel & reflect & (cb != 0.0f));
        ratio = select(ratio, (fv)(0.0f), bends);
        before += wavelength_pdf(wl.c[i]) * rw.c[i];
        rw.c[i] *= ratio;
        after += wavelength_pdf(wl.c[i]) * rw.c[i];
#if DEFECT == TDEFECT_DISPERSION_KEEPS_SECONDARIES
        beta.c[i] *= select(ratio, (fv)(1.0f), bends);
#else
        beta.c[i] *= ratio;
#endif
      }
      /* the balance heuristic over the wavelengths' path pdfs is 1/Σ_j p(λj)·rw_j, and to_rgb
       * divides by Σ_j p(λj): what the path adds from here on carries their ratio */
      beta = csel(beta, cscale(beta, before / after), diel);
#endif
      beta = csel(beta, cscale(beta, e * e), refract);
      eta2 = select(eta2, eta2 / (e * e), refract);
#if HAS_MEDIUM
      med = select(med, medium_beyond(prim, n, dn SCENE_ARG), refract);
#endif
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
      beta = csel(beta, cscale(cmul(beta, refl), cos_o), mirror);
#else
      beta = csel(beta, cmul(beta, refl), mirror);
#endif
    }
#endif
    mv black = diffuse & (cmax(refl) <= 0.0f);
    end |= black;
    diffuse &= ~black;
    if (ANY(diffuse)) {
#if METHOD == METHOD_PATH_NEE
      mv room = diffuse;
      if (MAX_DEPTH >= 0) room &= depth + 1 <= MAX_DEPTH;
      if (ANY(room)) {
#if HAS_MEDIUM
        intv lmed = med;
#else
        intv lmed = (intv)(-1);
#endif
        col Ld = next_event(u01_floatv(B.v[0]), u01_floatv(B.v[1]), u01_floatv(B.v[2]), p, n, refl, prim, room,
                            (mv)(0), d, (fv)(0.0f), lmed WL_ARG SCENE_ARG);
        L = cadd(L, csel(csplat(0.0f), cmul(beta, Ld), room));
      }
#endif
      fv c;
      v3 dd = sample_cosine_hemisphere(n, u01_floatv(A.v[2]), u01_floatv(A.v[3]), &c);
      dn = sel3(dn, dd, diffuse);
      beta = csel(beta, cmul(beta, refl), diffuse);
      prev_n = sel3(prev_n, n, diffuse);
    }
#if HAS_MEDIUM
    if (ANY(vol)) {
      fv hg;
      GATHER(hg, med, MED(j, M_G));
#if METHOD == METHOD_PATH_NEE
      mv room = vol;
      if (MAX_DEPTH >= 0) room &= depth + 1 <= MAX_DEPTH;
      if (ANY(room)) {
        col Ld = next_event(u01_floatv(B.v[0]), u01_floatv(B.v[1]), u01_floatv(B.v[2]), p, n, refl, (intv)(-1), room,
                            room, d, hg, med WL_ARG SCENE_ARG);
        L = cadd(L, csel(csplat(0.0f), cmul(beta, Ld), room));
      }
#endif
      fv ppdf;
      v3 dv = sample_phase(d, hg, u01_floatv(C.v[2]), u01_floatv(C.v[3]), &ppdf);
      dn = sel3(dn, dv, vol);
      prev_pdf = select(prev_pdf, ppdf, vol);
    }
    prev_vol = select(prev_vol, vol, go | vol);
    go |= vol;
    dn = sel3(dn, d, pass);
    med = select(med, medium_beyond(prim, n, d SCENE_ARG), pass);
#endif
    go &= ~end;
    specular = select(specular, ~diffuse, go);
#if HAS_MEDIUM
    specular &= ~vol;
#endif
    mv rr = go & (depth >= RR_DEPTH);
    if (ANY(rr)) {
      fv q = fmin(cmax(beta) * eta2, 0.95f);
      mv die = rr & ~(u01_floatv(B.v[3]) < q);
#if DEFECT != TDEFECT_RR_NO_DIVISION
      beta = csel(beta, cscale(beta, 1.0f / q), rr & ~die);
#endif
      end |= die;
      go &= ~die;
    }
    prev = sel3(prev, p, go);
#if HAS_MEDIUM
    self = select(self, select(prim, (intv)(-1), vol), go | pass);
    go |= pass;
#else
    self = select(self, prim, go);
#endif
    o = sel3(o, p, go);
#if HAS_MEDIUM
    /* a null face met again at (almost) no distance: the ray is on an edge between two null faces,
     * which would take turns as `self` forever; step past the edge (the step is far below what
     * any test resolves) */
    o = sel3(o, madd3(d, (fv)(NULL_EDGE_STEP), p), pass & (t < NULL_EDGE_STEP));
#endif
    d = sel3(d, dn, go);
    k += CONVERT(uintv, go) & 1u;

    /* lanes whose path ended: score it, and start the lane's next sample */
    mv done = active & ~go;
    if (ANY(done)) {
      v3 Lc = to_rgb(L, wl, wnorm);
      mv fin = isfinite(Lc.x) & isfinite(Lc.y) & isfinite(Lc.z);
      mv take = done & fin;
      bad -= CONVERT(uintv, done & ~fin);
      doublev r = CONVERT(doublev, select((fv)(0.0f), Lc.x, take)), g = CONVERT(doublev, select((fv)(0.0f), Lc.y, take)),
              bl = CONVERT(doublev, select((fv)(0.0f), Lc.z, take));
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
  w[PX_S1] = HSUM(s1r); w[PX_S1 + 1] = HSUM(s1g); w[PX_S1 + 2] = HSUM(s1b);
  w[PX_S2] = HSUM(s2r); w[PX_S2 + 1] = HSUM(s2g); w[PX_S2 + 2] = HSUM(s2b);
  w[PX_S3] = HSUM(s3r); w[PX_S3 + 1] = HSUM(s3g); w[PX_S3 + 2] = HSUM(s3b);
  w[PX_NON_FINITE] = (double)HSUM(bad); w[PX_CAPPED] = (double)HSUM(capped); w[PX_SEGMENTS] = (double)HSUM(segments);
}
