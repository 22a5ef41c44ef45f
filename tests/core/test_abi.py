"""The kernels' ABI has one source, the Python tables: the generated headers must be current,
no kernel may define one of their names again, and each table must match what the case and
scene parsers accept."""
import re

import pytest

from harness.core.device import KERNEL_DIR
from harness.estimators import abi as est_abi
from harness.transport import abi as tr_abi

HEADERS = [(est_abi, KERNEL_DIR / "abi.h"), (tr_abi, KERNEL_DIR / "transport" / "abi.h")]
DEFINE = re.compile(r"^\s*#\s*define\s+([A-Za-z_]\w*)", re.M)


def _kernel_sources():
    generated = {p.resolve() for _, p in HEADERS}
    return {p: p.read_text() for p in sorted(KERNEL_DIR.rglob("*")) if p.suffix in (".h", ".cl")
            and p.resolve() not in generated}


@pytest.mark.parametrize("module, path", HEADERS, ids=["kernels/abi.h", "kernels/transport/abi.h"])
def test_generated_header_is_current(module, path):
    assert path.read_text() == module.header(), (
        f"{path} differs from the tables of {module.__name__}: run `python -m {module.__name__}` and commit both")


def test_no_kernel_defines_an_abi_name_again():
    """Codes and layouts are defined nowhere else; a knob's default nowhere else in its
    header's folder (METHOD and DEFECT are the integrals' and walks' knobs too, with their own)."""
    sources = _kernel_sources()
    again = []
    for _, header in HEADERS:
        text = header.read_text()
        knobs = set(re.findall(r"^#ifndef (\w+)", text, re.M)) - {"MCH_ABI_H", "MCH_TRANSPORT_ABI_H"}
        names = set(DEFINE.findall(text)) - knobs - {"MCH_ABI_H", "MCH_TRANSPORT_ABI_H"}
        for p, src in sources.items():
            mine = knobs if p.is_relative_to(header.parent) else set()
            again += [f"{p.relative_to(KERNEL_DIR)}: {n}" for n in DEFINE.findall(src) if n in names | mine]
    assert not again, f"defined in a generated abi.h and again by hand (take it from abi.h): {again}"


@pytest.mark.parametrize("prefix, table, host_only", [
    ("TDEFECT_", tr_abi.DEFECTS, tr_abi.HOST_DEFECTS),
    ("DEFECT_", est_abi.DEFECT, ()),
    ("WDEFECT_", est_abi.WALK_DEFECT, ())])
def test_every_defect_has_kernel_code(prefix, table, host_only):
    """A broken twin the host can ask for is one the kernels implement (or the host plants)."""
    text = "\n".join(_kernel_sources().values())
    missing = [d for d in table if d and d not in host_only and not re.search(rf"\b{prefix}{d.upper()}\b", text)]
    assert not missing, f"defects in the Python table that no kernel tests for: {missing}"


def test_tables_match_what_cases_accept():
    from harness.estimators import cases
    from harness.transport import scene
    assert set(cases.ESTIMATORS) - {"walk"} == set(est_abi.EST)
    assert tuple(cases.WALK_METHODS) == tuple(est_abi.WALK_METHOD)
    assert tuple(cases.HEURISTICS) == tuple(est_abi.HEURISTIC)
    assert {d for e, ds in cases.DEFECTS.items() if e != "walk" for d in ds} == set(est_abi.DEFECT) - {""}
    assert set(cases.DEFECTS["walk"]) == set(est_abi.WALK_DEFECT) - {""}
    assert tuple(scene.METHODS) == tuple(tr_abi.METHOD_CODE)
    assert tuple(scene.MIS) == tuple(tr_abi.MIS_CODE)
    assert tuple(scene.BSDFS) == tuple(tr_abi.BSDF)
    assert sorted(est_abi.MOMENT_AT.values()) == list(range(est_abi.WORDS))

