/* lanes.h: LANES paths at once, one per vector lane (structure of arrays): lanes of 3-vectors,
 * a frame about a vector, and per-lane reads of the scene's records. */
#ifndef MCH_TRANSPORT_LANES_H
#define MCH_TRANSPORT_LANES_H

#define INV_PI 0.31830988618379067f
#define PI_F 3.14159265358979323f

/* ---- lanes of 3-vectors (structure of arrays) ---- */
typedef REALV fv;
typedef MASKV mv;
typedef struct { fv x, y, z; } v3;

static inline v3 V3(fv x, fv y, fv z) { v3 r; r.x = x; r.y = y; r.z = z; return r; }
static inline v3 splat3(float x, float y, float z) { return V3((fv)(x), (fv)(y), (fv)(z)); }
static inline v3 add3(v3 a, v3 b) { return V3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline v3 sub3(v3 a, v3 b) { return V3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline v3 mul3(v3 a, v3 b) { return V3(a.x * b.x, a.y * b.y, a.z * b.z); }
static inline v3 scale3(v3 a, fv s) { return V3(a.x * s, a.y * s, a.z * s); }
static inline v3 madd3(v3 a, fv s, v3 b) { return V3(fma(a.x, s, b.x), fma(a.y, s, b.y), fma(a.z, s, b.z)); }
static inline fv dot3(v3 a, v3 b) { return fma(a.x, b.x, fma(a.y, b.y, a.z * b.z)); }
static inline v3 cross3(v3 a, v3 b) {
  return V3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline v3 normalize3(v3 a) { return scale3(a, rsqrt(dot3(a, a))); }
static inline v3 neg3(v3 a) { return V3(-a.x, -a.y, -a.z); }
static inline v3 sel3(v3 a, v3 b, mv m) { return V3(select(a.x, b.x, m), select(a.y, b.y, m), select(a.z, b.z, m)); }
static inline fv maxc3(v3 a) { return fmax(a.x, fmax(a.y, a.z)); }

#if LANES == 1
/* one lane's v3 and REAL's OpenCL 3-vector, both ways (the samplers suite's sources) */
static inline v3 of_real3(MCH_PASTE(REAL, 3) a) { return V3(a.x, a.y, a.z); }
static inline MCH_PASTE(REAL, 3) to_real3(v3 a) { return (MCH_PASTE(REAL, 3))(a.x, a.y, a.z); }
#endif

/* per-lane reads of primitive (or light) fields: one read where every lane wants the same
 * record (a scene with one light, say), else a gather through a private array */
#define UNIFORM(idx) (!MCH_ANY((idx) != (intv)((idx).s0)))
#define GATHER(out, idx, expr_of_j) do { \
    if (UNIFORM(idx)) { int j = max((idx).s0, 0); out = (fv)(expr_of_j); break; } \
    float g_[LANES]; int i_[LANES]; MCH_PASTE(vstore, LANES)(idx, 0, i_); \
    for (int l_ = 0; l_ < LANES; ++l_) { int j = max(i_[l_], 0); g_[l_] = (expr_of_j); } \
    out = MCH_PASTE(vload, LANES)(0, g_); } while (0)
#define GATHER3(out, idx, expr_w, w0) do { \
    if (UNIFORM(idx)) { int j = max((idx).s0, 0); \
      out = splat3(expr_w(j, (w0)), expr_w(j, (w0) + 1), expr_w(j, (w0) + 2)); break; } \
    float gx_[LANES], gy_[LANES], gz_[LANES]; int i_[LANES]; MCH_PASTE(vstore, LANES)(idx, 0, i_); \
    for (int l_ = 0; l_ < LANES; ++l_) { int j = max(i_[l_], 0); \
      gx_[l_] = expr_w(j, (w0)); gy_[l_] = expr_w(j, (w0) + 1); gz_[l_] = expr_w(j, (w0) + 2); } \
    out = V3(MCH_PASTE(vload, LANES)(0, gx_), MCH_PASTE(vload, LANES)(0, gy_), MCH_PASTE(vload, LANES)(0, gz_)); \
  } while (0)

#define ANY(m) MCH_ANY(m)
/* a lane vector to and from a private array, for per-lane loops */
#define LANE_STORE(v, p) MCH_PASTE(vstore, LANES)(v, 0, p)
#define LANE_LOAD(p) MCH_PASTE(vload, LANES)(0, p)

/* lane k of the result is lane idx[k] of x (idx < LANES): OpenCL's shuffle (slower than copying
 * lane by lane under PoCL here); on AVX2, vpermps on each half (6 instructions for 16 lanes) */
static inline uintv lane_permute(uintv x, uintv idx) {
#if LANES == 16 && defined(__AVX2__)
  int8 il = as_int8(idx.lo), ih = as_int8(idx.hi);
  float8 lo = as_float8(x.lo), hi = as_float8(x.hi);
  float8 a = __builtin_ia32_permvarsf256(lo, il), b = __builtin_ia32_permvarsf256(hi, il);
  float8 c = __builtin_ia32_permvarsf256(lo, ih), d = __builtin_ia32_permvarsf256(hi, ih);
  return (uintv)(as_uint8(select(a, b, il >= 8)), as_uint8(select(c, d, ih >= 8)));
#elif LANES == 1
  return x;
#else
  return shuffle(x, idx);
#endif
}

/* a frame around unit n: (t, b) */
static inline void frame(v3 n, v3 *t, v3 *b) {
  mv big = fabs(n.x) > 0.5f;
  v3 a = sel3(V3((fv)(0.0f), n.z, -n.y), V3(n.y, -n.x, (fv)(0.0f)), big);
  *t = normalize3(a);
  *b = cross3(n, *t);
}

#endif
