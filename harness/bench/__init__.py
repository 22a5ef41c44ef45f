"""`mc-harness bench`: our kernels against NumPy and a plain C ceiling (estimators, cref), float
maths' accuracy (mathcost), transport's specialised kernels and Mitsuba 3 (transport), cost per
path against triangle count, ours and Mitsuba 3's (meshes), in one run, to JSON and a
self-contained page (reports/bench.py)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..core.atomic import write_atomic
from ..core.device import Device
from ..pipeline import prepare
from . import cref, mathcost
from .estimators import ROUNDS, scaling, workloads
from .meshes import mesh_scaling
from .transport import transport_bench


def suite_times() -> dict:
    """`run integrals` end to end in a fresh process, from empty caches and then warm."""
    import subprocess
    import sys
    import tempfile
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "MC_HARNESS_CACHE": d}
        env.pop("POCL_CACHE_DIR", None)
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "harness", "run", "integrals", "--json", str(Path(d) / "r.json")],
                               env=env, capture_output=True, text=True)
            out[label] = {"seconds": time.perf_counter() - t0, "exit_code": r.returncode}
    print(f"`run integrals`: {out['cold']['seconds']:.1f} s from cold caches, {out['warm']['seconds']:.1f} s warm "
          f"(exit codes {out['cold']['exit_code']}, {out['warm']['exit_code']})")
    return out


def host_info() -> dict:
    """The machine, as far as it says: CPU model and vector extensions (a VM may hide the model),
    logical CPUs, and the C compiler the ceiling was built with."""
    import platform
    import subprocess
    info: dict[str, str] = {}
    try:                                   # Linux; elsewhere only what platform knows
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or platform.machine()
    flags = set(info.get("flags", info.get("Features", "")).split())
    cc = cref.compiler()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[:1] if cc else []
    return {"cpu": model, "logical_cpus": os.cpu_count(), "machine": platform.machine(),
            "vector_extensions": [f for f in ("avx2", "avx512f", "avx512dq", "amx_tile", "sve", "asimd") if f in flags],
            "c_compiler": version[0] if version else None}


def main(quick: bool = False, json_path: Path | None = None, html_path: Path | None = None) -> int:
    device = Device()
    suite = prepare(["integrals"])
    prepared = {p.case.id: p for p in suite + prepare(["walks"])}
    print(f"device: {device.info['device']}, PoCL {device.info['pocl']}; "
          f"{'quick smoke run' if quick else 'full run'}; kernel and C alternate, best of {ROUNDS[quick]} rounds each")
    host = host_info()
    print(f"host: {host['cpu']}, {host['logical_cpus']} logical CPUs, {' '.join(host['vector_extensions']) or 'no'} "
          f"vector extensions of note; C compiler: {host['c_compiler'] or 'none'}")
    result = {"device": device.info, "host": host, "quick": quick, "results": workloads(device, prepared, quick)}
    result["math"] = mathcost.table(device, n=1 << 16 if quick else mathcost.N_POINTS)
    print("float maths, max error in ulps (accurate / PoCL builtin / native_): " + "; ".join(
        f"{r['function']} {r['range']}: {r['accurate']:.1f}/{r['builtin']:.1f}/{r['native']:.3g}"
        for r in result["math"] if r["function"] in ("sin", "tan") and "≤" in r["range"]))
    result["scaling"] = scaling(device, prepared, suite, quick)
    result["transport"] = transport_bench(device, quick)
    result["meshes"] = mesh_scaling(device, quick)
    if not quick:
        result["suite"] = suite_times()
    if json_path:
        write_atomic(json_path, json.dumps(result, indent=1) + "\n")
    if html_path:
        from reports.bench import render_bench
        write_atomic(html_path, render_bench(result))
    return 0
