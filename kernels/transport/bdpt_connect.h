/* bdpt_connect.h: joining BDPT's subpaths (bdpt.cl): the MIS weights as running sums, and the
 * connections of all lanes packed into full vectors (lane moves, the pairs (s, lane), each
 * slot's vertices and wavelengths). Included by bdpt.cl alone, after bdpt_subpath.h. */
#ifndef MCH_TRANSPORT_BDPT_CONNECT_H
#define MCH_TRANSPORT_BDPT_CONNECT_H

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

/* light vertex a = y[s-1]'s tail (a2 = y[s-2] and d3, y[s-3] is delta; s >= 2, 4), a connected to q */
static inline tail_t light_tail(vertex a, vertex a2, mv d3, intv s, v3 q SCENE_PARAM) {
  tail_t r;
  fv yr2 = select((fv)(0.0f), to_area_at(scatter_pdf_from(a, q, a2.p SCENE_ARG), a.p, a2, TSEG(a)), s >= 2);
  r.q = ratio(yr2, a2.fwd);
  r.ok = one_if(~a2.delta & ((s <= 3) | ~d3)) + a.acc;
  r.delta = a2.delta;
  return r;
}

/* a camera vertex's tail, given the reverse pdf zr2 of pv = z[t-2] (pd: z[t-3] is delta) */
static inline tail_t camera_tail_of(fv zr2, vertex pv, mv pd) {
  tail_t r;
  r.q = ratio(zr2, pv.fwd);
  r.ok = one_if(~pv.delta & ~pd);
  r.delta = pv.delta;
  return r;
}

/* camera vertex b = z[t-1]'s tail, b connected to q */
static inline tail_t camera_tail(vertex b, vertex pv, mv pd, int t, v3 q SCENE_PARAM) {
  fv zr2 = t >= 3 ? to_area_at(scatter_pdf_from(b, q, pv.p SCENE_ARG), b.p, pv, TSEG(b)) : (fv)(0.0f);
  return camera_tail_of(zr2, pv, pd);
}

/* the light side's sum for strategy (s, ·), s per lane: a = y[s-1] and its tail, given the
 * reverse pdf yr1 of a the connection sets. y[0].delta is a point light: it rules out s = 0 but
 * not a connection to y[0]. The terms a lane's s leaves out are added as exact zeros (fma(0, 0, x)
 * is x), so the sums are those of a uniform s */
static inline fv light_side(vertex a, tail_t tl, intv s, fv yr1) {
#if DEFECT == TDEFECT_BDPT_CAMERA_WEIGHTS_ONLY
  return (fv)(0.0f);
#else
  fv p1 = ratio(yr1, a.fwd);
  fv sum = select((fv)(0.0f), p1, (s == 2) | select(~tl.delta, ~a.delta, s == 1));
  mv two = s >= 2;
  return fma(select((fv)(0.0f), p1 * tl.q, two), select((fv)(0.0f), tl.ok, two), sum);
#endif
}

/* the camera side's strategies (s + j, t - j), j = 1..m, that exist, for a path of t camera vertices */
#if DEFECT == TDEFECT_BDPT_CAP_NOT_RENORMALISED
#define CAMERA_WINDOW(s, t) min((t) - 1, NL)          /* strategies with more than NL light vertices counted too */
#else
#define CAMERA_WINDOW(s, t) min(NL - (s), (t) - 1)
#endif

/* the camera side's sum for strategy (s, t) at cur = z[t-1] and its tail, m = CAMERA_WINDOW(s, t)
 * per lane, given the reverse pdf zr1 of cur; Wm: the camera walk's window sum W[m - 2] (m >= 3) */
static inline fv camera_side(vertex cur, tail_t tc, fv Wm, intv m, fv zr1) {
  fv r1 = ratio(zr1, cur.fwd);
  fv sum = select((fv)(0.0f), r1, ~tc.delta);
  mv two = m >= 2;
  sum = fma(select((fv)(0.0f), r1 * tc.q, two), select((fv)(0.0f), tc.ok + select((fv)(0.0f), Wm, m >= 3), two), sum);
  return select(sum, (fv)(0.0f), m < 1);
}

static inline fv mis_weight(fv camera_sum, fv light_sum) {
#if MIS == MIS_NONE
  return (fv)(1.0f);
#else
  return 1.0f / (1.0f + camera_sum + light_sum);
#endif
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

/* rows gathered across lanes: row r of lane k of dst is word word[k] + r · LANES of src (src a
 * struct or array of lane vectors, word[k] picking each slot's struct and lane) */
static inline void gather_rows(void *dst, const void *src, intv word, int n) {
  uintv *o = (uintv *)dst;
#if LANES == 16 && defined(__AVX2__)
  const float *x = (const float *)src;
  const float8 all = as_float8((int8)(-1));
  for (int r = 0; r < n; ++r) {
    float8 lo = __builtin_ia32_gatherd_ps256((float8)(0.0f), x + r * LANES, word.lo, all, 4);
    float8 hi = __builtin_ia32_gatherd_ps256((float8)(0.0f), x + r * LANES, word.hi, all, 4);
    o[r] = (uintv)(as_uint8(lo), as_uint8(hi));
  }
#else
  const uint *x = (const uint *)src;
  int w_[LANES];
  LANE_STORE(word, w_);
  for (int r = 0; r < n; ++r) {
    uint t_[LANES];
    for (int k = 0; k < LANES; ++k) t_[k] = x[w_[k] + r * LANES];
    o[r] = LANE_LOAD(t_);
  }
#endif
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
#if REV_FIXED
    a->tail = y[sv - 1].tail;
#else
    copy_rows(a2, &y[max(sv - 2, 0)], HEAD_ROWS);
    *d3 = y[max(sv - 3, 0)].delta;
#endif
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
  /* each slot's rows gathered from its lane of y[s-1] (and y[s-2], y[s-3]: a2 and d3 count only
   * where s >= 2, s >= 4, light_side; elsewhere they read y[0]) */
  intv l = CONVERT(intv, *lane), rows = (intv)(ROWS_OF(vertex) * LANES);
  gather_rows(a, y, (*s - 1) * rows + l, END_ROWS);
#if REV_FIXED
  gather_rows(&a->tail, y, (*s - 1) * rows + l + ROW_OF(tail) * LANES, ROWS_OF(tail_t));
#else
  gather_rows(a2, y, max(*s - 2, 0) * rows + l, HEAD_ROWS);
  gather_rows(d3, y, max(*s - 3, 0) * rows + l + ROW_OF(delta) * LANES, 1);
#endif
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

#endif
