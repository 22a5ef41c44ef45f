"""Transport cases: `estimator = "transport"` tables of a case file -> TransportCase."""
from __future__ import annotations

import difflib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import CaseError
from .kernel import DEFECTS, TransportSpec
from .scene import MIS, Scene, resolve_scene

FIELDS = {"id", "estimator", "description", "scene", "method", "mis", "spp", "max_depth", "agrees_with", "defect",
          "expect", "kernel"}
DEFAULT_SPP = 256
MAX_SPP = 1 << 20


@dataclass(frozen=True)
class TransportCase:
    id: str
    where: str
    scene: Scene
    method: str
    mis: str = "power"
    spp: int = DEFAULT_SPP
    max_depth: int = -1
    agrees_with: str = ""
    defect: str = ""
    expect: str = ""
    kernel: str = "specialised"     # or "generic": every feature on, the scene from a buffer
    description: str = ""
    estimator: str = "transport"
    precision: str = "float"

    @property
    def key(self) -> int:
        return zlib.crc32(self.id.encode())

    @property
    def spec(self) -> TransportSpec:
        return TransportSpec(self.method, self.mis if self.method == "path_nee" else "none", self.max_depth,
                             self.defect, self.kernel == "generic")

    def field_where(self, name: str) -> str:
        return f"{self.where}, field '{name}'"


def transport_case(t: dict[str, Any], where: str, base: Path | None) -> TransportCase:
    def at(name: str) -> str:
        return f"{where}, field '{name}'"

    for key in t:
        if key not in FIELDS:
            hint = difflib.get_close_matches(key, sorted(FIELDS), n=1)
            raise CaseError(at(key), "not a field of a 'transport' case",
                            f"did you mean {hint[0]!r}?" if hint else f"fields: {', '.join(sorted(FIELDS))}")
    for key in ("scene", "method"):
        if key not in t:
            raise CaseError(at(key), "required for estimator 'transport' but missing", f"add {key} = ...")
    name = t["scene"]
    if not isinstance(name, str):
        raise CaseError(at("scene"), f"must be a built-in scene name or a scene file path, got {name!r}")
    path = Path(name)
    if base is not None and not path.is_absolute() and (base / path).exists():
        path = base / path
    scene = resolve_scene(str(path) if path.exists() else name, at("scene"))
    method = t["method"]
    scene.check_method(method, at("method"))
    mis = t.get("mis", "power")
    if mis not in MIS:
        raise CaseError(at("mis"), f"unknown MIS heuristic {mis!r}", f"use one of {', '.join(MIS)}")
    if "mis" in t and method != "path_nee":
        raise CaseError(at("mis"), f"only method 'path_nee' combines strategies (method is {method!r})")
    spp = t.get("spp", DEFAULT_SPP)
    if isinstance(spp, bool) or not isinstance(spp, int) or not 2 <= spp <= MAX_SPP:
        raise CaseError(at("spp"), f"must be a whole number of samples per pixel in [2, {MAX_SPP}], got {spp!r}",
                        "per-pixel variances need at least two samples")
    depth = t.get("max_depth", -1)
    if isinstance(depth, bool) or not isinstance(depth, int) or not (depth == -1 or 1 <= depth <= 4096):
        raise CaseError(at("max_depth"), f"must be -1 (unbounded) or a depth in [1, 4096], got {depth!r}")
    defect = t.get("defect", "")
    if defect not in DEFECTS:
        raise CaseError(at("defect"), f"unknown defect {defect!r} for 'transport'",
                        f"defects: {', '.join(d for d in DEFECTS if d)}")
    expect = t.get("expect", "")
    if expect not in ("", "fail", "biased"):
        raise CaseError(at("expect"), f"must be 'fail' or 'biased' if given, got {expect!r}")
    kernel = t.get("kernel", "specialised")
    if kernel not in ("specialised", "generic"):
        raise CaseError(at("kernel"), f"must be 'specialised' or 'generic', got {kernel!r}")
    other = t.get("agrees_with", "")
    if not isinstance(other, str) or other == t["id"]:
        raise CaseError(at("agrees_with"), f"must be the id of another case, got {other!r}")
    return TransportCase(t["id"], where, scene, method, mis, spp, depth, other, defect, expect, kernel,
                         str(t.get("description", "")))
