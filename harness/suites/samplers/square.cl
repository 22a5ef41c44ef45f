/* the density 4xy on the unit square by inversion (x = √u1, y = √u2). Twin knob: SHIFT (every
 * sample moved towards +x, +y by up to SHIFT, squeezed to stay inside, with the density claimed
 * at the moved point: Mitsuba's χ² at 10⁶ samples misses SHIFT = 1/4096). */
REAL2 sample(REAL2 u, REAL *density) {
  REAL2 x = sqrt(u);
#ifdef SHIFT
  x = (REAL2)(SHIFT) + x * (1.0f - (REAL)(SHIFT));
#endif
  *density = 4.0f * x.x * x.y;
  return x;
}

REAL pdf(REAL2 x) { return 4.0f * x.x * x.y; }
