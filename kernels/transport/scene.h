/* scene.h: the scene as the transport kernels read it (path.cl, light.cl, bdpt.cl): the
 * broken twins' numbers, primitive, light and medium records, and their reads, from
 * compiled-in constants or, with SCENE_IN_BUFFER, the `scene` argument (transport/kernel.py
 * writes both). */
#ifndef MCH_TRANSPORT_SCENE_H
#define MCH_TRANSPORT_SCENE_H

/* broken twins of the transport kernels (DEFECT), one list for all of them */
#define TDEFECT_NONE 0
#define TDEFECT_NEE_NO_LIGHT_COSINE 1   /* the light sample's area-to-solid-angle pdf drops cos at the light */
#define TDEFECT_MIS_DOUBLE_COUNT 2      /* both strategies weighted 1 */
#define TDEFECT_RR_NO_DIVISION 3        /* roulette survivors not divided by the survival probability */
#define TDEFECT_LOSSY_MIRROR 4          /* the mirror multiplies by cos θ as if it were diffuse */
#define TDEFECT_PIXEL_OFFSET 5          /* the film is read one pixel to the right */
#define TDEFECT_LIGHT_NO_COS3 6         /* the camera's importance without 1/cos³ θ_c */
#define TDEFECT_BDPT_CAMERA_WEIGHTS_ONLY 7   /* MIS sums over the camera side's strategies only: weights do not sum to 1 */
#define TDEFECT_BDPT_NO_VISIBILITY 8    /* connections without the shadow ray */
#define TDEFECT_FREE_FLIGHT_PDF 9       /* distances drawn with σt, weighted as if drawn with 0.9·σt */
#define TDEFECT_LIGHT_MEDIUM_NO_TRANSMITTANCE 10  /* light tracing: medium vertices reach the camera unattenuated */
#define TDEFECT_CMF_NO_NORMALISATION 11 /* the host's matching functions lack 1/∫ȳ (the kernel is unchanged) */
#define TDEFECT_HERO_PDF 12             /* hero wavelengths weighted NW/Σp: each as if it alone were sampled */
#define TDEFECT_DISPERSION_KEEPS_SECONDARIES 13  /* after a dispersive refraction the other wavelengths keep their
                                                  * throughput along the hero's direction */

#define K_RECTANGLE 0
#define K_DISK 1
#define K_TRIANGLE 2
#define K_SPHERE 3
#define B_DIFFUSE 0
#define B_MIRROR 1
#define B_DIELECTRIC 2
#define B_NULL 3                /* an index-matched boundary of a medium: rays pass straight through */

/* primitive record: o e1 e2 a1 a2 n (3 each; a1, a2 the dual basis of e1, e2 in the plane),
 * radius, sign (spheres: +1 normals out), kind, bsdf, reflectance (3), ior ratio (in/out),
 * two_sided, radiance (3), light index (-1: none), 1/area. Planar primitives come first. */
#define PRIM_WORDS 32
#define W_O 0
#define W_E1 3
#define W_E2 6
#define W_A1 9
#define W_A2 12
#define W_N 15
#define W_RADIUS 18
#define W_SIGN 19
#define W_KIND 20
#define W_BSDF 21
#define W_REFL 22
#define W_ETA 25
#define W_CAUCHY_B 23           /* spectral scenes: η(λ) = W_ETA + W_CAUCHY_B/λ² (nm), Cauchy's dispersion */
#define W_TWO 26
#define W_LE 27
#define W_LIGHT 30
#define W_INV_AREA 31
/* light record: prim index (-1: point light), position (3), intensity (3), a point light's medium (-1: none) */
#define LIGHT_WORDS 8
/* medium record (HAS_MEDIUM): σt (3), σs (3), g (Henyey–Greenstein; 0: isotropic), a pad; and per
 * primitive the media against its normal (interior) and on its side (exterior), -1: none */
#define MEDIUM_WORDS 8
#define M_SIGMA_T 0
#define M_SIGMA_S 3
#define M_G 6

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene
#define SCENE_ARG , scene
#define N_PRIMS_ ((int)scene[0])
#define N_LIGHTS_ ((int)scene[1])
#define N_PLANAR_ ((int)scene[2])
#define PRIM(i, w) scene[4 + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#define PMED(i, w) scene[4 + N_PRIMS_ * PRIM_WORDS + N_LIGHTS_ * LIGHT_WORDS + (i) * 2 + (w)]
#define MED(i, w) scene[4 + N_PRIMS_ * (PRIM_WORDS + 2) + N_LIGHTS_ * LIGHT_WORDS + (i) * MEDIUM_WORDS + (w)]
#else
#define SCENE_PARAM
#define SCENE_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_ N_PLANAR
#define PRIM(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#define PMED(i, w) PRIM_MEDIA[(i) * 2 + (w)]
#define MED(i, w) MEDIA[(i) * MEDIUM_WORDS + (w)]
#endif

#endif
