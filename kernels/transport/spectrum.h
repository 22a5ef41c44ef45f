/* spectrum.h: a path's colour. */
#ifndef MCH_TRANSPORT_SPECTRUM_H
#define MCH_TRANSPORT_SPECTRUM_H

#include "abi.h"
#include "lanes.h"

/* ---- colour: RGB channels, or (HAS_SPECTRAL) a path's radiance at its NW wavelengths ----
 * Spectral scenes store spectra on a 1 nm grid of SPECTRUM_KNOTS knots from 360 nm
 * (SPECTRA, one row per spectrum; records hold a row index where RGB scenes hold a triple),
 * linear between knots, and the sRGB matching functions M·(x̄, ȳ, z̄)/∫ȳ on the same grid
 * (CMF_RGB): transport/spectral.py writes both from colour-science's data. A path's
 * wavelengths are kept as grid positions x = (λ − 360 nm)/1 nm. Wavelength-independent
 * sampling throughout (no dispersion, no spectral media): the NW wavelengths' path pdfs are
 * equal, so the balance heuristic over them weighs each by 1/NW. */
/* a sample's wavelengths: word 0 of this block of its stream, above every block a path's
 * iterations, media or lobes draw */
#define WAVELENGTH_BLOCK 0xffffffffu

#if HAS_SPECTRAL
#define SPECTRUM_SPAN ((float)(SPECTRUM_KNOTS - 1))
typedef struct { fv c[NW]; } col;
static inline col csplat(float x) { col r; for (int i = 0; i < NW; ++i) r.c[i] = (fv)(x); return r; }
static inline col cmul(col a, col b) { for (int i = 0; i < NW; ++i) a.c[i] *= b.c[i]; return a; }
static inline col cscale(col a, fv s) { for (int i = 0; i < NW; ++i) a.c[i] *= s; return a; }
static inline col cadd(col a, col b) { for (int i = 0; i < NW; ++i) a.c[i] += b.c[i]; return a; }
static inline col cmadd(col a, fv s, col b) { for (int i = 0; i < NW; ++i) a.c[i] = fma(a.c[i], s, b.c[i]); return a; }
static inline col csel(col a, col b, mv m) { for (int i = 0; i < NW; ++i) a.c[i] = select(a.c[i], b.c[i], m); return a; }
static inline fv cmax(col a) { fv m = a.c[0]; for (int i = 1; i < NW; ++i) m = fmax(m, a.c[i]); return m; }
#define WL_PARAM , col wl
#define WL_ARG , wl

/* the first wavelength's pdf per unit grid position (1 nm): uniform, or (WL_VISIBLE) Mitsuba's
 * visible pdf C/cosh²(A(x − CENTRE)), whose CDF is a tanh */
static inline fv wavelength_pdf(fv x) {
#if WL_VISIBLE
  fv c = cosh(WL_A * (x - WL_CENTRE));
  return WL_C / (c * c);
#else
  return (fv)(1.0f / SPECTRUM_SPAN);
#endif
}

/* a lane's NW wavelengths from one uniform number: λ0 by wavelength_pdf, λk = λ0 + kΛ/NW
 * wrapped, so λk has pdf p(λk − kΛ/NW); *norm = 1/Σ_j p(λj), the balance heuristic's weight
 * over the NW wavelengths divided by each one's pdf (the same for all of them: they form one
 * rotated set), Wilkie et al. 2014 */
static inline col wavelengths(fv u, fv *norm) {
  col x;
#if WL_VISIBLE
  fv x0 = WL_CENTRE + atanh(WL_T0 + u * (WL_T1 - WL_T0)) / WL_A;
  x0 = clamp(x0, (fv)(0.0f), (fv)(SPECTRUM_SPAN * 0.99999994f));
#else
  fv x0 = u * SPECTRUM_SPAN;
#endif
  fv p = (fv)(0.0f);
  for (int i = 0; i < NW; ++i) {
    fv xi = x0 + (float)i * (SPECTRUM_SPAN / (float)NW);
    x.c[i] = select(xi, xi - SPECTRUM_SPAN, xi >= SPECTRUM_SPAN);
    p += wavelength_pdf(x.c[i]);
  }
#if DEFECT == TDEFECT_HERO_PDF
  *norm = (float)NW / p;
#else
  *norm = 1.0f / p;
#endif
  return x;
}

/* lanes `fresh` start a sample of stream (sample, stream): its wavelengths from word 0 of
 * WAVELENGTH_BLOCK, and 1/Σ_j p(λj) */
static inline void start_wavelengths(col *wl, fv *norm, mv fresh, uintv sample, uintv stream, uint case_key, uint k0,
                                     uint k1) {
  philox4x32_10v_block W = philox4x32_10v(sample, stream, (uintv)(WAVELENGTH_BLOCK), (uintv)(case_key), k0, k1);
  fv wn;
  *wl = csel(*wl, wavelengths(u01_floatv(W.v[0]), &wn), fresh);
  *norm = select(*norm, wn, fresh);
}

/* each lane's spectrum (its row of SPECTRA) at its NW grid positions, linearly; one pass over
 * the lanes for all wavelengths */
static inline col spectrum_at(fv row, col wl) {
  float r_[LANES], x_[NW][LANES], o_[NW][LANES];
  MCH_PASTE(vstore, LANES)(row, 0, r_);
  for (int i = 0; i < NW; ++i) MCH_PASTE(vstore, LANES)(wl.c[i], 0, x_[i]);
  for (int l_ = 0; l_ < LANES; ++l_) {
    __constant const float *t = SPECTRA + (int)r_[l_] * SPECTRUM_KNOTS;
    for (int i = 0; i < NW; ++i) {
      int k = min((int)x_[i][l_], SPECTRUM_KNOTS - 2);
      float f = x_[i][l_] - (float)k;
      o_[i][l_] = fma(f, t[k + 1] - t[k], t[k]);
    }
  }
  col r;
  for (int i = 0; i < NW; ++i) r.c[i] = MCH_PASTE(vload, LANES)(0, o_[i]);
  return r;
}
#define COLOUR_AT(out, idx, REC, w) do { fv row_; GATHER(row_, idx, REC(j, w)); out = spectrum_at(row_, wl); } while (0)

/* dispersion: η at wavelength grid position x of a record's Cauchy coefficients */
static inline fv cauchy_eta(fv a, fv b, fv x) {
  fv lam = x + (float)SPECTRUM_LAMBDA_MIN;
  return a + b / (lam * lam);
}

/* the path's linear sRGB: Σ_k L(λk) c̄(λk) / Σ_j p(λj) (norm, from wavelengths) */
static inline v3 to_rgb(col L, col wl, fv norm) {
  float x_[NW][LANES], L_[NW][LANES], o_[3][LANES];
  for (int i = 0; i < NW; ++i) {
    MCH_PASTE(vstore, LANES)(wl.c[i], 0, x_[i]);
    MCH_PASTE(vstore, LANES)(L.c[i], 0, L_[i]);
  }
  for (int l_ = 0; l_ < LANES; ++l_) {
    float r = 0.0f, g = 0.0f, b = 0.0f;
    for (int i = 0; i < NW; ++i) {
      int k = min((int)x_[i][l_], SPECTRUM_KNOTS - 2);
      float f = x_[i][l_] - (float)k, v = L_[i][l_];
      __constant const float *t = CMF_RGB + 3 * k;
      r = fma(v, fma(f, t[3] - t[0], t[0]), r);
      g = fma(v, fma(f, t[4] - t[1], t[1]), g);
      b = fma(v, fma(f, t[5] - t[2], t[2]), b);
    }
    o_[0][l_] = r; o_[1][l_] = g; o_[2][l_] = b;
  }
  return scale3(V3(MCH_PASTE(vload, LANES)(0, o_[0]), MCH_PASTE(vload, LANES)(0, o_[1]),
                   MCH_PASTE(vload, LANES)(0, o_[2])), norm);
}
#if HAS_DISPERSION
/* a path whose wavelengths' pdfs relative to the hero's are rw (a product over both subpaths'
 * dispersive choices, bdpt.cl): Σ_j p(λj) / Σ_j p(λj)·rw_j, what its radiance takes besides
 * to_rgb's 1/Σ_j p(λj) for the balance heuristic over the wavelengths (path.cl folds the same
 * ratio into the throughput vertex by vertex; a joined path's cannot be folded per side) */
static inline fv spectral_balance(col wl, col rw) {
  fv all = (fv)(0.0f), kept = (fv)(0.0f);
  for (int i = 0; i < NW; ++i) {
    fv p = wavelength_pdf(wl.c[i]);
    all += p;
    kept += p * rw.c[i];
  }
  return all / kept;
}
#endif
#define CHANNELS NW
#else
typedef v3 col;
#define CHANNELS 3
#define csplat(x) splat3(x, x, x)
#define cmul mul3
#define cscale scale3
#define cadd add3
#define cmadd madd3
#define csel sel3
#define cmax maxc3
#define WL_PARAM
#define WL_ARG
#define COLOUR_AT(out, idx, REC, w) GATHER3(out, idx, REC, w)
#define to_rgb(L, wl, norm) (L)
#endif

/* channel i of a colour (RGB's x, y, z; a spectrum's wavelengths), for loops over them */
#define CHANNEL(c, i) (((fv *)&(c))[i])

#endif
