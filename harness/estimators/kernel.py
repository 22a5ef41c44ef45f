"""A case's kernel: generated OpenCL C (its expressions as inline functions) plus -D knobs
for kernels/integrals.cl or kernels/walks.cl; only what the case needs is compiled in.
"""
from __future__ import annotations

from dataclasses import replace

from ..core.device import CHUNK, KernelSpec
from .abi import DEFECT, EST, HEURISTIC, MAX_STEPS, WALK_DEFECT, WALK_METHOD, WALK_WORDS
from .cases import Case

LANES = {"float": 16, "double": 8}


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
        "ESTIMATOR": str(EST[case.estimator]),
        "DEFECT": str(DEFECT[case.defect]),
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
        d["HEURISTIC"] = str(HEURISTIC[case.heuristic])
        d["BETA"] = _lit(case.beta, "double")
        d["BETA_IS_TWO"] = "1" if case.beta == 2 else "0"
    if case.estimator == "roulette":
        d["SURVIVAL"] = _lit(case.survival, "double")
    if case.estimator == "control_variate":
        from .truth import integrate01  # J derived when the case does not give it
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
    # walks.h first: what a step draws sizes rng.h's buffer
    source = "#include \"walks.h\"\n" + _PRELUDE + "\n".join(fns) + "\n#include \"walks.cl\"\n"
    d = {"LANES": str(LANES[prec]), "REAL_IS_DOUBLE": "1" if prec == "double" else "0", "CHUNK": str(CHUNK),
         "METHOD": str(WALK_METHOD[case.method]), "DEPTH": str(case.depth), "AT": _lit(case.at, "double"),
         "DEFECT": str(WALK_DEFECT[case.defect]), "MAX_STEPS": f"{MAX_STEPS}u",
         "NEEDS_DIRECTION": "1" if _walk_moves_matter(case) else "0",
         "ACC_WHEN_ENDED": "1" if _rough_walk_length(case) >= LONG_WALK else "0",
         "MATH_NATIVE": "1" if case.math == "native" else "0"}
    spec = KernelSpec(source, tuple(d.items()), entry="run_walks", words=WALK_WORDS)
    # the compress path (moments.h) uses clang's x86 builtins; a compiler that refuses them
    # still runs the walks, accumulating as they go
    return replace(spec, fallback=replace(spec, defines=spec.defines + (("MCH_COMPRESS", "0"),)))
