"""Mitsuba 3's XML scene files as a tree (mitsuba_import.py maps it to our scene): the elements
with their file and line, `<include>`s read in place, `$name` substituted and `<default>`s
applied as Mitsuba's parser does (src/core/parser.cpp), property values, and transforms composed
as Mitsuba composes them."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ..core.errors import CaseError

_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


@dataclass
class Element:
    tag: str
    attrs: dict[str, str]
    line: int
    file: str
    children: list[Element] = field(default_factory=list)

    @property
    def where(self) -> str:
        desc = "".join(f' {k}="{self.attrs[k]}"' for k in ("type", "name", "id") if k in self.attrs)
        return f"{self.file}, line {self.line}: <{self.tag}{desc}>"

    def refuse(self, problem: str, fix: str = "") -> CaseError:
        return CaseError(self.where, problem, fix)


def _read(path: Path, label: str) -> Element:
    """The file's element tree, each element with its line. No DOCTYPE: nothing is expanded."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise CaseError(label, f"cannot be read ({e.strerror or e})", "check the path") from None
    p = expat.ParserCreate()
    stack: list[Element] = []
    top: list[Element] = []

    def start(tag, attrs):
        e = Element(tag, dict(attrs), p.CurrentLineNumber, label)
        (stack[-1].children if stack else top).append(e)
        stack.append(e)

    def doctype(*_):
        raise CaseError(f"{label}, line {p.CurrentLineNumber}", "has a DOCTYPE (entities are not expanded here, "
                        "nor by Mitsuba)", "remove the <!DOCTYPE ...> declaration")
    p.StartElementHandler, p.EndElementHandler = start, lambda tag: stack.pop()
    p.StartDoctypeDeclHandler = doctype
    try:
        p.Parse(data, True)
    except expat.ExpatError as e:
        raise CaseError(f"{label}, line {e.lineno}", f"not well-formed XML ({expat.ErrorString(e.code)}, "
                        f"column {e.offset + 1})", "fix the XML at that line") from None
    root = top[0]
    if "version" not in root.attrs:
        raise root.refuse("the root element has no version attribute (Mitsuba requires one)",
                          'write <scene version="3.0.0">')
    try:
        major = int(root.attrs["version"].split(".")[0])
    except ValueError:
        raise root.refuse(f"invalid version {root.attrs['version']!r}", 'write version="3.0.0"') from None
    if major < 2:
        raise root.refuse(f"a Mitsuba {root.attrs['version']} file (its camelCase names are not upgraded here)",
                          "load and save it with Mitsuba 3 first, or rename its parameters as Mitsuba 3's")
    return root


class _Expander:
    """Substitution, <default>s and <include>s, in document order as Mitsuba's parser does them."""

    def __init__(self, defines: dict[str, str], top: Path):
        self.values = dict(defines)
        self.given, self.used = set(defines), set()
        self.top = top
        self.files: list[bytes] = []

    def substitute(self, text: str, e: Element) -> str:
        for key in sorted(self.values, key=len, reverse=True):
            k, pos = "$" + key, 0
            while (pos := text.find(k, pos)) != -1:
                if pos > 0 and text[pos - 1] == "\\":
                    pos += len(k)
                    continue
                text = text[:pos] + self.values[key] + text[pos + len(k):]
                self.used.add(key)
                pos += len(self.values[key])
        if m := re.search(r"(?<!\\)\$(\w*)", text):
            raise e.refuse(f"undefined parameter ${m.group(1)}",
                           f'add <default name="{m.group(1)}" value="..."/> or pass -D {m.group(1)}=...')
        return text.replace("\\$", "$")

    def expand(self, e: Element, chain: tuple[Path, ...]) -> list[Element]:
        attrs = {k: self.substitute(v, e) if "$" in v else v for k, v in e.attrs.items()}
        out = Element(e.tag, attrs, e.line, e.file)
        if e.tag == "default":
            if set(attrs) != {"name", "value"} or not attrs["name"]:
                raise out.refuse("a <default> has a non-empty name and a value, nothing else")
            self.values.setdefault(attrs["name"], attrs["value"])
            return []
        if e.tag == "include":
            return self.include(out, chain)
        out.children = [x for c in e.children for x in self.expand(c, chain)]
        return [out]

    def include(self, e: Element, chain: tuple[Path, ...]) -> list[Element]:
        if "filename" not in e.attrs or set(e.attrs) - {"filename", "name"}:
            raise e.refuse("an <include> has a filename (and an optional name)")
        f = Path(e.attrs["filename"])
        here = chain[-1].parent
        found = next((p for p in (here / f, self.top.parent / f, Path.cwd() / f) if p.is_file()), None)
        if found is None:
            raise e.refuse(f"included file {str(f)!r} not found (looked beside {chain[-1].name}, then in the "
                           "working directory)", "check the filename (relative to the including file)")
        found = found.resolve()
        if found in chain:
            cycle = " -> ".join(p.name for p in chain[chain.index(found):] + (found,))
            raise e.refuse(f"a cycle of includes: {cycle}", "remove the include that closes the cycle")
        root = _read(found, str(found))
        self.files.append(found.read_bytes())
        kids = [x for c in root.children for x in self.expand(c, chain + (found,))]
        if root.tag == "scene":
            return kids
        one = Element(root.tag, {k: self.substitute(v, root) if "$" in v else v for k, v in root.attrs.items()
                                 if k != "version"}, root.line, root.file, kids)
        if "name" in e.attrs:
            one.attrs["name"] = e.attrs["name"]
        return [one]


def _floats(text: str, e: Element, what: str) -> list[float]:
    tokens = [t for t in re.split(r"[,\s]+", text.strip()) if t]
    if not all(_NUMBER.fullmatch(t) for t in tokens):
        raise e.refuse(f"could not parse {what} {text!r}", "write decimal numbers")
    return [float(t) for t in tokens]


def _float(e: Element) -> float:
    v = _floats(e.attrs.get("value", ""), e, "the value")
    if len(v) != 1:
        raise e.refuse(f"needs one number, got {e.attrs.get('value', '')!r}")
    return v[0]


def _xyz(e: Element, default: float) -> np.ndarray:
    """x/y/z attributes, or value (one number for all, or three), as Mitsuba's expand_value_to_xyz."""
    if "value" in e.attrs:
        if {"x", "y", "z"} & set(e.attrs):
            raise e.refuse('mixes "value" and "x"/"y"/"z"', "give one or the other")
        v = _floats(e.attrs["value"], e, "the value")
        if len(v) not in (1, 3):
            raise e.refuse(f'"value" needs 1 or 3 numbers, got {len(v)}')
        return np.array(v * 3 if len(v) == 1 else v)
    return np.array([_float(Element(e.tag, {"value": e.attrs[k]}, e.line, e.file)) if k in e.attrs else default
                     for k in "xyz"])


def _check_attrs(e: Element, allowed: set[str]) -> None:
    if extra := sorted(set(e.attrs) - allowed):
        raise e.refuse(f"unexpected attribute {extra[0]!r}", f"<{e.tag}> takes {', '.join(sorted(allowed))}")


def _rotate(axis: np.ndarray, degrees: float) -> np.ndarray:
    """dr::rotate: Rodrigues' form with the axis as given (Mitsuba does not normalise it)."""
    s, c = math.sin(math.radians(degrees)), math.cos(math.radians(degrees))
    x, y, z = axis
    R = np.eye(4)
    R[:3, :3] = [[x * x * (1 - c) + c, x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
                 [x * y * (1 - c) + z * s, y * y * (1 - c) + c, y * z * (1 - c) - x * s],
                 [x * z * (1 - c) - y * s, y * z * (1 - c) + x * s, z * z * (1 - c) + c]]
    return R


def _coordinate_system(n: np.ndarray) -> np.ndarray:
    """The first tangent of Mitsuba's coordinate_system(n) (Duff et al. 2017): lookat's up when none is given."""
    sign = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (sign + n[2])
    return np.array([sign * n[0] * n[0] * a + 1, sign * n[0] * n[1] * a, -sign * n[0]])


def _look_at(origin, target, up) -> np.ndarray:
    d = target - origin
    d = d / np.linalg.norm(d)
    left = np.cross(up, d)
    left = left / np.linalg.norm(left)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = left, np.cross(d, left), d, origin
    return M


def transform(e: Element) -> tuple[np.ndarray, tuple | None]:
    """A <transform>'s matrix (each step applied after those above it: M = step · M) and, when it is
    one <lookat> alone, its (origin, target, up) as written."""
    M, lookat = np.eye(4), None
    for s in e.children:
        if s.tag == "translate":
            _check_attrs(s, {"x", "y", "z", "value"})
            S = np.eye(4)
            S[:3, 3] = _xyz(s, 0.0)
        elif s.tag == "scale":
            _check_attrs(s, {"x", "y", "z", "value"})
            S = np.diag([*_xyz(s, 1.0), 1.0])
        elif s.tag == "rotate":
            _check_attrs(s, {"x", "y", "z", "value", "angle"})
            axis = _xyz(s, 0.0)
            if "angle" not in s.attrs:
                raise s.refuse("needs an angle (degrees)")
            if not axis.any():
                raise s.refuse("the rotation axis is zero", 'give x, y or z, e.g. <rotate y="1" angle="30"/>')
            S = _rotate(axis, _float(Element(s.tag, {"value": s.attrs["angle"]}, s.line, s.file)))
        elif s.tag == "matrix":
            _check_attrs(s, {"value"})
            v = _floats(s.attrs.get("value", ""), s, "the matrix")
            if len(v) not in (9, 16):
                raise s.refuse(f"a matrix has 9 or 16 numbers (row by row), got {len(v)}")
            S = np.eye(4)
            n = 4 if len(v) == 16 else 3
            S[:n, :n] = np.reshape(v, (n, n))
        elif s.tag == "lookat":
            _check_attrs(s, {"origin", "target", "up"})
            if "origin" not in s.attrs or "target" not in s.attrs:
                raise s.refuse("needs origin and target (and up)")
            vec = {k: np.array(_floats(s.attrs[k], s, k)) for k in ("origin", "target", "up") if k in s.attrs}
            if any(len(v) != 3 for v in vec.values()):
                raise s.refuse("origin, target and up need 3 numbers each")
            up = vec.get("up", np.zeros(3))
            d = vec["target"] - vec["origin"]
            if not d.any():
                raise s.refuse("target equals origin: the camera looks nowhere")
            if not up.any():
                up = _coordinate_system(d / np.linalg.norm(d))
            if np.linalg.norm(np.cross(up, d)) == 0:
                raise s.refuse("up is parallel to the view direction (an invalid lookat in Mitsuba too)")
            S = _look_at(vec["origin"], vec["target"], up)
            if len(e.children) == 1:
                lookat = (vec["origin"], vec["target"], up)
        else:
            raise s.refuse(f"<{s.tag}> is not a transform step", "use translate, rotate, scale, matrix or lookat")
        M = S @ M
    return M, lookat
