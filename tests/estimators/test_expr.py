import builtins
import math
import shutil
import subprocess

import numpy as np
import pytest

from harness.estimators.expr import C_ALIASES, MAX_DEPTH, ExprError, Expr, parse

XY = ("x", "y")


def value(text: str, *args: float, variables: tuple[str, ...] = ()) -> float:
    return float(parse(text, variables).to_numpy()(*args))


# ---------------------------------------------------------------- language


@pytest.mark.parametrize(
    "text, expected",
    [
        ("-3**2", -9.0),
        ("(-3)**2", 9.0),
        ("2**3**2", 512.0),
        ("(2**3)**2", 64.0),
        ("2**-1", 0.5),
        ("-2**-2", -0.25),
        ("1-2-3", -4.0),
        ("8/4/2", 1.0),
        ("2+3*4", 14.0),
        ("(2+3)*4", 20.0),
        ("2*3+4*5", 26.0),
        ("--2", 2.0),
        ("+-+2", -2.0),
        ("-2*-3", 6.0),
        ("10/-4", -2.5),
        ("2.5", 2.5),
        (".5", 0.5),
        ("2.", 2.0),
        ("1e-3", 1e-3),
        ("1.5E+10", 1.5e10),
        ("3e2", 300.0),
        ("pi", math.pi),
        ("2*pi", 2 * math.pi),
        (" 1 +\t2\n", 3.0),
    ],
)
def test_constant_arithmetic(text: str, expected: float) -> None:
    e = parse(text, ())
    assert e.is_constant()
    assert e.variables == frozenset()
    assert value(text) == pytest.approx(expected, rel=1e-15)


def test_unary_minus_binds_looser_than_power() -> None:
    assert value("-x**2", 3.0, variables=("x",)) == -9.0
    assert str(parse("-x**2", ("x",))) == "(-(x ** 2.0))"
    assert value("x**-1", 4.0, variables=("x",)) == 0.25


@pytest.mark.parametrize(
    "text, expected",
    [
        ("exp(x)", math.exp(0.7)),
        ("log(x)", math.log(0.7)),
        ("sqrt(x)", math.sqrt(0.7)),
        ("sin(x)", math.sin(0.7)),
        ("cos(x)", math.cos(0.7)),
        ("tan(x)", math.tan(0.7)),
        ("abs(-x)", 0.7),
        ("pow(x, 3)", 0.7**3),
        ("min(x, 2)", 0.7),
        ("max(x, 2)", 2.0),
        ("min(3, x, -1)", -1.0),
        ("max(3, x, -1, 5)", 5.0),
    ],
)
def test_functions(text: str, expected: float) -> None:
    assert value(text, 0.7, variables=("x",)) == pytest.approx(expected, rel=1e-15)


def test_variables_used_and_argument_order() -> None:
    e = parse("x - 2*z", ("x", "y", "z"))
    assert isinstance(e, Expr)
    assert e.text == "x - 2*z"
    assert e.variables == frozenset({"x", "z"})
    assert not e.is_constant()
    assert e.to_numpy()(1.0, 100.0, 3.0) == -5.0
    assert e.to_numpy("z", "x")(3.0, 1.0) == -5.0
    with pytest.raises(ExprError, match="'z'"):
        e.to_numpy("x")
    with pytest.raises(TypeError):
        e.to_numpy()(1.0)


def test_constant_folding() -> None:
    assert parse("sqrt(2)*x", ("x",)).to_c("double") == f"({math.sqrt(2)!r} * x)"
    assert parse("2*3 + x*(1+1)", ("x",)).to_c("double") == "(6.0 + (x * 2.0))"
    assert str(parse("cos(pi)", ())) == "(-1.0)"


def test_numpy_broadcasting_and_scalars() -> None:
    x = np.linspace(0, 1, 5)[:, None]
    y = np.linspace(1, 2, 3)[None, :]
    f = parse("x*y + 1", XY).to_numpy()
    assert f(x, y).shape == (5, 3)
    np.testing.assert_allclose(f(x, y), x * y + 1)
    assert isinstance(f(0.5, 2.0), float)
    assert f(0.5, 2.0) == 2.0
    # Constants and unused arguments still produce the broadcast shape.
    c = parse("2*pi", ("x",)).to_numpy()
    assert c(np.zeros(7)).shape == (7,)
    np.testing.assert_array_equal(c(np.zeros(7)), np.full(7, 2 * np.pi))
    assert parse("x", XY).to_numpy()(np.zeros(3), np.zeros((2, 1))).shape == (2, 3)
    # Integer input is evaluated in float64 (no integer-power errors).
    assert parse("x**-2", ("x",)).to_numpy()(np.array([2]))[0] == 0.25


def test_numpy_invalid_points_give_nan_without_warnings() -> None:
    f = parse("log(x) + sqrt(x)", ("x",)).to_numpy()
    with np.errstate(all="raise"):
        out = f(np.array([-1.0, 0.0, 1.0]))
    assert np.isnan(out[0]) and out[1] == -np.inf and out[2] == 1.0


def test_min_max_ignore_nan_like_c_fmin() -> None:
    # The kernel uses fmin/fmax, which return the other argument when one is NaN.
    f = parse("min(sqrt(x), 1) + max(log(x), 0)", ("x",)).to_numpy()
    assert f(-1.0) == 1.0


def test_never_uses_eval(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("eval/exec/compile must not be used")

    for name in ("eval", "exec", "compile"):
        monkeypatch.setattr(builtins, name, forbidden)
    e = parse("exp(-x)*sin(3*x) + min(x, y, 1)**2", XY)
    e.to_c("float")
    assert e.to_numpy()(np.array([0.5]), np.array([2.0])).shape == (1,)


def test_nesting_up_to_the_limit_works() -> None:
    deep = "(" * MAX_DEPTH + "x" + ")" * MAX_DEPTH
    assert parse(deep, ("x",)).to_numpy()(2.0) == 2.0
    assert parse("sin(" * MAX_DEPTH + "x" + ")" * MAX_DEPTH, ("x",)).to_c("float").count("sin") == MAX_DEPTH
    chain = "+".join(["x"] * (MAX_DEPTH + 1))
    e = parse(chain, ("x",))
    assert e.to_numpy()(1.0) == MAX_DEPTH + 1
    assert e.to_c("double").count("x") == MAX_DEPTH + 1
    assert parse(" " * 9999 + "x", ("x",)).to_numpy()(1.0) == 1.0


DEEP = {
    "parens": lambda n: "(" * n + "x" + ")" * n,
    "calls": lambda n: "sin(" * n + "x" + ")" * n,
    "pow calls": lambda n: "pow(" * n + "x" + ", 1)" * n,
    "min calls": lambda n: "min(1, " * n + "x" + ")" * n,
    "negated parens": lambda n: "-(" * n + "x" + ")" * n,
    "power parens": lambda n: "x**(" * n + "x" + ")" * n,
}


@pytest.mark.parametrize("kind", DEEP)
def test_deep_nesting_is_bounded_not_a_recursion_error(kind: str) -> None:
    # Somewhere within the limit every back end must work; one past it is a clean ExprError.
    ok = parse(DEEP[kind](MAX_DEPTH // 2), ("x",))
    assert ok.to_c("float") and ok.to_c("double") and str(ok)
    assert np.isfinite(ok.to_numpy()(0.5))
    with pytest.raises(ExprError, match="deeper than 200"):
        parse(DEEP[kind](MAX_DEPTH + 1), ("x",))


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize(
    "text, fragments, position",
    [
        ("", ["empty"], None),
        ("   ", ["empty"], None),
        ("x^2", ["'^'", "use ** for powers"], 1),
        ("y + 1", ["unknown name 'y'", "allowed variables: x", "pi", "sqrt"], 0),
        ("x + xx", ["unknown name 'xx'", "did you mean 'x'"], 4),
        ("sinn(x)", ["unknown function 'sinn'", "did you mean 'sin'"], 0),
        ("lambda", ["unknown name 'lambda'"], 0),
        ("__import__('os')", ["unexpected character"], 11),
        ("__import__(os)", ["unknown function '__import__'"], 0),
        ("'os'", ["unexpected character", "\"'\""], 0),
        ("x.real", ["unexpected character '.'"], 1),
        ("x; 1", ["unexpected character ';'"], 1),
        ("x # comment", ["unexpected character '#'"], 2),
        ("exp(x, 1)", ["exp() takes exactly 1 argument (got 2)"], 0),
        ("sin()", ["sin() takes exactly 1 argument (got 0)"], 0),
        ("2*pow(x)", ["pow() takes exactly 2 arguments (got 1)"], 2),
        ("min(x)", ["min() takes at least 2 arguments (got 1)"], 0),
        ("min(x,)", ["got ')'"], 6),
        ("sin", ["function 'sin' must be called"], 0),
        ("x(2)", ["'x' is not a function"], 0),
        ("pi(2)", ["'pi' is not a function"], 0),
        ("x y", ["unexpected 'y'", "missing operator"], 2),
        ("2x", ["unexpected 'x'"], 1),
        ("1 2", ["unexpected '2'"], 2),
        ("x)", ["unmatched ')'"], 1),
        ("(x + 1", ["missing ')'", "'('"], 0),
        ("sin(x", ["missing ')'"], 3),
        ("((x)", ["missing ')'"], 0),
        ("()", ["got ')'"], 1),
        ("x +", ["ends unexpectedly", "'+'"], 3),
        ("x ** * 2", ["got '*'"], 5),
        ("x, 1", ["unexpected ','"], 1),
        ("1e", ["malformed number '1e'"], 0),
        ("1.5e+ * x", ["malformed number '1.5e+'"], 0),
        ("x" + "+x" * 5000, ["too long", "10001"], None),
        ("(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1), ["deeper than 200", "'('"], MAX_DEPTH),
        ("+".join(["x"] * (MAX_DEPTH + 2)), ["deeper than 200", "'+'"], 2 * MAX_DEPTH + 1),
        ("-" * (MAX_DEPTH + 1) + "x", ["deeper than 200", "'-'"], None),
        ("x" + "**x" * (MAX_DEPTH + 1), ["deeper than 200", "'**'"], None),
    ],
)
def test_errors(text: str, fragments: list[str], position: int | None) -> None:
    with pytest.raises(ExprError) as info:
        parse(text, ("x",))
    err = info.value
    assert isinstance(err, ValueError)
    assert err.text == text
    message = str(err)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message
    if position is not None:
        assert err.position == position
        assert f"position {position}" in message
    elif "deeper" not in message:
        assert err.position is None


def test_non_string_and_bad_variable_names() -> None:
    with pytest.raises(ExprError, match="must be a string"):
        parse(3, ("x",))  # type: ignore[arg-type]
    for bad in ("sin", "pi", "2x", "a-b"):
        with pytest.raises(ValueError, match="invalid variable"):
            parse("1", (bad,))


@pytest.mark.parametrize("text", ["1/0 + x", "1e999*x", "sqrt(-1)*x", "log(0)*x", "exp(1000) + x"])
def test_non_finite_constants_rejected_by_c_backend(text: str) -> None:
    e = parse(text, ("x",))
    for precision in ("float", "double"):
        with pytest.raises(ExprError, match="not finite"):
            e.to_c(precision)
    assert not np.isfinite(e.to_numpy()(1.0))  # the NumPy side just propagates inf/nan


def test_float_range() -> None:
    e = parse("1e300*x", ("x",))
    assert e.to_c("double") == "(1e+300 * x)"
    with pytest.raises(ExprError, match="out of range for float"):
        e.to_c("float")
    with pytest.raises(ValueError):
        e.to_c("half")


# ---------------------------------------------------------------- C text


@pytest.mark.parametrize(
    "text, precision, expected",
    [
        ("x**2", "float", "(x*x)"),
        ("x**3", "double", "(x*x*x)"),
        ("x**-2", "float", "(1.0f/(x*x))"),
        ("x**-1", "double", "(1.0/x)"),
        ("x**0", "float", "1.0f"),
        ("x**1", "float", "x"),
        ("x**9", "double", "mch_pow(x, ((REALV)(9.0)))"),
        ("x**2.5", "float", "mch_pow(x, ((REALV)(2.5f)))"),
        ("2**x", "float", "mch_pow(((REALV)(2.0f)), x)"),
        ("(x+1)**2", "float", "((x + 1.0f)*(x + 1.0f))"),
        ("pow(x, y)", "double", "mch_pow(x, y)"),
        ("-2*x", "float", "((-2.0f) * x)"),
        ("0.1*x", "float", "(0.1f * x)"),
        ("1e-30*x", "double", "(1e-30 * x)"),
        ("x - -y", "double", "(x - (-y))"),
        ("abs(x)", "float", "fabs(x)"),
        ("min(x, -1, y)", "float", "fmin(fmin(x, ((REALV)((-1.0f)))), y)"),
        ("max(x, y)", "double", "fmax(x, y)"),
        ("exp(x)+log(x)*sqrt(x)", "double", "(mch_exp(x) + (mch_log(x) * mch_sqrt(x)))"),
        ("2", "float", "2.0f"),
        ("-0.5", "double", "(-0.5)"),
    ],
)
def test_c_text(text: str, precision: str, expected: str) -> None:
    assert parse(text, XY).to_c(precision) == expected


def test_c_text_stays_small_for_nested_integer_powers() -> None:
    assert len(parse("(((x**8)**8)**8)**8", ("x",)).to_c("float")) < 500


# ---------------------------------------------------------------- against gcc and hand-written numpy

TABLE = [
    ("exp(-x)*sin(3*x) + x**2", lambda x, y: np.exp(-x) * np.sin(3 * x) + x**2),
    ("-x**2 + 2**3**2", lambda x, y: -(x**2) + 512.0),
    ("1 - x - y - 3", lambda x, y: 1 - x - y - 3),
    ("x / y / 2", lambda x, y: x / y / 2),
    ("(x + 1)**8 / (1 + y**2)", lambda x, y: (x + 1) ** 8 / (1 + y**2)),
    ("sqrt(x**2 + y**2)", lambda x, y: np.sqrt(x**2 + y**2)),
    ("log(1 + abs(x)) * cos(y)", lambda x, y: np.log(1 + np.abs(x)) * np.cos(y)),
    ("tan(x/4) - +y", lambda x, y: np.tan(x / 4) - y),
    ("pow(abs(x) + 1, y)", lambda x, y: np.power(np.abs(x) + 1, y)),
    ("pow(2, x) + 2**y", lambda x, y: 2.0**x + 2.0**y),
    ("min(x, y, 0.5)", lambda x, y: np.minimum(np.minimum(x, y), 0.5)),
    ("max(x, -y, 1e-3, sin(x))", lambda x, y: np.maximum(np.maximum(np.maximum(x, -y), 1e-3), np.sin(x))),
    ("sqrt(2)*x + pi", lambda x, y: np.sqrt(2) * x + np.pi),
    ("x**0 + x**1 + x**-1 + x**-3 + y**5", lambda x, y: 1 + x + 1 / x + x**-3.0 + y**5),
    ("abs(x)**2.5 + abs(y)**-0.5", lambda x, y: np.abs(x) ** 2.5 + np.abs(y) ** -0.5),
    ("1.5E+1*x + .5*y + 2.e-3", lambda x, y: 15 * x + 0.5 * y + 2e-3),
    ("(sin(x) + cos(x))**4", lambda x, y: (np.sin(x) + np.cos(x)) ** 4),
    ("exp(-(x**2 + y**2)/2) / (2*pi)", lambda x, y: np.exp(-(x**2 + y**2) / 2) / (2 * np.pi)),
    ("2**-1", lambda x, y: 0.5 + 0 * x),
]
PX = np.array([-1.7, -0.4, 0.3, 1.1, 2.5, 0.9])
PY = np.array([0.6, 1.9, -0.8, 0.25, 1.3, -2.2])


def test_numpy_matches_hand_written() -> None:
    x, y = PX[:, None], PY[None, :]
    for text, reference in TABLE:
        got = parse(text, XY).to_numpy()(x, y)
        assert got.shape == (len(PX), len(PY)), text
        want = np.broadcast_to(reference(x, y), got.shape)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=0, err_msg=text)


def run_c(precision: str, tmp_path) -> np.ndarray:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not found; cannot compile emitted C")
    real = "float" if precision == "float" else "double"
    lines = [
        f"#define REAL {real}",
        f"#define REALV {real}",
        "#include <math.h>",
        "#include <tgmath.h>",  # float arguments use the float functions, as in OpenCL
        "#include <stdio.h>",
        C_ALIASES,
    ]
    for k, (text, _) in enumerate(TABLE):
        code = parse(text, XY).to_c(precision)
        lines.append(f"static REALV f{k}(REALV x, REALV y) {{ (void)x; (void)y; return {code}; }}")
    lines += [
        "static REALV (*const fns[])(REALV, REALV) = {" + ", ".join(f"f{k}" for k in range(len(TABLE))) + "};",
        "static const double px[] = {" + ", ".join(repr(float(v)) for v in PX) + "};",
        "static const double py[] = {" + ", ".join(repr(float(v)) for v in PY) + "};",
        "int main(void) {",
        f"  for (int k = 0; k < {len(TABLE)}; k++)",
        f"    for (int i = 0; i < {len(PX)}; i++)",
        '      printf("%.17g\\n", (double)fns[k]((REALV)px[i], (REALV)py[i]));',
        "  return 0;",
        "}",
    ]
    src, exe = tmp_path / f"expr_{precision}.c", tmp_path / f"expr_{precision}"
    src.write_text("\n".join(lines) + "\n")
    # -Wdouble-promotion catches any double literal sneaking into float code.
    flags = ["-std=c99", "-O1", "-Wall", "-Werror", "-Wdouble-promotion", "-ffp-contract=off"]
    build = subprocess.run([gcc, *flags, "-o", str(exe), str(src), "-lm"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr + "\n" + src.read_text()
    run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    return np.array(run.stdout.split(), dtype=np.float64).reshape(len(TABLE), len(PX))


@pytest.mark.parametrize("precision, rtol", [("double", 1e-12), ("float", 1e-5)])
def test_c_matches_numpy(precision: str, rtol: float, tmp_path) -> None:
    got = run_c(precision, tmp_path)
    # Reference at the inputs the C program actually saw.
    px, py = (PX.astype(np.float32).astype(np.float64), PY.astype(np.float32).astype(np.float64)) \
        if precision == "float" else (PX, PY)
    for k, (text, _) in enumerate(TABLE):
        want = parse(text, XY).to_numpy()(px, py)
        atol = 0.0 if precision == "double" else 1e-6 * max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got[k], want, rtol=rtol, atol=atol, err_msg=f"{text} ({precision})")
