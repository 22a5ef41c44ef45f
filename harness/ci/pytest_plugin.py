"""mc-harness in your own pytest suite.

Registered as the pytest plugin `mc_harness` (entry point `pytest11`), or load it with
`-p harness.ci.pytest_plugin`. It gives importable helpers and a fixture, `mc_harness`, with the
same methods bound to the session's options:

    from harness.ci.pytest_plugin import assert_unbiased, assert_variance, check_case, check_kernel, run_suite

    def test_my_sampler():
        assert_unbiased(my_estimates(1 << 20), mean=0.25)          # a NumPy array
        assert_unbiased(lambda i, seed: my_batch(i, seed), mean=0.25)   # 64 batches from (batch_index, seed)
        assert_variance(my_estimates(1 << 20), variance=1 / 80)

    def test_case():
        check_case({"estimator": "importance", "integrand": "x**2", "pdf": "2*x", "sample": "sqrt(u)"})

    def test_kernel():
        check_kernel("REAL u = next_uniform(rng); return u * u;", mean=1 / 3, variance=4 / 45)

    def test_suite():
        run_suite("tests/cases.toml")

Each helper runs the harness's own checks (verdicts.examine, Holm over the checks of that one
assertion at α) and raises `HarnessCheckFailed` (an AssertionError) naming what differed by how
much: the mean against the expected, their difference (absolute and relative), t, p against α,
and the detectable bias at that α; the variance ratio and its z; or the case's reasons.

Options:
  --harness-seed S     seed for check_case/check_kernel/run_suite and for generators (default: the harness's)
  --harness-alpha A    α of every assertion (default 0.01); an explicit alpha= argument wins
  --harness-holm       collect the p-value of every check of the session. Each assertion still
                       decides at its own α, and
                       the end of the session lists every check with its Holm-adjusted p-value
                       over the session at --harness-alpha, and which would fail after Holm.
  --harness-holm-gate  the same collection, but assertions do not fail on a p-value at all (non-finite values,
                       unverifiable variances and case reasons without a p-value still fail);
                       the session fails (exit 1) if Holm over the session rejects any check,
                       and the rejected ones are listed. Holm is over one process's checks:
                       with pytest-xdist each worker is its own family.
"""
from __future__ import annotations

import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reports.views import _g, view_of

DEFAULT_BATCHES = 64


class HarnessCheckFailed(AssertionError):
    """A harness check failed; `.result` holds the case's JSON dict (as `run --json` writes it)."""

    def __init__(self, message: str, result: dict[str, Any] | None = None):
        super().__init__(message)
        self.result = result


@dataclass
class Record:
    test: str
    check: str
    p_value: float
    message: str


@dataclass
class _State:
    seed: int
    alpha: float
    holm: str | None = None               # None | "report" | "gate"
    records: list[Record] = field(default_factory=list)
    holm_result: list[tuple[Record, float, bool]] | None = None


_STACK: list[_State] = []     # one per configured pytest session (pytester nests them)
_DEVICE = None


def _state() -> _State:
    if _STACK:
        return _STACK[-1]
    from ..estimators.run import DEFAULT_SEED
    from ..pipeline import DEFAULT_ALPHA
    return _State(DEFAULT_SEED, DEFAULT_ALPHA)


def _device():
    global _DEVICE
    if _DEVICE is None:
        from ..core.device import Device
        _DEVICE = Device()
    return _DEVICE


def _current_test() -> str:
    t = os.environ.get("PYTEST_CURRENT_TEST", "")
    return t.rsplit(" (", 1)[0] if t else "(outside a test)"


def _record_and_decide(case: dict[str, Any], alpha: float, what: str) -> dict[str, Any]:
    """Record the case's p-valued checks for the session's Holm, and raise if the case fails
    (in gate mode, not on p-values alone). A case that expects to fail (a broken twin) is
    decided by its verdict: caught, it passes; its checks are not under the null, so they stay
    out of the session's Holm."""
    __tracebackhide__ = True
    st = _state()
    test = _current_test()
    twin = case.get("expect") == "fail"
    for k in case["checks"]:
        if k.get("p_value") is not None and st.holm and not twin:
            st.records.append(Record(test, f"{case['id']}:{k['name']}", float(k["p_value"]), k.get("reason", "")))
    failed = [] if twin else [k for k in case["checks"] if k.get("outcome") == "fail"]
    if not failed and case["verdict"] == "fail":        # expect = "fail", and nothing caught it
        failed = [{"name": "expect", "reason": case["reasons"][0]}]
    if st.holm == "gate":                                # p-values are decided by Holm at the end
        failed = [k for k in failed if k.get("p_value") is None]
    if failed:
        raise HarnessCheckFailed(_message(case, failed, alpha, what), case)
    return case


def _message(case: dict[str, Any], failed: list[dict[str, Any]], alpha: float, what: str) -> str:
    from ..core.jsonio import read_number
    view = view_of(case)
    n, unit = view.count(case)
    lines = [f"{what} {case['id']!r} failed at α = {alpha:g} ({n} {unit}):"]
    for k in failed:
        name = k["name"]
        if name == "bias" and case.get("mean") is not None:
            m, e, se = (read_number(case.get(x)) for x in ("mean", "expected_mean", "std_error"))
            if case.get("estimator_mean") is not None:
                e = read_number(case["estimator_mean"])
            d = m - e
            rel = f" ({100 * d / abs(e):+.3g} %)" if e else ""
            det = read_number(case.get("detectable_bias"))
            lines.append(f"  bias: mean {_g(m, 9)} ± {_g(se, 3)} vs expected {_g(e, 9)}: differs by {d:+.4g}{rel}, "
                         f"z = {d / se if se > 0 else math.inf:+.2f}, p = {_g(k.get('p_value'), 3)} "
                         f"(Holm over the assertion's checks: {_g(k.get('adjusted_p_value'), 3)}) < α = {alpha:g}; "
                         f"the smallest bias this run detects (80 % power) is {_g(det, 3)}"
                         + (f" ({100 * det / abs(e):.3g} %)" if e and math.isfinite(det) else ""))
        else:
            lines.append(f"  {name}: {k.get('reason', '')}")
    if where := view.where(case):
        lines.append(f"  map: {where}")
    return "\n".join(lines)


def _values(samples: Any, batches: int, seed: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    from .samples import batched
    if callable(samples):
        return batched(samples, batches, _state().seed if seed is None else seed)
    return np.asarray(samples), None


def _check_values(samples: Any, mean: float | None, variance: float | None, alpha: float | None, checks: tuple[str, ...],
                  name: str | None, batches: int, seed: int | None, what: str) -> dict[str, Any]:
    __tracebackhide__ = True
    from .samples import examine_values, values_result
    alpha = _state().alpha if alpha is None else alpha
    values, starts = _values(samples, batches, seed)
    if mean is None:      # a variance check alone: the moments are taken about the values' own mean
        mean = float(np.nanmean(np.asarray(values, dtype=np.float64)))
    cid = name or _slug(_current_test())
    v = examine_values(values, mean, variance, alpha=alpha, case_id=cid, where=what, starts=starts, checks=checks)
    case = values_result(v, alpha=alpha, command=["pytest", _current_test()], target=_current_test())["cases"][0]
    return _record_and_decide(case, alpha, what)


def assert_unbiased(samples: Any, mean: float, *, alpha: float | None = None, name: str | None = None,
                    batches: int = DEFAULT_BATCHES, seed: int | None = None, variance: float | None = None) -> dict:
    """The bias check (and the finite check) on values your code produced: Student's t on 64
    batch means of consecutive values against `mean`, at `alpha`. `samples`: a 1-D array, or
    a callable generate(batch_index, seed) -> 1-D array called for batch_index in
    range(batches), each batch one batch of the test. `variance=inf` refers the test to stable
    batch means (a heavy tail). Returns the case's JSON dict; raises HarnessCheckFailed."""
    __tracebackhide__ = True
    return _check_values(samples, mean, variance if variance is not None and math.isinf(variance) else None,
                         alpha, ("finite", "bias"), name, batches, seed, "unbiased")


def assert_variance(samples: Any, variance: float, *, mean: float | None = None, alpha: float | None = None,
                    name: str | None = None, batches: int = DEFAULT_BATCHES, seed: int | None = None) -> dict:
    """The variance check (and the finite check): the sample variance of one value against
    `variance`, with an interval on log s² from the sample kurtosis; a tail too heavy to verify
    the variance fails as unverifiable. Values must be independent."""
    __tracebackhide__ = True
    return _check_values(samples, mean, variance, alpha, ("finite", "variance"), name, batches, seed, "variance")


def assert_samples(samples: Any, mean: float, variance: float | None = None, *, alpha: float | None = None,
                   name: str | None = None, batches: int = DEFAULT_BATCHES, seed: int | None = None) -> dict:
    """Every check of `check-samples` (finite, bias, variance if given), Holm over them at alpha."""
    __tracebackhide__ = True
    return _check_values(samples, mean, variance, alpha, ("finite", "bias", "variance"), name, batches, seed,
                         "samples")


def _slug(s: str) -> str:
    s = s.rsplit("::", 1)[-1] if "::" in s else s
    return re.sub(r"[^A-Za-z0-9_.\-\[\]]+", "-", s).strip("-") or "case"


def _toml_key(k: Any) -> str:
    import json
    k = str(k)
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    import json
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else "nan" if math.isnan(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)       # JSON string escapes are TOML basic-string escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} in a case table")


def case_toml(tables: list[dict[str, Any]]) -> str:
    out = []
    for t in tables:
        out.append("[[case]]")
        out += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in t.items()]
        out.append("")
    return "\n".join(out)


def _run(targets: list[str], trials: int | None, seed: int | None, alpha: float | None,
         label: tuple[str, str] | None = None) -> dict[str, Any]:
    """session.run on the session's device; bad input (exit code 2, 3, 4 in the CLI) fails the
    test with the harness's one-line message alone."""
    __tracebackhide__ = True
    from .. import session
    from ..core.errors import HarnessError
    st = _state()
    try:
        return session.run(targets, trials=trials, seed=st.seed if seed is None else seed,
                           alpha=st.alpha if alpha is None else alpha, device=_device(),
                           command=["pytest", _current_test()])
    except HarnessError as e:
        msg = str(e).replace(*label) if label else str(e)
    import pytest
    pytest.fail(f"mc-harness: {msg}", pytrace=False)     # outside the except: no chained traceback


def _decide_run(result: dict[str, Any], what: str, reproduce: str | None = None) -> dict[str, Any]:
    __tracebackhide__ = True
    alpha = result["harness"]["alpha"]
    errors = []
    for c in result["cases"]:
        try:
            _record_and_decide(c, alpha, what)
        except HarnessCheckFailed as e:
            errors.append(str(e))
    if errors:
        h = result["harness"]
        how = reproduce or f"python -m harness run {' '.join(h['targets'])}"
        raise HarnessCheckFailed("\n".join(errors) + f"\n(seed {h['seed']}, Holm over {h['family_size']} checks; "
                                 f"reproduce: {how} --seed {h['seed']} --alpha {alpha:g})", result)
    return result


def check_case(table: dict[str, Any], *, trials: int | None = None, seed: int | None = None,
               alpha: float | None = None) -> dict[str, Any]:
    """A case table as in a case file (id optional: the test's name), run on the device and
    asserted. Returns the case's JSON dict."""
    __tracebackhide__ = True
    table = dict(table)
    table.setdefault("id", _slug(_current_test()))
    scene = table.get("scene")
    if isinstance(scene, str) and scene.endswith(".toml") and not Path(scene).is_absolute():
        table["scene"] = str(Path(scene).resolve())      # relative to the test's directory, not the temp file's
    text = case_toml([table])
    with tempfile.TemporaryDirectory(prefix="mc-harness-") as d:
        path = Path(d) / "case.toml"
        path.write_text(text, encoding="utf-8")
        result = _run([str(path)], trials, seed, alpha, label=(str(path), "check_case table"))
    for c in result["cases"]:
        c["target"] = "check_case"
    how = f"save as case.toml:\n{text}\nand run python -m harness run case.toml" + (f" --trials {trials}" if trials else "")
    return _decide_run(result, "case", how)["cases"][0]


def check_kernel(source: str, mean: float, variance: float | None = None, **fields: Any) -> dict[str, Any]:
    """Your own OpenCL C, the body of `REAL estimate(rng_t *rng)` (next_uniform(rng) draws a
    uniform), run as a `kernel` case against `mean` (and `variance`); other case fields
    (samples, precision, id, trials, ...) as keywords; seed and alpha too."""
    __tracebackhide__ = True
    run_kw = {k: fields.pop(k) for k in ("seed", "alpha") if k in fields}
    table = {"estimator": "kernel", "source": source, "mean": float(mean), **fields}
    if variance is not None:
        table["variance"] = float(variance)
    trials = table.pop("trials", None)
    return check_case(table, trials=trials, **run_kw)


def run_suite(target: str | os.PathLike, *, trials: int | None = None, seed: int | None = None,
              alpha: float | None = None) -> dict[str, Any]:
    """A case file (or built-in suite) run as `python -m harness run` would; fails if any case
    fails, listing each. Returns the result dict (the JSON `run --json` writes)."""
    __tracebackhide__ = True
    return _decide_run(_run([str(target)], trials, seed, alpha), "suite case")


class Harness:
    """The `mc_harness` fixture: the helpers, with the session's seed and α."""
    assert_unbiased = staticmethod(assert_unbiased)
    assert_variance = staticmethod(assert_variance)
    assert_samples = staticmethod(assert_samples)
    check_case = staticmethod(check_case)
    check_kernel = staticmethod(check_kernel)
    run_suite = staticmethod(run_suite)

    @property
    def seed(self) -> int:
        return _state().seed

    @property
    def alpha(self) -> float:
        return _state().alpha


# ---- pytest hooks -------------------------------------------------------------------------

def pytest_addoption(parser) -> None:
    from ..estimators.run import DEFAULT_SEED
    g = parser.getgroup("mc-harness", "mc-harness statistical checks")
    g.addoption("--harness-seed", type=lambda s: int(s, 0), default=DEFAULT_SEED,
                help=f"seed of harness runs and generators (default {DEFAULT_SEED})")
    g.addoption("--harness-alpha", type=float, default=0.01, help="α of every harness assertion (default 0.01)")
    g.addoption("--harness-holm", action="store_const", const="report", default=None,
                help="Holm over every harness check of the session: list at the end which checks would fail "
                     "after Holm at --harness-alpha (each assertion still decides at its own α)")
    g.addoption("--harness-holm-gate", dest="harness_holm", action="store_const", const="gate",
                help="Holm over the session decides instead: assertions do not fail on a p-value, and the session "
                     "fails (exit 1) if Holm rejects any check")


def pytest_configure(config) -> None:
    alpha = config.getoption("--harness-alpha")
    if not 0 < alpha < 1:
        import pytest
        raise pytest.UsageError(f"--harness-alpha must be in (0, 1), got {alpha}")
    # pyopencl warns on any compiler output (PoCL's notes): noise in a user's test log
    config.addinivalue_line("filterwarnings", "ignore:Non-empty compiler output")
    _STACK.append(_State(config.getoption("--harness-seed"), alpha, config.getoption("harness_holm")))
    config.stash[_KEY] = _STACK[-1]


def pytest_unconfigure(config) -> None:
    st = config.stash.get(_KEY, None)
    if st is not None and st in _STACK:
        _STACK.remove(st)


def pytest_sessionfinish(session, exitstatus) -> None:
    st = session.config.stash.get(_KEY, None)
    if st is None or not st.holm or not st.records:
        return
    from ..core.statistics import holm
    rejected, adjusted = holm([r.p_value for r in st.records], st.alpha)
    st.holm_result = list(zip(st.records, adjusted, rejected))
    if st.holm == "gate" and any(rejected) and session.exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    st = config.stash.get(_KEY, None)
    if st is None or not st.holm:
        return
    tr = terminalreporter
    tr.section("mc-harness: Holm over the session")
    if not st.holm_result:
        tr.write_line("no harness checks with a p-value ran")
        return
    rows = sorted(st.holm_result, key=lambda r: r[0].p_value)
    n_rej = sum(r[2] for r in rows)
    raw = sum(r[0].p_value <= st.alpha for r in rows)
    tr.write_line(f"{len(rows)} checks, family-wise α = {st.alpha:g}: {n_rej} rejected after Holm"
                  f" ({raw} at their own level α)" + ("; mode gate: the session fails" if st.holm == "gate" and n_rej
                                                      else ""))
    for rec, adj, rej in rows:
        mark = "✘ FAIL after Holm" if rej else ("~ fails alone, passes after Holm" if rec.p_value <= st.alpha else "✔")
        tr.write_line(f"  {mark:32s} p = {rec.p_value:.3g}, Holm p = {adj:.3g}  {rec.test} [{rec.check}]")


try:
    import pytest as _pytest

    _KEY = _pytest.StashKey[_State]()

    @_pytest.fixture
    def mc_harness() -> Harness:
        """mc-harness's helpers with the session's --harness-seed and --harness-alpha."""
        return Harness()
except ImportError:  # pragma: no cover - the helpers work without pytest's hooks
    _KEY = None
