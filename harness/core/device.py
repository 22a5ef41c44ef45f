"""OpenCL side: device choice, kernel specs (generated source and -D knobs) and their builds,
memoised per context and cached across runs. Every family builds through here; what a
family's kernel is lives with the family (estimators/kernel.py, transport/source.py).
"""
from __future__ import annotations

import atexit
import hashlib
import os
import re
import shutil
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

from .errors import BuildError, DeviceError

CACHE_DIR = Path(os.environ.get("MC_HARNESS_CACHE", Path.home() / ".cache" / "mc-harness"))
# PoCL reads this when the platform is first opened; our own directory keeps its cache ours.
os.environ.setdefault("POCL_CACHE_DIR", str(CACHE_DIR / "pocl"))

CHUNK = 4096                     # trials per work-item (moments.h)


def _kernel_dir() -> Path:
    """The package harness.kernels (the repository's kernels/, which setup.py maps there) as a
    folder, which -I needs. Installed by pip, editable or not, it is one."""
    try:
        top = resources.files("harness.kernels")
    except ModuleNotFoundError:
        raise ImportError("harness.kernels cannot be imported: harness runs from a checkout that is not installed, "
                          "or from an editable install older than the kernels' packaging; install it with "
                          "`pip install -e .` (./setup.sh does)") from None
    if isinstance(top, Path):
        return top
    # Imported from a zip: copied out for this process (so its builds are not cached across runs).
    out = Path(tempfile.mkdtemp(prefix="mc-harness-kernels-"))
    atexit.register(shutil.rmtree, out, True)
    todo = [(top, out)]
    while todo:
        src, dst = todo.pop()
        for t in src.iterdir():
            if t.is_dir():
                (dst / t.name).mkdir()
                todo.append((t, dst / t.name))
            else:
                (dst / t.name).write_bytes(t.read_bytes())
    return out


KERNEL_DIR = _kernel_dir()


def _headers_hash() -> str:
    h = hashlib.sha256()
    for p in sorted(KERNEL_DIR.rglob("*")):
        if p.suffix in (".h", ".cl"):
            h.update(p.relative_to(KERNEL_DIR).as_posix().encode() + p.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class KernelSpec:
    """Everything that decides a program's binary: generated source and -D knobs."""
    source: str
    defines: tuple[tuple[str, str], ...]
    entry: str = "run_trials"      # the kernel function
    words: int = 8                 # doubles each work-item writes
    fallback: "KernelSpec | None" = None   # built instead if this one does not compile

    @property
    def lanes(self) -> int:
        return int(dict(self.defines)["LANES"])

    @property
    def path(self) -> str:
        """"vector" (LANES lanes per work-item) or "scalar", as reports name it."""
        return "vector" if self.lanes > 1 else "scalar"

    def options(self) -> list[str]:
        # The headers' hash makes any edit of kernels/ a different build for every cache.
        return [f"-I{KERNEL_DIR}", f"-DMCH_HEADERS={_headers_hash()}",
                *(f"-D{k}={v}" for k, v in self.defines)]


_QUIET_LOCK = threading.Lock()
_quiet = {"depth": 0, "saved": -1}


@contextmanager
def _quiet_stderr(quiet: bool):
    """PoCL's compiler prints its error count to fd 2; an attempt that may fail by design
    (its log is in the exception anyway) should not alarm the user. fd 2 is the process's, so
    overlapping attempts (build_all's threads) share one redirection, counted."""
    if not quiet:
        yield
        return
    with _QUIET_LOCK:
        if _quiet["depth"] == 0:
            _quiet["saved"] = os.dup(2)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
        _quiet["depth"] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _quiet["depth"] -= 1
            if _quiet["depth"] == 0:
                os.dup2(_quiet["saved"], 2)
                os.close(_quiet["saved"])


class Device:
    """One OpenCL device with its context, queue and a memo of built programs."""

    def __init__(self, preference: str | None = None):
        try:
            import pyopencl as cl
        except ImportError as e:  # pragma: no cover - install problem
            raise DeviceError(f"pyopencl cannot be imported ({e}); run ./setup.sh to install it") from None
        self.cl = cl
        try:
            platforms = cl.get_platforms()
        except cl.Error:
            platforms = []
        preference = preference or os.environ.get("MC_HARNESS_PLATFORM", "")
        devices = [(p, d) for p in platforms for d in p.get_devices()
                   if not preference or preference.lower() in (p.name + " " + d.name).lower()]
        devices.sort(key=lambda pd: ("portable computing language" not in pd[0].name.lower(),
                                     pd[1].type != cl.device_type.CPU))
        if not devices:
            raise DeviceError("no OpenCL platform found" + (f" matching {preference!r}" if preference else "")
                              + "; install PoCL: `apt-get install pocl-opencl-icd` (Debian) or "
                              "`pip install pocl-binary-distribution`, or run ./setup.sh")
        self.platform, self.device = devices[0]
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context)
        self._programs: dict[tuple[str, tuple[str, ...]], object] = {}
        self._failed: set[tuple[str, tuple[str, ...]]] = set()     # specs with a fallback that did not build
        self._compresses: dict[tuple, int] = {}
        self._lock = threading.Lock()
        if not self.device.double_fp_config:
            raise DeviceError(f"device {self.device.name!r} has no double precision, which accumulation needs")

    @cached_property
    def info(self) -> dict[str, str]:
        m = re.search(r"PoCL\s+([\w.+~-]+)", self.platform.version)
        return {"platform": self.platform.name, "platform_version": self.platform.version,
                "device": self.device.name, "device_version": self.device.version,
                "driver_version": self.device.driver_version, "compute_units": str(self.device.max_compute_units),
                "pocl": m.group(1) if m else None}

    def compress_mode(self, spec: KernelSpec) -> int:
        """Which of moments.h's compress paths spec's kernel takes, as this device's compiler
        decides it (MCH_CAN_COMPRESS): 1 with AVX-512 F and DQ and full-width lanes, 2 with AVX2
        and 16 float lanes, 0 for none."""
        d = dict(spec.defines)
        key = (d["LANES"], d.get("REAL_IS_DOUBLE", "0"), d.get("MCH_COMPRESS"))
        if key not in self._compresses:
            opts = [f"-I{KERNEL_DIR}", f"-DLANES={key[0]}", f"-DREAL_IS_DOUBLE={key[1]}"] + \
                ([f"-DMCH_COMPRESS={key[2]}"] if key[2] is not None else [])
            self._compresses[key] = 0
            for mode in (1, 2):
                src = ('#include "rng.h"\n#include "moments.h"\n'
                       f'#if MCH_COMPRESS != {mode}\n#error no\n#endif\n__kernel void k(void) {{}}\n')
                try:
                    with _quiet_stderr(True):
                        self.cl.Program(self.context, src).build(options=opts)
                    self._compresses[key] = mode
                    break
                except self.cl.RuntimeError:
                    pass
        return self._compresses[key]

    def compresses(self, spec: KernelSpec) -> bool:
        return self.compress_mode(spec) != 0

    def walk_moments(self, spec: KernelSpec) -> str:
        """How a walk kernel takes its moments: "compressed" (ended walks appended in the order
        they end, moments at the end), "compressed in lane order" (appended, then put back where
        accumulating would have added them: the same bits) or "accumulated" (as they end)."""
        return ("accumulated", "compressed", "compressed in lane order")[self.compress_mode(spec)]

    def build(self, spec: KernelSpec, label: str):
        """The program for spec, built once per context (PoCL also caches binaries on disk)."""
        key = (spec.source, tuple(spec.options()))
        with self._lock:
            if key in self._programs:
                return self._programs[key]
        cl = self.cl
        try:
            prg = cl.Program(self.context, spec.source).build(options=list(key[1]))
        except cl.RuntimeError as e:
            log = str(e)
            lines = [ln for ln in log.splitlines() if "error" in ln.lower() or "warning" in ln.lower()]
            raise BuildError(f"{label}: kernel failed to compile; the compiler said:\n  "
                             + "\n  ".join(lines[:20] or log.splitlines()[:20])) from None
        with self._lock:
            self._programs[key] = prg
        return prg

    def program(self, spec: KernelSpec, label: str) -> tuple[KernelSpec, object]:
        """The spec that runs and its program: spec's, or its fallback's where spec does not
        compile (a user kernel that branches on random values)."""
        while True:
            key = (spec.source, tuple(spec.options()))
            if spec.fallback is None or key not in self._failed:
                try:
                    with _quiet_stderr(spec.fallback is not None):
                        return spec, self.build(spec, label)
                except BuildError:
                    if spec.fallback is None:
                        raise
                    with self._lock:
                        self._failed.add(key)
            spec = spec.fallback

    def build_all(self, specs: list[tuple[KernelSpec, str]], workers: int = 2) -> None:
        """Warm the memo in parallel (PoCL compiles release the GIL): (spec, label) pairs."""
        todo = {(s.source, tuple(s.options())): (s, label) for s, label in specs}
        with ThreadPoolExecutor(max_workers=workers) as ex:
            for f in [ex.submit(self.program, s, label) for s, label in todo.values()]:
                f.result()
