"""MATLAB expression text into tokens (names, numbers, text, operators)."""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from typing import Any

from ev3drive.io.matlab.values import ExpressionError


@dataclass(frozen=True)
class _Tok:
    kind: str  # "num", "name", "str", "op", "end"
    text: str
    value: Any
    space: bool  # whitespace before the token (separates matrix elements)


# MATLAB's names and numbers are ASCII ('¹'.isdigit() and 'º'.isalpha() are true in Python)
_DIGITS = frozenset("0123456789")
_LETTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ")
_WORD_CHARS = _DIGITS | _LETTERS | {"_"}
_NUM = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eEdD][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_OPS = (".^", ".*", "./", ".\\", ".'", "==", "~=", "<=", ">=", "&&", "||", "+", "-", "*", "/",
        "\\", "^", "(", ")", "[", "]", "{", "}", ",", ";", ":", "=", "<", ">", "&", "|", "~",
        "!", "@", ".")
_CLOSERS = (")", "]", "}", "'", ".'")


def _tokenize(text: str) -> list[_Tok]:
    toks: list[_Tok] = []
    i, n, space = 0, len(text), False
    while i < n:
        c = text[i]
        if c in " \t\r\n":
            space, i = True, i + 1
            continue
        prev = toks[-1] if toks else None
        if c == "'" and prev is not None and not space and (
                prev.kind in ("num", "name") or prev.text in _CLOSERS):
            toks.append(_Tok("op", "'", None, space))
            i += 1
        elif c in "'\"":
            j, buf = i + 1, []
            while True:
                if j >= n:
                    raise ExpressionError(f"unterminated text {text[i:i + 20]!r}")
                if text[j] == c:
                    if j + 1 < n and text[j + 1] == c:  # '' inside '...' is one quote
                        buf.append(c)
                        j += 2
                        continue
                    break
                buf.append(text[j])
                j += 1
            toks.append(_Tok("str", text[i:j + 1], "".join(buf), space))
            i = j + 1
        elif c in _DIGITS or (c == "." and i + 1 < n and text[i + 1] in _DIGITS):
            m = _NUM.match(text, i)
            assert m is not None  # a digit always starts a number
            lit, i = m.group(), m.end()
            if i < n and text[i] in "ij" and not (i + 1 < n and text[i + 1] in _WORD_CHARS):
                raise ExpressionError(f"{lit}{text[i]} is complex: complex numbers are not "
                                      "supported")
            if i < n and text[i] in _WORD_CHARS:
                raise ExpressionError(f"malformed number {text[m.start():i + 1]!r}")
            value = float(lit.replace("d", "e").replace("D", "e"))
            if not math.isfinite(value):
                raise ExpressionError(f"{lit} is too large (beyond {sys.float_info.max:.3g})")
            toks.append(_Tok("num", lit, value, space))
        elif c in _LETTERS:
            m = _NAME.match(text, i)
            assert m is not None
            toks.append(_Tok("name", m.group(), None, space))
            i = m.end()
        else:
            op = next((o for o in _OPS if text.startswith(o, i)), None)
            if op is None:
                raise ExpressionError(f"unexpected character {c!r}")
            toks.append(_Tok("op", op, None, space))
            i += len(op)
        space = False
    toks.append(_Tok("end", "", None, space))
    return toks
