"""OpenCL side: device choice, kernel specs (generated source and -D knobs) and their builds,
memoised per context and cached across runs. Every family builds through here; what a
family's kernel is lives with the family (estimators/kernel.py, transport/source.py).
"""
from __future__ import annotations

import atexit
import hashlib
import logging
import os
import re
import shutil
import sys
import tempfile
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

from .atomic import write_atomic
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
        # The headers' hash makes any edit of kernels/ a different build for every cache. PoCL's
        # cache ignores #line's file names, and would hand back another file's build log: the
        # names of a user's files (user_files) make their builds theirs.
        names = sorted(user_files(self.source))
        return [f"-I{KERNEL_DIR}", f"-DMCH_HEADERS={_headers_hash()}",
                *(f"-D{k}={v}" for k, v in self.defines),
                *([f"-DMCH_USER_FILES={hashlib.sha256(chr(0).join(names).encode()).hexdigest()[:16]}"]
                  if names else [])]


_FD2_LOCK = threading.Lock()
_fd2 = {"depth": 0, "saved": -1, "file": None}
_COUNTS = re.compile(rb"^\d+ (warning|error)s? generated\.$")      # clang's tally, on fd 2


@contextmanager
def _compiler_stderr():
    """PoCL's compiler prints its tally ("1 warning generated.") straight to fd 2: noise, as
    the build log holds the diagnostics themselves (build() shows what matters). While builds
    run, fd 2 goes to a temporary file; when the last ends, whatever else was written there
    meanwhile (another thread's message) is written to the real fd 2, less the tallies. fd 2
    is the process's, so overlapping builds (build_all's threads) share one redirection, counted."""
    with _FD2_LOCK:
        if _fd2["depth"] == 0:
            try:
                sys.stderr.flush()
                _fd2["saved"] = os.dup(2)
            except (OSError, ValueError, AttributeError):   # no fd 2 (a daemon): nothing to keep clean
                _fd2["saved"] = -1
            if _fd2["saved"] >= 0:
                _fd2["file"] = tempfile.TemporaryFile()
                os.dup2(_fd2["file"].fileno(), 2)
        _fd2["depth"] += 1
    try:
        yield
    finally:
        with _FD2_LOCK:
            _fd2["depth"] -= 1
            if _fd2["depth"] == 0 and _fd2["saved"] >= 0:
                sys.stderr.flush()
                os.dup2(_fd2["saved"], 2)
                os.close(_fd2["saved"])
                f = _fd2["file"]
                f.seek(0)
                kept = b"".join(ln for ln in f.read().splitlines(keepends=True) if not _COUNTS.match(ln.strip()))
                f.close()
                if kept:
                    os.write(2, kept)


_WARN_LOCK = threading.Lock()
_muted = {"depth": 0, "entry": None}


@contextmanager
def _no_compiler_warning(cl):
    """pyopencl turns a non-empty build log into a CompilerWarning pointing at its own source
    line ("Non-empty compiler output encountered"); build() reads the log itself. A filter is
    process-wide and catch_warnings is not thread-safe (builds overlap), so one filter is put in
    front while any build runs, counted, and taken out after the last."""
    with _WARN_LOCK:
        if _muted["depth"] == 0:
            warnings.filterwarnings("ignore", category=cl.CompilerWarning)
            _muted["entry"] = warnings.filters[0]
        _muted["depth"] += 1
    try:
        yield
    finally:
        with _WARN_LOCK:
            _muted["depth"] -= 1
            if _muted["depth"] == 0:
                try:
                    warnings.filters.remove(_muted["entry"])
                    getattr(warnings, "_filters_mutated", lambda: None)()
                except ValueError:      # someone reset the filters meanwhile (pytest does)
                    pass


# "warning: FILE:LINE:COL: message", as PoCL's build log has it
_DIAGNOSTIC = re.compile(r"^(?:(warning|error|note): )?(.+?):(\d+):(\d+): (?:(warning|error|note): )?(.*)$")
_LINE_FILE = re.compile(r'^\s*#\s*line\s+\d+\s+"([^"]+)"', re.M)
_PACKAGE = Path(__file__).resolve().parent.parent          # harness/: our suites' sources, our kernels
_shown: set[str] = set()
_log = logging.getLogger("harness.build")
BUILD_LOGS = CACHE_DIR / "build-logs"


def user_files(source: str) -> set[str]:
    """The files of a user's own code in a generated source: those its #line directives name
    (the samplers and kernel estimators mark the user's text so), less our own suites' files."""
    out = set()
    for name in _LINE_FILE.findall(source):
        try:
            if Path(name).resolve().is_relative_to(_PACKAGE):
                continue
        except (OSError, ValueError):
            pass
        out.add(name)
    return out


def report_build_log(spec: "KernelSpec", log: str, label: str, stream=None) -> list[str]:
    """What a successful build's compiler said: the diagnostics in the user's own files are
    shown (once a process, in the compiler's words: file:line:col: warning: ...); everything
    else, our kernels' warnings included, goes to the debug log (logger "harness.build") and to
    BUILD_LOGS/<hash>.log beside the build caches, for a developer. The lines shown."""
    log = log.strip()
    if not log:
        return []
    digest = hashlib.sha256((spec.source + "\0" + " ".join(spec.options())).encode()).hexdigest()[:16]
    _log.debug("%s: the compiler said (kept in %s):\n%s", label, BUILD_LOGS / f"{digest}.log", log)
    try:
        write_atomic(BUILD_LOGS / f"{digest}.log", f"{label}\n{log}\n")
    except OSError:
        pass                               # a cache: its loss costs a developer a rebuild's look, no more
    mine = user_files(spec.source)
    shown = []
    for line in log.splitlines():
        m = _DIAGNOSTIC.match(line.strip())
        if not m or m.group(2) not in mine:
            continue
        kind = m.group(1) or m.group(5) or "warning"
        where = f"{m.group(2)}:{m.group(3)}:{m.group(4)}"
        text = f"{where}: {kind}: {m.group(6)}" if Path(m.group(2)).is_file() else f"{label}: {where}: {kind}: {m.group(6)}"
        if text not in _shown:
            _shown.add(text)
            shown.append(text)
    for text in shown:
        print(f"mc-harness: {text}", file=stream or sys.stderr)
    return shown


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
                    with _compiler_stderr(), _no_compiler_warning(self.cl):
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
            with _compiler_stderr(), _no_compiler_warning(cl):
                prg = cl.Program(self.context, spec.source).build(options=list(key[1]))
        except cl.RuntimeError as e:
            log = str(e)
            lines = [ln for ln in log.splitlines() if "error" in ln.lower() or "warning" in ln.lower()]
            raise BuildError(f"{label}: kernel failed to compile; the compiler said:\n  "
                             + "\n  ".join(lines[:20] or log.splitlines()[:20])) from None
        report_build_log(spec, prg.get_build_info(self.device, cl.program_build_info.LOG), label)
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
