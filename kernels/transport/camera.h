/* camera.h: the pinhole camera's film: rays through it, connections to it, splats on it. */
#ifndef MCH_TRANSPORT_CAMERA_H
#define MCH_TRANSPORT_CAMERA_H

#include "lanes.h"
#include "intersect.h"
#include "media.h"

/* the film: rays through film positions (fx, fy) in pixels, per lane */
static inline v3 camera_ray(fv fx, fv fy) {
  fv x = (2.0f * fx / (float)WIDTH - 1.0f) * CAM_HX;
  fv y = (1.0f - 2.0f * fy / (float)HEIGHT) * CAM_HY;
  float3 r = CAM_RIGHT, u = CAM_UP, f = CAM_FORWARD;
  return normalize3(V3(x * r.x + y * u.x + f.x, x * r.y + y * u.y + f.y, x * r.z + y * u.z + f.z));
}

#define FILM_AREA (4.0f * CAM_HX * CAM_HY)     /* at distance 1 */

/* the connection of lanes `on` at x (normal n on the side light leaves) to the camera: the pixel
 * (-1: none) and the factor 1/(d² A_pix cos³ θ_c), the camera's importance 1/(A_pix cos⁴ θ_c)
 * times cos θ_c / d²; x's cosine towards the camera in *cos_x and the camera's direction pdf
 * 1/(A_film cos³ θ_c) in *pdf_cam */
static inline intv camera_connection(v3 x, v3 n, intv self, mv on, fv *factor, fv *cos_x, fv *pdf_cam SCENE_PARAM) {
  const float3 c = CAM_ORIGIN, r = CAM_RIGHT, u = CAM_UP, f = CAM_FORWARD;
  v3 w = sub3(splat3(c.x, c.y, c.z), x);
  fv d2 = dot3(w, w), dist = sqrt(d2);
  w = scale3(w, 1.0f / dist);                       /* x -> camera */
  fv ct = -(w.x * f.x + w.y * f.y + w.z * f.z);     /* cos θ_c */
  fv sx = -(w.x * r.x + w.y * r.y + w.z * r.z) / ct, sy = -(w.x * u.x + w.y * u.y + w.z * u.z) / ct;
  fv fx = (sx / CAM_HX + 1.0f) * (0.5f * (float)WIDTH), fy = (1.0f - sy / CAM_HY) * (0.5f * (float)HEIGHT);
  *cos_x = dot3(w, n);
  mv ok = on & (ct > 0.0f) & (*cos_x > 0.0f) & (fx >= 0.0f) & (fx < (float)WIDTH) & (fy >= 0.0f) &
          (fy < (float)HEIGHT);
  if (ANY(ok)) ok &= ~occluded(x, w, dist, (intv)(-1), self, ok SCENE_ARG);
  fv c3 = ct * ct * ct;
#if DEFECT == TDEFECT_LIGHT_NO_COS3
  *factor = (float)(WIDTH * HEIGHT) / (d2 * FILM_AREA);
#else
  *factor = (float)(WIDTH * HEIGHT) / (d2 * FILM_AREA * c3);
#endif
  *pdf_cam = 1.0f / (FILM_AREA * c3);
  intv px = min(CONVERT(intv, fx), (intv)(WIDTH - 1)), py = min(CONVERT(intv, fy), (intv)(HEIGHT - 1));
  return select((intv)(-1), py * (int)WIDTH + px, ok);
}

#if HAS_MEDIUM
/* the transmittance from x (on `self`, in medium med) to the camera, for lanes `on`: what a
 * camera connection (camera_connection has found the occluders) multiplies by in a medium */
static inline v3 camera_transmittance(v3 x, intv self, intv med, mv on SCENE_PARAM) {
  const float3 c = CAM_ORIGIN;
  v3 w = sub3(splat3(c.x, c.y, c.z), x);
  fv dist = sqrt(dot3(w, w));
  return transmittance(x, scale3(w, 1.0f / dist), dist, self, med, on SCENE_ARG);
}
#endif

/* add each lane's contribution to its pixel (-1: none) of a batch image that only this work-item
 * writes, lanes in order; non-finite contributions are dropped and counted */
static inline void splat(__global double *img, intv pixel, v3 c, uintv *bad) {
  mv fin = isfinite(c.x) & isfinite(c.y) & isfinite(c.z);
  *bad -= CONVERT(uintv, (pixel >= 0) & ~fin);
  intv where = select((intv)(-1), pixel, fin);
  if (!ANY(where >= 0)) return;
  int p_[LANES];
  float x_[LANES], y_[LANES], z_[LANES];
  MCH_PASTE(vstore, LANES)(where, 0, p_);
  MCH_PASTE(vstore, LANES)(c.x, 0, x_);
  MCH_PASTE(vstore, LANES)(c.y, 0, y_);
  MCH_PASTE(vstore, LANES)(c.z, 0, z_);
  for (int l = 0; l < LANES; ++l)
    if (p_[l] >= 0) {
      __global double *q = img + 3 * (size_t)p_[l];
      q[0] += (double)x_[l]; q[1] += (double)y_[l]; q[2] += (double)z_[l];
    }
}

#endif
