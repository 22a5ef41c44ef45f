"""Random walks: the Nyström truth against closed forms and simulation, the load-time
checks, the safety cap, and the built-in suites end to end."""
import json
import math
import textwrap
from dataclasses import replace

import numpy as np
import pytest

from harness.estimators import kernel
from harness.bench.numpy_ref import numpy_walks
from harness.case_files import load
from harness.core.errors import CaseError
from harness.estimators.run import run_case
from harness.estimators.truth import check_theory, derive
from harness.estimators.verdicts import examine

from tests.helpers import catching_check, cli, variance_with_se


def walk(tmp_path, **fields):
    base = {"id": "w", "estimator": "walk", "source": "1", "kernel": "0.5", "at": 0.3, "method": "collision",
            "survival": 0.5, "sampling": {"pdf": "1", "sample": "u"}}
    base.update(fields)
    base = {k: v for k, v in base.items() if v is not None}
    lines = ["[[case]]"]
    for k, v in base.items():
        if isinstance(v, dict):
            v = "{ " + ", ".join(f'{a} = "{b}"' for a, b in v.items()) + " }"
        elif isinstance(v, str):
            v = f'"{v}"'
        lines.append(f"{k} = {v}")
    p = tmp_path / "w.toml"
    p.write_text("\n".join(lines) + "\n")
    return load(p).cases[0]


@pytest.mark.parametrize("c", [0.3, 0.9, 0.99])
def test_constant_kernel_closed_forms(tmp_path, c):
    t = derive(walk(tmp_path, kernel=str(c), survival=c))
    f = 1 / (1 - c)
    assert t.mean == pytest.approx(f, rel=1e-12)
    # collision walk: m = 2f − 1 + c m
    assert t.variance == pytest.approx((2 * f - 1) / (1 - c) - f * f, rel=1e-10)
    assert t.mean_steps == pytest.approx(c / (1 - c), rel=1e-10)
    # weighted roulette with P: m = 2f − 1 + (c²/P) m
    P = 0.995          # c²/P < 1: finite second moment
    t = derive(walk(tmp_path, kernel=str(c), survival=P, method="roulette", sampling=None))
    assert t.variance == pytest.approx((2 * f - 1) / (1 - c * c / P) - f * f, rel=1e-10)
    t = derive(walk(tmp_path, kernel=str(c), survival=None, method="truncated", depth=4, sampling=None))
    assert t.estimator_mean == pytest.approx(sum(c ** i for i in range(5)), rel=1e-12)


def test_tail_exponent_of_an_infinite_variance_walk(tmp_path):
    """Weights K/P = 0.5/0.2 = 2.5 per step, survival 0.2: P(X > 2.5^k) ~ 0.2^k, so the tail
    index solves 0.2 · 2.5^s = 1 (Kesten): s = ln 5 / ln 2.5. A finite-variance walk has none."""
    t = derive(walk(tmp_path, kernel="0.5", survival=0.2, method="roulette", sampling=None))
    assert math.isinf(t.variance) and t.tail_exponent == pytest.approx(math.log(5) / math.log(2.5), rel=1e-6)
    assert derive(walk(tmp_path, kernel="0.5", survival=0.5, method="roulette", sampling=None)).tail_exponent is None


def test_infinite_variance_walk_bias_check_holds_its_level_and_finds_a_bias(tmp_path, device):
    """The built-in infinite-variance walk over 200 seeds: Student's t alarmed on 9 % of them at
    5 % (400 seeds, all on the low side); referred to stable batch means with the theory's tail
    index it stays near the level. Its broken twin, claiming a mean 10 % too high, is caught."""
    c = walk(tmp_path, kernel="0.5", survival=0.2, method="roulette", sampling=None)
    t = derive(c)
    p = [examine(run_case(device, c, t, 1 << 20, s)).bias.p_value for s in range(1, 201)]
    assert np.mean(np.array(p) < 0.05) <= 0.08
    wrong = replace(t, mean=t.mean * 1.1)
    v = examine(run_case(device, c, wrong, 1 << 22, 1))
    assert v.bias.stable_alpha == pytest.approx(1.75) and v.bias.p_value < 1e-3


def test_separable_kernel_closed_form(tmp_path):
    # f = x + λ x a with a = ∫ y f = 1/3 + λ a/3
    lam = 1.5
    t = derive(walk(tmp_path, source="x", kernel=f"{lam}*x*y", at=0.6, method="roulette", survival=0.8,
                    sampling={"pdf": "2*y", "sample": "sqrt(u)"}))
    a = (1 / 3) / (1 - lam / 3)
    assert t.mean == pytest.approx(0.6 + lam * 0.6 * a, rel=1e-12)


@pytest.mark.parametrize("method", ["roulette", "next_event", "truncated"])
def test_second_moments_against_simulation(tmp_path, method):
    extra = {"roulette": dict(method="roulette", survival="0.5 + 0.4*x"),
             "next_event": dict(method="next_event", survival="0.9*x",
                                next_event={"pdf": "2*x", "sample": "sqrt(u)"}),
             "truncated": dict(method="truncated", survival=None, depth=3)}[method]
    c = walk(tmp_path, source="x", kernel="1.8*x*y", at=0.7, sampling={"pdf": "2*y", "sample": "sqrt(u)"}, **extra)
    check_theory(c)
    t = derive(c)
    est, steps = numpy_walks(c, np.random.default_rng(3), 400_000)
    mean = t.estimator_mean if t.estimator_mean is not None else t.mean
    assert est.mean() == pytest.approx(mean, abs=5 * est.std() / math.sqrt(est.size))
    # the variance and the mean walk length to 4 of their standard errors (0.2-0.5 % and 0.2 %;
    # the truncated walk's length is exactly 3): false alarm 6e-5 each
    var, se = variance_with_se(est)
    assert abs(var - t.variance) < 4 * se, ((var - t.variance) / se, se)
    assert abs(steps.mean() - t.mean_steps) <= 4 * steps.std() / math.sqrt(steps.size), (steps.mean(), t.mean_steps)


def test_infinite_second_moment_is_reported(tmp_path):
    t = derive(walk(tmp_path, method="roulette", survival=0.2, sampling=None))
    assert t.mean == pytest.approx(2.0) and math.isinf(t.variance)


@pytest.mark.parametrize("fields, words", [
    (dict(kernel="1.2", method="roulette", survival=0.9, sampling=None), "spectral radius"),
    (dict(survival=0.6), "needs the subcritical walk"),
    (dict(survival="1.5*x"), "must lie in (0, 1]"),
    (dict(sampling={"pdf": "2*y", "sample": "y"}), "field 'sampling"),
    (dict(method="next_event", next_event={"pdf": "2*x", "sample": "u"}), "field 'next_event.sample'"),
])
def test_bad_walks_are_refused(tmp_path, fields, words):
    with pytest.raises(CaseError) as e:
        c = walk(tmp_path, **fields)
        check_theory(c)
        derive(c)
    assert words in str(e.value), str(e.value)


def test_safety_cap_is_counted_and_fails(tmp_path, device, monkeypatch):
    monkeypatch.setattr(kernel, "MAX_STEPS", 8)
    c = walk(tmp_path, kernel="0.9", survival=0.9)
    v = examine(run_case(device, c, derive(c), 1 << 18, 1))
    cap = next(k for k in v.checks if k.name == "walk_cap")
    assert cap.outcome == "fail" and v.walk["capped"] > 0 and v.walk["max_walk_length"] <= 8


def test_walk_estimates_do_not_depend_on_launch_split(tmp_path, device):
    c = walk(tmp_path, source="x", kernel="1.8*x*y", at=0.7, survival="0.9*x",
             sampling={"pdf": "2*y", "sample": "sqrt(u)"})
    t = derive(c)
    a = run_case(device, c, t, 1 << 18, 5, local_size=2, launch_chunks=6)
    b = run_case(device, c, t, 1 << 18, 5, local_size=16, launch_chunks=64)
    np.testing.assert_array_equal(a.chunks.m2, b.chunks.m2)
    np.testing.assert_array_equal(a.extra, b.extra)


def _with(spec, **defines):
    d = dict(spec.defines)
    d.update({k: str(v) for k, v in defines.items()})
    return replace(spec, defines=tuple(d.items()))


@pytest.mark.parametrize("kernel", ["0.9", "0.99"])
def test_skipping_accumulators_between_ends_changes_no_number(tmp_path, device, kernel):
    """ACC_WHEN_ENDED is a speed knob of the accumulate-as-you-go path: with and without it,
    every chunk's words are identical."""
    from harness.estimators.kernel import spec_for
    c = walk(tmp_path, kernel=kernel, survival=float(kernel), method="roulette", sampling=None)
    t = derive(c)
    spec = spec_for(c)
    a, b = (run_case(device, c, t, 1 << 17, 3, spec=_with(spec, MCH_COMPRESS=0, ACC_WHEN_ENDED=w)) for w in (0, 1))
    for f in ("n", "mean", "m2", "m3", "m4", "lo", "hi", "non_finite"):
        np.testing.assert_array_equal(getattr(a.chunks, f), getattr(b.chunks, f))
    np.testing.assert_array_equal(a.extra, b.extra)


@pytest.mark.parametrize("method", ["roulette", "next_event"])
def test_the_refill_size_changes_no_number(tmp_path, device, method):
    """walks.h sizes the Philox buffer to whole steps (2 blocks for roulette's 2 words, 6 for
    next-event's 3); 1 and 4 blocks (where next-event's steps straddle refills) give the same
    words, so every chunk's words are identical."""
    from harness.estimators.kernel import spec_for
    c = walk(tmp_path, source="x", kernel="1.8*x*y", at=0.7, survival="0.9*x", method=method,
             sampling={"pdf": "2*y", "sample": "sqrt(u)"},
             **({"next_event": {"pdf": "2*x", "sample": "sqrt(u)"}} if method == "next_event" else {}))
    t = derive(c)
    spec = spec_for(c)
    assert "RNG_BLOCKS" not in dict(spec.defines)          # walks.h chooses
    runs = [run_case(device, c, t, 1 << 17, 3, spec=s) for s in (spec, _with(spec, RNG_BLOCKS=1), _with(spec, RNG_BLOCKS=4))]
    for r in runs[1:]:
        for f in ("n", "mean", "m2", "m3", "m4", "lo", "hi", "non_finite"):
            np.testing.assert_array_equal(getattr(runs[0].chunks, f), getattr(r.chunks, f))
        np.testing.assert_array_equal(runs[0].extra, r.extra)


def test_walks_take_the_compress_path_where_the_target_has_one(tmp_path, device):
    """The accumulate path is only a fallback: on an AVX-512 or AVX2 target the walk kernel must
    build with compress (a build failure there would otherwise hide behind the fallback)."""
    from harness.estimators.kernel import spec_for
    c = walk(tmp_path, kernel="0.5", survival=0.5, method="roulette", sampling=None)
    spec, _ = device.program(spec_for(c), c.where)
    assert spec.fallback is not None and dict(spec.fallback.defines)["MCH_COMPRESS"] == "0"
    first = spec_for(c)
    assert device.walk_moments(spec) == ("accumulated", "compressed", "compressed in lane order")[
        device.compress_mode(first)]
    assert device.walk_moments(spec.fallback) == "accumulated"
    if not device.compresses(first):
        pytest.skip("this target has no compress path (neither AVX-512 nor AVX2): only the fallback was checked")
    assert spec == first                                      # the first choice built


@pytest.mark.parametrize("method,precision", [("roulette", "float"), ("next_event", "float"), ("roulette", "double")])
def test_compressed_and_accumulated_walks_agree(tmp_path, device, method, precision):
    """Holding ended walks back (MCH_COMPRESS) changes at most the order of the sums: lengths,
    counts and extremes are identical, and moments agree to rounding (AVX-512, in the order the
    walks end) or to the bit (AVX2, put back in each lane's order)."""
    from harness.estimators.kernel import spec_for
    c = walk(tmp_path, source="x", kernel="1.8*x*y", at=0.7, survival="0.9*x", method=method,
             sampling={"pdf": "2*y", "sample": "sqrt(u)"}, precision=precision,
             **({"next_event": {"pdf": "2*x", "sample": "sqrt(u)"}} if method == "next_event" else {}))
    t = derive(c)
    spec = spec_for(c)
    mode = device.compress_mode(spec)
    if not mode:
        pytest.skip(f"PoCL's target has no compress path for {precision} walks: they only accumulate as they go")
    a, b = (run_case(device, c, t, 1 << 17, 3, spec=_with(spec, MCH_COMPRESS=m)) for m in (0, mode))
    for f in ("n", "lo", "hi", "non_finite"):
        np.testing.assert_array_equal(getattr(a.chunks, f), getattr(b.chunks, f))
    for f in ("mean", "m2", "m3", "m4"):
        if mode == 2:
            np.testing.assert_array_equal(getattr(a.chunks, f), getattr(b.chunks, f))
        else:
            np.testing.assert_allclose(getattr(a.chunks, f), getattr(b.chunks, f), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(a.extra, b.extra)


@pytest.fixture(scope="module")
def walks_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("walks")
    # with the report too: its zero-variance walk once crashed the convergence plot's log axes
    r = cli("run", "walks", "--json", str(d / "w.json"), "--html", str(d / "w.html"))
    assert (d / "w.html").stat().st_size > 0, r.stderr
    return r, json.loads((d / "w.json").read_text())


def test_walks_suite_passes(walks_run):
    r, result = walks_run
    assert r.returncode == 0, r.stdout + r.stderr
    by_id = {c["id"]: c for c in result["cases"]}
    assert {c["method"] for c in result["cases"]} == {"truncated", "roulette", "collision", "next_event"}
    for c in result["cases"]:
        assert c["verdict"] == "pass"
        assert c["max_walk_length"] >= c["mean_walk_length"] and c["capped"] == 0
        assert c["mean_walk_length"] == pytest.approx(c["expected_walk_length"], rel=0.02), c["id"]
    # the truncated walk is reported as biased, as the theory says
    trunc = {k["name"]: k for k in by_id["walk-const-truncated-3"]["checks"]}
    assert trunc["solution"]["outcome"] == "pass" and "biased, as the case expects" in trunc["solution"]["reason"]
    assert by_id["walk-roulette-survival-too-small"]["variance_outcome"] == "infinite"
    # ... and its bias check is referred to stable batch means with the theory's tail index
    bias = {k["name"]: k for k in by_id["walk-roulette-survival-too-small"]["checks"]}["bias"]
    assert "infinite variance: p against a stable law with α ≥ 1.75" in bias["reason"]
    assert "stable" not in {k["name"]: k for k in by_id["walk-const-collision"]["checks"]}["bias"]["reason"]
    # float and double agree within their errors
    f, d = by_id["walk-near-critical-0.99"], by_id["walk-near-critical-0.99-double"]
    assert abs(f["mean"] - d["mean"]) < 4 * math.hypot(f["std_error"], d["std_error"])


def test_broken_walks_fail(tmp_path):
    r = cli("run", "walks-broken", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 1
    for c in json.loads((tmp_path / "b.json").read_text())["cases"]:
        outcomes = {k["name"]: k["outcome"] for k in c["checks"]}
        assert c["verdict"] == "fail" and outcomes[catching_check(c["id"], c["defect"])] == "fail", (c["id"], outcomes)
