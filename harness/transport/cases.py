"""Transport cases: `estimator = "transport"` tables of a case file -> TransportCase."""
from __future__ import annotations

import difflib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import CaseError
from .abi import DEFECTS
from .scene import MIS, Scene
from .scene_files import resolve_scene
from .source import TransportSpec

FIELDS = {"id", "estimator", "description", "scene", "method", "mis", "spp", "max_depth", "agrees_with", "defect",
          "expect", "kernel", "strategies", "wavelengths"}
DEFAULT_SPP = 256
MAX_SPP = 1 << 20


@dataclass(frozen=True)
class TransportCase:
    family = "transport"            # its room (harness/families.py); not a field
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
    strategies: tuple[tuple[int, int], ...] = ()    # bdpt: only these (s, t), weighted unless mis = "none"
    wavelengths: str = ""           # a spectral scene's wavelength sampling, if not the scene's own
    estimator: str = "transport"
    precision: str = "float"

    @property
    def key(self) -> int:
        return zlib.crc32(self.id.encode())

    @property
    def spec(self) -> TransportSpec:
        return TransportSpec(self.method, self.mis if self.method in COMBINING else "none", self.max_depth,
                             self.defect, self.kernel == "generic", self.strategies, wavelengths=self.wavelengths)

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
    spp = t.get("spp", DEFAULT_SPP)
    if isinstance(spp, bool) or not isinstance(spp, int) or not 2 <= spp <= MAX_SPP:
        raise CaseError(at("spp"), f"must be a whole number of samples per pixel in [2, {MAX_SPP}], got {spp!r}",
                        "per-pixel variances need at least two samples")
    depth = t.get("max_depth", -1)
    mis, strategies = check_options(method, t.get("mis"), depth, t.get("strategies"), at)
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
    wavelengths = t.get("wavelengths", "")
    if "wavelengths" in t:
        from .spectral import WAVELENGTHS
        if not scene.spectral:
            raise CaseError(at("wavelengths"), f"scene {scene.name!r} is RGB: it samples no wavelengths",
                            "remove the field, or use a spectral scene (one with a [spectral] table)")
        if wavelengths not in WAVELENGTHS:
            raise CaseError(at("wavelengths"), f"unknown wavelength sampling {wavelengths!r}",
                            f"use one of {', '.join(map(repr, WAVELENGTHS))}")
    return TransportCase(t["id"], where, scene, method, mis, spp, depth, other, defect, expect, kernel,
                         str(t.get("description", "")), strategies=strategies, wavelengths=wavelengths)


COMBINING = ("path_nee", "bdpt")      # methods with MIS over strategies


def check_options(method: str, mis: Any, depth: Any, strategies: Any, at) -> tuple[str, tuple[tuple[int, int], ...]]:
    """The MIS heuristic and bdpt strategies of a method, checked (at(name) says where): for
    case files and the render command alike."""
    if isinstance(depth, bool) or not isinstance(depth, int) or not (depth == -1 or 1 <= depth <= 4096):
        raise CaseError(at("max_depth"), f"must be -1 (unbounded) or a depth in [1, 4096], got {depth!r}")
    if mis is not None and method not in COMBINING:
        raise CaseError(at("mis"), f"only methods {' and '.join(map(repr, COMBINING))} combine strategies "
                        f"(method is {method!r})")
    mis = "power" if mis is None else mis
    if mis not in MIS:
        raise CaseError(at("mis"), f"unknown MIS heuristic {mis!r}", f"use one of {', '.join(MIS)}")
    if strategies is None:
        if method == "bdpt" and mis == "none":
            raise CaseError(at("mis"), "bdpt without MIS weights counts every path once per strategy",
                            "use 'balance' or 'power', or give strategies = [[s, t], ...] to score alone")
        return mis, ()
    if method != "bdpt":
        raise CaseError(at("strategies"), f"only method 'bdpt' has strategies (method is {method!r})")
    if depth == -1:
        raise CaseError(at("strategies"), "strategies are chosen among the paths up to a max_depth",
                        "add max_depth = 3, say")
    ok = isinstance(strategies, list) and strategies and all(
        isinstance(x, list) and len(x) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in x)
        for x in strategies)
    if not ok:
        raise CaseError(at("strategies"), f"must be a list of [s, t] pairs of whole numbers, got {strategies!r}",
                        "e.g. strategies = [[0, 3], [1, 2]]")
    for s_, t_ in strategies:
        if s_ < 0 or t_ < 1 or s_ + t_ < 2 or s_ + t_ - 1 > depth:
            raise CaseError(at("strategies"), f"[{s_}, {t_}] is no strategy of paths up to max_depth {depth}",
                            "s >= 0 light vertices, t >= 1 camera vertices, 1 <= s + t - 1 <= max_depth segments")
    return mis, tuple(sorted({(a, b) for a, b in strategies}))
