/* light.cl: light tracing (docs/theory.md §9; Veach 1997, 10.2): paths start on the emitters
 * and every vertex that can scatter towards the camera is connected to it (the t = 1
 * strategies), including the emitter's own point (s = 1, t = 1: emitters the camera sees).
 *
 * A path leaves light l (picked uniformly) from a point uniform by area with a cosine-
 * distributed direction on the emitting side (a point light: uniformly over the sphere), so
 * its weight is Le·A·π·N_LIGHTS (I·4π·N_LIGHTS). A connection of vertex x to the pinhole at c
 * adds β f(x) |cos θ_x| / (d² A_pix cos³ θ_c) to the pixel the segment crosses: the camera's
 * importance 1/(A_pix cos⁴ θ_c) on a film at distance 1 (A_pix its pixel area) times the
 * geometry term cos θ_x cos θ_c / d². Light paths carry importance: refraction has no
 * (η_i/η_t)² factor. Delta vertices cannot be connected, so a scene whose camera sees a delta
 * surface directly is refused on the host.
 *
 * Splatting stays reproducible: work-item b owns batch image b, which it alone adds to, its
 * lanes in lane order. Batch b traces paths i = 0, 1, ... of its own, i in lane
 * i mod LANES, in launches of fixed size, so the bytes are a function of the seed, the case
 * and the batch count alone. The batches are independent images: the host takes each
 * pixel's mean and standard error over them.
 *
 * Random numbers: iteration k of path i of batch b draws Philox blocks 2k and 2k + 1 of stream
 * b · 2^32 + i. Words at k = 0: 0 light selection, 1, 2 the point on the light, 3, 4 the
 * emitted direction; at every k: 5, 6 the BSDF sample (or 5 the dielectric's choice), 7
 * roulette. (max_depth >= 1 always, so the s = 1 connection is always in.) A lane in a medium
 * also draws block 2^31 + k, as path.cl's (below 2k for any k a path reaches, so scenes
 * without media draw what they drew before): 0 the channel, 1 the free-flight distance, 2, 3
 * the phase direction; a medium vertex takes its roulette from word 7.
 *
 * Media (HAS_MEDIUM), as path.cl's camera paths (its top comment): importance attenuates
 * and scatters as radiance does, so the free flights, the hero channel with the per-path balance
 * over channels (free_flight) and phase sampling are the same. A path starts in the medium on
 * its emitter's exterior (the side it emits to; a point light: the medium it sits in); null
 * boundaries switch it without a vertex or depth, refraction by the side of the normal. Every
 * medium vertex is a vertex of depth and roulette like a surface one, and is connected to the
 * camera with the phase function in place of f·|cos θ_x|; every connection, the s = 1 one
 * included, multiplies by the transmittance to the camera (which may sit in a medium). A camera
 * in a scattering medium is refused on the host: connections from vertices d from the pinhole
 * weigh 1/d², and the pixels' variance diverges (scene.camera_scatters).
 *
 * Spectral scenes (HAS_SPECTRAL): a path carries its importance at the NW wavelengths a sample
 * draws (spectrum.h, as path.cl's), and each connection becomes linear sRGB as it is splatted;
 * a dispersive refraction leaves the hero wavelength alone, and the balance heuristic over the
 * wavelengths weighs each connection by spectral_balance of the pdf ratios the path carries.
 *
 * Knobs (-D, defaults in abi.h): MAX_DEPTH (-1: unbounded; segments, the camera connection included), RR_DEPTH,
 * DEFECT, SAFETY_DEPTH, the HAS_* features, SCENE_IN_BUFFER.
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

__kernel void splat_paths(ulong seed, uint case_key, uint n_batches, uint first, uint count,
                          __global double *images, __global double *stats SCENE_PARAM) {
  const uint batch = get_global_id(0);
  if (batch >= n_batches) return;
  __global double *img = images + (size_t)batch * (3 * WIDTH * HEIGHT);
  const uint k0 = (uint)seed, k1 = (uint)(seed >> 32), end = first + count;
  uintv bad = (uintv)(0), capped = (uintv)(0), segments = (uintv)(0);

  uintv path = (uintv)(first) + CONVERT(uintv, LANE_IOTA);
  mv active = CONVERT(MASKV, path < end);
  uintv k = (uintv)(0);
  v3 o = splat3(0.0f, 0.0f, 0.0f), d = o;
  col beta = csplat(0.0f);
  fv beta0 = (fv)(1.0f);                            /* roulette compares the weight with its start */
#if HAS_SPECTRAL
  col wl = csplat(0.0f);                            /* the path's wavelengths (spectrum.h) ... */
  fv wnorm = (fv)(1.0f);                            /* ... and 1/Σ of their pdfs */
#if HAS_DISPERSION
  col rw = csplat(1.0f);                            /* each wavelength's path pdf over the hero's */
#endif
#endif
  intv self = (intv)(-1), depth = (intv)(0), crossings = (intv)(0);
#if HAS_MEDIUM
  intv med = (intv)(-1);                            /* the medium each lane's ray is in */
  intv hero = (intv)(-1);                           /* the channel free flights are drawn with */
  v3 rel = splat3(1.0f, 1.0f, 1.0f);                /* the channels' path pdfs, over their largest */
  const float3 cam = CAM_ORIGIN;
#endif

  while (ANY(active)) {
    philox4x32_10v_block A = philox4x32_10v(path, (uintv)(batch), 2u * k, (uintv)(case_key), k0, k1);
    philox4x32_10v_block B = philox4x32_10v(path, (uintv)(batch), 2u * k + 1u, (uintv)(case_key), k0, k1);
    mv fresh = active & CONVERT(MASKV, k == 0u);
    if (ANY(fresh)) {
#if HAS_SPECTRAL
      start_wavelengths(&wl, &wnorm, fresh, path, (uintv)(batch), case_key, k0, k1);
#if HAS_DISPERSION
      rw = csel(rw, csplat(1.0f), fresh);
#endif
#endif
      /* the light, the point on it and the emitted direction */
      emission_t e = sample_emission(u01_floatv(A.v[0]), u01_floatv(A.v[1]), u01_floatv(A.v[2]), u01_floatv(A.v[3]),
                                     u01_floatv(B.v[0]) WL_ARG SCENE_ARG);
      col b0 = csel(cscale(e.Le, (float)N_LIGHTS_ * PI_F / e.inv_area), cscale(e.Le, 4.0f * PI_F * (float)N_LIGHTS_),
                    e.point);
      mv surface = fresh & ~e.point;
#if HAS_MEDIUM
      intv m0 = emission_medium(e SCENE_ARG);
      med = select(med, m0, fresh);
      hero = select(hero, (intv)(-1), fresh);
      rel = sel3(rel, splat3(1.0f, 1.0f, 1.0f), fresh);
#endif
      /* s = 1: the emitter's own point, seen by the camera (Le / p_A and the connection) */
      {
        fv g, cy;
        fv pc;
        intv pix = camera_connection(e.y, e.ny, e.li, surface, &g, &cy, &pc SCENE_ARG);
        col c = cscale(e.Le, (float)N_LIGHTS_ / e.inv_area * g * cy);
#if HAS_MEDIUM
        c = mul3(c, camera_transmittance(e.y, e.li, m0, surface & (pix >= 0) SCENE_ARG));
#endif
        splat(img, pix, to_rgb(c, wl, wnorm), &bad);
      }
      o = sel3(o, e.y, fresh);
      d = sel3(d, e.w, fresh);
      beta = csel(beta, b0, fresh);
      beta0 = select(beta0, cmax(b0), fresh);
      self = select(self, e.li, fresh);
      depth = select(depth, (intv)(0), fresh);
      crossings = select(crossings, (intv)(0), fresh);
    }
    intv prim;
    fv t = intersect(o, d, self, &prim SCENE_ARG);
    mv hit = active & (prim >= 0);
#if HAS_MEDIUM
    /* free flight: scatter at ts < t (lanes vol), or reach the surface (or escape) */
    philox4x32_10v_block C;
    mv vol = medium_flight(path, (uintv)(batch), k, case_key, k0, k1, med, active, &t, &hit, &hero, &beta, &rel, &C
                           SCENE_ARG);
    segments -= CONVERT(uintv, hit | vol);
#else
    segments -= CONVERT(uintv, hit);
#endif
    v3 p = madd3(d, t, o);
    v3 n = normal_at(prim, p SCENE_ARG);
    fv cos_o = -dot3(d, n);
#if HAS_MEDIUM
    mv pass = null_crossing(prim, hit SCENE_ARG);   /* through a null boundary: no vertex, no depth */
    mv real = (hit & ~pass) | vol;
#else
    mv real = hit;
#endif
    depth += CONVERT(intv, real) & 1;
    mv go = real;
    if (MAX_DEPTH >= 0) go &= depth < MAX_DEPTH;     /* the camera connection adds a segment */
    mv cap = go & (depth >= SAFETY_DEPTH);
#if HAS_MEDIUM
    /* null crossings add no depth: they have their own cap (path.cl says why) */
    crossings += CONVERT(intv, pass) & 1;
    cap |= pass & (crossings >= SAFETY_DEPTH);
    pass &= ~cap;
#endif
    capped -= CONVERT(uintv, cap);
    go &= ~cap;
#if HAS_MEDIUM
    vol &= go;
    go &= ~vol;                                      /* go: the lanes at surface vertices */
#endif

#if HAS_ROUGH_DIELECTRIC
    /* the rough dielectric's lobe: word 0 of block 3·2^30 + k, which no other draw reaches */
    philox4x32_10v_block D = philox4x32_10v(path, (uintv)(batch), 0xC0000000u + k, (uintv)(case_key), k0, k1);
#endif
    scatter_t sc = scatter_surface(prim, d, n, cos_o, go, u01_floatv(B.v[1]), u01_floatv(B.v[2])
                                   LOBE_ARG(u01_floatv(D.v[0])) WL_ARG SCENE_ARG);
    if (ANY(sc.diffuse)) {
      /* t = 1: connect to the camera */
      fv g, cx, pc;
      intv pix = camera_connection(p, sc.n, prim, sc.diffuse, &g, &cx, &pc SCENE_ARG);
      col c = cscale(cmul(beta, sc.weight), INV_PI * g * cx);
#if HAS_MEDIUM
      c = mul3(c, camera_transmittance(p, prim, med, sc.diffuse & (pix >= 0) SCENE_ARG));
#endif
#if HAS_DISPERSION
      c = cscale(c, spectral_balance(wl, rw));
#endif
      splat(img, pix, to_rgb(c, wl, wnorm), &bad);
    }
#if HAS_ROUGH
    if (ANY(sc.glossy)) {
      /* t = 1 from a rough surface: f·|cos θ_x| towards the camera (importance's: no η² for a
       * dielectric's refraction), the camera on either side of a dielectric */
      fv g, cx, pc;
      const float3 cp = CAM_ORIGIN;
      v3 wc = normalize3(sub3(splat3(cp.x, cp.y, cp.z), p));
      v3 nc = sel3(sc.n, neg3(sc.n), dot3(wc, sc.n) < 0.0f);
      intv pix = camera_connection(p, nc, prim, sc.glossy, &g, &cx, &pc SCENE_ARG);
      rough_t rs = rough_at(prim, sc.n SCENE_ARG);
      v3 c = scale3(mul3(beta, rough_eval(&rs, neg3(d), wc, 0)), g);
#if HAS_MEDIUM
      c = mul3(c, camera_transmittance(p, prim, med, sc.glossy & (pix >= 0) SCENE_ARG));
#endif
      splat(img, pix, c, &bad);
    }
#endif
    go = sc.go;
    beta = csel(beta, cmul(beta, sc.weight), go);
#if HAS_DISPERSION
    rw = csel(rw, cmul(rw, sc.rw), go);
#endif
    v3 dn = sc.dn;                                   /* d where no surface scattered: null crossings */
#if HAS_MEDIUM
    med = select(med, medium_beyond(prim, n, dn SCENE_ARG), go & sc.refract);
    if (ANY(vol)) {
      fv hg;
      GATHER(hg, med, MED(j, M_G));
      /* t = 1 from a medium vertex: the phase function towards the camera in place of f·cos
       * (the connection's normal is the camera's direction, so its cosine test passes) */
      v3 wc = normalize3(sub3(splat3(cam.x, cam.y, cam.z), p));
      fv g, cx, pc;
      intv pix = camera_connection(p, wc, (intv)(-1), vol, &g, &cx, &pc SCENE_ARG);
      v3 c = scale3(beta, phase_eval(dot3(d, wc), hg) * g);
#if DEFECT != TDEFECT_LIGHT_MEDIUM_NO_TRANSMITTANCE
      c = mul3(c, camera_transmittance(p, (intv)(-1), med, vol & (pix >= 0) SCENE_ARG));
#endif
      splat(img, pix, c, &bad);
      fv ppdf;
      dn = sel3(dn, sample_phase(d, hg, u01_floatv(C.v[2]), u01_floatv(C.v[3]), &ppdf), vol);
    }
    go |= vol;
    med = select(med, medium_beyond(prim, n, d SCENE_ARG), pass);
#endif
    mv rr = go & (depth >= RR_DEPTH);
    if (ANY(rr)) {
      fv q = fmin(cmax(beta) / beta0, 0.95f);
      mv die = rr & ~(u01_floatv(B.v[3]) < q);
      beta = csel(beta, cscale(beta, 1.0f / q), rr & ~die);
      go &= ~die;
    }
#if HAS_MEDIUM
    self = select(self, select(prim, (intv)(-1), vol), go | pass);
    go |= pass;                                      /* null crossings: no roulette */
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

    mv done = active & ~go;
    if (ANY(done)) {
      path = select(path, path + (uint)LANES, CONVERT(uintv, done));
      k = select(k, (uintv)(0u), CONVERT(uintv, done));
      active &= ~(done & CONVERT(MASKV, path >= end));
    }
  }
  __global double *s = stats + (size_t)batch * STAT_WORDS;
  s[ST_NON_FINITE] += (double)HSUM(bad); s[ST_CAPPED] += (double)HSUM(capped); s[ST_SEGMENTS] += (double)HSUM(segments);
}
