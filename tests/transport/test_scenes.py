"""Scene files: the built-in scenes load, transforms compose as Mitsuba's do, and every kind of
bad scene gets exit code 2 and one line naming the file, the shape or field, and the fix."""
import re
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from harness.core.errors import EXIT_BAD_INPUT, CaseError
from harness.transport.geometry import primitives
from harness.transport.scene_files import builtin_scenes, load_scene, to_world_matrix

GOOD = """
[camera]
origin = [0, 0, 3.9]
target = [0, 0, 0]
up = [0, 1, 0]
fov = 39.3077
width = 8
height = 8

[[shape]]
type = "rectangle"
bsdf = { type = "diffuse", reflectance = [0.8, 0.8, 0.8] }
emitter = { type = "area", radiance = [1, 1, 1] }
"""


FOG = """
[[shape]]
type = "cube"
to_world = [{ translate = [0, 0, 1] }, { scale = 0.5 }]
bsdf = { type = "null" }
medium = { sigma_a = 0.1, sigma_s = [1, 2, 3], phase = { hg = 0.5 } }
"""


def load_text(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return load_scene(p)


def test_builtin_scenes_load_with_features():
    scenes = builtin_scenes()
    assert {"furnace", "point-in-sphere", "sphere-over-plane", "cornell-box", "mirror", "glass"} <= set(scenes)
    for name, path in scenes.items():
        s = load_scene(path)
        assert s.features() and s.methods(), name
    assert load_scene(scenes["point-in-sphere"]).methods() == ("path_nee", "light", "bdpt")
    assert load_scene(scenes["glass-furnace"]).methods() == ("path", "path_nee", "bdpt")


def test_transform_list_composes_like_mitsuba():
    # T().translate(t).rotate(axis z, 90).scale(2): the scale acts first, then the rotation
    M = to_world_matrix([{"translate": [1, 2, 3]}, {"rotate": {"axis": [0, 0, 1], "angle": 90}}, {"scale": 2}], "here")
    p = M @ np.array([1.0, 0, 0, 1])
    assert np.allclose(p[:3], [1, 4, 3])


def test_primitives_of_a_cube_face_outward():
    s = load_scene(builtin_scenes()["cornell-box"])
    for p in primitives(s):
        assert math.isclose(np.linalg.norm(p.n), 1.0, rel_tol=1e-12)
    cube = next(i for i, sh in enumerate(s.shapes) if sh.type == "cube")
    faces = [p for p in primitives(s) if p.shape == cube]
    centre = np.mean([p.o for p in faces], axis=0)
    assert len(faces) == 6 and all(np.dot(p.o - centre, p.n) > 0 for p in faces)


@pytest.mark.parametrize("edit, where, words", [
    (lambda t: t.replace('type = "rectangle"', 'type = "rectangel"'), "shape #1", "did you mean 'rectangle'"),
    (lambda t: t.replace('type = "rectangle"', 'type = "rectangle"\nflip_normals = "yes"'),
     "shape #1 (rectangle), field 'flip_normals'", "true or false"),
    # valid edits: the scene still loads, and says it took the edit (a no-op edit would not)
    (lambda t: t.replace('type = "rectangle"', 'type = "rectangle"\nflip_normals = true'), None,
     lambda s: s.shapes[0].flip_normals),
    (lambda t: t.replace("width = 8", "width = 8\nzoom = 2"), "camera, field 'zoom'", "unknown field"),
    (lambda t: t.replace("[0.8, 0.8, 0.8]", "[1.2, 0.8, 0.8]"), "reflectance", "must be in [0, 1]"),
    (lambda t: t.replace("radiance = [1, 1, 1]", "radiance = [1, -1, 1]"), "emitter.radiance", ">= 0"),
    (lambda t: t.replace("up = [0, 1, 0]", "up = [0, 0, 2]"), "camera, field 'up'", "parallel"),
    (lambda t: t.replace('emitter = { type = "area", radiance = [1, 1, 1] }', ""), "s.toml", "no emitter"),
    (lambda t: t.replace('type = "rectangle"', 'type = "rectangle"\nto_world = [{ scale = [1, 0, 1] }]'),
     "to_world", "singular"),
    (lambda t: t.replace('type = "rectangle"', 'type = "sphere"\nto_world = [{ scale = [1, 2, 1] }]'),
     "to_world", "unevenly"),
    (lambda t: t.replace("fov = 39.3077", "fov = 180"), "camera, field 'fov'", "(0, 180)"),
    (lambda t: t + FOG, None, lambda s: len(s.shapes) == 2 and s.shapes[1].medium is not None),
    (lambda t: (t + FOG).replace("sigma_a = 0.1", "sigma_a = -0.1"), "shape #2 (cube), field 'medium.sigma_a'", ">= 0"),
    (lambda t: (t + FOG).replace("hg = 0.5", "hg = 1.0"), "field 'medium.phase.hg'", "(-1, 1)"),
    (lambda t: (t + FOG).replace("hg = 0.5", "hg = 0.0001"), "field 'medium.phase.hg'", "isotropic"),
    (lambda t: (t + FOG).replace("{ hg = 0.5 }", '"isotropc"'), "field 'medium.phase'", "did you mean 'isotropic'"),
    (lambda t: (t + FOG).replace("{ hg = 0.5 }", '"rayleigh"'), "field 'medium.phase'", "hg = g"),
    (lambda t: (t + FOG).replace('type = "cube"', 'type = "disk"'), "shape #2 (disk), field 'medium'", "open"),
    (lambda t: (t + FOG).replace('{ type = "null" }', '{ type = "diffuse" }'), "field 'medium'", "never reached"),
    (lambda t: (t + FOG).replace('bsdf = { type = "null" }', 'bsdf = { type = "null" }\nflip_normals = true'),
     "field 'flip_normals'", "interior"),
    (lambda t: (t + FOG).replace("medium = {", "x = {").replace("x = {", "# {"), "field 'bsdf'", "null BSDF is invisible"),
    (lambda t: (t + FOG).replace("sigma_a = 0.1, sigma_s = [1, 2, 3]", "sigma_t = 2, albedo = 1.5"),
     "field 'medium.albedo'", "[0, 1]"),
    (lambda t: (t + FOG).replace("sigma_a = 0.1", "sigma_t = 0.1"), "field 'medium'", "not both"),
    (lambda t: (t + FOG).replace("sigma_a = 0.1", "sigma_at = 0.1"), "field 'medium.sigma_at'", "did you mean"),
    (lambda t: t + FOG + FOG.replace("translate = [0, 0, 1]", "translate = [0, 0, 1.5]"), "shape #3", "overlap"),
    (lambda t: t + FOG + "[medium]\nsigma_a = 0.1\nsigma_b = 1\n", "[medium], field 'sigma_b'", "did you mean"),
])
def test_bad_scenes_are_refused_with_where_and_fix(tmp_path, edit, where, words):
    text = edit(textwrap.dedent(GOOD))
    if where is None:                      # an edit that leaves the scene valid stays valid
        assert words(load_text(tmp_path, text))
        return
    with pytest.raises(CaseError) as e:
        load_text(tmp_path, text)
    msg = str(e.value)
    assert msg.startswith(str(tmp_path / "s.toml")) and where in msg and words in msg, msg


def test_media_as_mitsuba_places_them():
    """The camera's medium is the one around it; a medium's shape has it inside (against the
    normal) and the scene's outside; opaque shapes have the medium they sit in on both sides."""
    import tomllib
    from harness.transport.scene_files import parse_scene
    s = parse_scene(tomllib.loads(textwrap.dedent(GOOD) + FOG + "[medium]\nsigma_a = 0.2\n"), "s.toml", "s")
    assert {"medium", "hg", "null"} <= set(s.features())
    assert len(s.media) == 2 and s.media[0].sigma_a == (0.2, 0.2, 0.2) and s.media[1].g == 0.5
    assert s.boundary_media() == [(0, 0), (1, 0)]
    assert s.medium_at([0, 0, 1]) == 1 and s.medium_at([0, 0, 3.9]) == 0
    plain = load_scene(builtin_scenes()["cornell-box"])
    assert "medium" not in plain.features() and plain.medium_at(plain.camera.origin) == -1


def test_method_that_cannot_see_point_lights_is_refused(tmp_path):
    s = load_scene(builtin_scenes()["point-in-sphere"])
    with pytest.raises(CaseError, match="cannot see the lights"):
        s.check_method("path", "here")


def test_bad_scene_on_the_command_line_exits_2_with_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("[0.8, 0.8, 0.8]", "[2, 0.8, 0.8]"))
    r = subprocess.run([sys.executable, "-m", "harness", "render", str(p)], capture_output=True, text=True)
    assert r.returncode == EXIT_BAD_INPUT and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "bad.toml: shape #1 (rectangle), field 'bsdf.reflectance'" in r.stderr
    cases = tmp_path / "cases.toml"
    cases.write_text('[[case]]\nid = "a"\nestimator = "transport"\nscene = "point-in-sphere"\nmethod = "path"\n')
    r = subprocess.run([sys.executable, "-m", "harness", "run", str(cases)], capture_output=True, text=True)
    assert r.returncode == EXIT_BAD_INPUT and "cannot see the lights" in r.stderr, r.stderr


def test_scenes_command_lists_every_builtin_scene_with_features():
    r = subprocess.run([sys.executable, "-m", "harness", "scenes"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in builtin_scenes():
        assert f"{name}: " in r.stdout
    assert "point-in-sphere: 32x32, features diffuse, point_light, sphere; methods path_nee" in r.stdout


def test_case_of_a_scene_without_truth_must_take_part_in_an_agreement(tmp_path):
    cases = tmp_path / "cases.toml"
    cases.write_text('[[case]]\nid = "lonely"\nestimator = "transport"\nscene = "glass"\nmethod = "path"\n')
    r = subprocess.run([sys.executable, "-m", "harness", "run", str(cases)], capture_output=True, text=True)
    assert r.returncode == EXIT_BAD_INPUT and "nothing would check it" in r.stderr and "agrees_with" in r.stderr


def test_scene_path_in_a_case_file_is_relative_to_it(tmp_path):
    (tmp_path / "s.toml").write_text(textwrap.dedent(GOOD))
    cases = tmp_path / "cases.toml"
    cases.write_text('[[case]]\nid = "a"\nestimator = "transport"\nscene = "s.toml"\nmethod = "path"\nspp = 4\n'
                     '[[case]]\nid = "b"\nestimator = "transport"\nscene = "s.toml"\nmethod = "path_nee"\nspp = 4\n'
                     'agrees_with = "a"\n')
    from harness.pipeline import load
    assert [p.case.scene.name for p in load([str(cases)])] == ["s", "s"]


def test_agreement_across_scenes_is_refused(tmp_path):
    cases = tmp_path / "cases.toml"
    cases.write_text('[[case]]\nid = "a"\nestimator = "transport"\nscene = "mirror"\nmethod = "path"\n'
                     '[[case]]\nid = "b"\nestimator = "transport"\nscene = "glass"\nmethod = "path"\n'
                     'agrees_with = "a"\n')
    r = subprocess.run([sys.executable, "-m", "harness", "run", str(cases)], capture_output=True, text=True)
    assert r.returncode == EXIT_BAD_INPUT and "renders another scene" in r.stderr, r.stderr


@pytest.mark.parametrize("fields, where, words", [
    ({"method": "bdpt", "max_depth": 0}, "max_depth", "must be -1 (unbounded) or a depth in [1, 4096]"),
    ({"method": "bdpt", "strategies": [[1, 1]]}, "strategies", "chosen among the paths up to a max_depth"),
    ({"method": "bdpt", "max_depth": 3, "mis": "none"}, "mis", "counts every path once per strategy"),
    ({"method": "bdpt", "max_depth": 3, "strategies": [[2, 3]]}, "strategies", "no strategy of paths up to"),
    ({"method": "bdpt", "max_depth": 3, "strategies": [[0, 0]]}, "strategies", "no strategy"),
    ({"method": "bdpt", "max_depth": 3, "strategies": [1, 2]}, "strategies", "list of [s, t] pairs"),
    ({"method": "path_nee", "strategies": [[1, 1]]}, "strategies", "only method 'bdpt' has strategies"),
    ({"method": "light", "mis": "power"}, "mis", "combine strategies"),
])
def test_bad_transport_options_are_refused_with_the_field(fields, where, words):
    from harness.transport.cases import transport_case
    with pytest.raises(CaseError, match=re.escape(words)) as e:
        transport_case({"id": "x", "estimator": "transport", "scene": "furnace", **fields}, "c.toml: case 'x'", None)
    assert f"field '{where}'" in str(e.value)


def test_media_refusals_name_what_is_missing():
    """Light tracing has media, but not with the camera in a scattering medium (infinite
    variance); a clear bubble around the camera lets it in. bdpt takes both (MIS tames the
    connections near the pinhole)."""
    fog, furnace, bubble = (load_scene(builtin_scenes()[n]) for n in ("fog-box", "medium-furnace", "medium-furnace-bubble"))
    fog.check_method("bdpt", "here")
    furnace.check_method("bdpt", "here")
    fog.check_method("light", "here")
    bubble.check_method("light", "here")
    assert not fog.camera_scatters() and not bubble.camera_scatters() and furnace.camera_scatters()
    with pytest.raises(CaseError, match="infinite variance|finite variance"):
        furnace.check_method("light", "here")
    assert furnace.methods() == ("path", "path_nee", "bdpt")
    assert bubble.methods() == ("path", "path_nee", "light", "bdpt")


def test_hull_faces_are_the_planes_with_the_scene_on_one_side():
    """occluded() skips hull faces (encode.hull_faces): cornell-box's ceiling, back and side walls
    and the large box's bottom, not the floor (the large box reaches 1 cm below it) nor the light
    under the ceiling; none where media could put vertices anywhere. Checked against points drawn
    on every primitive of every built-in scene (edges and sphere surfaces included), independently
    of the corners and radii the flags were found from."""
    from harness.transport.encode import hull_faces, ordered_primitives, record_shapes
    from harness.transport.meshes import world_triangles
    from harness.transport.scene_files import resolve_scene
    cornell = resolve_scene("cornell-box")
    h = hull_faces(cornell)
    shapes = record_shapes(cornell)
    assert sorted({shapes[i] for i in h}) == [2, 3, 4, 5, 7]
    large_box_faces = [i for i in h if shapes[i] == 7]
    assert len(large_box_faces) == 1 and ordered_primitives(cornell)[large_box_faces[0]].n[1] < -0.99
    assert hull_faces(resolve_scene("fog-box")) == [] and len(hull_faces(resolve_scene("box-furnace"))) == 6
    rng = np.random.default_rng(3)
    for name in builtin_scenes():
        scene = resolve_scene(name)
        order = ordered_primitives(scene)
        pts = [np.asarray(scene.camera.origin, float)[None]]
        for p in order:
            if p.kind == "sphere":
                w = rng.normal(size=(400, 3))
                pts.append(np.asarray(p.o) + p.radius * w / np.linalg.norm(w, axis=1)[:, None])
            else:
                uv = rng.uniform(-1, 1, size=(400, 2))
                uv[:4] = [[-1, -1], [-1, 1], [1, -1], [1, 1]]
                if p.kind == "triangle":
                    uv = np.abs(uv) / np.maximum(1, np.abs(uv).sum(axis=1))[:, None]
                elif p.kind == "disk":
                    uv /= np.maximum(1, np.linalg.norm(uv, axis=1))[:, None]
                pts.append(np.asarray(p.o) + uv[:, :1] * np.asarray(p.e1) + uv[:, 1:] * np.asarray(p.e2))
        pts += [world_triangles(s).reshape(-1, 3) for s in scene.shapes if s.type == "mesh"]
        pts += [np.asarray(pl.position, float)[None] for pl in scene.point_lights]
        P = np.concatenate(pts)
        tol = 1e-5 * max(1.0, float(np.abs(P).max()))
        for i in hull_faces(scene):
            d = (P - np.asarray(order[i].o)) @ (np.asarray(order[i].n) / np.linalg.norm(order[i].n))
            assert d.min() >= -tol or d.max() <= tol, (name, i, d.min(), d.max())
