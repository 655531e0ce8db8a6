"""The expression evaluator: a recursive-descent parser that computes as it parses, and its
entries :func:`evaluate` and :func:`safe_eval`."""

from __future__ import annotations

import math
import sys

from ev3drive.io.matlab.arithmetic import (
    _binary,
    _concatenate,
    _index,
    _negate,
    _range,
    _transpose,
)
from ev3drive.io.matlab.functions import FUNCTIONS
from ev3drive.io.matlab.lexer import _Tok, _tokenize
from ev3drive.io.matlab.values import (
    MAX_DEPTH,
    MAX_EXPR_CHARS,
    ExpressionError,
    UnknownNameError,
    UnsupportedCallError,
    Value,
    _describe,
    _numeric,
)

_MULTI_OUTPUT = {"tfdata"}
_CONSTANTS: dict[str, Value] = {"pi": math.pi, "eps": sys.float_info.epsilon, "true": True,
                                "false": False}
_NOT_FINITE = {"Inf", "inf", "NaN", "nan", "NA"}
_IMAGINARY = {"i", "j", "1i", "1j"}


class _Parser:
    """Recursive descent over MATLAB's expression grammar, evaluating as it parses.

    Precedence, lowest first: ``:`` ranges; ``+ -``; ``* / \\ .* ./ .\\``; unary ``+ -``;
    ``^ .^`` (left-associative; the exponent may carry a sign, ``2^-1``); postfix transpose,
    calls and indexing. Comparisons and logical operators are refused.
    """

    def __init__(self, text: str, env: dict[str, Value]) -> None:
        self.toks = _tokenize(text)
        self.i = 0
        self.env = env
        self.depth = 0
        self.matrix = [False]  # inside [...] directly: whitespace separates elements

    def peek(self, k: int = 0) -> _Tok:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def take(self) -> _Tok:
        t = self.toks[self.i]
        self.i = min(self.i + 1, len(self.toks) - 1)
        return t

    def is_op(self, *ops: str, k: int = 0) -> bool:
        t = self.peek(k)
        return t.kind == "op" and t.text in ops

    def expect(self, op: str) -> None:
        t = self.take()
        if t.kind != "op" or t.text != op:
            got = "the end of the expression" if t.kind == "end" else repr(t.text)
            raise ExpressionError(f"expected {op!r}, found {got}")

    def enter(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ExpressionError(f"nested more than {MAX_DEPTH} levels deep")

    def parse(self, nargout: int = 1) -> Value:
        if nargout > 1:
            t = self.take()
            if t.kind != "name" or not self.is_op("(") or t.text not in _MULTI_OUTPUT:
                raise ExpressionError(f"only {sorted(_MULTI_OUTPUT)} return several values")
            value = self.call(t.text, nargout)
        else:
            value = self.expr()
        if self.peek().kind != "end":
            raise ExpressionError(f"unexpected {self.peek().text!r}")
        if isinstance(value, tuple) and nargout == 1:
            value = value[0]
        return value

    def expr(self) -> Value:
        self.enter()
        first = self.additive()
        if self.is_op(":"):
            self.take()
            second = self.additive()
            if self.is_op(":"):
                self.take()
                value = _range(first, second, self.additive())
            else:
                value = _range(first, 1.0, second)
        else:
            value = first
        self.depth -= 1
        return value

    def additive(self) -> Value:
        v = self.multiplicative()
        while True:
            t = self.peek()
            if t.kind == "op" and t.text in ("+", "-"):
                if self.matrix[-1] and t.space and not self.peek(1).space:
                    break  # [1 -2]: a new element with a sign
                self.take()
                v = _binary(t.text, v, self.multiplicative())
            elif t.kind == "op" and t.text in ("==", "~=", "<", ">", "<=", ">=", "&", "|",
                                                "&&", "||"):
                raise ExpressionError(f"comparisons and logical operators ({t.text!r}) are "
                                      "not evaluated")
            else:
                return v
        return v

    def multiplicative(self) -> Value:
        v = self.unary()
        while self.is_op("*", "/", ".*", "./", "\\", ".\\"):
            op = self.take().text
            v = _binary(op, v, self.unary())
        return v

    def unary(self) -> Value:
        if self.is_op("+", "-"):
            op = self.take().text
            self.enter()
            v = self.unary()
            self.depth -= 1
            return _negate(v) if op == "-" else _numeric(v, "+")
        if self.is_op("~", "!"):
            raise ExpressionError("logical not is not evaluated")
        return self.power()

    def power(self) -> Value:
        v = self.postfix()
        while self.is_op("^", ".^"):
            op = self.take().text
            v = _binary(op, v, self.exponent())
        return v

    def exponent(self) -> Value:
        if self.is_op("+", "-"):
            op = self.take().text
            self.enter()
            v = self.exponent()
            self.depth -= 1
            return _negate(v) if op == "-" else v
        return self.postfix()

    def postfix(self) -> Value:
        v = self.primary()
        while self.is_op("'", ".'"):
            self.take()
            v = _transpose(v)
        return v

    def primary(self) -> Value:
        t = self.take()
        if t.kind == "num":
            return t.value
        if t.kind == "str":
            return t.value
        if t.kind == "name":
            if self.is_op("(") and not (self.matrix[-1] and self.peek().space):
                return self.call(t.text, 1)
            return self.lookup(t.text)
        if t.kind == "op" and t.text == "(":
            self.matrix.append(False)
            v = self.expr()
            self.expect(")")
            self.matrix.pop()
            return v
        if t.kind == "op" and t.text == "[":
            return self.matrix_literal()
        if t.kind == "op" and t.text == "{":
            raise ExpressionError("cell arrays ({...}) are not evaluated")
        if t.kind == "op" and t.text == "@":
            raise ExpressionError("function handles (@) are not evaluated")
        if t.kind == "end":
            raise ExpressionError("incomplete expression")
        raise ExpressionError(f"unexpected {t.text!r}")

    def lookup(self, name: str) -> Value:
        if name in self.env:
            return self.env[name]
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name in _NOT_FINITE:
            raise ExpressionError(f"{name} is not finite")
        if name in _IMAGINARY:
            raise ExpressionError(f"{name} is the imaginary unit here: complex values are not "
                                  "supported")
        if name in FUNCTIONS:
            raise ExpressionError(f"{name} needs arguments")
        raise UnknownNameError(name)

    def arguments(self) -> list[Value]:
        self.expect("(")
        self.enter()
        self.matrix.append(False)
        args: list[Value] = []
        if not self.is_op(")"):
            while True:
                args.append(self.expr())
                if self.is_op(","):
                    self.take()
                    continue
                break
        self.expect(")")
        self.matrix.pop()
        self.depth -= 1
        return args

    def call(self, name: str, nargout: int) -> Value:
        if name in self.env:  # indexing a variable
            return _index(name, self.env[name], self.arguments())
        if name not in FUNCTIONS:
            raise UnsupportedCallError(name)
        args = self.arguments()
        return FUNCTIONS[name](args, nargout)

    def matrix_literal(self) -> Value:
        self.enter()
        self.matrix.append(True)
        rows: list[list[Value]] = []
        row: list[Value] = []
        while True:
            t = self.peek()
            if t.kind == "op" and t.text == "]":
                self.take()
                break
            if t.kind == "end":
                raise ExpressionError("'[' is not closed")
            if t.kind == "op" and t.text == ";":
                self.take()
                rows.append(row)
                row = []
                continue
            if t.kind == "op" and t.text == ",":
                self.take()
                continue
            row.append(self.expr())
        rows.append(row)
        self.matrix.pop()
        self.depth -= 1
        return _concatenate(rows)


def evaluate(expr: str, names: dict[str, Value] | None = None, *, nargout: int = 1) -> Value:
    """Evaluate one MATLAB expression (never executed: parsed and computed here).

    Parameters
    ----------
    expr : str
        The expression, e.g. ``"Km0*[To*To 2*To 1]"``.
    names : dict, optional
        Values of the names it may use.
    nargout : int
        Number of values wanted (2 for ``tfdata``).

    Returns
    -------
    float, bool, str, ndarray (2-D) or TransferFunction
        A 1x1 result is a float; with ``nargout > 1`` a tuple.

    Raises
    ------
    ExpressionError
        Malformed, too long or too deep, overflowing, complex, or using an unknown name
        (:class:`UnknownNameError`) or function (:class:`UnsupportedCallError`).
    """
    text = expr.strip()
    if len(text) > MAX_EXPR_CHARS:
        raise ExpressionError(f"an expression of {len(text)} characters (at most "
                              f"{MAX_EXPR_CHARS})")
    if not text:
        raise ExpressionError("empty expression")
    return _Parser(text, dict(names or {})).parse(nargout)


def safe_eval(expr: str, names: dict[str, float] | None = None) -> float:
    """Evaluate an arithmetic expression to one finite real number, without ``eval``.

    Accepts what :func:`evaluate` accepts (``1/6``, ``2*Ts``, ``To^2``, ``sqrt(2)``, ``pi``)
    when the result is a single number.

    Raises
    ------
    ExpressionError
        (a ``ValueError``) for anything else, with the reason.
    """
    value = evaluate(expr, names)
    if isinstance(value, bool) or not isinstance(value, float):
        raise ExpressionError(f"{expr.strip()!r} is {_describe(value)}, not a number")
    return value
