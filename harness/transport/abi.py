"""The transport kernels' ABI: method, MIS and defect numbers, the scene's and the outputs'
record layouts, and the knobs' defaults, emitted as kernels/transport/abi.h
(`python -m harness.transport.abi`; tests/test_abi.py checks the file is current)."""
from __future__ import annotations

from ..core import abi

METHOD_CODE = {"path": 1, "path_nee": 2, "light": 3, "bdpt": 4}
MIS_CODE = {"none": 0, "balance": 1, "power": 2}
DEFECTS = {"": 0, "nee_no_light_cosine": 1, "mis_double_count": 2, "rr_no_division": 3, "lossy_mirror": 4,
           "pixel_offset": 5, "light_no_cos3": 6, "bdpt_camera_weights_only": 7, "bdpt_no_visibility": 8,
           "free_flight_pdf": 9, "light_medium_no_transmittance": 10, "cmf_no_normalisation": 11, "hero_pdf": 12,
           "dispersion_keeps_secondaries": 13, "microfacet_height_correlated_g": 14, "rough_jacobian": 15,
           "rough_fresnel_side": 16, "bvh_skips_far_child": 17, "triangle_winding": 18, "bvh_split_off_by_one": 19,
           "generic_light_count": 30, "mis_area_measure": 31, "point_light_no_transmittance": 32,
           "bdpt_rr_no_division": 40, "bdpt_cap_not_renormalised": 41,
           "bdpt_medium_no_transmittance": 42, "bdpt_dispersion_no_balance": 43}
DEFECT_NOTES = {
    "nee_no_light_cosine": "the light sample's area-to-solid-angle pdf drops cos at the light",
    "mis_double_count": "both strategies weighted 1",
    "rr_no_division": "roulette survivors not divided by the survival probability",
    "lossy_mirror": "the mirror multiplies by cos θ as if it were diffuse",
    "pixel_offset": "the film is read one pixel to the right",
    "light_no_cos3": "the camera's importance without 1/cos³ θ_c",
    "bdpt_camera_weights_only": "MIS sums over the camera side's strategies only: weights do not sum to 1",
    "bdpt_no_visibility": "connections without the shadow ray",
    "free_flight_pdf": "distances drawn with σt, weighted as if drawn with 0.9·σt",
    "light_medium_no_transmittance": "light tracing: medium vertices reach the camera unattenuated",
    "cmf_no_normalisation": "the host's matching functions lack 1/∫ȳ (the kernel is unchanged)",
    "hero_pdf": "hero wavelengths weighted NW/Σp: each as if it alone were sampled",
    "dispersion_keeps_secondaries": "after a dispersive refraction the other wavelengths keep their throughput "
                                    "along the hero's direction",
    "microfacet_height_correlated_g": "microfacet BSDFs with the height-correlated G2 = 1/(1 + Λi + Λo) where "
                                      "Mitsuba's is separable (microfacet.h's MICROFACET_G = 1)",
    "rough_jacobian": "roughdielectric's refraction term without its η² (MICROFACET_JACOBIAN = 1)",
    "rough_fresnel_side": "roughdielectric's Fresnel term as if seen from outside (MICROFACET_FRESNEL_SIDE = 1)",
    "bvh_skips_far_child": "BVH traversal drops the far child of a node whose near child was hit",
    "triangle_winding": "mesh triangles' front taken as cross(e2, e1): every face normal flipped",
    "bvh_split_off_by_one": "the BVH builder boxes a left child without its split bin's triangles (the kernel is unchanged)",
    "generic_light_count": "the generic kernel only (scene in its buffer): next-event estimation's light pick taken "
                           "as 1/(primitives), not 1/(lights)",
    "mis_area_measure": "the light pdf in BSDF-sampled hits' MIS weights left per unit area (no d²/cos): the "
                        "weights mix measures and no longer sum to 1",
    "point_light_no_transmittance": "next-event estimation to a point light forgets the media's transmittance",
    "bdpt_rr_no_division": "BDPT's roulette (both subpaths) does not divide survivors by the survival probability",
    "bdpt_cap_not_renormalised": "BDPT's camera-side MIS sums count strategies with more light vertices than are stored: "
                                 "long paths' weights sum to less than 1",
    "bdpt_medium_no_transmittance": "BDPT's connections through media (the t = 1 ones to the camera included) without "
                                    "the transmittance along the connecting segment",
    "bdpt_dispersion_no_balance": "BDPT's paths through dispersive glass without the balance over the wavelengths' "
                                  "pdf ratios (spectral_balance): the hero weighted as if all NW wavelengths had come along"}
HOST_DEFECTS = ("cmf_no_normalisation", "bvh_split_off_by_one")     # broken on the host side: no kernel code of their own
KIND = {"rectangle": 0, "disk": 1, "triangle": 2, "sphere": 3, "mesh": 4}
BSDF = {"diffuse": 0, "mirror": 1, "dielectric": 2, "null": 3, "roughconductor": 4, "roughdielectric": 5}
LANES = 16                       # paths per work-item, one per vector lane

# primitive record: o e1 e2 a1 a2 n (a1, a2 the dual basis of e1, e2 in the plane), radius and
# sign (spheres: +1 normals out), kind, bsdf, reflectance, ior ratio (in/out), two_sided,
# radiance, light index (-1: none), 1/area; microfacet BSDFs: roughness along the frame's two axes,
# 1 for GGX (0: Beckmann), a conductor's complex index eta + i k per channel; an emitting mesh: where its
# triangles' CDF starts in the mesh_lights buffer, and their count; hull: 1 for a planar primitive with
# the whole scene and the camera on one side of its plane (no shadow ray can cross it: encode.hull_faces).
# Planar primitives come first, then
# spheres, then one record per mesh (its triangles, in the tris buffer, share it).
PRIM_FIELDS = (("o", 3), ("e1", 3), ("e2", 3), ("a1", 3), ("a2", 3), ("n", 3), ("radius", 1), ("sign", 1),
               ("kind", 1), ("bsdf", 1), ("refl", 3), ("eta", 1), ("two", 1), ("le", 3), ("light", 1),
               ("inv_area", 1), ("alpha", 2), ("ggx", 1), ("cond_eta", 3), ("cond_k", 3), ("tris", 2), ("hull", 1))
PRIM_AT, PRIM_WORDS = abi.layout(PRIM_FIELDS)
PRIM_AT["cauchy_b"] = PRIM_AT["refl"] + 1    # spectral scenes (a one-word reflectance): η(λ) = eta + cauchy_b/λ²
# light record: its primitive (-1: a point light), a point light's position, intensity and medium (-1: none)
LIGHT_FIELDS = (("prim", 1), ("position", 3), ("intensity", 3), ("medium", 1))
LIGHT_AT, LIGHT_WORDS = abi.layout(LIGHT_FIELDS)
# medium record: σt, σs, g (Henyey–Greenstein; 0: isotropic), a pad; and per primitive the media
# against its normal (interior) and on its side (exterior), -1: none
MEDIUM_FIELDS = (("sigma_t", 3), ("sigma_s", 3), ("g", 1), ("pad", 1))
MEDIUM_AT, MEDIUM_WORDS = abi.layout(MEDIUM_FIELDS)
PRIM_MEDIUM_FIELDS = (("interior", 1), ("exterior", 1))
PRIM_MEDIUM_AT, PRIM_MEDIUM_WORDS = abi.layout(PRIM_MEDIUM_FIELDS)
# a mesh triangle (tris buffer, in the BVH's leaf order): v0 and its mesh; e1 = v1 − v0; e2 = v2 − v0 and
# the area density with which next-event estimation picks a point on it (0: not an emitter's)
TRI_FIELDS = (("v0", 3), ("mesh", 1), ("e1", 3), ("pad", 1), ("e2", 3), ("pdf", 1))
TRI_AT, TRI_WORDS = abi.layout(TRI_FIELDS)
# the BVH (nodes buffer): a head with the whole mesh's box, then 4-wide nodes, each its four children's
# boxes (lanes of x, y, z) and (int bits) refs: a leaf's first triangle and count (> 0), an interior
# child's node and 0, or -1 for no child; node 0 is the root
BVH_HEAD_FIELDS = (("lo", 3), ("pad_lo", 1), ("hi", 3), ("pad_hi", 1))
BVH_HEAD_AT, BVH_HEAD_WORDS = abi.layout(BVH_HEAD_FIELDS)
NODE_FIELDS = (("lo_x", 4), ("lo_y", 4), ("lo_z", 4), ("hi_x", 4), ("hi_y", 4), ("hi_z", 4), ("ref", 4), ("count", 4))
NODE_AT, NODE_WORDS = abi.layout(NODE_FIELDS)
# the generic kernel's scene buffer starts with the counts (primitives, lights, planar, meshes)
SCENE_HEAD_FIELDS = (("n_prims", 1), ("n_lights", 1), ("n_planar", 1), ("n_meshes", 1))
SCENE_HEAD_AT, SCENE_HEAD_WORDS = abi.layout(SCENE_HEAD_FIELDS)
# path.cl's output per pixel: Σ, Σ², Σ³ of each channel over its finite samples, then the counts of
# non-finite samples, of capped paths and of segments traced
PIXEL_FIELDS = (("s1", 3), ("s2", 3), ("s3", 3), ("non_finite", 1), ("capped", 1), ("segments", 1))
PIXEL_AT, PIXEL_WORDS = abi.layout(PIXEL_FIELDS)
# light.cl's and bdpt.cl's per batch, beside its images: the same counts
STAT_FIELDS = (("non_finite", 1), ("capped", 1), ("segments", 1))
STAT_AT, STAT_WORDS = abi.layout(STAT_FIELDS)

BDPT_LIGHT_CAP = 8              # bdpt at unbounded depth: light vertices stored a sample (source.light_cap may ask fewer)
KNOBS = (("METHOD", "METHOD_PATH_NEE", ""), ("MIS", "MIS_POWER", ""),
         ("MAX_DEPTH", "-1", "-1: unbounded"), ("RR_DEPTH", "5", "Mitsuba's default"),
         ("DEFECT", "TDEFECT_NONE", ""),
         ("SAFETY_DEPTH", "4096", "a path this long is cut, counted, and fails the case"),
         ("SCENE_IN_BUFFER", "0", "1: the scene from the `scene` argument (the generic kernel)"),
         ("HAS_SPECTRAL", "0", ""), ("HAS_DISPERSION", "0", "spectral scenes whose glass has η(λ)"),
         ("NW", "4", "wavelengths per path (spectral scenes)"),
         ("STRATEGY_ON(s, t)", "1", "bdpt: the host writes the chosen set as a macro of (s, t)"),
         ("STRATEGY_IMAGES", "0", "bdpt, 1: also each strategy's weighted image, after the total"),
         ("BDPT_LIGHT_CAP", str(BDPT_LIGHT_CAP), "bdpt: light vertices stored per lane at unbounded depth; strategies with more have none"),
         ("BVH_STACK", "192", "BVH traversal's stack: up to 3 entries a level, bvh.py keeps trees within 64 levels"))


def header() -> str:
    return abi.header(
        "abi.h", "MCH_TRANSPORT_ABI_H", "the transport kernels' numbers and record layouts, as the host writes them",
        [("methods (METHOD) and MIS heuristics (MIS)", abi.codes("METHOD_", METHOD_CODE) + abi.codes("MIS_", MIS_CODE)),
         ("broken twins (DEFECT), one list for every transport kernel", abi.codes("TDEFECT_", DEFECTS, DEFECT_NOTES)),
         ("primitive kinds and BSDFs (B_NULL: an index-matched boundary of a medium, rays pass straight through)",
          abi.codes("K_", KIND) + abi.codes("B_", BSDF)),
         ("primitive record (planar primitives first); W_CAUCHY_B: spectral scenes, η(λ) = W_ETA + W_CAUCHY_B/λ² "
          "(nm), Cauchy's dispersion; W_ALPHA (α_u, α_v), W_GGX, W_COND_ETA, W_COND_K: microfacet BSDFs", abi.offsets("W_", PRIM_FIELDS, "PRIM_WORDS") + [
              f"#define W_CAUCHY_B {PRIM_AT['cauchy_b']}"]),
         ("light record: its primitive (-1: a point light), a point light's position, intensity, medium (-1: none)",
          abi.offsets("LW_", LIGHT_FIELDS, "LIGHT_WORDS")),
         ("medium record (HAS_MEDIUM): σt, σs, g (Henyey–Greenstein; 0: isotropic), a pad; per primitive its "
          "media against its normal (interior) and on its side (exterior), -1: none",
          abi.offsets("M_", MEDIUM_FIELDS, "MEDIUM_WORDS") + abi.offsets("PM_", PRIM_MEDIUM_FIELDS,
                                                                           "PRIM_MEDIUM_WORDS")),
         ("mesh triangles (HAS_MESH; int bits in TR_MESH): v0 and its mesh, e1 = v1 − v0, e2 = v2 − v0 and "
          "next-event estimation's area density on it",
          abi.offsets("TR_", TRI_FIELDS, "TRI_WORDS")),
         ("the BVH (HAS_MESH): a head (the whole mesh's box), then 4-wide nodes, each its children's boxes as "
          "lanes of x, y, z and (int bits) refs: a leaf's first triangle and count (> 0), an interior child's node "
          "and 0, or -1 (none); node 0 is the root",
          abi.offsets("BH_", BVH_HEAD_FIELDS, "BVH_HEAD_WORDS") + abi.offsets("ND_", NODE_FIELDS, "NODE_WORDS")),
         ("the generic kernel's scene buffer: counts (primitives, lights, planar primitives, meshes), then the records",
          abi.offsets("SB_", SCENE_HEAD_FIELDS, "SCENE_HEAD_WORDS")),
         ("path.cl's words per pixel: Σ, Σ², Σ³ per channel, counts of non-finite samples, capped paths, segments",
          abi.offsets("PX_", PIXEL_FIELDS, "PIXEL_WORDS")),
         ("light.cl's and bdpt.cl's counts per batch", abi.offsets("ST_", STAT_FIELDS, "STAT_WORDS")),
         ("knobs (-D) and their defaults", abi.knobs(KNOBS))],
        "harness.transport.abi")


if __name__ == "__main__":
    from ..core.device import KERNEL_DIR
    abi.write(KERNEL_DIR / "transport" / "abi.h", header())
