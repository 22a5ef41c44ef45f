/* scene.h: how the transport kernels (path.cl, light.cl, bdpt.cl) read the scene's records
 * (abi.h's layouts): from compiled-in constants or, with SCENE_IN_BUFFER, the `scene`
 * argument (harness/transport/encode.py writes both). */
#ifndef MCH_TRANSPORT_SCENE_H
#define MCH_TRANSPORT_SCENE_H

#include "abi.h"

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene
#define SCENE_ARG , scene
#define N_PRIMS_ ((int)scene[SB_N_PRIMS])
#define N_LIGHTS_ ((int)scene[SB_N_LIGHTS])
#define N_PLANAR_ ((int)scene[SB_N_PLANAR])
#define PRIM(i, w) scene[SCENE_HEAD_WORDS + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[SCENE_HEAD_WORDS + N_PRIMS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#define PMED(i, w) scene[SCENE_HEAD_WORDS + N_PRIMS_ * PRIM_WORDS + N_LIGHTS_ * LIGHT_WORDS + (i) * PRIM_MEDIUM_WORDS + (w)]
#define MED(i, w) scene[SCENE_HEAD_WORDS + N_PRIMS_ * (PRIM_WORDS + PRIM_MEDIUM_WORDS) + N_LIGHTS_ * LIGHT_WORDS + (i) * MEDIUM_WORDS + (w)]
#else
#define SCENE_PARAM
#define SCENE_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_ N_PLANAR
#define PRIM(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#define PMED(i, w) PRIM_MEDIA[(i) * PRIM_MEDIUM_WORDS + (w)]
#define MED(i, w) MEDIA[(i) * MEDIUM_WORDS + (w)]
#endif

#endif
