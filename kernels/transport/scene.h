/* scene.h: how the transport kernels (path.cl, light.cl, bdpt.cl) read the scene's records
 * (abi.h's layouts): from compiled-in constants or, with SCENE_IN_BUFFER, the `scene`
 * argument (harness/transport/encode.py writes both). Mesh triangles and their BVH (HAS_MESH)
 * are always buffers: `tris`, `nodes`, and `mesh_lights` (emitting meshes' CDFs). */
#ifndef MCH_TRANSPORT_SCENE_H
#define MCH_TRANSPORT_SCENE_H

#include "abi.h"

#if HAS_MESH
#define MESH_PARAM , __global const float *tris, __global const float *nodes, __global const float *mesh_lights
#define MESH_ARG , tris, nodes, mesh_lights
#else
#define MESH_PARAM
#define MESH_ARG
#endif

#if SCENE_IN_BUFFER
#define SCENE_PARAM , __global const float *scene MESH_PARAM
#define SCENE_ARG , scene MESH_ARG
#define N_PRIMS_ ((int)scene[SB_N_PRIMS])
#define N_LIGHTS_ ((int)scene[SB_N_LIGHTS])
#define N_PLANAR_ ((int)scene[SB_N_PLANAR])
#define N_MESHES_ ((int)scene[SB_N_MESHES])
#define N_RECORDS_ (N_PRIMS_ + N_MESHES_)
#define PRIM_RECORD(i, w) scene[SCENE_HEAD_WORDS + (i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) scene[SCENE_HEAD_WORDS + N_RECORDS_ * PRIM_WORDS + (i) * LIGHT_WORDS + (w)]
#define PMED_RECORD(i, w) scene[SCENE_HEAD_WORDS + N_RECORDS_ * PRIM_WORDS + N_LIGHTS_ * LIGHT_WORDS + (i) * PRIM_MEDIUM_WORDS + (w)]
#define MED(i, w) scene[SCENE_HEAD_WORDS + N_RECORDS_ * (PRIM_WORDS + PRIM_MEDIUM_WORDS) + N_LIGHTS_ * LIGHT_WORDS + (i) * MEDIUM_WORDS + (w)]
#else
#define SCENE_PARAM MESH_PARAM
#define SCENE_ARG MESH_ARG
#define N_PRIMS_ N_PRIMS
#define N_LIGHTS_ N_LIGHTS
#define N_PLANAR_ N_PLANAR
#define N_MESHES_ N_MESHES
#define PRIM_RECORD(i, w) PRIMS[(i) * PRIM_WORDS + (w)]
#define LIGHT(i, w) LIGHTS[(i) * LIGHT_WORDS + (w)]
#define PMED_RECORD(i, w) PRIM_MEDIA[(i) * PRIM_MEDIUM_WORDS + (w)]
#define MED(i, w) MEDIA[(i) * MEDIUM_WORDS + (w)]
#endif

/* Hit ids: primitives 0 .. N_PRIMS_ - 1, then mesh triangles from TRI_BASE_ on (their leaf-order
 * index plus TRI_BASE_); a triangle reads its material, light and media from its mesh's record. */
#if HAS_MESH
#define TRI_BASE_ (N_PRIMS_ + N_MESHES_)
#define TRI(i, w) tris[max((i) - TRI_BASE_, 0) * TRI_WORDS + (w)]
#define RECORD_OF(i) ((i) < TRI_BASE_ ? (i) : N_PRIMS_ + as_int(TRI(i, TR_MESH)))
#else
#define RECORD_OF(i) (i)
#endif
#define PRIM(i, w) PRIM_RECORD(RECORD_OF(i), w)
#define PMED(i, w) PMED_RECORD(RECORD_OF(i), w)

#endif
