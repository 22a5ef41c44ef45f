"""Triangle meshes from PLY and OBJ files, read with trimesh, in Mitsuba 3's conventions: a
triangle's front is where cross(v1 - v0, v2 - v0) points, a polygon (v0, ..., vn) becomes the fan
(v0, vi, vi+1) in the file's vertex order, and face k of the file gives the k-th run of triangles.

trimesh reads the files, but its own triangulation is not used, because it does not keep that
order (trimesh 5.2): a file of only quads comes back as every quad's first triangle, then every
second one, each second triangle as (v2, v3, v0); a PLY of mixed polygons as all its triangles,
then all its quads, then the rest; an OBJ with `usemtl` chunks in reverse, each chunk with its own
copy of the vertices; and a PLY with UVs loses its unreferenced vertices. So PLY polygons come
from trimesh's raw elements (metadata["_ply_raw"]), and OBJ polygons from the file's face lines
(the vertex refs before any '/', relative ones resolved against the vertex lines above), fanned
here; trimesh reads an OBJ's vertex lines alone (one mesh, every vertex in file order). Index
ranges, finite coordinates and degenerate triangles are checked here: trimesh checks none of them.
trimesh cannot read a binary PLY whose faces differ in size (it takes every list to be as long as
the first): such a file is refused, with the advice to re-export it.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.core.errors import CaseError

FORMATS = (".ply", ".obj")
PLY_ELEMENT = re.compile(r"^element[ \t]+(\S+)[ \t]+(\d+)", re.MULTILINE)
PLY_INDEX_NAMES = ("vertex_indices", "vertex_index")
PLY_NORMALS = {"nx", "ny", "nz", "normal_x", "normal_y", "normal_z"}
PLY_UVS = {"u", "v", "s", "t", "texture_u", "texture_v", "texture_s", "texture_t"}
PLY_COLOURS = {"red", "green", "blue", "alpha", "r", "g", "b", "a",
               "diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha"}
OBJ_VERTICES = re.compile(r"^[ \t]*v[ \t][^\n]*", re.MULTILINE)      # vertex lines, for trimesh
OBJ_FACES = re.compile(r"^[ \t]*f[ \t]+([^\n#]*)", re.MULTILINE)
OBJ_REF_TAIL = re.compile(r"/\S*")                                    # the /vt/vn of a face ref
OBJ_SPACE = re.compile(r"[ \t\r\f\v]+")
OBJ_LINE_ENDS = re.compile(r" ?\n ?")
OBJ_ATTRIBUTES = (("vn", "vertex normals"), ("vt", "UVs"))


@dataclass(frozen=True, eq=False)          # eq=False: hashed by identity (arrays inside)
class MeshData:
    path: Path
    sha256: str                  # of the file's bytes (keys caches)
    vertices: np.ndarray         # (V, 3) float64, in the file's (object) space
    faces: np.ndarray            # (F, 3) int64: triangles after fanning polygons, degenerate ones dropped
    dropped: int                 # degenerate triangles dropped (zero area, or repeated index)
    ignored: tuple[str, ...]     # attributes the file has that we read and ignore: "vertex normals", "UVs", "vertex colours"


def load_mesh(path: Path, where: str) -> MeshData:
    """The mesh in `path` (.ply or .obj); CaseError naming `where` and the file if it is unusable."""
    path = Path(path)

    def fail(problem: str, fix: str) -> CaseError:
        return CaseError(where, f"{path}: {problem}", fix)

    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise fail(f"unsupported mesh format {path.suffix or '(no extension)'!r}",
                   "give a .ply or .obj file (convert others, e.g. with trimesh or Blender)")
    if not path.exists():
        raise fail("no such file", "check `file` (a relative path is relative to the scene file)")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise fail(f"unreadable ({e.strerror or type(e).__name__})", "check that it is a readable file") from None
    if suffix == ".ply":
        vertices, starts, refs, ignored = _read_ply(data, fail)
        base = 0
    else:
        vertices, starts, refs, ignored = _read_obj(data, fail)
        base = 1
    _check(vertices, starts, refs, base, fail)
    faces = _fan(starts, refs - base, fail)
    faces, dropped = _drop_degenerate(vertices, faces)
    if not len(faces):
        raise fail(f"no faces left: all {dropped} triangles are degenerate (zero area or a repeated vertex)",
                   "export the mesh again, or check its units and vertex order")
    return MeshData(path=path, sha256=hashlib.sha256(data).hexdigest(), vertices=vertices,
                    faces=faces, dropped=dropped, ignored=ignored)


@contextlib.contextmanager
def _quiet():
    """trimesh logs (e.g. "triangulating faces") and warns at load: none of it is for our user."""
    names = ["trimesh"] + [n for n in logging.root.manager.loggerDict if n.startswith("trimesh.")]
    loggers = [logging.getLogger(n) for n in names]
    before = [lg.disabled for lg in loggers]
    for lg in loggers:
        lg.disabled = True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, was in zip(loggers, before):
            lg.disabled = was


def _trimesh_load(data: bytes, file_type: str, fail):
    import trimesh          # only when a mesh is read: it is a heavy import
    try:
        with _quiet():
            return trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh",
                                process=False, maintain_order=True)
    except Exception as e:              # trimesh raises anything from ValueError to IndexError
        raise fail(f"not a readable {file_type.upper()} mesh (trimesh: {e})",
                   f"check that it is a {file_type.upper()} file, not truncated or of another format") from None


# ------------------------------------------------------------------ PLY

def _read_ply(data: bytes, fail):
    header = data[:data.find(b"end_header")].decode("ascii", "replace") if b"end_header" in data else ""
    counts = {name: int(n) for name, n in PLY_ELEMENT.findall(header)}
    if counts.get("vertex") and not counts.get("face"):
        raise fail("no faces (a point cloud?)", "give a mesh with a face element")
    try:
        mesh = _trimesh_load(data, "ply", fail)
    except CaseError as e:
        if "binary" in header and "unexpected length" in e.problem:
            raise fail("its data is not the length its header says: truncated, or a binary PLY with "
                       "faces of different sizes (which trimesh cannot read)",
                       "export it again (triangulated, or as ASCII PLY or OBJ, if it mixes polygon sizes)") from None
        raise
    raw = getattr(mesh, "metadata", {}).get("_ply_raw")
    if raw is None or "vertex" not in raw:
        raise fail("not a mesh: no vertex and face elements", "give a PLY mesh (elements vertex and face)")
    vertex = _columns(raw["vertex"]["data"])
    if not all(k in vertex for k in "xyz"):
        raise fail("the vertex element has no x, y, z properties", "give a PLY mesh with vertex positions x, y, z")
    vertices = np.column_stack([np.asarray(vertex[k], dtype=np.float64).reshape(-1) for k in "xyz"])
    face = raw.get("face")
    if face is None or not face["length"]:
        raise fail("no faces (a point cloud?)", "give a mesh with a face element")
    face_columns = _columns(face["data"])
    name = next((k for k in PLY_INDEX_NAMES if k in face_columns), None)
    if name is None:
        raise fail("the face element has no vertex_indices list", "give faces as `property list uchar int vertex_indices`")
    lists = face_columns[name]
    if lists.dtype.names:                           # binary, every face the same size: (count, indices)
        lists = lists[lists.dtype.names[-1]]
    if lists.dtype != object:                       # every face the same size: (F, k)
        lists = np.asarray(lists, dtype=np.int64)
        k = lists.shape[1] if lists.ndim == 2 else 1
        starts = np.arange(len(lists) + 1, dtype=np.int64) * k
        refs = lists.reshape(-1)
    else:
        parts = [np.asarray(f, dtype=np.int64).reshape(-1) for f in lists]
        starts = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
        refs = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    props = set(vertex)
    ignored = [label for label, names in (("vertex normals", PLY_NORMALS), ("UVs", PLY_UVS),
                                          ("vertex colours", PLY_COLOURS)) if props & names]
    if set(face_columns) & PLY_COLOURS:
        ignored.append("face colours")
    known = set("xyz") | PLY_NORMALS | PLY_UVS | PLY_COLOURS
    ignored += [f"vertex property {p!r}" for p in vertex if p not in known]
    return vertices, starts, refs, tuple(ignored)


def _columns(data) -> dict:
    """A raw PLY element's properties by name: trimesh gives a dict (ASCII) or a structured array (binary)."""
    if isinstance(data, np.ndarray) and data.dtype.names:
        return {name: data[name] for name in data.dtype.names}
    return dict(data)


# ------------------------------------------------------------------ OBJ

def _read_obj(data: bytes, fail):
    text = data.decode("utf-8", "replace")
    vertex_lines = OBJ_VERTICES.findall(text)
    if not vertex_lines:
        raise fail("not a mesh: no vertex lines (`v x y z`)", "give an OBJ mesh with vertices and faces")
    bodies = OBJ_FACES.findall(text)
    if not bodies:
        raise fail("no faces (`f` lines): a point cloud?", "give a mesh with faces")
    # one line per face, its vertex refs (before any /vt/vn) separated by single spaces
    # (each substitution only where needed: over a large file each costs a second)
    refs_text = "\n".join(bodies)
    if "/" in refs_text:
        refs_text = OBJ_REF_TAIL.sub("", refs_text)
    if any(c in refs_text for c in ("\t", "\r", "\f", "\v", "  ")):
        refs_text = OBJ_SPACE.sub(" ", refs_text)
    if refs_text.startswith(" ") or refs_text.endswith(" ") or " \n" in refs_text or "\n " in refs_text:
        refs_text = OBJ_LINE_ENDS.sub("\n", refs_text).strip(" ")
    chars = np.frombuffer(refs_text.encode(), np.uint8)
    ends = np.flatnonzero(chars == ord("\n"))
    first, last = np.concatenate([[0], ends + 1]), np.concatenate([ends, [len(chars)]])
    spaces = np.flatnonzero(chars == ord(" "))
    counts = np.where(last > first, np.searchsorted(spaces, last) - np.searchsorted(spaces, first) + 1, 0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            refs = np.fromstring(refs_text, dtype=np.int64, sep=" ")
    except ValueError:                              # numpy 2.4: stopped at a non-integer
        refs = None
    if refs is None or len(refs) != counts.sum():
        raise fail("a face line has a vertex reference that is not an integer",
                   "check its `f` lines (`f v1 v2 v3`, `f v1/vt1/vn1 ...`)")
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    relative = refs < 0
    if relative.any():
        # -1 is the last vertex line above the face line
        line = np.repeat(np.arange(len(bodies)), counts)[relative]
        absolute = _vertices_above_faces(text)[line] + refs[relative] + 1
        refs[relative] = np.where(absolute > 0, absolute, -1)     # -1: before the first vertex
    # trimesh reads the vertex lines alone (one chunk, every vertex kept in order); it drops
    # vertices from a file without faces, hence one face of no consequence
    vertex_text = "\n" + "\n".join(line.strip() for line in vertex_lines) + "\nf 1 1 1\n"
    mesh = _trimesh_load(vertex_text.encode(), "obj", fail)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if len(vertices) != len(vertex_lines):
        raise fail(f"trimesh read {len(vertices)} of its {len(vertex_lines)} vertex lines",
                   "check its `v` lines (`v x y z`, optionally `r g b` after)")
    ignored = [label for key, label in OBJ_ATTRIBUTES if _has_line(text, key)]
    if getattr(mesh.visual, "kind", None) == "vertex":
        ignored.append("vertex colours")
    if _has_line(text, "usemtl"):
        ignored.append("materials")
    return vertices, starts, refs, tuple(ignored)


def _has_line(text: str, key: str) -> bool:
    """Whether a line starts with the keyword `key` (a substring search: regexes are slow here)."""
    if f"{key} " not in text and f"{key}\t" not in text:
        return False
    return any(text.startswith(key + s) or f"\n{key}{s}" in text for s in (" ", "\t")) \
        or re.search(rf"^[ \t]+{key}[ \t]", text, re.MULTILINE) is not None


def _vertices_above_faces(text: str) -> np.ndarray:
    """For each face line, how many vertex lines come before it (for relative refs)."""
    above, seen = [], 0
    for line in text.splitlines():
        head = line.lstrip()[:2]
        if head in ("v ", "v\t"):
            seen += 1
        elif head in ("f ", "f\t"):
            above.append(seen)
    return np.array(above, dtype=np.int64)


# ------------------------------------------------------------------ shared

def _fan(starts: np.ndarray, refs: np.ndarray, fail) -> np.ndarray:
    """Polygons (refs[starts[i]:starts[i + 1]]) as fans (v0, vi, vi+1), face by face."""
    sizes = np.diff(starts)
    if (sizes < 3).any():
        k = int(np.argmax(sizes < 3))
        raise fail(f"face #{k + 1} has {sizes[k]} vertices", "every face needs at least 3 vertices")
    per = sizes - 2
    first = np.repeat(starts[:-1], per)
    j = np.arange(int(per.sum()), dtype=np.int64) - np.repeat(np.cumsum(per) - per, per)
    return np.stack([refs[first], refs[first + j + 1], refs[first + j + 2]], axis=1)


def _check(vertices: np.ndarray, starts: np.ndarray, refs: np.ndarray, base: int, fail) -> None:
    """Every face's refs (refs[starts[k]:starts[k + 1]], the file's numbering from `base`: PLY 0,
    OBJ 1) name a vertex of the file, and every vertex is finite."""
    V = len(vertices)
    bad = (refs < base) | (refs >= V + base)
    if bad.any():
        at = int(np.argmax(bad))
        k = int(np.searchsorted(starts, at, side="right"))           # the face, counting from 1
        i = int(refs[at])
        shown = "a relative index before the first vertex" if i == -1 and base == 1 else f"vertex {i}"
        raise fail(f"face #{k} refers to {shown}, but the file has {V} vertices (indices {base}..{V - 1 + base})",
                   "export the mesh again: its faces and vertices disagree")
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise fail(f"vertex {i + base} has a non-finite coordinate {tuple(vertices[i].tolist())}",
                   "fix or remove that vertex")


def _drop_degenerate(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Triangles with a repeated index or a zero cross product (in float64) removed, in order."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = np.cross(b - a, c - a)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    keep = ~repeated & (n != 0).any(axis=1)
    return np.ascontiguousarray(faces[keep]), int((~keep).sum())
