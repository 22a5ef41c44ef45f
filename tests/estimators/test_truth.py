"""Truth derivation against closed forms, and the theory checks that refuse bad cases."""
import math
import textwrap

import numpy as np
import pytest

from harness.case_files import load
from harness.core.errors import CaseError
from harness.estimators.truth import check_theory, derive
from tests.helpers import variance_with_se


def case(tmp_path, body):
    p = tmp_path / "c.toml"
    p.write_text(textwrap.dedent(body))
    return load(p).cases[0]


def test_uniform_closed_form(tmp_path):
    t = derive(case(tmp_path, '[[case]]\nid="a"\nestimator="uniform"\nintegrand="x**2"\nsamples=4\n'))
    assert t.mean == pytest.approx(1 / 3, rel=1e-13)
    assert t.variance == pytest.approx((1 / 5 - 1 / 9) / 4, rel=1e-12)


def test_stratified_closed_form(tmp_path):
    N = 8
    t = derive(case(tmp_path, f'[[case]]\nid="a"\nestimator="stratified"\nintegrand="x"\nstrata={N}\n'))
    # one uniform point per stratum of width 1/N: Var(x_i) = 1/(12 N²); mean of N of them: 1/(12 N³)
    assert t.variance == pytest.approx(1 / (12 * N ** 3), rel=1e-12)


def test_importance_zero_variance_and_infinite_variance(tmp_path):
    t = derive(case(tmp_path, '''
        [[case]]
        id = "a"
        estimator = "importance"
        integrand = "2*x"
        pdf = "2*x"
        sample = "sqrt(u)"
        '''))
    assert t.mean == pytest.approx(1.0) and t.variance == 0.0
    t = derive(case(tmp_path, '[[case]]\nid="b"\nestimator="uniform"\nintegrand="1/sqrt(x)"\n'))
    assert t.mean == pytest.approx(2.0, rel=1e-12) and math.isinf(t.variance)
    assert t.tail_exponent == pytest.approx(2.0)          # P(x^-1/2 > v) = v^-2: the boundary case


@pytest.mark.parametrize("body,alpha", [
    ('estimator="uniform"\nintegrand="x**-0.7 + 1"', 1 / 0.7),                 # P(f > v) ~ v^(-1/0.7)
    ('estimator="uniform"\nintegrand="3*x**-0.55 - x"', 1 / 0.55),
    # f / p = 2x^-0.8 / (2x) at x = √u: u^-0.9 ⇒ α = 1/0.9
    ('estimator="importance"\nintegrand="x**-0.8"\npdf="2*x"\nsample="sqrt(u)"', 1 / 0.9),
    ('estimator="uniform"\nintegrand="x**-0.7"\nsamples=4', 1 / 0.7),         # averages keep α
    ('estimator="roulette"\nintegrand="x**-0.7"\nsurvival=0.5', 1 / 0.7),
    # technique 1 (uniform) carries x^-0.7 / (1 + 2x); technique 2's term is u^-0.35: finite
    ('estimator="mis"\nintegrand="x**-0.7"\nheuristic="balance"\ntechniques=[{pdf="1", sample="u", samples=1}, '
     '{pdf="2*x", sample="sqrt(u)", samples=1}]', 1 / 0.7),
])
def test_tail_exponent_of_infinite_variance_integrals(tmp_path, body, alpha):
    t = derive(case(tmp_path, f'[[case]]\nid="c"\n{body}\n'))
    assert math.isinf(t.variance) and t.tail_exponent == pytest.approx(alpha, rel=1e-3)


def test_roulette_and_control_variate(tmp_path):
    t = derive(case(tmp_path, '[[case]]\nid="a"\nestimator="roulette"\nintegrand="x"\nsurvival=0.25\n'))
    assert t.variance == pytest.approx((1 / 3) / 0.25 - 0.25, rel=1e-12)     # E[X²] = ∫f²/P
    t = derive(case(tmp_path, '[[case]]\nid="a"\nestimator="control_variate"\nintegrand="x**2"\ncontrol="x"\n'))
    d = np.polynomial.Polynomial([0, -1, 1])       # f − g = x² − x
    v = (d ** 2).integ()(1) - d.integ()(1) ** 2
    assert t.variance == pytest.approx(v, rel=1e-12)


def test_mis_balance_closed_form(tmp_path):
    # f = 1, p1 = 1, p2 = 2x, balance: σ² = ∫ 1/(1+2x) dx − Σ_i (∫ p_i/(1+2x))²
    t = derive(case(tmp_path, '''
        [[case]]
        id = "a"
        estimator = "mis"
        integrand = "1"
        heuristic = "balance"
        techniques = [ { pdf = "1", sample = "u" }, { pdf = "2*x", sample = "sqrt(u)" } ]
        '''))
    a = math.log(3) / 2                       # ∫ 1/(1+2x)
    b = 1 - a                                 # ∫ 2x/(1+2x)
    assert t.mean == pytest.approx(1.0, rel=1e-12)
    assert t.variance == pytest.approx(a - a * a - b * b, rel=1e-9)


def test_nrooks_variance_against_simulation(tmp_path):
    c = case(tmp_path, '[[case]]\nid="a"\nestimator="stratified"\nintegrand="exp(-x*y) + x*y**2"\nstrata=4\n')
    t = derive(c)
    rng = np.random.default_rng(5)
    f = c.integrand.to_numpy("x", "y")
    n, N = 400_000, 4
    px = np.argsort(rng.random((n, N)), axis=1)
    x = (np.arange(N) + rng.random((n, N))) / N
    y = (px + rng.random((n, N))) / N
    est = f(x, y).mean(axis=1)
    assert est.mean() == pytest.approx(t.mean, abs=5 * est.std() / math.sqrt(n))
    var, se = variance_with_se(est)        # se ≈ 0.2 % of it: 4 se, false alarm 6e-5
    assert abs(var - t.variance) < 4 * se, ((var - t.variance) / se, se)


@pytest.mark.parametrize("body, field, words", [
    ('integrand="x"\npdf="x"\nsample="sqrt(2*u)"', "pdf", "integrates to 0.5"),
    ('integrand="x"\npdf="3*x - 0.5"\nsample="u"', "pdf", "negative"),
    ('integrand="1"\npdf="2*x"\nsample="sqrt(u)"', "pdf", None),
    ('integrand="1 + x"\npdf="4*max(0, x - 0.5)*2"\nsample="0.5 + sqrt(u)/2"', "pdf", "zero at"),
    ('integrand="x"\npdf="2*x"\nsample="u"', "sample", "does not invert"),
])
def test_theory_violations_are_refused(tmp_path, body, field, words):
    c = case(tmp_path, f'[[case]]\nid="a"\nestimator="importance"\n{body}\n')
    if words is None:     # a valid case (pdf zero only at a point where f is 1: measure zero)
        check_theory(c)
        return
    with pytest.raises(CaseError) as e:
        check_theory(c)
    assert f"field '{field}'" in str(e.value) and words in str(e.value) and "c.toml" in str(e.value)


def test_mis_weights_that_cannot_sum_to_one(tmp_path):
    c = case(tmp_path, '''
        [[case]]
        id = "a"
        estimator = "mis"
        integrand = "1"
        heuristic = "balance"
        techniques = [ { pdf = "8*max(0, x - 0.5)", sample = "0.5 + sqrt(u)/2" } ]
        ''')
    with pytest.raises(CaseError, match="weights sum to 0"):
        check_theory(c)


def test_wrong_control_integral(tmp_path):
    c = case(tmp_path, '[[case]]\nid="a"\nestimator="control_variate"\nintegrand="x"\ncontrol="x"\ncontrol_integral=0.4\n')
    with pytest.raises(CaseError, match="control_integral"):
        check_theory(c)


def test_truth_cache_is_keyed_by_the_maths(tmp_path):
    from harness.estimators.truth import derive_cached, truth_key
    a = case(tmp_path, '[[case]]\nid="a"\nestimator="uniform"\nintegrand="exp(-x)*sin(3*x)"\n')
    b = case(tmp_path, '[[case]]\nid="b"\nestimator="uniform"\nintegrand="exp(-x)*sin(3*x)"\ndescription="z"\n')
    c = case(tmp_path, '[[case]]\nid="a"\nestimator="uniform"\nintegrand="exp(-x)*sin(3.0001*x)"\n')
    assert truth_key(a) == truth_key(b) != truth_key(c)
    cache = tmp_path / "cache"
    first = derive_cached(a, cache)
    assert first == derive(a)
    (path,) = (cache / "truth").glob("*.json")
    assert derive_cached(b, cache) == first                  # read back, not re-derived
    path.write_text("{not json")                             # a corrupt entry is derived again
    assert derive_cached(a, cache) == first
    assert derive_cached(c, cache).mean != first.mean


@pytest.mark.parametrize("integrand,mean,alpha", [("(1-x)**-0.5", 2.0, 2.0), ("(1-x)**-0.6", 2.5, 1 / 0.6),
                                                  ("1/sqrt(abs(x-0.5))", 2 * math.sqrt(2), 2.0)])
def test_singularities_short_of_where_doubles_reach(tmp_path, integrand, mean, alpha):
    """Doubles stop 1e-16 short of 1 (and of 0.5), where ∫(1−x)^-0.5 still lacks 3e-8: the
    steady fall of the increments is extrapolated. These were refused as 'not finite'. Their
    tail exponents come from the power law at the end or the panel edge."""
    t = derive(case(tmp_path, f'[[case]]\nid="s"\nestimator="uniform"\nintegrand="{integrand}"\n'))
    assert t.mean == pytest.approx(mean, rel=1e-10) and math.isinf(t.variance)
    assert t.tail_exponent == pytest.approx(alpha, rel=1e-3)       # |x − x0|^-a: α = min(2, 1/a)


def test_a_singularity_at_one_it_cannot_resolve_is_refused_with_the_way_out(tmp_path):
    with pytest.raises(CaseError, match="move the singularity at x = 1 to x = 0"):
        derive(case(tmp_path, '[[case]]\nid="s"\nestimator="uniform"\nintegrand="(1-x)**-0.3"\n'))
