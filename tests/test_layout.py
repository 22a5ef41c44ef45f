"""The package's shape: no import cycles (function-level imports count: they only hide one),
`statistics` free of OpenCL, and the rooms reached through the family interface only."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("harness", "reports")


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """The package modules `name` imports anywhere in its file. Its own ancestor packages are
    not edges: they are initialised before it, whatever it imports from them."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[:len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            if t in known and t != name and not name.startswith(t + "."):
                out.add(t)
    return out


def import_graph() -> dict[str, set[str]]:
    files = {_module(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    known = set(files)
    return {m: _imports(p, m, known) for m, p in files.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (c := visit(n)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


@pytest.mark.parametrize("module", ["harness.core.statistics", "harness.core.moments"])
def test_statistics_never_reach_opencl(module):
    """What statistics imports, transitively, never includes the device."""
    graph = import_graph()
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph.get(m, ()))
    assert "harness.core.device" not in seen
    src = "".join((ROOT / (m.replace(".", "/") + ".py")).read_text() for m in seen)
    assert "pyopencl" not in src


HALLWAY = ("harness.session", "harness.pipeline", "harness.executors", "harness.results", "harness.calibrate")


@pytest.mark.parametrize("module", HALLWAY)
def test_the_hallway_never_asks_which_family(module):
    """The session, pipeline, executors, results and calibration reach a family's run, truth and
    verdicts only through its Family object (harness/families.py), never by name."""
    src = (ROOT / (module.replace(".", "/") + ".py")).read_text()
    for word in ("is_transport", "TransportVerdict", "TransportCase", "transport.", '"transport"', "CaseVerdict"):
        assert word not in src, f"{module} names {word!r}"


def test_every_family_implements_the_interface():
    from harness.core.family import Family
    from harness.families import FAMILIES, family_named
    assert FAMILIES and all(isinstance(f, Family) for f in FAMILIES)
    names = [e for f in FAMILIES for e in f.estimators]
    assert len(names) == len(set(names)), "an estimator name belongs to two families"
    assert all(family_named(e).estimators.count(e) == 1 for e in names)

    class Half:                     # what the check would say of a family missing a stage
        name, estimators, not_sequential = "half", ("half",), None

        def parse(self, table, where, base): ...
    assert not isinstance(Half(), Family)
