"""Safe math expressions from case files -> OpenCL C source and NumPy callables.

User text is tokenized and parsed by hand; nothing is ever passed to eval/exec/compile.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

MAX_LENGTH = 10_000
MAX_DEPTH = 200
_MAX_REPEAT_LEN = 60  # longer bases use pow() so nested integer powers cannot blow up the C text
_FLT_MAX = float(np.finfo(np.float32).max)

# name -> (min args, max args or None for unbounded)
_ARITY: dict[str, tuple[int, int | None]] = {
    **{f: (1, 1) for f in ("exp", "log", "sqrt", "sin", "cos", "tan", "abs")},
    "pow": (2, 2),
    "min": (2, None),
    "max": (2, None),
}
# mch_*: kernels/mathf.h, accurate and several times faster than PoCL's float builtins
_C_FUNCS = {"abs": "fabs", "pow": "mch_pow", "min": "fmin", "max": "fmax", "sin": "mch_sin", "cos": "mch_cos",
            "tan": "mch_tan", "exp": "mch_exp", "log": "mch_log", "sqrt": "mch_sqrt"}
# for plain C compilers of to_c's text (tests, the C reference): the mch_* names as the libm ones
C_ALIASES = "".join(f"#define {c} {name}\n" for name, c in _C_FUNCS.items() if c.startswith("mch_"))
# fmin/fmax (not minimum/maximum) so NaN handling matches C's fmin/fmax in the kernel.
_NP_FUNCS: dict[str, Callable[..., Any]] = {
    "exp": np.exp, "log": np.log, "sqrt": np.sqrt, "sin": np.sin, "cos": np.cos,
    "tan": np.tan, "abs": np.abs, "pow": np.power, "min": np.fmin, "max": np.fmax,
}
_NP_BINARY = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "**": np.power}
_PREC = {"+": 1, "-": 1, "*": 2, "/": 2}
_CONSTANTS = {"pi": math.pi}


class ExprError(ValueError):
    """A bad expression: one-line message, index into the text (or None), and the text."""

    def __init__(self, message: str, position: int | None = None, text: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.position = position
        self.text = text


# ---------------------------------------------------------------- AST


@dataclass(frozen=True)
class _Node:
    # Tree height (leaves are 0), bounded by MAX_DEPTH so recursive walks stay far from the recursion limit.
    height: int = field(init=False, repr=False, compare=False)

    def children(self) -> tuple[Node, ...]:
        return ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "height", 1 + max((c.height for c in self.children()), default=-1))


@dataclass(frozen=True)
class Num(_Node):
    value: float
    src: str | None = field(default=None, compare=False, repr=False)  # for error messages

    def __str__(self) -> str:
        s = repr(self.value)
        return f"({s})" if s.startswith("-") else s


@dataclass(frozen=True)
class Var(_Node):
    name: str

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Unary(_Node):
    op: str  # only "-": unary plus is dropped by the parser
    operand: Node

    def children(self) -> tuple[Node, ...]:
        return (self.operand,)

    def __str__(self) -> str:
        return f"({self.op}{self.operand})"


@dataclass(frozen=True)
class Binary(_Node):
    op: str
    left: Node
    right: Node

    def children(self) -> tuple[Node, ...]:
        return (self.left, self.right)

    def __str__(self) -> str:
        return f"({self.left} {self.op} {self.right})"


@dataclass(frozen=True)
class Call(_Node):
    name: str
    args: tuple[Node, ...]

    def children(self) -> tuple[Node, ...]:
        return self.args

    def __str__(self) -> str:
        return f"{self.name}({', '.join(map(str, self.args))})"


Node = Num | Var | Unary | Binary | Call


# ---------------------------------------------------------------- tokenizer / parser


class _Token(NamedTuple):
    kind: str  # "num", "name", "op", "end"
    text: str
    pos: int


# Explicit ASCII classes: \d and \w would accept Unicode digits that float() happily converts.
_TOKEN_RE = re.compile(
    r"(?P<ws>[ \t\r\n]+)"
    r"|(?P<num>(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]*)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/(),])"
)
_IDENT_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class _Parser:
    """Recursive descent, written so one parenthesis level costs only three Python frames."""

    def __init__(self, text: str, variables: tuple[str, ...]) -> None:
        self.text = text
        self.variables = variables
        self.tokens = self._tokenize()
        self.i = 0
        self.depth = 0

    def error(self, message: str, pos: int | None, detail: str = "") -> ExprError:
        where = "" if pos is None else f" at position {pos}"
        return ExprError(f"{message}{where}{detail}", pos, self.text)

    def _tokenize(self) -> list[_Token]:
        tokens, pos, text = [], 0, self.text
        while pos < len(text):
            m = _TOKEN_RE.match(text, pos)
            if m is None:
                if text[pos] == "^":
                    raise self.error("'^' is not an operator", pos, "; use ** for powers")
                raise self.error(f"unexpected character {text[pos]!r}", pos)
            kind, tok = m.lastgroup, m.group()
            if kind == "num" and tok[-1] in "eE+-":
                raise self.error(f"malformed number {tok!r}", pos, " (exponent has no digits)")
            if kind != "ws":
                tokens.append(_Token(kind, tok, pos))
            pos = m.end()
        tokens.append(_Token("end", "", len(text)))
        return tokens

    def peek(self) -> _Token:
        return self.tokens[self.i]

    def next(self) -> _Token:
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def make(self, node: Node, tok: _Token) -> Node:
        if node.height > MAX_DEPTH:
            raise self.error(f"expression nests deeper than {MAX_DEPTH} levels at {tok.text!r}", tok.pos)
        return node

    def enter(self, tok: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.error(f"expression nests deeper than {MAX_DEPTH} levels at {tok.text!r}", tok.pos)

    def parse(self) -> Node:
        node = self.expr()
        tok = self.peek()
        if tok.kind != "end":
            raise self.unexpected(tok)
        return node

    def unexpected(self, tok: _Token, opener: _Token | None = None) -> ExprError:
        if tok.kind == "end" and opener is not None:
            return self.error(f"missing ')' to close the {opener.text!r}", opener.pos)
        if tok.text == ")":
            return self.error("unmatched ')'", tok.pos)
        if tok.text == ",":
            return self.error("unexpected ','", tok.pos, " outside a function call")
        return self.error(f"unexpected {tok.text!r}", tok.pos, " after a complete expression (missing operator?)")

    def expr(self) -> Node:
        # Operator-precedence loop for + - * / (one frame for both levels).
        operands, ops = [self.unary()], []

        def reduce() -> None:
            op = ops.pop()
            right, left = operands.pop(), operands.pop()
            operands.append(self.make(Binary(op.text, left, right), op))

        while self.peek().text in _PREC:
            tok = self.next()
            while ops and _PREC[ops[-1].text] >= _PREC[tok.text]:
                reduce()
            ops.append(tok)
            operands.append(self.unary())
        while ops:
            reduce()
        return operands[0]

    def unary(self) -> Node:
        signs = []
        while self.peek().text in ("+", "-"):
            tok = self.next()
            if tok.text == "-":
                signs.append(tok)
        node = self.primary()
        if self.peek().text == "**":  # binds tighter than the signs; right operand may be signed
            tok = self.next()
            self.enter(tok)
            node = self.make(Binary("**", node, self.unary()), tok)
            self.depth -= 1
        for tok in reversed(signs):
            node = self.make(Unary("-", node), tok)
        return node

    def primary(self) -> Node:
        # Parentheses and calls are handled inline so each nesting level costs three frames.
        tok = self.next()
        if tok.kind == "num":
            return Num(float(tok.text), tok.text)
        if tok.kind == "name" and (tok.text not in _ARITY or self.peek().text != "("):
            return self.lookup(tok)
        if tok.text == "(":
            self.enter(tok)
            node = self.expr()
            self.close(tok)
            return node
        if tok.kind == "name":
            opener = self.next()
            self.enter(opener)
            args: list[Node] = []
            if self.peek().text != ")":
                args.append(self.expr())
                while self.peek().text == ",":
                    self.next()
                    args.append(self.expr())
            self.close(opener)
            return self.make(self.check_arity(tok, args), tok)
        if tok.kind == "end":
            prev = self.tokens[self.i - 2].text if self.i >= 2 else ""
            raise self.error(f"expression ends unexpectedly after {prev!r}", tok.pos)
        raise self.error(f"expected a number, name or '(' but got {tok.text!r}", tok.pos)

    def close(self, opener: _Token) -> None:
        tok = self.peek()
        if tok.text != ")":
            raise self.unexpected(tok, opener)
        self.next()
        self.depth -= 1

    def lookup(self, tok: _Token) -> Node:
        """A name that is not a function call: a variable, a constant, or an error."""
        name, is_call = tok.text, self.peek().text == "("
        if name in _ARITY:
            raise self.error(f"function {name!r} must be called, e.g. {name}(...)", tok.pos)
        known = name in self.variables or name in _CONSTANTS
        if is_call:
            what = f"{name!r} is not a function" if known else f"unknown function {name!r}"
            raise self.error(what, tok.pos, self.hint(name, list(_ARITY)))
        if name in self.variables:
            return Var(name)
        if name in _CONSTANTS:
            return Num(_CONSTANTS[name], name)
        raise self.error(f"unknown name {name!r}", tok.pos, self.hint(name, [*self.variables, *_CONSTANTS, *_ARITY]))

    def hint(self, name: str, candidates: list[str]) -> str:
        close = difflib.get_close_matches(name, candidates, n=1)
        maybe = f" (did you mean {close[0]!r}?)" if close else ""
        variables = ", ".join(self.variables) or "none"
        return (f"{maybe}; allowed variables: {variables}; constants: {', '.join(_CONSTANTS)}; "
                f"functions: {', '.join(_ARITY)}")

    def check_arity(self, name_tok: _Token, args: list[Node]) -> Call:
        name, (lo, hi) = name_tok.text, _ARITY[name_tok.text]
        if not lo <= len(args) <= (hi if hi is not None else len(args)):
            need = f"exactly {lo}" if lo == hi else f"at least {lo}"
            plural = "" if lo == 1 else "s"
            raise self.error(f"{name}() takes {need} argument{plural} (got {len(args)})", name_tok.pos)
        return Call(name, tuple(args))


# ---------------------------------------------------------------- folding / back ends


def _compile(node: Node, index: dict[str, int]) -> Callable[[Sequence[Any]], Any]:
    """Compose closures; env is a sequence of float64 arrays in the order of `index`."""
    match node:
        case Num(value=v):
            c = np.float64(v)
            return lambda env: c
        case Var(name=name):
            i = index[name]
            return lambda env: env[i]
        case Unary(operand=a):
            f = _compile(a, index)
            return lambda env: np.negative(f(env))
        case Binary(op=op, left=a, right=b):
            ufunc, fa, fb = _NP_BINARY[op], _compile(a, index), _compile(b, index)
            return lambda env: ufunc(fa(env), fb(env))
        case Call(name=name, args=args):
            fn, fs = _NP_FUNCS[name], [_compile(a, index) for a in args]
            if len(fs) == 1:
                f = fs[0]
                return lambda env: fn(f(env))
            return lambda env: functools.reduce(fn, [f(env) for f in fs])
    raise TypeError(f"not an expression node: {node!r}")


def _fold(node: Node) -> Node:
    """Replace variable-free subtrees by one Num, evaluated exactly as to_numpy would."""
    match node:
        case Num() | Var():
            return node
        case Unary(op=op, operand=a):
            new: Node = Unary(op, _fold(a))
        case Binary(op=op, left=a, right=b):
            new = Binary(op, _fold(a), _fold(b))
        case Call(name=name, args=args):
            new = Call(name, tuple(_fold(a) for a in args))
    if not all(isinstance(c, Num) for c in new.children()):
        return new
    with np.errstate(all="ignore"):
        value = float(_compile(new, {})(()))
    # Source text only matters for values to_c will reject (not finite, or beyond float range).
    return Num(value, None if abs(value) <= _FLT_MAX else str(node))


def _literal(node: Num, precision: str) -> str:
    v = node.value
    src = node.src or repr(v)
    if not math.isfinite(v):
        raise ExprError(f"constant subexpression {src!r} is not finite ({v!r})", None, src)
    if precision == "float" and abs(v) > _FLT_MAX:
        raise ExprError(f"constant subexpression {src!r} = {v!r} is out of range for float", None, src)
    s = repr(v) + ("f" if precision == "float" else "")  # repr: shortest round-trip, has '.' or 'e'
    return f"({s})" if s.startswith("-") else s


def _c(node: Node, precision: str) -> str:
    def arg(n: Node) -> str:
        # OpenCL vector built-ins lack (vector, scalar) overloads, so literal arguments get the vector type.
        text = _c(n, precision)
        return f"((REALV)({text}))" if isinstance(n, Num) else text

    match node:
        case Num():
            return _literal(node, precision)
        case Var(name=name):
            return name
        case Unary(op=op, operand=a):
            return f"({op}{_c(a, precision)})"
        case Binary(op="**", left=a, right=b):
            base = arg(a)
            n = b.value if isinstance(b, Num) else None
            if n is not None and n.is_integer() and abs(n) <= 8 and len(base) <= _MAX_REPEAT_LEN:
                return _int_power(base, int(n), precision)
            return f"mch_pow({base}, {arg(b)})"
        case Binary(op=op, left=a, right=b):
            return f"({_c(a, precision)} {op} {_c(b, precision)})"
        case Call(name=name, args=args):
            fn, texts = _C_FUNCS.get(name, name), [arg(a) for a in args]
            if len(texts) == 1:
                return f"{fn}({texts[0]})"
            out = texts[0]
            for t in texts[1:]:  # min/max with more than two arguments nest
                out = f"{fn}({out}, {t})"
            return out
    raise TypeError(f"not an expression node: {node!r}")


def _int_power(base: str, n: int, precision: str) -> str:
    one = _literal(Num(1.0), precision)
    if n == 0:
        return one
    prod = base if abs(n) == 1 else "(" + "*".join([base] * abs(n)) + ")"
    return prod if n > 0 else f"({one}/{prod})"


def _free_variables(node: Node) -> frozenset[str]:
    if isinstance(node, Var):
        return frozenset((node.name,))
    return frozenset().union(*(_free_variables(c) for c in node.children()))


# ---------------------------------------------------------------- public API


@dataclass(frozen=True)
class Expr:
    text: str
    variables: frozenset[str]
    tree: Node = field(repr=False)  # constant-folded AST
    names: tuple[str, ...] = field(repr=False, default=())  # allowed variables, default argument order

    def to_c(self, precision: str) -> str:
        if precision not in ("float", "double"):
            raise ValueError(f"precision must be 'float' or 'double', not {precision!r}")
        try:
            return _c(self.tree, precision)
        except ExprError as e:
            raise ExprError(f"{e.message} in {self.text!r}", e.position, self.text) from None

    def to_numpy(self, *names: str) -> Callable[..., Any]:
        names = names or self.names
        if len(set(names)) != len(names):
            raise ExprError(f"duplicate argument names in {names}", None, self.text)
        missing = sorted(self.variables - set(names))
        if missing:
            raise ExprError(f"expression {self.text!r} uses {missing} which are not among the arguments {names}",
                            None, self.text)
        fn = _compile(self.tree, {n: i for i, n in enumerate(names)})

        def evaluate(*args: Any) -> Any:
            if len(args) != len(names):
                raise TypeError(f"expected {len(names)} arguments ({', '.join(names)}), got {len(args)}")
            arrays = tuple(np.asarray(a, dtype=np.float64) for a in args)
            with np.errstate(all="ignore"):
                out = np.asarray(fn(arrays), dtype=np.float64)
            shape = np.broadcast_shapes(*(a.shape for a in arrays))
            if out.shape != shape:  # constant, or not every argument used
                out = np.broadcast_to(out, shape).copy()
            return out[()] if out.ndim == 0 else out

        return evaluate

    def is_constant(self) -> bool:
        return not self.variables

    def __str__(self) -> str:
        return str(self.tree)


def parse(text: str, variables: tuple[str, ...]) -> Expr:
    """Parse `text` allowing the given variable names; raise ExprError on any problem."""
    if not isinstance(text, str):
        raise ExprError(f"expression must be a string, not {type(text).__name__}", None, str(text))
    variables = tuple(variables)
    for v in variables:
        if not isinstance(v, str) or not _IDENT_RE.match(v) or v in _ARITY or v in _CONSTANTS:
            raise ValueError(f"invalid variable name {v!r}")
    if len(text) > MAX_LENGTH:
        raise ExprError(f"expression is too long ({len(text)} characters, limit {MAX_LENGTH})", None, text)
    if not text.strip():
        raise ExprError("empty expression", None, text)
    raw = _Parser(text, variables).parse()
    return Expr(text, _free_variables(raw), _fold(raw), variables)
