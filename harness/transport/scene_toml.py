"""Scene dicts written as our scene TOML (scene_files.py reads it back), and the import-mitsuba
command: a Mitsuba 3 XML file, read and validated as `render scene.xml` reads it, written as TOML
with its meshes referred to relative to the output."""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

from ..core.atomic import write_atomic
from ..core.errors import CaseError
from .mitsuba_import import read_scene
from .scene_files import parse_scene

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"TOML scene values are finite, got {v!r}")
        return repr(v)                      # the shortest text that reads back as the same double
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)   # JSON's escapes are TOML basic-string escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def toml_text(data: dict[str, Any]) -> str:
    """Plain values first, then tables, then arrays of tables ([[shape]], [[emitter]])."""
    out = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list))]
    for k, v in data.items():
        if isinstance(v, dict):
            out += ["", f"[{_key(k)}]"] + [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
    for k, v in data.items():
        if isinstance(v, list):
            for t in v:
                out += ["", f"[[{_key(k)}]]"] + [f"{_key(a)} = {_value(b)}" for a, b in t.items()]
    return "\n".join(out) + "\n"


def import_mitsuba(xml: Path, out: Path, defines: list[str] = ()):
    """Read (with -D name=value overrides), validate and write; nothing is written if the file is
    refused. Returns the Scene."""
    xml, out, defines = Path(xml), Path(out), parse_defines(list(defines))
    if not xml.is_file():
        raise CaseError(str(xml), "no such file", "give the path of a Mitsuba 3 XML scene file")
    scene, imp = read_scene(xml, out.stem, parse_scene, defines)
    data = dict(imp.data)
    here = out.resolve().parent
    data["shape"] = [t | {"file": os.path.relpath(t["file"], here)} if "file" in t else t
                     for t in data.get("shape", [])]
    if not data["shape"]:
        del data["shape"]
    write_atomic(out, toml_text(data))
    return scene


def parse_defines(items: list[str]) -> dict[str, str]:
    """-D name=value pairs, as Mitsuba's command line takes them."""
    out = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or not re.fullmatch(r"\w+", name):
            raise CaseError(f"-D {item}", "must be name=value", "e.g. -D spp=64")
        out[name] = value
    return out
