"""Reading meshes (harness/transport/mesh_files.py): PLY in its three encodings and OBJ, polygons
fanned as Mitsuba does in the file's order, winding kept, ignored attributes reported, and every
kind of bad file refused with one line naming the file."""
from __future__ import annotations

import hashlib
import logging
import struct
from pathlib import Path

import numpy as np
import pytest

from harness.core.errors import CaseError
from harness.transport.mesh_files import load_mesh

WHERE = "scene.toml: shape #3 (mesh)"
PLY_TYPES = {"double": "d", "float": "f", "uchar": "B", "int": "i"}

# a square, a point above it and one off to the side: room for a triangle, a quad and a pentagon
VERTICES = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0], [2, 0.25, 1]], float)
POLYGONS = [(0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 4, 3), (1, 5, 2)]
FANNED = [(0, 1, 2), (0, 1, 2), (0, 2, 3), (0, 1, 2), (0, 2, 4), (0, 4, 3), (1, 5, 2)]
QUADS = [(0, 1, 2, 3), (1, 5, 2, 0), (3, 2, 4, 0)]
QUADS_FANNED = [[0, 1, 2], [0, 2, 3], [1, 5, 2], [1, 2, 0], [3, 2, 4], [3, 4, 0]]


def write_ply(path: Path, vertices, faces, encoding: str = "ascii", vertex_extra=(), face_extra=(),
              coordinate: str = "double") -> Path:
    """A PLY written by hand; extras are (name, PLY type, values) per vertex or per face."""
    header = ["ply", f"format {encoding} 1.0", f"element vertex {len(vertices)}"]
    header += [f"property {coordinate} {a}" for a in "xyz"] + [f"property {t} {n}" for n, t, _ in vertex_extra]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    header += [f"property {t} {n}" for n, t, _ in face_extra] + ["end_header"]
    head = ("\n".join(header) + "\n").encode()
    vrows = [list(v) + [vals[i] for _, _, vals in vertex_extra] for i, v in enumerate(vertices)]
    frows = [[len(f)] + list(f) + [vals[i] for _, _, vals in face_extra] for i, f in enumerate(faces)]
    if encoding == "ascii":
        body = "".join(" ".join(number(x) for x in row) + "\n" for row in vrows + frows).encode()
    else:
        e = "<" if encoding == "binary_little_endian" else ">"
        vfmt = e + PLY_TYPES[coordinate] * 3 + "".join(PLY_TYPES[t] for _, t, _ in vertex_extra)
        body = b"".join(struct.pack(vfmt, *row) for row in vrows)
        for f, row in zip(faces, frows):
            ffmt = e + "B" + "i" * len(f) + "".join(PLY_TYPES[t] for _, t, _ in face_extra)
            body += struct.pack(ffmt, *row)
    path.write_bytes(head + body)
    return path


def number(x) -> str:
    return repr(float(x)) if isinstance(x, (float, np.floating)) else str(int(x))


def write_obj(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def obj_vertices(vertices=VERTICES) -> str:
    return "".join(f"v {number(x)} {number(y)} {number(z)}\n" for x, y, z in vertices)


def refused(path: Path) -> str:
    """The one line a bad file gets, checked to name the shape and the file."""
    with pytest.raises(CaseError) as e:
        load_mesh(path, WHERE)
    message = str(e.value)
    assert message.startswith(WHERE + ": ") and str(path) in message and "\n" not in message
    assert e.value.fix and e.value.exit_code == 2
    return message


# ------------------------------------------------------------------ reading

@pytest.mark.parametrize("encoding", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_in_every_encoding(tmp_path, encoding):
    """Quads, face by face: trimesh alone gives every quad's first triangle, then every second
    one, as (v2, v3, v0)."""
    path = write_ply(tmp_path / "m.ply", VERTICES, QUADS, encoding)
    mesh = load_mesh(path, WHERE)
    assert mesh.vertices.dtype == np.float64 and np.array_equal(mesh.vertices, VERTICES)
    assert mesh.faces.dtype == np.int64 and mesh.faces.tolist() == QUADS_FANNED
    assert mesh.dropped == 0 and mesh.ignored == () and mesh.path == path
    assert mesh.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    triangles = load_mesh(write_ply(tmp_path / "t.ply", VERTICES, FANNED, encoding), WHERE)
    assert triangles.faces.tolist() == [list(f) for f in FANNED]


def test_ascii_ply_of_mixed_polygons(tmp_path):
    """trimesh alone gives all the triangles, then all the quads' halves, then the other polygons."""
    mesh = load_mesh(write_ply(tmp_path / "m.ply", VERTICES, POLYGONS), WHERE)
    assert mesh.faces.tolist() == [list(f) for f in FANNED]


def test_binary_ply_of_mixed_polygons_is_refused(tmp_path):
    """trimesh reads binary lists as all the size of the first one: it cannot read these."""
    message = refused(write_ply(tmp_path / "m.ply", VERTICES, POLYGONS, "binary_little_endian"))
    assert "faces of different sizes" in message and "ASCII PLY or OBJ" in message


@pytest.mark.parametrize("encoding", ["ascii", "binary_big_endian"])
def test_ply_of_float_coordinates(tmp_path, encoding):
    path = write_ply(tmp_path / "m.ply", VERTICES + 0.1, POLYGONS[:1], encoding, coordinate="float")
    mesh = load_mesh(path, WHERE)
    assert np.array_equal(mesh.vertices, (VERTICES + 0.1).astype(np.float32).astype(np.float64))


def test_obj_polygons_are_fanned_in_file_order(tmp_path):
    text = obj_vertices() + "".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in POLYGONS)
    mesh = load_mesh(write_obj(tmp_path / "m.obj", text), WHERE)
    assert np.array_equal(mesh.vertices, VERTICES)
    assert mesh.faces.tolist() == [list(f) for f in FANNED]


def test_obj_of_quads_and_of_pentagons(tmp_path):
    quads = obj_vertices() + "f 1 2 3 4\nf 2 6 3 1\n"
    mesh = load_mesh(write_obj(tmp_path / "q.obj", quads), WHERE)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 5, 2], [1, 2, 0]]
    pentagons = obj_vertices() + "f 1 2 3 5 4\nf 6 3 5 4 1\n"
    mesh = load_mesh(write_obj(tmp_path / "p.obj", pentagons), WHERE)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 4], [0, 4, 3], [5, 2, 4], [5, 4, 3], [5, 3, 0]]


def test_obj_objects_groups_and_materials_are_one_mesh_in_order(tmp_path):
    """trimesh alone splits at `usemtl`, reverses the chunks and copies the vertices into each."""
    text = ("mtllib missing.mtl\n" + obj_vertices() + "o first\nf 1 2 3\ng part\nusemtl red\nf 2 6 3 1\n"
            "o second\nusemtl blue\ns 1\nf 3 4 5\nusemtl red\nf 1 3 4\n")
    mesh = load_mesh(write_obj(tmp_path / "g.obj", text), WHERE)
    assert len(mesh.vertices) == 6
    assert mesh.faces.tolist() == [[0, 1, 2], [1, 5, 2], [1, 2, 0], [2, 3, 4], [0, 2, 3]]
    assert mesh.ignored == ("materials",)


def test_obj_refs_with_slashes_tabs_crlf_and_relative_indices(tmp_path):
    text = ("v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nvt 0 0\r\nvn 0 0 1\r\n"
            "f 1/1/1\t2/1/1   3/1/1 # a comment\r\n"
            "f  -3//1 -2//1 -1//1\r\n"            # relative: the three vertices above this line
            "v 0 0 1\r\nf -4 -3 -1\r\n")            # and here the fourth, just above
    mesh = load_mesh(write_obj(tmp_path / "s.obj", text), WHERE)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 1, 2], [0, 1, 3]]
    assert mesh.ignored == ("vertex normals", "UVs")


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_winding_is_kept(tmp_path, kind):
    """The front is where cross(v1 - v0, v2 - v0) points: +z for the first triangle, -z for the second."""
    v = VERTICES[:3]
    faces = [(0, 1, 2), (0, 2, 1)]
    if kind == "ply":
        path = write_ply(tmp_path / "w.ply", v, faces)
    else:
        path = write_obj(tmp_path / "w.obj", obj_vertices(v) + "f 1 2 3\nf 1 3 2\n")
    mesh = load_mesh(path, WHERE)
    p = mesh.vertices[mesh.faces]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert normals.tolist() == [[0, 0, 1], [0, 0, -1]]


def test_ply_attributes_read_and_ignored(tmp_path):
    V = len(VERTICES)
    extra = [("nx", "float", [0.0] * V), ("ny", "float", [0.0] * V), ("nz", "float", [1.0] * V),
             ("u", "float", [0.5] * V), ("v", "float", [0.5] * V),
             ("red", "uchar", [255] * V), ("green", "uchar", [0] * V), ("blue", "uchar", [0] * V)]
    for encoding in ("ascii", "binary_little_endian"):
        mesh = load_mesh(write_ply(tmp_path / f"a_{encoding}.ply", VERTICES, QUADS[:1], encoding, extra), WHERE)
        assert mesh.ignored == ("vertex normals", "UVs", "vertex colours")
        assert np.array_equal(mesh.vertices, VERTICES)          # trimesh's UV path drops unused vertices
        assert mesh.faces.tolist() == QUADS_FANNED[:2]
    faces_coloured = write_ply(tmp_path / "fc.ply", VERTICES, POLYGONS[:1],
                               face_extra=[("red", "uchar", [1]), ("green", "uchar", [2]), ("blue", "uchar", [3])])
    assert load_mesh(faces_coloured, WHERE).ignored == ("face colours",)


def test_obj_attributes_read_and_ignored(tmp_path):
    text = ("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\n"
            "f 1/1/1 2/2/1 3/3/1\n")
    mesh = load_mesh(write_obj(tmp_path / "a.obj", text), WHERE)
    assert mesh.ignored == ("vertex normals", "UVs", "vertex colours")
    assert mesh.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


def test_hash_is_of_the_bytes(tmp_path):
    a = write_ply(tmp_path / "a.ply", VERTICES, POLYGONS)
    b = write_ply(tmp_path / "b.ply", VERTICES, QUADS, "binary_little_endian")
    ha, hb = load_mesh(a, WHERE).sha256, load_mesh(b, WHERE).sha256
    assert ha == hashlib.sha256(a.read_bytes()).hexdigest() and ha != hb


def test_degenerate_triangles_are_dropped_and_counted(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [1e-300, 0, 0]], float)
    faces = [(0, 1, 2), (0, 1, 3), (0, 0, 2), (2, 1, 0), (1, 2, 2), (0, 4, 2)]
    mesh = load_mesh(write_ply(tmp_path / "d.ply", v, faces), WHERE)
    # (0, 1, 3) is collinear, (0, 0, 2) and (1, 2, 2) repeat an index; (0, 4, 2) is tiny, not zero
    assert mesh.faces.tolist() == [[0, 1, 2], [2, 1, 0], [0, 4, 2]] and mesh.dropped == 3


def test_quiet(tmp_path, caplog, capsys):
    """trimesh logs at load (e.g. "triangulating faces" for quads); none of it reaches the user."""
    caplog.set_level(logging.DEBUG)
    load_mesh(write_ply(tmp_path / "q.ply", VERTICES, [(0, 1, 2, 3)] * 3), WHERE)
    load_mesh(write_obj(tmp_path / "q.obj", obj_vertices() + "f 1 2 3 4\nf 1 2 3\n"), WHERE)
    assert [r for r in caplog.records if r.name.startswith("trimesh")] == []
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


# ------------------------------------------------------------------ refusals

def test_missing_file(tmp_path):
    assert "no such file" in refused(tmp_path / "nope.ply")


def test_unreadable_file(tmp_path):
    folder = tmp_path / "folder.obj"
    folder.mkdir()
    assert "unreadable" in refused(folder)


@pytest.mark.parametrize("name", ["m.stl", "m.off", "m"])
def test_unsupported_format(tmp_path, name):
    path = tmp_path / name
    path.write_text("solid x\nendsolid x\n")
    message = refused(path)
    assert "unsupported mesh format" in message and ".ply or .obj" in message


def test_not_a_mesh(tmp_path):
    garbage = tmp_path / "g.ply"
    garbage.write_bytes(b"\x00\x01 this is not a ply")
    assert "not a readable PLY mesh" in refused(garbage)
    truncated = write_ply(tmp_path / "t.ply", VERTICES, QUADS, "binary_little_endian")
    truncated.write_bytes(truncated.read_bytes()[:-7])
    assert "truncated" in refused(truncated)
    text = tmp_path / "t.obj"
    text.write_text("this is a text file\nwith no vertices\n")
    assert "no vertex lines" in refused(text)


def test_point_clouds_and_no_faces(tmp_path):
    cloud = tmp_path / "c.ply"
    cloud.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    assert "point cloud" in refused(cloud)
    assert "no faces" in refused(write_ply(tmp_path / "e.ply", VERTICES, []))
    assert "no faces" in refused(write_obj(tmp_path / "c.obj", obj_vertices()))


@pytest.mark.parametrize("kind, faces, shown", [
    ("ply", [(0, 1, 2), (0, 1, 6)], "face #2 refers to vertex 6, but the file has 6 vertices (indices 0..5)"),
    ("ply", [(0, -1, 2)], "face #1 refers to vertex -1"),
    ("obj", "f 1 2 3\nf 1 2 3 7\n", "face #2 refers to vertex 7, but the file has 6 vertices (indices 1..6)"),
    ("obj", "f 0 1 2\n", "face #1 refers to vertex 0, but the file has 6 vertices (indices 1..6)"),
    ("obj", "f -1 -2 -7\n", "face #1 refers to a relative index before the first vertex"),
])
def test_index_out_of_range(tmp_path, kind, faces, shown):
    if kind == "ply":
        path = write_ply(tmp_path / "r.ply", VERTICES, faces)
    else:
        path = write_obj(tmp_path / "r.obj", obj_vertices() + faces)
    assert shown in refused(path)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_non_finite_coordinates(tmp_path, kind, bad):
    v = VERTICES.copy()
    v[4, 1] = bad
    if kind == "ply":
        path = write_ply(tmp_path / "n.ply", v, QUADS, "binary_big_endian")
    else:
        path = write_obj(tmp_path / "n.obj", obj_vertices(v) + "f 1 2 3\n")
    message = refused(path)
    assert f"vertex {4 if kind == 'ply' else 5} has a non-finite coordinate" in message


def test_faces_of_fewer_than_three_vertices(tmp_path):
    assert "face #2 has 2 vertices" in refused(write_ply(tmp_path / "s.ply", VERTICES, [(0, 1, 2), (0, 1)]))
    assert "face #1 has 2 vertices" in refused(write_obj(tmp_path / "s.obj", obj_vertices() + "f 1 2\n"))


def test_obj_refs_that_are_not_integers(tmp_path):
    assert "not an integer" in refused(write_obj(tmp_path / "i.obj", obj_vertices() + "f 1 2 x3\n"))


def test_every_triangle_degenerate(tmp_path):
    message = refused(write_ply(tmp_path / "z.ply", VERTICES, [(0, 1, 1), (0, 0, 0), (0, 1, 0)]))
    assert "no faces left: all 3 triangles are degenerate" in message
