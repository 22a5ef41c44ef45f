"""Mitsuba 3 XML in (transport/mitsuba_import.py): import(export(scene)) is the scene, record for
record and render for render; Mitsuba's own cornell_box() imports to our cornell-box; Mitsuba's
conventions (transform order, an unnormalised rotation axis, fov axes) are met; and everything
outside the subset is refused with one line naming the element and its line."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.core.errors import CaseError
from harness.transport import encode
from harness.transport.launch import render_sums
from harness.transport.mitsuba_import import import_xml
from harness.transport.mitsuba_xml import export
from harness.transport.scene_files import builtin_scenes, load_scene, resolve_scene
from tests.helpers import MITSUBA_OPTIONAL

RGB_SCENES = [n for n in builtin_scenes() if not n.startswith("spectral-")]


def _records(scene) -> list[bytes]:
    """Everything the kernels read of a scene (encode.py), as bytes (NaN words compare too)."""
    prims, lights, planar = encode.scene_arrays(scene)
    per_prim, media = encode.medium_arrays(scene)
    tris, nodes, mesh_lights, _ = encode.mesh_buffers(scene)
    return [a.tobytes() for a in (prims, lights, np.array([planar]), per_prim, media, tris, nodes, mesh_lights)] + \
        [repr(scene.camera).encode()]


@pytest.mark.parametrize("name", RGB_SCENES)
def test_import_of_the_export_has_the_scenes_records(tmp_path, name):
    scene = resolve_scene(name)
    export(scene, tmp_path / f"{name}.xml")
    back = load_scene(tmp_path / f"{name}.xml")
    assert back.name == name and back.features() == scene.features()
    assert _records(back) == _records(scene)


def test_the_records_check_sees_a_changed_albedo(tmp_path):
    """The twin of the test above: an export edited by 1e-7 in one reflectance differs."""
    export(resolve_scene("furnace"), tmp_path / "furnace.xml")
    xml = tmp_path / "furnace.xml"
    xml.write_text(xml.read_text().replace('value="0.8, 0.5, 0.2"', 'value="0.8000001, 0.5, 0.2"'))
    assert _records(load_scene(xml)) != _records(resolve_scene("furnace"))


def test_import_of_the_export_renders_bit_identically(tmp_path, device):
    scene = resolve_scene("fog-box")                 # media, a null boundary, shapes in and out of it
    export(scene, tmp_path / "fog-box.xml")
    back = load_scene(tmp_path / "fog-box.xml")
    from harness.transport.cases import TransportCase
    case = TransportCase("render-fog-box", "test", scene, "path_nee", "power", 4, -1)
    a = render_sums(device, scene, case.spec, 4, 11, case.key).moments()
    b = render_sums(device, back, case.spec, 4, 11, case.key).moments()
    assert a.mean.tobytes() == b.mean.tobytes() and a.sem2.tobytes() == b.sem2.tobytes()
    assert a.mean.max() > 0


@pytest.mark.parametrize("name", ["cornell-box-mesh", "fog-box", "medium-furnace-bubble", "rough-glass",
                                  "point-in-sphere"])
def test_import_mitsuba_writes_toml_that_loads_to_the_same_scene(tmp_path, capsys, name):
    scene = resolve_scene(name)
    export(scene, tmp_path / "s.xml")
    out = tmp_path / "elsewhere" / f"{name}.toml"
    assert main(["import-mitsuba", str(tmp_path / "s.xml"), "-o", str(out)]) == 0
    data = tomllib.loads(out.read_text())
    for mesh in (s for s in data["shape"] if s["type"] == "mesh"):
        assert not Path(mesh["file"]).is_absolute() and (out.parent / mesh["file"]).resolve().is_file()
    assert _records(load_scene(out)) == _records(scene)
    assert f"{len(scene.shapes)} shapes, {len(scene.point_lights)} point lights" in capsys.readouterr().out


def test_render_takes_the_xml(tmp_path, capsys):
    export(resolve_scene("furnace"), tmp_path / "my-furnace.xml")
    j = tmp_path / "r.json"
    assert main(["render", str(tmp_path / "my-furnace.xml"), "--spp", "4", "--json", str(j)]) == 0
    r = json.loads(j.read_text())
    assert r["scene"] == "my-furnace" and r["width"] == 32
    assert abs(np.mean(r["image_mean"]) - np.mean([1 / (1 - x) for x in (0.8, 0.5, 0.2)])) < 0.2


def test_a_case_file_takes_the_xml(tmp_path, capsys):
    export(resolve_scene("furnace"), tmp_path / "f.xml")
    (tmp_path / "cases.toml").write_text('[[case]]\nid = "xml-furnace"\nestimator = "transport"\n'
                                         'scene = "f.xml"\nmethod = "path_nee"\nspp = 64\n')
    assert main(["run", str(tmp_path / "cases.toml"), "--json", str(tmp_path / "r.json")]) == 0
    case = json.loads((tmp_path / "r.json").read_text())["cases"][0]
    assert case["verdict"] == "pass"


# ---- Mitsuba's conventions, read from files we write by hand

SENSOR = ('<sensor type="perspective"><float name="fov" value="40"/><transform name="to_world">'
          '<lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform><film type="hdrfilm">'
          '<integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>')
LIGHT = ('<shape type="sphere"><float name="radius" value="10"/><boolean name="flip_normals" value="true"/>'
         '<emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>')


def _xml(path: Path, body: str, sensor: str = SENSOR, light: str = LIGHT) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ['<scene version="3.0.0">', sensor, light, *body.strip().splitlines(), "</scene>"]
    path.write_text("\n".join(lines) + "\n")
    return path


def _line(path: Path, marker: str) -> int:
    return next(i for i, t in enumerate(path.read_text().splitlines(), 1) if marker in t)


def test_defaults_substitution_and_overrides(tmp_path):
    xml = _xml(tmp_path / "s.xml", '<default name="r" value="0.5"/>\n<default name="rr" value="0.9"/>\n'
               '<shape type="sphere"><float name="radius" value="$rr"/><bsdf type="diffuse">'
               '<float name="reflectance" value="$r"/></bsdf></shape>')
    shape = import_xml(xml).data["shape"][1]
    assert shape["radius"] == 0.9 and shape["bsdf"]["reflectance"] == 0.5   # the longer name first
    shape = import_xml(xml, {"r": "0.25"}).data["shape"][1]
    assert shape["bsdf"]["reflectance"] == 0.25 and shape["radius"] == 0.9  # -D beats <default>


BSDFS = [
    ('<bsdf type="dielectric"/>', {"type": "dielectric", "ior": 1.5046, "ext_ior": 1.000277}),   # Mitsuba's defaults
    ('<bsdf type="dielectric"><string name="int_ior" value="Water"/><float name="ext_ior" value="1.1"/></bsdf>',
     {"type": "dielectric", "ior": 1.333, "ext_ior": 1.1}),
    ('<bsdf type="conductor"><rgb name="specular_reflectance" value="0.9, 0.8, 0.7"/></bsdf>',
     {"type": "mirror", "reflectance": [0.9, 0.8, 0.7]}),
    ('<bsdf type="twosided"><bsdf type="diffuse"><float name="reflectance" value="0.3"/></bsdf></bsdf>',
     {"type": "diffuse", "reflectance": 0.3, "two_sided": True}),
    ('<bsdf type="roughconductor"><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/>'
     '<rgb name="k" value="3, 2, 1"/></bsdf>',
     {"type": "roughconductor", "distribution": "ggx", "alpha": 0.2, "k": [3.0, 2.0, 1.0], "eta": 0.0}),
    ('<bsdf type="roughdielectric"><float name="alpha_u" value="0.2"/><float name="alpha_v" value="0.2"/></bsdf>',
     {"type": "roughdielectric", "alpha": 0.2, "int_ior": 1.5046, "ext_ior": 1.000277}),
    ('<bsdf type="diffuse"><spectrum name="reflectance" value="0.25"/></bsdf>', {"type": "diffuse", "reflectance": 0.25}),
]


@pytest.mark.parametrize("bsdf, ours", BSDFS)
def test_bsdfs_take_mitsubas_names_and_defaults(tmp_path, bsdf, ours):
    xml = _xml(tmp_path / "s.xml", f'<shape type="sphere"><float name="radius" value="0.5"/>{bsdf}</shape>')
    assert import_xml(xml).data["shape"][1]["bsdf"] == ours
    load_scene(xml)                                   # and it is a valid scene


def test_includes_resolve_against_the_including_file(tmp_path):
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "red.xml").write_text('<bsdf version="3.0.0" type="diffuse" id="red">'
                                                '<rgb name="reflectance" value="0.7, 0.1, 0.1"/></bsdf>\n')
    (tmp_path / "parts" / "floor.xml").write_text('<scene version="3.0.0">\n<include filename="red.xml"/>\n'
                                                  '<shape type="rectangle"><ref id="red"/></shape>\n</scene>\n')
    xml = _xml(tmp_path / "s.xml", '<include filename="parts/floor.xml"/>')
    floor = import_xml(xml).data["shape"][1]
    assert floor == {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": [0.7, 0.1, 0.1]}}


def test_a_camera_matrix_is_the_lookat_it_came_from(tmp_path):
    from harness.transport.mitsuba_tree import _look_at
    o, t, u = np.array([1.0, 2, 3]), np.array([0.2, -0.1, 0.4]), np.array([0.1, 1, 0.2])
    M = _look_at(o, t, u)
    cams = []
    for i, step in enumerate((f'<lookat origin="{", ".join(map(str, o))}" target="{", ".join(map(str, t))}" '
                              f'up="{", ".join(map(str, u))}"/>',
                              f'<matrix value="{" ".join(repr(float(x)) for x in M.ravel())}"/>')):
        sensor = SENSOR.replace(SENSOR[SENSOR.index("<lookat"):SENSOR.index("</transform>")], step)
        cams.append(load_scene(_xml(tmp_path / f"c{i}.xml", "", sensor=sensor)).camera)
    x, y = np.meshgrid(np.arange(8) + 0.5, np.arange(8) + 0.5)
    a, b = (c.rays(x.ravel(), y.ravel())[1] for c in cams)
    assert np.abs(a - b).max() < 1e-12


def test_transforms_compose_as_mitsubas_parser_composes_them(tmp_path):
    mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    mi.set_variant("scalar_rgb")
    steps = ('<scale x="0.5" y="2" z="1.5"/><rotate x="2" y="1" angle="33"/><translate value="1 -2 0.5"/>'
             '<matrix value="1 0.2 0 0 0 1 0 0 0 0.3 1 0 0 0 0 1"/><rotate value="0, 0, 1" angle="-80"/>')
    xml = _xml(tmp_path / "t.xml", f'<shape type="cube"><transform name="to_world">{steps}</transform></shape>')
    ours = np.array(import_xml(xml).data["shape"][1]["to_world"])
    state = mi.parser.parse_file(mi.parser.ParserConfig("scalar_rgb"), str(xml))
    theirs = [np.array(n.props["to_world"].matrix) for n in state.nodes if n.props.plugin_name() == "cube"][0]
    assert np.abs(ours - theirs).max() < 1e-12
    unit = steps.replace('x="2" y="1"', 'x="0.894427191" y="0.4472135955"')   # Mitsuba does not normalise
    xml = _xml(tmp_path / "n.xml", f'<shape type="cube"><transform name="to_world">{unit}</transform></shape>')
    assert not np.allclose(ours, import_xml(xml).data["shape"][1]["to_world"], atol=1e-6)


@pytest.mark.parametrize("size", [(64, 32), (32, 64)])
@pytest.mark.parametrize("axis", ["x", "y", "diagonal", "smaller", "larger", "focal"])
def test_every_fov_axis_gives_mitsubas_field_of_view(tmp_path, size, axis):
    mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    mi.set_variant("scalar_rgb")
    w, h = size
    fov = '<string name="focal_length" value="35mm"/>' if axis == "focal" else \
        f'<float name="fov" value="50"/><string name="fov_axis" value="{axis}"/>'
    sensor = (f'<sensor type="perspective">{fov}<film type="hdrfilm"><integer name="width" value="{w}"/>'
              f'<integer name="height" value="{h}"/></film></sensor>')
    xml = _xml(tmp_path / "f.xml", "", sensor=sensor)
    cam = load_scene(xml).camera
    x_fov = float(mi.traverse(mi.load_file(str(xml)).sensors()[0])["x_fov"])
    assert 2 * np.degrees(np.arctan(cam.half_extent()[0])) == pytest.approx(x_fov, rel=1e-6)


def test_mitsubas_cornell_box_imports_to_ours(tmp_path, capsys):
    mi = pytest.importorskip("mitsuba", reason=MITSUBA_OPTIONAL)
    mi.set_variant("scalar_rgb")
    xml = tmp_path / "cornell_box.xml"
    xml.write_text(mi.parser.write_string(mi.parser.parse_dict(mi.parser.ParserConfig("scalar_rgb"),
                                                                mi.cornell_box())))
    theirs, ours = load_scene(xml), resolve_scene("cornell-box")
    assert len(theirs.shapes) == len(ours.shapes) and not theirs.point_lights
    for a, b in zip(theirs.shapes, ours.shapes):
        assert (a.type, a.bsdf, a.radiance, a.flip_normals) == (b.type, b.bsdf, b.radiance, b.flip_normals)
        assert np.abs(a.matrix - b.matrix).max() < 1e-6          # float32 Transform4f against its transcription
    ca, cb = theirs.camera, ours.camera
    assert (ca.fov, ca.width, ca.height) == (cb.fov, cb.width, cb.height)
    assert np.abs(np.subtract(ca.frame(), cb.frame())).max() < 1e-6 and np.allclose(ca.origin, cb.origin)
    err = capsys.readouterr().err              # the render settings it does not carry, said once
    assert "max_depth 8: pass --max-depth 8" in err and "rfilter 'gaussian'" in err


# ---- refusals: one line naming the element, its line and what we would need

REFUSED = [
    ('<shape type="rectangle"><bsdf type="plastic"/></shape>', "plastic", 'bsdf type="plastic"', "not simulated"),
    ('<shape type="cylinder"/>', "cylinder", 'shape type="cylinder"', "we read rectangle"),
    ('<shape type="serialized"><string name="filename" value="a.serialized"/></shape>', "serialized",
     'shape type="serialized"', "convert it to PLY"),
    ('<emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>', "envmap", "emitter",
     "enclosing emitting sphere"),
    ('<shape type="rectangle"><bsdf type="diffuse"><texture type="checkerboard" name="reflectance"/></bsdf>'
     '</shape>', "checkerboard", "texture", "give a constant"),
    ('<shape type="rectangle"><bsdf type="twosided"><bsdf type="conductor"/></bsdf></shape>', "twosided",
     'bsdf type="twosided"', "two-sided mirror"),
    ('<shape type="rectangle"><bsdf type="roughconductor"><float name="alpha_u" value="0.1"/>'
     '<float name="alpha_v" value="0.3"/></bsdf></shape>', "alpha_u", "roughconductor", "anisotropic"),
    ('<shape type="rectangle"><bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>',
     "Au", 'bsdf type="conductor"', "Fresnel conductor"),
    ('<shape type="ply"><string name="filename" value="nope.ply"/></shape>', "nope", 'shape type="ply"',
     "not found"),
    ('<shape type="rectangle"><bsdf type="null"/><medium type="heterogeneous" name="interior"/></shape>',
     "heterogeneous", 'medium type="heterogeneous"', "homogeneous"),
    ('<shape type="sphere"><float name="radius" value="$r"/></shape>', "$r", '<float name="radius">',
     "undefined parameter $r"),
    ('<shape type="rectangle"><ref id="nope"/></shape>', "nope", "ref", "no object has id 'nope'"),
    ('<bsdf type="diffuse" id="a"/>\n<bsdf type="diffuse" id="a"/>', 'id="a"/>', 'bsdf type="diffuse" id="a"',
     "duplicate id"),
    ('<shape type="rectangle"><float name="foo" value="1"/></shape>', "foo", 'float name="foo"',
     "is not simulated"),
    ('<foo/>', "<foo/>", "<foo>", "not read"),
    ('<sensor type="perspective"/>', '<sensor type="perspective"/>', "sensor", "a second sensor"),
    ('<shape type="rectangle"><bsdf type="diffuse"><rgb name="reflectance" value="1.2, 0.5, 0.5"/></bsdf>'
     '</shape>', "1.2", "shape #2 (rectangle, line", "must be in [0, 1]"),
    ('<shape type="rectangle"><bsdf type="diffuse"><spectrum name="reflectance" value="400:0.1, 700:0.5"/>'
     '</bsdf></shape>', "400:", "spectrum", "give <rgb>"),
    ('<shape type="rectangle"><bsdf type="conductor"><rgb name="k" value="2"/></bsdf></shape>', "conductor",
     'bsdf type="conductor"', "Fresnel conductor"),
    ('<shape type="sphere"><bsdf type="null"/><medium type="homogeneous"/></shape>', "homogeneous", "medium",
     'name it "interior" or "exterior"'),
    ('<shape type="rectangle"><emitter type="area"><spectrum name="radiance" type="d65"/></emitter></shape>', "d65",
     "spectrum", "a spectrum plugin (d65)"),
]


@pytest.mark.parametrize("body, marker, element, problem", REFUSED, ids=[r[2].split()[0] + "-" + r[1] for r in REFUSED])
def test_outside_the_subset_is_refused_naming_the_element_and_line(tmp_path, body, marker, element, problem):
    xml = _xml(tmp_path / "s.xml", body)
    with pytest.raises(CaseError) as e:
        load_scene(xml)
    msg = str(e.value)
    line = max(_line(xml, marker), 1)
    assert f"line {line}" in msg and element in msg and problem in msg and "\n" not in msg, msg


SENSORS_REFUSED = [
    ('<sensor type="thinlens"/>', "sensor 'thinlens' is not simulated"),
    (SENSOR.replace("</film>", '<integer name="crop_width" value="4"/></film>'), "crop window"),
    (SENSOR.replace('<lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/>',
                    '<scale value="2"/><translate z="4"/>'), "its to_world scales"),
    (SENSOR.replace('<lookat', '<scale x="-1"/><lookat'), "mirrors the image"),
]


@pytest.mark.parametrize("sensor, problem", SENSORS_REFUSED)
def test_sensors_outside_the_subset_are_refused(tmp_path, sensor, problem):
    xml = _xml(tmp_path / "s.xml", "", sensor=sensor)
    with pytest.raises(CaseError, match="line 2") as e:
        load_scene(xml)
    assert problem in str(e.value)


def test_media_where_our_model_would_put_others_are_refused(tmp_path):
    """A fog-filled scene whose floor names no exterior medium: Mitsuba traces the floor's
    reflections through nothing, our model through the fog; refused. With it, accepted."""
    fog = '<medium type="homogeneous" id="fog"><float name="sigma_t" value="0.1"/></medium>'
    sensor = SENSOR.replace("</sensor>", '<ref id="fog"/></sensor>')
    light = LIGHT.replace("</shape>", '<ref name="exterior" id="fog"/></shape>')
    xml = _xml(tmp_path / "s.xml", fog + '\n<shape type="rectangle"/>', sensor=sensor, light=light)
    with pytest.raises(CaseError, match=f"line {_line(xml, 'rectangle')}.*exterior medium is none"):
        load_scene(xml)
    xml = _xml(tmp_path / "t.xml", fog + '\n<shape type="rectangle"><ref name="exterior" id="fog"/></shape>',
               sensor=sensor, light=light)
    assert load_scene(xml).medium is not None


def test_bad_files_exit_2_with_one_line(tmp_path, capsys):
    cases = {
        "malformed": ('<scene version="3.0.0">\n<shape type="rectangle">\n</scene>\n', "line 3", "not well-formed"),
        "no-version": ('<scene>\n</scene>\n', "line 1", "no version attribute"),
        "doctype": ('<!DOCTYPE scene [<!ENTITY a "b">]>\n<scene version="3.0.0"/>\n', "line 1", "DOCTYPE"),
        "missing-include": (f'<scene version="3.0.0">\n{SENSOR}\n<include filename="gone.xml"/>\n</scene>\n',
                            "line 3", "included file 'gone.xml' not found"),
        "plugin": (f'<scene version="3.0.0">\n{SENSOR}\n{LIGHT}\n<shape type="rectangle">'
                   '<bsdf type="principled"/></shape>\n</scene>\n', "line 4", "BSDF 'principled' is not simulated"),
    }
    for name, (text, line, problem) in cases.items():
        (tmp_path / f"{name}.xml").write_text(text)
        assert main(["render", str(tmp_path / f"{name}.xml"), "--spp", "1"]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and line in err[0] and problem in err[0], (name, err)


def test_a_cycle_of_includes_is_refused(tmp_path, capsys):
    (tmp_path / "a.xml").write_text(f'<scene version="3.0.0">\n{SENSOR}\n<include filename="b.xml"/>\n</scene>\n')
    (tmp_path / "b.xml").write_text('<scene version="3.0.0">\n<include filename="a.xml"/>\n</scene>\n')
    assert main(["import-mitsuba", str(tmp_path / "a.xml"), "-o", str(tmp_path / "a.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "b.xml, line 2" in err[0] and "a cycle of includes: a.xml -> b.xml -> a.xml" in err[0]
    assert not (tmp_path / "a.toml").exists()


def test_an_unused_define_is_refused(tmp_path, capsys):
    xml = _xml(tmp_path / "s.xml", "")
    assert main(["import-mitsuba", str(xml), "-o", str(tmp_path / "s.toml"), "-D", "sp=4"]) == 2
    assert "-D sp=4: is not used" in capsys.readouterr().err
    assert main(["import-mitsuba", str(xml), "-o", str(tmp_path / "s.toml"), "-D", "=4"]) == 2
    assert main(["import-mitsuba", str(xml), "-o", str(tmp_path / "s.toml")]) == 0
