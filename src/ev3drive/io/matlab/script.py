"""A lab script read without running it: its assignments evaluated, the rest skipped with a note."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.io.matlab.evaluator import evaluate
from ev3drive.io.matlab.functions import FUNCTIONS
from ev3drive.io.matlab.tfalgebra import _same_tf
from ev3drive.io.matlab.values import (
    MAX_EXPR_CHARS,
    ExpressionError,
    TransferFunction,
    UnknownNameError,
    Value,
    _array,
    _describe,
    _fmt_vec,
)
from ev3drive.model.controllers import tustin_open_loop_coeffs
from ev3drive.model.params import LAB_ALIASES, LabParams


@dataclass(frozen=True)
class MatlabScript:
    """What :func:`read_matlab_script` found in a script.

    Attributes
    ----------
    values : dict of str to float
        The lab's parameters, by their lab names (``Km``, ``Ts``, ...).
    lines : dict of str to int
        The line of the assignment each value comes from.
    notes : tuple of str
        One line per statement skipped or recognised, ``file:line: ...``.
    hints : dict of str to str
        For a lab name, the likely mix-up behind its value (``Km = Ke``).
    """

    values: dict[str, float]
    lines: dict[str, int]
    notes: tuple[str, ...]
    hints: dict[str, str] = field(default_factory=dict)


_HOUSEKEEPING = {"clear", "clc", "close", "format", "clearvars", "more", "warning", "beep",
                 "tic", "toc", "diary", "echo", "pause", "home"}
_PLOTTING = {"figure", "plot", "plot3", "hold", "grid", "xlabel", "ylabel", "zlabel", "title",
             "legend", "axis", "xlim", "ylim", "zlim", "clf", "cla", "subplot", "stairs", "stem",
             "bar", "scatter", "semilogx", "semilogy", "loglog", "text", "line", "drawnow",
             "print", "saveas", "colorbar", "sgtitle", "bode", "bodeplot", "step", "impulse",
             "nyquist", "nichols", "rlocus", "margin", "pzmap", "lsim", "sisotool",
             "rltool", "gcf", "gca", "set", "box", "shg"}
_SIMULINK = {"open_system", "sim", "set_param", "get_param", "load_system", "close_system",
             "save_system", "simset", "simulink", "slbuild", "find_system"}
_BLOCKS = {"for", "parfor", "while", "if", "switch", "try", "function"}
_BLOCK_END = re.compile(r"^end(?:for|while|if|switch|function|try|_try_catch)?$")
_BRANCHES = {"else", "elseif", "case", "otherwise", "catch", "break", "continue", "return"}
_WORD = re.compile(r"^([A-Za-z]\w*)", re.ASCII)
_MULTI = re.compile(r"^\[\s*((?:[A-Za-z]\w*|~)(?:\s*,?\s*(?:[A-Za-z]\w*|~))*)\s*\]$", re.ASCII)
_FOR_VAR = re.compile(r"^(?:par)?for\s*\(?\s*([A-Za-z]\w*)\s*=", re.ASCII)
#: Names that usually hold a motor's back-EMF or torque constant (V s/rad, N m/A).
_BACK_EMF = re.compile(r"^(?:k_?[ebtv]\w*|kemf\w*|kb\w*|emf\w*)$", re.IGNORECASE | re.ASCII)


def _short(stmt: str) -> str:
    """A statement as shown in a message (a 200k-term line is not printed whole)."""
    return stmt if len(stmt) <= 80 else stmt[:77] + "..."


def _scan(line: str) -> tuple[str, bool]:
    """Return ``line`` without its comment and whether it ends in ``...`` (continued)."""
    out: list[str] = []
    quote: str | None = None
    i = 0
    while i < len(line):
        ch = line[i]
        if quote:
            out.append(ch)
            if ch == quote:
                quote = None
            i += 1
            continue
        if ch == '"' or (ch == "'" and (not out or out[-1] in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch == "%":
            break
        elif line.startswith("...", i):
            return "".join(out), True
        out.append(ch)
        i += 1
    return "".join(out), False


def _depths(text: str) -> tuple[int, int]:
    """Open ``[``/``{`` and ``(`` at the end of ``text`` (outside quotes)."""
    sq = par = 0
    quote: str | None = None
    prev = ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not prev or prev in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "[{":
            sq += 1
        elif ch in "]}":
            sq -= 1
        elif ch == "(":
            par += 1
        elif ch == ")":
            par -= 1
        prev = ch
    return sq, par


def _logical_lines(text: str) -> list[tuple[int, str]]:
    """Join continued lines (``...`` and open brackets) and drop comments and block comments."""
    out: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    in_block = False
    for no, raw in enumerate(text.splitlines(), 1):
        s = raw.strip()
        if in_block:
            in_block = s != "%}"
            continue
        if s == "%{":
            in_block = True
            continue
        code, continued = _scan(raw)
        start, buf = (pending[0], pending[1] + code) if pending else (no, code)
        if len(buf) > 2 * MAX_EXPR_CHARS:  # keep joining bounded; evaluation refuses it
            out.append((start, buf))
            pending = None
            continue
        sq, _ = _depths(buf)
        if continued:
            pending = (start, buf + " ")
        elif sq > 0:
            pending = (start, buf + ";")  # a newline inside brackets separates rows
        else:
            out.append((start, buf))
            pending = None
    if pending:
        out.append(pending)
    return out


def _statements(code: str) -> list[str]:
    """Split on ``;`` and ``,`` outside brackets and quotes (MATLAB statement separators)."""
    parts: list[str] = []
    cur: list[str] = []
    depth = 0
    quote: str | None = None
    for ch in code:
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not cur or cur[-1] in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth = max(depth - 1, 0)
        if ch in ";," and depth == 0 and quote is None:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def _split_assignment(stmt: str) -> tuple[str, str] | None:
    """``(lhs, rhs)`` at the first ``=`` outside brackets and quotes that is not ``==``."""
    depth = 0
    quote: str | None = None
    prev = ""
    for i, ch in enumerate(stmt):
        if quote:
            if ch == quote:
                quote = None
        elif ch == '"' or (ch == "'" and (not prev or prev in " \t=([{,;+-*/^:<>&|~!")):
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "=" and depth == 0 and prev not in "=<>~!" and stmt[i + 1:i + 2] != "=":
            return stmt[:i].strip(), stmt[i + 1:].strip()
        prev = ch
    return None


@dataclass
class _Block:
    kind: str
    start: int
    var: str | None
    depth: int = 1
    assigned: dict[str, int] = field(default_factory=dict)


class _ScriptReader:
    def __init__(self, source: str) -> None:
        self.source = source
        self.env: dict[str, Value] = {}
        self.line_of: dict[str, int] = {}
        self.values: dict[str, float] = {}
        self.lines: dict[str, int] = {}
        self.hints: dict[str, str] = {}
        self.notes: list[tuple[int, str]] = []  # (line, note): sorted by line at the end
        self.unknown: dict[str, tuple[str, int]] = {}  # name -> (why it has no value, line)
        self.block: _Block | None = None
        self.tfs: list[tuple[str, int, TransferFunction]] = []
        self.tfdata: list[tuple[tuple[str, str], int, np.ndarray, np.ndarray, float]] = []

    def where(self, line: int, end: int | None = None) -> str:
        return f"{self.source}:{line}" + (f"-{end}" if end is not None and end != line else "")

    def note(self, line: int, text: str) -> None:
        self.notes.append((line, f"{self.where(line)}: {text}"))

    # -- statements ------------------------------------------------------------------------
    def statement(self, line: int, stmt: str) -> None:
        m = _WORD.match(stmt)
        word = m.group(1) if m else ""
        rest = stmt[len(word):].lstrip()
        is_assign = rest.startswith("=") and not rest.startswith("==")
        if self.block is not None:
            self.in_block(line, stmt, word, is_assign)
            return
        if word in _BLOCKS and not is_assign:
            fv = _FOR_VAR.match(stmt)
            self.block = _Block(word, line, fv.group(1) if fv else None)
            return
        if (_BLOCK_END.match(stmt) or word in _BRANCHES) and not is_assign:
            self.note(line, f"'{stmt}' outside a block; ignored")
            return
        parts = _split_assignment(stmt)
        if parts is not None:
            lhs, rhs = parts
            if _WORD.fullmatch(lhs):
                self.assign(line, stmt, lhs, rhs)
                return
            multi = _MULTI.match(lhs)
            if multi:
                names = [n for n in re.split(r"[\s,]+", multi.group(1)) if n]
                self.assign_many(line, stmt, names, rhs)
                return
            base = _WORD.match(lhs)
            if base and base.group(1) in LAB_ALIASES:
                raise ParameterError(self.where(line), _short(stmt), f"{base.group(1)} must be "
                                     f"a single number; '{lhs} = ...' makes it an array")
            if base:
                self.forget(base.group(1), f"{base.group(1)} is changed on line {line} by "
                            f"'{lhs} = ...', which is not evaluated", line)
            self.note(line, f"'{stmt}' assigns part of a variable ({lhs}); not evaluated, "
                      "skipped")
            return
        self.command(line, stmt, word, rest)

    def command(self, line: int, stmt: str, word: str, rest: str) -> None:
        if word in _HOUSEKEEPING:
            return
        if word in _PLOTTING:
            self.note(line, f"'{stmt}' is plotting; skipped")
        elif word.lower() in _SIMULINK:
            self.note(line, f"'{stmt}' is a Simulink command (ev3drive is the simulator); "
                      "skipped")
        elif word and (word in self.env or word in FUNCTIONS) and (
                rest == "" or rest.startswith("(")):
            self.note(line, f"'{stmt}' displays a value; skipped")
        elif word and (rest == "" or rest.startswith("(") or rest[0].isalpha() or rest[0] in "'\""):
            self.note(line, f"'{stmt}' calls {word}, which ev3drive does not run; skipped")
        else:
            self.note(line, f"'{stmt}' is not an assignment; ignored")

    def in_block(self, line: int, stmt: str, word: str, is_assign: bool) -> None:
        b = self.block
        assert b is not None
        if word in _BLOCKS and not is_assign:
            b.depth += 1
            return
        if _BLOCK_END.match(stmt):
            b.depth -= 1
            if b.depth == 0:
                self.close_block(line)
            return
        parts = _split_assignment(stmt)
        if parts is not None:
            lhs = parts[0]
            names = [lhs] if _WORD.fullmatch(lhs) else (
                re.split(r"[\s,]+", _MULTI.match(lhs).group(1)) if _MULTI.match(lhs) else [])
            for n in names:
                if n and n != "~":
                    b.assigned.setdefault(n, line)

    def close_block(self, end: int | None) -> None:
        b = self.block
        assert b is not None
        self.block = None
        what = {"for": "for loop", "parfor": "parfor loop", "while": "while loop",
                "if": "if block", "switch": "switch block", "try": "try block",
                "function": "function definition"}[b.kind]
        text = f"{self.where(b.start, end)}: {what}" + (f" over {b.var}" if b.var else "")
        text += (" skipped" if b.kind == "function" else
                 " skipped (ev3drive evaluates the script's assignments; it does not run loops "
                 "or branches)")
        if end is None and b.kind != "function":
            text += "; it is not closed by 'end'"
        kept = [n for n in b.assigned if n in self.env]
        only = [n for n in b.assigned if n not in self.env]
        if only:
            text += "; it assigns " + ", ".join(only)
        if kept:
            text += "; " + ", ".join(f"{n} keeps its value from line {self.line_of[n]}"
                                     for n in kept)
        self.notes.append((b.start, text))
        lines = (f"line {b.start}" if end == b.start else
                 f"lines {b.start}-{end}" if end is not None else f"line {b.start} on")
        inside = f"the {what} at {lines}, which ev3drive does not run"
        for n in only:
            if n != b.var:
                self.unknown[n] = (f"{n} is assigned only inside {inside}", b.assigned[n])
        if b.var and b.var not in self.env:
            self.unknown[b.var] = (f"{b.var} is the variable of {inside}", b.start)

    def forget(self, name: str, why: str, line: int) -> None:
        self.env.pop(name, None)
        self.unknown[name] = (why, line)

    def explain(self, exc: ExpressionError) -> str:
        if isinstance(exc, UnknownNameError) and exc.name in self.unknown:
            return self.unknown[exc.name][0]
        return str(exc)

    def assign(self, line: int, stmt: str, name: str, rhs: str) -> None:
        where = self.where(line)
        is_lab = name in LAB_ALIASES
        try:
            value = evaluate(rhs, self.env)
        except ExpressionError as exc:
            reason = self.explain(exc)
            if is_lab:
                raise ParameterError(where, _short(stmt), f"{name} cannot be evaluated: {reason}"
                                     ) from None
            self.forget(name, f"{name} (line {line}) is not evaluated: {reason}", line)
            self.note(line, f"'{name}' is not evaluated ({reason}); ignored")
            return
        self.env[name] = value
        self.line_of[name] = line
        self.unknown.pop(name, None)
        if is_lab:
            if isinstance(value, bool) or not isinstance(value, float):
                raise ParameterError(where, _short(stmt), f"{name} must be a number, not "
                                     f"{_describe(value)}")
            self.values[name] = value
            self.lines[name] = line
            self.check_mixup(line, name, rhs)
        elif isinstance(value, TransferFunction):
            self.tfs.append((name, line, value))
        else:
            self.note(line, f"'{name}' is not a lab parameter ev3drive uses; ignored")

    def assign_many(self, line: int, stmt: str, names: list[str], rhs: str) -> None:
        targets = [n for n in names if n != "~"]
        lab = [n for n in targets if n in LAB_ALIASES]
        if lab:
            raise ParameterError(self.where(line), _short(stmt),
                                 f"{lab[0]} must be a single number assigned on its own")
        try:
            values = evaluate(rhs, self.env, nargout=len(names))
        except ExpressionError as exc:
            reason = self.explain(exc)
            for n in targets:
                self.forget(n, f"{n} (line {line}) is not evaluated: {reason}", line)
            self.note(line, f"'{stmt}' is not evaluated ({reason}); ignored")
            return
        for n, v in zip(names, values, strict=True):
            if n != "~":
                self.env[n] = v
                self.line_of[n] = line
                self.unknown.pop(n, None)
        m = re.match(r"^tfdata\s*\(\s*([A-Za-z]\w*)", rhs)
        tf = self.env.get(m.group(1)) if m else None
        if len(names) == 2 and isinstance(tf, TransferFunction) and tf.ts_s is not None:
            self.tfdata.append(((names[0], names[1]), line, _array(values[0]).ravel(),
                                _array(values[1]).ravel(), tf.ts_s))
        else:
            self.note(line, f"{', '.join(targets)} are not lab parameters ev3drive uses; "
                      "ignored")

    def check_mixup(self, line: int, name: str, rhs: str) -> None:
        src = rhs.strip()
        if name in ("Km", "Km0") and _WORD.fullmatch(src) and _BACK_EMF.match(src):
            at = f" (line {self.line_of[src]})" if src in self.line_of else ""
            self.hints[name] = (f"{name} = {src} copies {src}{at}, which looks like a back-EMF "
                                "or torque constant (V s/rad, N m/A), not the gain of "
                                "G(s) = Km/(s(Tm s+1)) in deg/(s %)")
            self.note(line, f"{self.hints[name]}: check its units")

    # -- the end -----------------------------------------------------------------------------
    def finish(self) -> MatlabScript:
        if self.block is not None:
            self.close_block(None)
        for name in LAB_ALIASES:
            if name not in self.values and name in self.unknown:
                why, line = self.unknown[name]
                raise ParameterError(self.where(line), name, f"the run needs {name}: {why}; "
                                     "assign it outside the block")
        self.controller_notes()
        notes = tuple(n for _, n in sorted(self.notes, key=lambda item: item[0]))
        return MatlabScript(dict(self.values), dict(self.lines), notes, dict(self.hints))

    def controller_notes(self) -> None:
        lab = LabParams()
        km0 = self.values.get("Km0", lab.km0)
        tm0 = self.values.get("Tm0", lab.tm0_s)
        to = self.values.get("To", lab.to_s)
        ts = self.values.get("Ts", lab.ts_s)
        col_s = TransferFunction((tm0, 1.0, 0.0), (km0 * to * to, 2 * km0 * to, km0), None)
        col_z = None
        if all(math.isfinite(v) and v > 0 for v in (km0, tm0, to, ts)):
            with np.errstate(all="ignore"):
                num_z, den_z = tustin_open_loop_coeffs(km0, tm0, to, ts)
            col_z = TransferFunction(tuple(num_z.tolist()), tuple(den_z.tolist()), ts)
        how = ("ev3drive's open-loop controller C_OL is computed by ev3drive itself from "
               "Km0, Tm0, To and Ts")
        for name, line, tf in self.tfs:
            if tf.num == (1.0, 0.0) and tf.den == (1.0,):
                self.note(line, f"{name} = tf('{tf.variable}'), the transform variable of "
                          "the transfer functions built from it")
            elif _same_tf(tf, col_s) or (col_z is not None and _same_tf(tf, col_z)):
                self.note(line, f"{name} is C_OL({tf.variable}) of the lab's Km0, Tm0, To"
                          + (", Ts" if tf.ts_s is not None else "")
                          + f" (checked equal); {how}; skipped")
            else:
                self.note(line, f"{name} = {tf} is a transfer function ev3drive does not use "
                          f"(it is not the lab's C_OL: {how}); skipped")
        for (a, b), line, num, den, tts in self.tfdata:
            tf = TransferFunction(tuple(num.tolist()), tuple(den.tolist()), tts)
            if col_z is not None and _same_tf(tf, col_z):
                self.note(line, f"{a}, {b} are the coefficients of C_OL(z) (checked equal); "
                          f"{how}; skipped")
            else:
                self.note(line, f"{a} = {_fmt_vec(num)}, {b} = {_fmt_vec(den)} are not the "
                          f"coefficients of the lab's C_OL(z) ({how}); ev3drive does not use "
                          "them: to run them, give a TOML file with a controllers.left and a "
                          f"controllers.right table holding num = {_fmt_vec(num)}, den = "
                          f"{_fmt_vec(den)} and input = \"reference\"")


def read_matlab_script(text: str, source: str = "Robot_model_param.m") -> MatlabScript:
    """Read the lab's parameters from a MATLAB script without running it.

    Parameters
    ----------
    text : str
        The script.
    source : str
        Its name, used in notes and errors (``source:LINE``).

    Returns
    -------
    MatlabScript
        The lab's values with their lines, the notes and the likely mix-ups.

    Raises
    ------
    ParameterError
        Named ``source:LINE``, when a lab parameter's assignment is malformed, cannot be
        evaluated (an unknown name, an unsupported call, an overflow, a complex value) or is
        not a number, or when a lab parameter is set only inside a skipped block.
    """
    reader = _ScriptReader(source)
    for line, code in _logical_lines(text):
        for stmt in _statements(code):
            reader.statement(line, stmt)
    return reader.finish()
