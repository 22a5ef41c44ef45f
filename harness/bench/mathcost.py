"""What float maths costs in accuracy: the largest error, in ulps of the float result, of
kernels/mathf.h's functions, PoCL's builtins and their native_ versions against double, over
ranges that reach mathf.h's fallback. Tests bound it (tests/core/test_mathf.py); the benchmark
reports it beside the speed of math = "native"."""
from __future__ import annotations

import numpy as np

from ..core.device import KERNEL_DIR

N_POINTS = 1 << 20
TRIG_RANGES = (4.0, 100.0, 65536.0, 1e7)
POW_RANGES = (((1e-3, 10.0), (-3.0, 3.0)), ((1e-30, 1e30), (-1.0, 1.0)), ((0.0, 2.0), (0.5, 2.5)))
EXP_RANGE, LOG_RANGE, SQRT_RANGE = (-80.0, 80.0), (1e-30, 1e30), (0.0, 1e30)


def program(device, lanes: int = 16):
    import pyopencl as cl
    src = (KERNEL_DIR / "mathf_test.cl").read_text()
    return cl.Program(device.context, src).build([f"-I{KERNEL_DIR}", f"-DLANES={lanes}", "-DREAL_IS_DOUBLE=0"])


def evaluate(device, prg, lanes: int, name: str, x, y=None) -> np.ndarray:
    """name(x[, y]) in float on the device, name one of mathf_test.cl's f_* kernels."""
    import pyopencl as cl
    x = np.ascontiguousarray(x, np.float32)
    y = np.zeros_like(x) if y is None else np.ascontiguousarray(y, np.float32)
    mf = cl.mem_flags
    bx = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x)
    by = cl.Buffer(device.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=y)
    out = np.empty_like(x)
    bo = cl.Buffer(device.context, mf.WRITE_ONLY, out.nbytes)
    cl.Kernel(prg, "f_" + name)(device.queue, (x.size // lanes,), None, bx, by, bo)
    cl.enqueue_copy(device.queue, out, bo)
    return out


def ulps(got: np.ndarray, exact: np.ndarray) -> float:
    """max |got - exact| in units of the float spacing at exact."""
    spacing = np.spacing(np.abs(exact.astype(np.float32))).astype(np.float64)
    return float(np.max(np.abs(got.astype(np.float64) - exact) / spacing))


def trig_points(rng: np.random.Generator, hi: float, n: int = N_POINTS) -> np.ndarray:
    """Uniform in [-hi, hi], a quarter of them at float multiples of pi/2, where reduction loses most."""
    x = rng.uniform(-hi, hi, n).astype(np.float32)
    k = rng.integers(-int(hi / 1.6), int(hi / 1.6) + 1, n // 4)
    x[: n // 4] = (k * (np.pi / 2)).astype(np.float32)
    return x


def table(device, n: int = N_POINTS, lanes: int = 16) -> list[dict]:
    """One row per function and range: max ulps of the mch_ (accurate), builtin and native_ versions."""
    prg = program(device, lanes)
    rng = np.random.default_rng(1)
    rows = []

    def row(fn, rng_text, x, y, exact, names):
        got = {k: ulps(evaluate(device, prg, lanes, nm, x, y), exact) for k, nm in names.items()}
        rows.append({"function": fn, "range": rng_text, **got})

    for fn in ("sin", "cos", "tan"):
        for hi in TRIG_RANGES:
            x = trig_points(rng, hi, n)
            row(fn, f"|x| ≤ {hi:g}", x, None, getattr(np, fn)(x.astype(np.float64)),
                {"accurate": "mch_" + fn, "builtin": fn, "native": "native_" + fn})
    for (xl, xh), (yl, yh) in POW_RANGES:
        x = rng.uniform(xl, xh, n).astype(np.float32)
        y = rng.uniform(yl, yh, n).astype(np.float32)
        row("pow", f"x ∈ [{xl:g}, {xh:g}], y ∈ [{yl:g}, {yh:g}]", x, y,
            np.power(x.astype(np.float64), y.astype(np.float64)),
            {"accurate": "mch_pow", "builtin": "pow", "native": "native_powr"})
    for fn, (lo, hi), npf in (("exp", EXP_RANGE, np.exp), ("log", LOG_RANGE, np.log), ("sqrt", SQRT_RANGE, np.sqrt)):
        x = (rng.uniform(lo, hi, n) if fn == "exp" else np.exp(rng.uniform(np.log(max(lo, 1e-30)), np.log(hi), n)))
        x = x.astype(np.float32)
        row(fn, f"x ∈ [{lo:g}, {hi:g}]", x, None, npf(x.astype(np.float64)),
            {"accurate": fn, "builtin": fn, "native": "native_" + fn})
    return rows
