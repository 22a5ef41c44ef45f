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
 * per lane up to NL vertices (a bounded depth's all; else BDPT_LIGHT_CAP, where it stops: the
 * host asks for 2 where every surface is diffuse, harness/transport/source.py's light_cap); the
 * camera subpath is connected vertex by vertex as it is traced and keeps only its last two
 * vertices, so the private memory does not grow with depth. The lanes' subpaths end at different
 * lengths, so at each camera vertex (and the camera itself, t = 1) the connections of all lanes
 * are packed LANES to a vector (each slot gathers its lane's light vertex, a lane move brings the
 * camera vertex) rather than looped over s with most lanes idle, where that saves BDPT_PACK_GAIN
 * times the vectors. The MIS weights are kept as running sums (O(1) per strategy) and sum to 1
 * over the strategies that exist: those with at most NL light vertices (docs/theory.md §9); where
 * every BSDF is diffuse or delta, what they read behind a connection's ends is found once per
 * vertex (REV_FIXED, bdpt_connect.h's tails). The camera subpath carries radiance (refraction scales by
 * (η_i/η_t)²), the light subpath importance (it does not).
 *
 * bdpt_subpath.h holds the vertices and how a subpath grows them, bdpt_connect.h the MIS sums and
 * the packing of connections; this file the kernel that runs both subpaths and splats.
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

#include "bdpt_subpath.h"
#include "bdpt_connect.h"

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
#if REV_FIXED
      y[k].tail.q = y[k].tail.ok = (fv)(0.0f);
      y[k].tail.delta = (mv)(0);
#endif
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
#if REV_FIXED
      /* each light vertex's tail (from anywhere: diffuse pdfs do not depend on it) */
      for (int k = 1; k < NL; ++k)
        y[k].tail = light_tail(y[k], y[k - 1], y[max(k - 2, 0)].delta, (intv)(k + 1), y[k].p SCENE_ARG);
#endif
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
#if REV_FIXED
        tail_t tl = a.tail;
#else
        tail_t tl = light_tail(a, a2, d3, s, splat3(cp.x, cp.y, cp.z) SCENE_ARG);
#endif
        fv wt = mis_weight((fv)(0.0f), light_side(a, tl, s, yr1));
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
          fv wt = mis_weight(camera_side(cur, camera_tail_of(zr2, prev, pdelta), W[max(m - 2, 0)], (intv)(m), zr1),
                             (fv)(0.0f));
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
#if REV_FIXED
        const tail_t ct = camera_tail(cur, prev, pdelta, t, cur.p SCENE_ARG);    /* from anywhere */
#endif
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
          tail_t tc;
          light_pair(y, masks, pairs_, s_list, packed, chunk, n_pairs, s_, l_, &s, &lane, &on, &a, &a2, &d3);
          if (packed) {
            m = CAMERA_WINDOW(s, t);
            permute_rows(&b, &cur, lane, all, END_ROWS);
#if REV_FIXED
            permute_rows(&tc, &ct, lane, all, ROWS_OF(tail_t));
#else
            permute_rows(&pv, &prev, lane, all, HEAD_ROWS);
            permute_rows(&pd, &pdelta, lane, all, 1);
#endif
            gather_rows(&Wm, W, max(m - 2, 0) * LANES + CONVERT(intv, lane), 1);
          } else {
            int sv = s_[0];
            copy_rows(&b, &cur, END_ROWS);
#if REV_FIXED
            tc = ct;
#else
            copy_rows(&pv, &prev, HEAD_ROWS);
            pd = pdelta;
#endif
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
#if REV_FIXED
          tail_t tl = a.tail;
#else
          tc = camera_tail(b, pv, pd, t, a.p SCENE_ARG);
          tail_t tl = light_tail(a, a2, d3, s, b.p SCENE_ARG);
#endif
          fv wt = mis_weight(camera_side(b, tc, Wm, m, zr1), light_side(a, tl, s, yr1));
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
