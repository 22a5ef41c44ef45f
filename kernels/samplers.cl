/* samplers.cl: a sampling routine against the density it claims (docs/theory.md §13).
 *
 * The case's source (before this file) defines, for DOMAIN_SPHERE, REAL3 sample(REAL2 u, REAL
 * *density) and REAL pdf(REAL3 w); for DOMAIN_SQUARE, REAL2 sample(...) and REAL pdf(REAL2 x);
 * with HAS_EVAL also REAL eval(x), and sample then writes its weight through a third pointer.
 * Sample i draws u from Philox block (i_lo, i_hi, STREAM, case_key) under the run's key (i/2
 * in float, two samples a block): a function of (seed, case, i) alone. A point's cell coordinates (a, b) in [0,1)² have uniform
 * measure: on the sphere a = (1 - cos θ)/2, b = φ/2π (4π (a, b)-area per steradian).
 *
 * Knobs (-D): DOMAIN_SPHERE (1) or 0 for the square, HAS_EVAL (0), PER_ITEM samples per
 * work-item, DENSITY_TOL, DOMAIN_TOL.
 */
#ifndef PER_ITEM
#define PER_ITEM 4096
#endif
#ifndef HAS_EVAL
#define HAS_EVAL 0
#endif
#ifndef DENSITY_TOL
#define DENSITY_TOL 1e-3
#endif
#ifndef DOMAIN_TOL
#define DOMAIN_TOL 1e-4
#endif

#define STREAM_RUN 0u
#define STREAM_PILOT 1u
#define TWO_PI_D 6.283185307179586

/* The stats words (S_FAILED, S_NON_FINITE, ..., S_WORDS) and SUMS, the per-work-item sums (the
 * weights' sum and sum of squares, then the samples' first moments x, y, z and second xx, xy,
 * xz, yy, yz, zz; z and its products 0 on the square), come as -D from harness/samplers/kernel.py,
 * which reads them back by the same names. */

/* In float, samples 2k and 2k + 1 share Philox block k (two words each); in double, sample i
 * takes block i whole (53-bit uniforms from word pairs). */
static inline philox4x32_10_block block_of(ulong i, uint stream, uint case_key, uint k0, uint k1) {
#if !REAL_IS_DOUBLE
  i >>= 1;
#endif
  return philox4x32_10((uint)i, (uint)(i >> 32), stream, case_key, k0, k1);
}

static inline REAL2 uniforms_in(philox4x32_10_block b, ulong i) {
#if REAL_IS_DOUBLE
  return (REAL2)(u01_double(b.v[0], b.v[1]), u01_double(b.v[2], b.v[3]));
#else
  return (i & 1) ? (float2)(u01_float(b.v[2]), u01_float(b.v[3])) : (float2)(u01_float(b.v[0]), u01_float(b.v[1]));
#endif
}

static inline REAL2 uniforms(ulong i, uint stream, uint case_key, uint k0, uint k1) {
  return uniforms_in(block_of(i, stream, case_key, k0, k1), i);
}

#if DOMAIN_SPHERE
typedef REAL3 point_t;
static inline int point_finite(point_t x) { return isfinite(x.x) && isfinite(x.y) && isfinite(x.z); }
/* in REAL: a sample is checked and binned at the precision it was made in */
static inline int in_domain(point_t x) { return fabs(dot(x, x) - (REAL)(1)) <= (REAL)(2 * DOMAIN_TOL); }
/* atan2 in float by Cephes' atanf (relative error under 2e-7, as PoCL's own, at a fifth of its
 * cost here, where it was a third of a simple sampler's time); builtin in double */
#if REAL_IS_DOUBLE
#define azimuth atan2
#else
static inline float azimuth(float y, float x) {
  float ax = fabs(x), ay = fabs(y);
  float t = fmin(ax, ay) / fmax(fmax(ax, ay), FLT_MIN);     /* in [0, 1] */
  int big = t > 0.41421356f;                                 /* tan(π/8): reduce by π/4 */
  float z = big ? (t - 1.0f) / (t + 1.0f) : t, zz = z * z;
  float a = ((((8.05374449538e-2f * zz - 1.38776856032e-1f) * zz + 1.99777106478e-1f) * zz
              - 3.33329491539e-1f) * zz) * z + z + (big ? 0.78539816f : 0.0f);
  a = ay > ax ? 1.57079633f - a : a;
  a = x < 0 ? 3.14159265f - a : a;
  return y < 0 ? -a : a;
}
#endif

/* a = (1 - z)/2 without cancellation near the pole, b = φ/2π */
static inline double2 cell_coords(point_t w) {
  REAL r2 = w.x * w.x + w.y * w.y;
  REAL a = w.z >= 0 ? r2 / (2 * (1 + w.z)) : (REAL)(0.5) * (1 - w.z);
  REAL b = azimuth(w.y, w.x) * (REAL)(1.0 / TWO_PI_D);
  b = b < 0 ? b + 1 : b;
  return (double2)(fmin(fmax((double)a, 0.0), 1.0), b >= 1 ? 0.0 : (double)b);
}
static inline point_t from_coords(double a, double b) {
  double s = 2.0 * sqrt(a * (1.0 - a)), phi = TWO_PI_D * b;
  double3 w = (double3)(s * cos(phi), s * sin(phi), 1.0 - 2.0 * a);
#if REAL_IS_DOUBLE
  return w;
#else
  return convert_float3(w);
#endif
}
#define MEASURE (2.0 * TWO_PI_D)            /* steradians per unit (a, b)-area */
static inline double3 point3(point_t x) { return convert_double3(x); }
#else
typedef REAL2 point_t;
static inline int point_finite(point_t x) { return isfinite(x.x) && isfinite(x.y); }
static inline int in_domain(point_t x) { return x.x >= 0 && x.x < 1 && x.y >= 0 && x.y < 1; }
static inline double2 cell_coords(point_t x) { return convert_double2(x); }
static inline point_t from_coords(double a, double b) {
#if REAL_IS_DOUBLE
  return (double2)(a, b);
#else
  return (float2)((float)a, (float)b);
#endif
}
#define MEASURE 1.0
static inline double3 point3(point_t x) { return (double3)(convert_double2(x), 0.0); }
#endif

static inline point_t draw(REAL2 u, REAL *density, REAL *weight) {
  *density = (REAL)(-1);
  *weight = (REAL)(0);
#if HAS_EVAL
  return sample(u, density, weight);
#else
  return sample(u, density);
#endif
}

/* the pilot run: each sample's cell coordinates, and whether it is a valid sample */
__kernel void pilot(ulong first, uint case_key, uint k0, uint k1, __global double2 *ab, __global uchar *ok) {
  size_t j = get_global_id(0);
  REAL d, w;
  point_t x = draw(uniforms(first + j, STREAM_PILOT, case_key, k0, k1), &d, &w);
  int good = d > 0 && isfinite(d) && point_finite(x) && in_domain(x);
  ok[j] = good;
  ab[j] = good ? cell_coords(x) : (double2)(0.0, 0.0);
}

/* the k in [lo, hi] with e[k] <= v < e[k + 1] (e[lo] <= v < e[hi + 1] assumed): branch-free
 * halving, whose trip count depends on the range alone (a data-dependent branch mispredicts
 * every other step); the lookup tables make the range a few cells */
static inline int bin(__global const double *e, int lo, int hi, double v) {
  for (int len = hi - lo + 1; len > 1;) {
    int step = len >> 1;
    lo = e[lo + step] <= v ? lo + step : lo;
    len -= step;
  }
  return lo;
}

/* the cell of (a, b): the row between the rows of the float-bits bins around a's (a rounded
 * to float may cross into the next bin), the column between those of b's two steps */
static inline int cell_of(double2 c, __global const double *row_edges, __global const double *col_edges,
                          __global const int *row_info, __global const int *row_table,
                          __global const int *col_table, int rows) {
  int i = (int)(as_uint((float)c.x) >> ROW_SHIFT);
  int r = bin(row_edges, row_table[max(i, 1) - 1], row_table[i + 1], c.x);
  __global const int *ct = col_table + r * (COL_BINS + 1);
  int k = min((int)(c.y * COL_BINS), COL_BINS - 1);
  return row_info[3 * r + 2] + bin(col_edges + row_info[3 * r], ct[k], ct[k + 1], c.y);
}

static inline uint rel_bits(REAL x, REAL y) {
  float r = (float)(fabs(x - y) / fmax(fabs(x), fabs(y)));
  return as_uint(isnan(r) ? INFINITY : r);     /* positive floats order as their bits */
}

/* PER_ITEM samples per work-item from sample `first`: counts into the cells of one grid (the
 * refinement of every grid the checks use: rows of row edges, each row its own column edges,
 * row_info[r] = (first column edge, columns, first cell)) and the checks' counters. Sample
 * indices in stats are relative to `first`. */
__kernel void histogram(ulong first, uint case_key, uint k0, uint k1,
                        __global const double *row_edges, __global const double *col_edges,
                        __global const int *row_info, __global const int *row_table,
                        __global const int *col_table, int rows, __global volatile uint *cells, __global volatile uint *stats, __global double *sums) {
  size_t item = get_global_id(0);
  double sm[SUMS];
  for (int k = 0; k < SUMS; ++k) sm[k] = 0.0;
  /* the checks' counters are the work-item's own until its end: one atomic each, not one a sample */
  uint n[S_WORDS];
  for (int k = 0; k < S_WORDS; ++k) n[k] = 0;
  n[S_FIRST_BAD] = n[S_FIRST_MISMATCH] = n[S_FIRST_WEIGHT] = 0xFFFFFFFFu;
  philox4x32_10_block blk;
  for (uint k = 0; k < PER_ITEM; ++k) {
    uint j = (uint)(item * PER_ITEM + k);
    /* first and PER_ITEM are even: a pair never straddles two work-items */
    if (REAL_IS_DOUBLE || (k & 1) == 0) blk = block_of(first + j, STREAM_RUN, case_key, k0, k1);
    REAL2 u = uniforms_in(blk, first + j);
    REAL d, w;
    point_t x = draw(u, &d, &w);
    if (d == 0) { n[S_FAILED]++; continue; }
    int word = !(isfinite(d) && point_finite(x)) || d < 0 ? S_NON_FINITE : !in_domain(x) ? S_OUTSIDE : -1;
    REAL p = word < 0 ? pdf(x) : (REAL)(0);
    word = word < 0 && !(isfinite(p) && p >= 0) ? S_PDF_BAD : word;
    if (word >= 0) { n[word]++; n[S_FIRST_BAD] = min(n[S_FIRST_BAD], j); continue; }
    uint rel = rel_bits(d, p);
    if (as_float(rel) > DENSITY_TOL) { n[S_MISMATCH]++; n[S_FIRST_MISMATCH] = min(n[S_FIRST_MISMATCH], j); }
    n[S_MAX_REL] = max(n[S_MAX_REL], rel);
#if HAS_EVAL
    REAL f = eval(x);
    if (!(f == 0 && w == 0)) {
      uint wrel = rel_bits(w * d, f);
      if (!(as_float(wrel) <= DENSITY_TOL)) { n[S_WEIGHT_MISMATCH]++; n[S_FIRST_WEIGHT] = min(n[S_FIRST_WEIGHT], j); }
      n[S_MAX_WEIGHT_REL] = max(n[S_MAX_WEIGHT_REL], isfinite(as_float(wrel)) ? wrel : as_uint(INFINITY));
    }
    sm[0] += (double)w;
    sm[1] += (double)w * (double)w;
#endif
    double3 v = point3(x);
    sm[2] += v.x; sm[3] += v.y; sm[4] += v.z;
    sm[5] += v.x * v.x; sm[6] += v.x * v.y; sm[7] += v.x * v.z;
    sm[8] += v.y * v.y; sm[9] += v.y * v.z; sm[10] += v.z * v.z;
    double2 c = cell_coords(x);
    atomic_inc(&cells[cell_of(c, row_edges, col_edges, row_info, row_table, col_table, rows)]);
  }
  for (int k = 0; k < S_WORDS; ++k) {
    if (k == S_FIRST_BAD || k == S_FIRST_MISMATCH || k == S_FIRST_WEIGHT) {
      if (n[k] != 0xFFFFFFFFu) atomic_min(&stats[k], n[k]);
    } else if (k == S_MAX_REL || k == S_MAX_WEIGHT_REL) {
      if (n[k]) atomic_max(&stats[k], n[k]);
    } else if (n[k]) {
      atomic_add(&stats[k], n[k]);
    }
  }
  for (int k = 0; k < SUMS; ++k) sums[SUMS * item + k] = sm[k];
}

/* Gauss–Lobatto rules on [0, 1]: 5 points (rows 0-4) where the pdf is smooth, 3 (Simpson's,
 * rows 5-7) where refinement has gone deep (an edge of the support, where order buys nothing).
 * Their nodes include the ends: a sliver of support along a side of a rectangle is seen there,
 * where Gauss–Legendre's inner nodes would all miss it and agree on nothing. The end nodes sit
 * NODE_IN of the side inside it: a support that ends exactly on a side (an octant on the cells'
 * edges) is then seen by the rectangles on its side of it only, not by both. */
#define NODE_IN 9.313225746154785e-10            /* 2^-30 */
__constant double GL_X[8] = {NODE_IN, 0.17267316464601143, 0.5, 0.8273268353539886, 1.0 - NODE_IN,
                             NODE_IN, 0.5, 1.0 - NODE_IN};
__constant double GL_W[8] = {0.05, 0.2722222222222222, 0.35555555555555557, 0.2722222222222222, 0.05,
                             0.16666666666666666, 0.6666666666666666, 0.16666666666666666};

/* the rule of `order` points on a rectangle, for INTEGRANDS integrands at once: which = 0: pdf
 * and pdf·x, pdf·y, pdf·z (the means' check); which = 1: eval (and its products, unused) */
#define INTEGRANDS 4
static inline void rule(double a0, double a1, double b0, double b1, int which, int order, double *s) {
  int i0 = order == 5 ? 0 : 5, i1 = i0 + order;
  for (int k = 0; k < INTEGRANDS; ++k) s[k] = 0.0;
  for (int i = i0; i < i1; ++i)
    for (int k = i0; k < i1; ++k) {
      point_t x = from_coords(a0 + (a1 - a0) * GL_X[i], b0 + (b1 - b0) * GL_X[k]);
#if HAS_EVAL
      double v = which ? (double)eval(x) : (double)pdf(x);
#else
      double v = (double)pdf(x);
#endif
      double wv = GL_W[i] * GL_W[k] * v;
      double3 c = point3(x);
      s[0] += wv; s[1] += wv * c.x; s[2] += wv * c.y; s[3] += wv * c.z;
    }
  double area = (a1 - a0) * (b1 - b0) * MEASURE;
  for (int k = 0; k < INTEGRANDS; ++k) s[k] *= area;
}

/* each rectangle (a0, a1, b0, b1)'s integrals by the rule of `order` points on the whole (where
 * `whole`: refined rectangles know theirs from their parent) into out[(5 r) INTEGRANDS ..], and
 * on its four quarters into the next four groups of INTEGRANDS */
__kernel void integrate(__global const double4 *rects, int which, int order, int whole, __global double *out) {
  size_t r = get_global_id(0);
  double4 q = rects[r];
  double am = 0.5 * (q.x + q.y), bm = 0.5 * (q.z + q.w);
  double s[INTEGRANDS];
  __global double *o = out + 5 * INTEGRANDS * r;
  if (whole) rule(q.x, q.y, q.z, q.w, which, order, s);
  else for (int k = 0; k < INTEGRANDS; ++k) s[k] = 0.0;
  for (int k = 0; k < INTEGRANDS; ++k) o[k] = s[k];
  rule(q.x, am, q.z, bm, which, order, s);
  for (int k = 0; k < INTEGRANDS; ++k) o[INTEGRANDS + k] = s[k];
  rule(am, q.y, q.z, bm, which, order, s);
  for (int k = 0; k < INTEGRANDS; ++k) o[2 * INTEGRANDS + k] = s[k];
  rule(q.x, am, bm, q.w, which, order, s);
  for (int k = 0; k < INTEGRANDS; ++k) o[3 * INTEGRANDS + k] = s[k];
  rule(am, q.y, bm, q.w, which, order, s);
  for (int k = 0; k < INTEGRANDS; ++k) o[4 * INTEGRANDS + k] = s[k];
}

/* the uniforms of sample `index` of the run (for messages naming the first bad sample) */
__kernel void uniforms_of(ulong index, uint case_key, uint k0, uint k1, __global double *out) {
  REAL2 u = uniforms(index, STREAM_RUN, case_key, k0, k1);
  out[0] = (double)u.x;
  out[1] = (double)u.y;
}
