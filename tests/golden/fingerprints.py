"""Golden fingerprints: a handful of kernels' raw outputs (integral and walk chunk records, a
path_nee render's pixel sums, a BDPT render's batch images, a sampler's cell counts), each array
hashed by sha256 of its exact bytes, against the table in fingerprints.toml.

What the bits depend on besides our code: PoCL compiles every kernel with its LLVM for the CPU it
runs on (the device version's HSTR names the target, e.g. skylake-avx512), and OpenCL C lets it
contract a·b + c into an FMA where the target has one; the vector lanes' maths (SLEEF, our
mathf.h) and moments.h's compress path (AVX-512 or AVX2) follow the target too. The host side
(scene encoding, the sampler's grid from its pilot, the integrals' truth that records are
shifted by) is float64 NumPy and SciPy, whose SIMD loops are chosen by the CPU's features. So a
fingerprint holds for one platform: this PoCL and LLVM build, target CPU, NumPy with its CPU
features, and SciPy. The table keeps one set per platform it was made on; on a platform it does
not have the test skips, saying how the nearest one differs, rather than failing falsely. On a
platform it has, every bit must match.

Measured on one AVX-512 machine by retargeting PoCL (POCL_LLVM_CPU_NAME with POCL_KERNELLIB_NAME,
2026-12-25): for haswell (AVX2 and FMA) every golden but the walk's was the same, the walk's records
differed (moments.h compresses ended walks in the order they end with AVX-512, in lane order with
AVX2); for x86-64 (SSE2, no FMA) every golden differed, the sampler's pilot-fitted grid included.

Regenerate after an intended change (say why in the commit), or to add this machine's set:
    python -m tests.golden.regenerate          (this platform's set; the others kept)
    python -m tests.golden.regenerate --only   (this platform's set alone: after a change that
                                                alters the bits, the others' sets are stale)
"""
from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import numpy as np

TABLE = Path(__file__).with_name("fingerprints.toml")
SEED = 7


def digest(a) -> str:
    """sha256 of an array's dtype, shape and bytes in C order (an int: its decimal text)."""
    if isinstance(a, (int, np.integer)):
        return hashlib.sha256(str(int(a)).encode()).hexdigest()
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def platform(device) -> dict[str, str]:
    """What decides the bits besides the code (see the module's docstring)."""
    import scipy
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:                       # NumPy < 2
        from numpy.core._multiarray_umath import __cpu_features__
    return {"opencl_platform": device.info["platform_version"], "opencl_device": device.info["device_version"],
            "numpy": np.__version__, "numpy_cpu_features": " ".join(k for k, v in __cpu_features__.items() if v),
            "scipy": scipy.__version__}


def _case(target: str, cid: str):
    from harness.families import family_of
    from harness.pipeline import load
    p = next(p for p in load([target]) if p.case.id == cid)
    return p.case, family_of(p.case).truth(p.case)


def _records(device, target: str, cid: str, chunks: int) -> dict:
    from harness.estimators.run import chunk_records
    case, truth = _case(target, cid)
    r = chunk_records(device, case, truth, 0, chunks, SEED)
    return {"records": r.rec, "shift": np.float64(r.shift)}


def _render(device, scene: str, spec, spp: int) -> dict:
    from harness.transport.launch import render_sums
    from harness.transport.scene_files import resolve_scene
    r = render_sums(device, resolve_scene(scene), spec, spp, SEED, 12345)
    parts = {"s1": r.s1, "s2": r.s2, "s3": r.s3, "n": r.n, "segments": r.segments}
    if r.batches is not None:
        parts["batches"] = r.batches
    return parts


def _sampler(device, cid: str, samples: int) -> dict:
    from harness.samplers.run import run_unit
    case, truth = _case("samplers", cid)
    u = run_unit(device, case, truth, (0, samples), SEED)
    grid = {f"grid_{k}": np.asarray(v) for k, v in sorted(truth.packed.items())}
    return {**grid, "cells": u.cells, "stats": np.array([u.stats[k] for k in sorted(u.stats)], dtype=np.float64),
            "sums": u.sums}


def goldens():
    """name -> (what it is, a function of the device giving its named arrays)."""
    from harness.transport.source import TransportSpec
    return {
        "integrals-mis-balance": ("integrals suite, mis-balance: 64 chunk records",
                                  lambda d: _records(d, "integrals", "mis-balance", 64)),
        "walk-separable-next-event": ("walks suite, walk-separable-next-event: 32 chunk records (moments, lengths)",
                                      lambda d: _records(d, "walks", "walk-separable-next-event", 32)),
        "sphere-over-plane-path-nee": ("sphere-over-plane, path_nee with the power heuristic, 8 spp: pixel sums",
                                       lambda d: _render(d, "sphere-over-plane", TransportSpec("path_nee", "power"), 8)),
        "box-furnace-bdpt": ("box-furnace, BDPT of 3 segments with the power heuristic, 4 spp: batch images",
                             lambda d: _render(d, "box-furnace", TransportSpec("bdpt", "power", 3), 4)),
        "sampler-cosine-hemisphere": ("samplers suite, cosine-hemisphere: one unit of 2^16 samples (grid, cells, counters)",
                                      lambda d: _sampler(d, "cosine-hemisphere", 1 << 16)),
    }


def compute(device, names=None) -> dict[str, dict[str, str]]:
    """Each golden's parts' digests (all, or those named)."""
    out = {}
    for name, (_, make) in goldens().items():
        if names is None or name in names:
            out[name] = {k: digest(v) for k, v in make(device).items()}
    return out


def load_table(path: Path = TABLE) -> list[dict]:
    """The table's platforms, each {"platform": {...}, "fingerprints": {name: {part: sha256}}}."""
    return [{"platform": {k: v for k, v in e.items() if k != "fingerprints"}, "fingerprints": e["fingerprints"]}
            for e in tomllib.loads(path.read_text(encoding="utf-8")).get("platform", [])]


def entry_for(table: list[dict], plat: dict[str, str]) -> dict | None:
    return next((e for e in table if e["platform"] == plat), None)


def changes(stored: dict[str, dict[str, str]], now: dict[str, dict[str, str]]) -> list[str]:
    """One line per golden whose parts differ from the table's (or is missing from either side)."""
    lines = []
    for name in sorted(set(stored) | set(now)):
        if name not in now:
            lines.append(f"{name}: in the table but no longer computed")
        elif name not in stored:
            lines.append(f"{name}: computed but not in the table")
        elif stored[name] != now[name]:
            parts = sorted(k for k in set(stored[name]) | set(now[name]) if stored[name].get(k) != now[name].get(k))
            lines.append(f"{name}: {', '.join(parts)} changed")
    return lines


def table_text(table: list[dict]) -> str:
    def q(s: str) -> str:
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
    what = {name: w for name, (w, _) in goldens().items()}
    lines = ["# Golden fingerprints: sha256 of the exact bytes of a few kernels' outputs (tests/golden/fingerprints.py),",
             "# one [[platform]] per machine they were made on (PoCL/LLVM and its target CPU, NumPy and its CPU",
             "# features, SciPy): tests/golden/test_fingerprints.py compares with this machine's and skips, naming",
             "# what differs, where none matches. Written by `python -m tests.golden.regenerate`; not by hand."]
    for e in table:
        lines += ["", "[[platform]]"] + [f"{k} = {q(v)}" for k, v in e["platform"].items()]
        for name, parts in e["fingerprints"].items():
            lines += [f"# {what.get(name, name)}", f"[platform.fingerprints.{name}]"]
            lines += [f"{k} = {q(v)}" for k, v in parts.items()]
    return "\n".join(lines) + "\n"
