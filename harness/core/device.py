"""OpenCL side: device choice, kernel specialisation (a KernelSpec per case), builds
memoised per context and cached across runs.

A case becomes generated OpenCL C (its expressions as inline functions) plus -D knobs for
kernels/integrals.cl; only what the case needs is compiled in.
"""
from __future__ import annotations

import hashlib
import os
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

from ..estimators.cases import Case
from .errors import BuildError, DeviceError

KERNEL_DIR = Path(__file__).resolve().parent.parent.parent / "kernels"
CACHE_DIR = Path(os.environ.get("MC_HARNESS_CACHE", Path.home() / ".cache" / "mc-harness"))
# PoCL reads this when the platform is first opened; our own directory keeps its cache ours.
os.environ.setdefault("POCL_CACHE_DIR", str(CACHE_DIR / "pocl"))

CHUNK = 4096                     # trials per work-item (moments.h)
MAX_STEPS = 1 << 20              # walks' safety cap (walks.cl): hitting it is counted and fails the case
LANES = {"float": 16, "double": 8}

_EST = {"uniform": 1, "stratified": 2, "importance": 3, "mis": 4, "control_variate": 5, "roulette": 6,
        "kernel": 7}
_DEFECT = {"": 0, "shared_sample": 1, "overlapping_strata": 2, "no_pdf_division": 3,
           "weights_above_one": 4, "independent_control": 5, "no_survival_division": 6, "scaled": 7}
_HEURISTIC = {"average": 1, "maximum": 2, "balance": 3, "power": 4}
_METHOD = {"truncated": 1, "roulette": 2, "collision": 3, "next_event": 4}
_WALK_DEFECT = {"": 0, "no_survival_division": 1, "source_twice": 2, "skips_last_vertex": 3}


def _headers_hash() -> str:
    h = hashlib.sha256()
    for p in sorted(KERNEL_DIR.glob("*")):
        if p.suffix in (".h", ".cl"):
            h.update(p.name.encode() + p.read_bytes())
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


_PRELUDE = "#include \"rng.h\"\n#include \"moments.h\"\n#include \"mathf.h\"\n"


def _lit(v: float, precision: str) -> str:
    r = repr(float(v))
    if "e" not in r and "." not in r and "inf" not in r:
        r += ".0"
    return r + ("f" if precision == "float" else "")


def case_functions(case: Case) -> list[tuple[str, str, object]]:
    """(name, arguments, expression) of every function the case's estimator calls: one list
    for the kernels and the C reference, which both define them with inline_function."""
    if case.estimator == "walk":
        out = [("source", "REALV x", case.walk_source), ("kern", "REALV x, REALV y", case.walk_kernel)]
        if case.walk_survival is not None:
            out.append(("survival", "REALV x", case.walk_survival))
        out += [("sampling_pdf", "REALV x, REALV y", case.sampling_pdf),
                ("sampling_sample", "REALV x, REALV u", case.sampling_sample)]
        if case.nee_pdf is not None:
            out += [("nee_pdf", "REALV x", case.nee_pdf), ("nee_sample", "REALV u", case.nee_sample)]
        return out
    out = []
    if case.integrand is not None:
        out.append(("integrand", "REALV x, REALV y" if case.dims == 2 else "REALV x", case.integrand))
    if case.estimator == "importance":
        out += [("pdf", "REALV x", case.pdf), ("sample", "REALV u", case.sample)]
    if case.estimator == "control_variate":
        out.append(("control", "REALV x", case.control))
    if case.estimator == "mis":
        for i, t in enumerate(case.techniques):
            out += [(f"pdf_{i}", "REALV x", t.pdf), (f"sample_{i}", "REALV u", t.sample)]
    return out


def inline_function(name: str, args: str, expr, precision: str) -> str:
    return f"static inline REALV {name}({args}) {{ return {expr.to_c(precision)}; }}"


def spec_for(case: Case) -> KernelSpec:
    """Specialise integrals.cl (or walks.cl) to one case."""
    if case.estimator == "walk":
        return _walk_spec(case)
    prec = case.precision
    if case.estimator == "stratified" and case.dims == 2:
        return _trial_spec(case, 1)     # N-rooks shuffles a permutation per trial
    if case.estimator == "kernel":
        # the user's code with REAL as the lane vector compiles where it has no branch on random
        # values; where it does not, the same code runs one lane at a time, on the same streams
        return _trial_spec(case, LANES[prec], fallback=_trial_spec(case, 1))
    return _trial_spec(case, LANES[prec])


def _trial_spec(case: Case, lanes: int, fallback: KernelSpec | None = None) -> KernelSpec:
    prec = case.precision
    fns = [inline_function(*f, prec) for f in case_functions(case)]
    if case.estimator == "mis":
        n = len(case.techniques)
        cases_n = " ".join(f"case {i}: return {t.samples};" for i, t in enumerate(case.techniques))
        cases_s = " ".join(f"case {i}: return sample_{i}(u);" for i in range(n))
        fills = " ".join(f"q[{i}] = (REAL){t.samples} * pdf_{i}(x);" for i, t in enumerate(case.techniques))
        fns.append(f"static inline int tech_samples(int i) {{ switch (i) {{ {cases_n} }} return 0; }}")
        fns.append(f"static inline REALV tech_sample(int i, REALV u) {{ switch (i) {{ {cases_s} }} return u; }}")
        fns.append(f"static inline void tech_pdfs(REALV x, REALV *q) {{ {fills} }}")
    if case.estimator == "kernel":
        # #line makes compiler messages point into the user's own source text
        real = "float" if prec == "float" else "double"
        fns.append(f"#undef REAL\n#define REAL REALV\nstatic inline REALV estimate(rng_t *rng) {{\n"
                   f'#line 1 "{case.id}.source"\n{case.source}\n}}\n#undef REAL\n#define REAL {real}')
    source = _PRELUDE + "\n".join(fns) + "\n#include \"integrals.cl\"\n"
    d: dict[str, str] = {
        "LANES": str(lanes),
        "REAL_IS_DOUBLE": "1" if prec == "double" else "0",
        "CHUNK": str(CHUNK),
        "ESTIMATOR": str(_EST[case.estimator]),
        "DEFECT": str(_DEFECT[case.defect]),
        "DIMS": str(case.dims),
        "SAMPLES": str(case.samples),
        "MATH_NATIVE": "1" if case.math == "native" else "0",
    }
    if case.defect == "scaled":
        d["DEFECT_SCALE"] = _lit(case.defect_size, "double")
    if case.estimator == "stratified":
        d["STRATA"] = str(case.strata)
    if case.estimator == "mis":
        d["N_TECH"] = str(len(case.techniques))
        d["HEURISTIC"] = str(_HEURISTIC[case.heuristic])
        d["BETA"] = _lit(case.beta, "double")
        d["BETA_IS_TWO"] = "1" if case.beta == 2 else "0"
    if case.estimator == "roulette":
        d["SURVIVAL"] = _lit(case.survival, "double")
    if case.estimator == "control_variate":
        from ..estimators.truth import integrate01  # J derived when the case does not give it
        J = case.control_integral if case.control_integral is not None else integrate01(case.control.to_numpy())[0]
        d["CONTROL_INTEGRAL"] = _lit(J, "double")
    return KernelSpec(source, tuple(d.items()), fallback=fallback)


def _walk_moves_matter(case: Case) -> bool:
    """Whether where a walk goes can change what it scores or how long it lives."""
    exprs = (case.walk_source, case.walk_kernel, case.walk_survival, case.sampling_pdf)
    return any(e is not None and e.variables for e in exprs)


LONG_WALK = 24     # expected steps from which a step accumulates only when some lane's walk ended


def _rough_walk_length(case: Case) -> float:
    """Steps per walk, roughly (survival averaged over [0,1]): a speed hint, never a result."""
    if case.method == "truncated":
        return float(case.depth)
    import numpy as np
    with np.errstate(all="ignore"):
        P = float(np.mean(np.broadcast_to(case.walk_survival.to_numpy("x")(np.linspace(0, 1, 65)), (65,))))
    return P / (1 - P) if P < 1 else float("inf")


def _walk_spec(case: Case) -> KernelSpec:
    prec = case.precision
    fns = [inline_function(*f, prec) for f in case_functions(case)]
    source = _PRELUDE + "\n".join(fns) + "\n#include \"walks.cl\"\n"
    d = {"LANES": str(LANES[prec]), "REAL_IS_DOUBLE": "1" if prec == "double" else "0", "CHUNK": str(CHUNK),
         "METHOD": str(_METHOD[case.method]), "DEPTH": str(case.depth), "AT": _lit(case.at, "double"),
         "DEFECT": str(_WALK_DEFECT[case.defect]), "MAX_STEPS": f"{MAX_STEPS}u",
         "NEEDS_DIRECTION": "1" if _walk_moves_matter(case) else "0",
         "ACC_WHEN_ENDED": "1" if _rough_walk_length(case) >= LONG_WALK else "0",
         "MATH_NATIVE": "1" if case.math == "native" else "0"}
    spec = KernelSpec(source, tuple(d.items()), entry="run_walks", words=28)
    # the compress path (moments.h) uses clang's x86 builtins; a compiler that refuses them
    # still runs the walks, accumulating as they go
    return replace(spec, fallback=replace(spec, defines=spec.defines + (("MCH_COMPRESS", "0"),)))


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
        self._compresses: dict[tuple, bool] = {}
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

    def compresses(self, spec: KernelSpec) -> bool:
        """Whether spec's kernel takes moments.h's compress path, as this device's compiler
        decides it (MCH_CAN_COMPRESS: AVX-512 F and DQ, full-width lanes)."""
        d = dict(spec.defines)
        key = (d["LANES"], d.get("REAL_IS_DOUBLE", "0"), d.get("MCH_COMPRESS"))
        if key not in self._compresses:
            src = '#include "rng.h"\n#include "moments.h"\n#if !MCH_COMPRESS\n#error no\n#endif\n__kernel void k(void) {}\n'
            opts = [f"-I{KERNEL_DIR}", f"-DLANES={key[0]}", f"-DREAL_IS_DOUBLE={key[1]}"] + \
                ([f"-DMCH_COMPRESS={key[2]}"] if key[2] is not None else [])
            try:
                with _quiet_stderr(True):
                    self.cl.Program(self.context, src).build(options=opts)
                self._compresses[key] = True
            except self.cl.RuntimeError:
                self._compresses[key] = False
        return self._compresses[key]

    def walk_moments(self, spec: KernelSpec) -> str:
        """How a walk kernel takes its moments: "compressed" (ended walks appended, moments at
        the end) or "accumulated" (on every step)."""
        return "compressed" if self.compresses(spec) else "accumulated"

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

    def program(self, case: Case) -> tuple[KernelSpec, object]:
        """The spec that runs the case and its program: spec_for's, or its fallback where
        that does not compile (a user kernel that branches on random values)."""
        spec = spec_for(case)
        while True:
            key = (spec.source, tuple(spec.options()))
            if spec.fallback is None or key not in self._failed:
                try:
                    with _quiet_stderr(spec.fallback is not None):
                        return spec, self.build(spec, case.where)
                except BuildError:
                    if spec.fallback is None:
                        raise
                    with self._lock:
                        self._failed.add(key)
            spec = spec.fallback

    def build_all(self, cases: list[Case], workers: int = 2) -> None:
        """Warm the memo in parallel (PoCL compiles release the GIL)."""
        todo = {(s.source, tuple(s.options())): c for c in cases for s in [spec_for(c)]}
        with ThreadPoolExecutor(max_workers=workers) as ex:
            for f in [ex.submit(self.program, c) for c in todo.values()]:
                f.result()
