"""Triangle meshes in scenes: parsing, the kernels' traversal against the host's, truths that
recognise meshes, and renders that do not depend on how the work is split."""
import numpy as np
import pytest
import trimesh

from harness.core.errors import CaseError
from harness.transport.launch import render_sums
from harness.transport.meshes import convex_enclosure, scene_meshes
from harness.transport.scene_files import SCENES_DIR, parse_scene, resolve_scene
from harness.transport.source import TransportSpec
from harness.transport.truth import derive_image_truth

CAMERA = {"origin": [0.1, -0.05, 0.0], "target": [0.1, -0.05, 1.0], "up": [0, 1, 0], "fov": 60, "width": 16,
          "height": 16}


def _enclosure(tmp_path, mesh: trimesh.Trimesh, name="m.ply", **shape):
    mesh.export(tmp_path / name)
    data = {"camera": CAMERA, "shape": [{"type": "mesh", "file": name, "flip_normals": True,
                                          "bsdf": {"type": "diffuse", "reflectance": [0.6, 0.5, 0.4]},
                                          "emitter": {"type": "area", "radiance": 1.0}, **shape}]}
    return parse_scene(data, str(tmp_path / "s.toml"), "s", tmp_path / "s.toml")


def test_a_closed_convex_mesh_is_a_furnace_and_nothing_else_is(tmp_path):
    ico = trimesh.creation.icosphere(subdivisions=2)
    t = derive_image_truth(_enclosure(tmp_path, ico))
    assert t is not None and np.allclose(t.mean, 1 / (1 - np.array([0.6, 0.5, 0.4])))
    # facing outward: not an enclosure of the camera's
    assert derive_image_truth(_enclosure(tmp_path, ico, name="o.ply", flip_normals=False)) is None
    # a face missing: light escapes through the hole
    holed = trimesh.Trimesh(ico.vertices, ico.faces[1:], process=False)
    assert convex_enclosure(_enclosure(tmp_path, holed, name="h.ply").shapes[0]) is None
    # closed but not convex (a dent): its walls see themselves unevenly... still a furnace in
    # truth, but not one this recogniser may claim
    dented = ico.copy()
    dented.vertices[0] *= 0.7
    assert convex_enclosure(_enclosure(tmp_path, dented, name="d.ply").shapes[0]) is None
    # the camera outside the enclosure
    far = _enclosure(tmp_path, ico, name="f.ply", to_world=[{"scale": 0.05}])
    assert derive_image_truth(far) is None


def test_bad_mesh_fields_are_refused(tmp_path):
    trimesh.creation.icosphere(subdivisions=1).export(tmp_path / "m.ply")

    def scene(**shape):
        data = {"camera": CAMERA, "shape": [{"type": "mesh", "emitter": {"type": "area", "radiance": 1}, **shape}]}
        return parse_scene(data, "s.toml", "s", tmp_path / "s.toml")
    with pytest.raises(CaseError, match="field 'file'.*required"):
        scene()
    with pytest.raises(CaseError, match="media inside meshes"):
        scene(file="m.ply", bsdf={"type": "null"}, medium={"sigma_a": 0.1, "sigma_s": 0.1})
    with pytest.raises(CaseError, match="field 'center'"):
        scene(file="m.ply", center=[0, 0, 0])
    assert scene(file="m.ply").shapes[0].mesh.faces.shape == (80, 3)


def _torus_in_view(defect=""):
    data = {"camera": {"origin": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40, "width": 32, "height": 32},
            "shape": [{"type": "mesh", "file": "meshes/torus-2304.ply", "to_world": [{"rotate": {"axis": [1, 0, 0],
                                                                                               "angle": 60}}],
                       "bsdf": {"type": "diffuse", "reflectance": 0}, "emitter": {"type": "area", "radiance": 1}}]}
    return parse_scene(data, "torus.toml", "torus", SCENES_DIR / "torus.toml")


def _coverage(scene, per_side=8):
    """Per pixel, the fraction of a per_side² grid of camera rays that meet a mesh triangle's
    front, by the host's BVH cast (meshes.py, bvh.py)."""
    from harness.transport.geometry import cast
    cam = scene.camera
    g = (np.arange(per_side) + 0.5) / per_side
    X, Y = np.meshgrid((np.arange(cam.width)[:, None] + g).ravel(), (np.arange(cam.height)[:, None] + g).ravel())
    o, d = cam.rays(X.ravel(), Y.ravel())
    hit = cast([], np.ascontiguousarray(o), d, scene_meshes(scene))
    front = (hit.shape >= 0) & (np.einsum("ij,ij->i", d, hit.n) < 0)
    return front.reshape(cam.height, per_side, cam.width, per_side).mean(axis=(1, 3))


@pytest.mark.parametrize("defect", ["", "bvh_skips_far_child", "bvh_split_off_by_one", "triangle_winding"])
def test_the_kernels_hits_are_the_hosts(device, defect):
    """A one-segment render of an emitting torus (Le = 1, nothing else): each pixel's mean is
    the share of its square where a camera ray meets a triangle's front, which the host's cast
    measures on an 8×8 grid (to within the grid's 1/8 at a silhouette). The twins' traversal
    and winding must fail it."""
    scene = _torus_in_view()
    cover = _coverage(scene)
    spp = 256
    s = render_sums(device, scene, TransportSpec("path", max_depth=1, defect=defect), spp, 3, 1)
    mean = s.s1[..., 0] / s.n
    sigma = np.sqrt(np.maximum(cover * (1 - cover), 1 / spp) / spp)
    ok = np.abs(mean - cover) < 5 * sigma + 0.125
    assert 0.2 < cover.mean() < 0.8
    assert ok.all() == (defect == ""), (defect, int((~ok).sum()))


@pytest.mark.parametrize("method", ["path", "path_nee", "light"])
def test_mesh_renders_do_not_depend_on_the_work_group_size(device, method):
    scene = resolve_scene("mesh-furnace")
    t = TransportSpec(method)
    a = render_sums(device, scene, t, 4, 5, 1, local_size=8)
    b = render_sums(device, scene, t, 4, 5, 1, local_size=1)
    assert np.array_equal(a.s1, b.s1) and np.array_equal(a.s2, b.s2)


def test_generic_kernel_renders_a_mesh_scene_as_the_specialised_one(device):
    scene = resolve_scene("mesh-furnace")
    a = render_sums(device, scene, TransportSpec("path_nee"), 4, 5, 1)
    b = render_sums(device, scene, TransportSpec("path_nee", generic=True), 4, 5, 1)
    assert np.allclose(a.s1, b.s1, rtol=1e-5)


def test_builtin_mesh_scenes_ship_their_files():
    for name in ("mesh-furnace", "cornell-box-mesh"):
        scene = resolve_scene(name)
        for s in scene.shapes:
            if s.type == "mesh":
                assert s.mesh.path.is_relative_to(SCENES_DIR / "meshes")


def test_large_inline_triangle_sets_go_through_the_bvh(device):
    """Inline `triangles` beyond INLINE_BVH go through the BVH (the linear loop would cost O(N)): a
    rectangle emitter tiled by 32 triangles renders, one segment deep and with the same camera
    samples, as the rectangle does; 16 triangles stay in the analytic loop."""
    from harness.transport.scene_files import INLINE_BVH
    n = 4
    g = np.linspace(-1, 1, n + 1)
    V = [[float(x), float(y), 0.0] for y in g for x in g]
    F = [t for j in range(n) for i in range(n) for t in
         ([j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1],
          [j * (n + 1) + i, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i])]
    cam = {"origin": [0.3, 0.2, 3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 50, "width": 24, "height": 24}
    common = {"to_world": [{"rotate": {"axis": [1, 1, 0], "angle": 25}}], "emitter": {"type": "area", "radiance": 1}}

    def scene(shape):
        return parse_scene({"camera": cam, "shape": [{**shape, **common}]}, "t.toml", "t")
    tiled, rect = scene({"type": "triangles", "vertices": V, "indices": F}), scene({"type": "rectangle"})
    few = scene({"type": "triangles", "vertices": V, "indices": F[:INLINE_BVH]})
    assert len(F) > INLINE_BVH and "mesh" in tiled.features() and "triangle" in few.features()
    t = TransportSpec("path", max_depth=1)
    a, b = render_sums(device, tiled, t, 16, 3, 1), render_sums(device, rect, t, 16, 3, 1)
    assert a.s1.sum() > 0 and np.abs(a.s1 - b.s1).max() <= 1.0      # at most one sample of 16 per pixel differs
    assert np.mean(a.s1 != b.s1) < 0.02                             # (a ray along a shared edge, rounded)
