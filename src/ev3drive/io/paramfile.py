"""Parameter files: TOML, the JSON sidecar of a run, and the lab's ``Robot_model_param.m``.

TOML and JSON hold the sections of :meth:`ev3drive.sim.SimConfig.from_dict` (``sim``, ``lab``,
``robot``, ``signals``, ``controllers``); anything not given keeps its default::

    [sim]
    mode = "closed-loop"
    disturbance = true
    [lab]
    Kc = 3.5          # the lab's names or the field names (kc)
    [robot.battery]
    open_circuit_v = 7.0

The MATLAB script is read, never executed: numeric assignments of the lab's names with simple
arithmetic (``1/6``, ``2*Ts``, ``To^2``, ``pi``) are evaluated by a small expression evaluator
over Python's ``ast``; comments and ``clear``/``close``/``clc`` are skipped; the ``tf``/``c2d``/
``tfdata`` lines are recognised as what ev3drive computes itself; any other line is reported
with its number; a malformed assignment is refused with its number.
"""

from __future__ import annotations

import ast
import json
import math
import operator
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import LAB_ALIASES

__all__ = ["ParamFile", "load_param_file", "parse_matlab_script", "safe_eval"]

_BINOPS = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
    ast.Div: operator.truediv, ast.Pow: operator.pow,
}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_CONSTANTS = {"pi": math.pi}
_FUNCS = {"sqrt": math.sqrt, "exp": math.exp}


def safe_eval(expr: str, names: dict[str, float] | None = None) -> float:
    """Evaluate an arithmetic expression of numbers and known names, without ``eval``.

    Accepts ``+ - * / ^`` (``^`` and ``.^`` as power, ``.*``/``./`` as products), parentheses,
    ``pi``, ``sqrt(x)``, ``exp(x)`` and the names in ``names``.

    Raises
    ------
    ValueError
        For anything else (a string, an unknown name, a call, an index, ...), with the reason.
    """
    env = {**_CONSTANTS, **(names or {})}
    text = expr.strip().replace(".^", "^").replace(".*", "*").replace("./", "/")
    text = text.replace("^", "**")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        raise ValueError(f"not an arithmetic expression: {expr.strip()!r}") from None

    def ev(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            try:
                return float(_BINOPS[type(node.op)](ev(node.left), ev(node.right)))
            except ZeroDivisionError:
                raise ValueError(f"division by zero in {expr.strip()!r}") from None
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return float(_UNARY[type(node.op)](ev(node.operand)))
        if isinstance(node, ast.Name):
            if node.id not in env:
                raise ValueError(f"unknown name {node.id!r}")
            return float(env[node.id])
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in _FUNCS and len(node.args) == 1 and not node.keywords:
            return float(_FUNCS[node.func.id](ev(node.args[0])))
        raise ValueError(f"unsupported element {ast.dump(node)[:40]}... in {expr.strip()!r}")

    value = ev(tree)
    if not math.isfinite(value):
        raise ValueError(f"{expr.strip()!r} is not finite")
    return value


@dataclass(frozen=True)
class ParamFile:
    """A parsed parameter file.

    Attributes
    ----------
    path : Path
        The file.
    data : dict
        Sections for :meth:`ev3drive.sim.SimConfig.from_dict`.
    notes : tuple of str
        What was skipped or recognised, with line numbers (MATLAB scripts).
    """

    path: Path
    data: dict[str, Any]
    notes: tuple[str, ...] = ()


_SKIP = re.compile(r"^(clear|close|clc|format|disp|fprintf)\b", re.IGNORECASE)
_ASSIGN = re.compile(r"^([A-Za-z]\w*)\s*=(?!=)\s*(.*)$")
_COMPUTED = re.compile(r"\b(tf|c2d|tfdata|zpk|ss)\s*\(")


def _strip_comment(line: str) -> str:
    out, quote = [], False
    for ch in line:
        if ch == "'" and (not out or out[-1] in " =(,[;" or quote):
            quote = not quote
        if ch == "%" and not quote:
            break
        out.append(ch)
    return "".join(out)


def _statements(line: str) -> list[str]:
    # split on ';' and ',' at bracket depth 0 (MATLAB statement separators)
    parts, depth, cur = [], 0, []
    for ch in line:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch in ";," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


def parse_matlab_script(text: str, source: str = "Robot_model_param.m"
                        ) -> tuple[dict[str, float], list[str]]:
    """Read the lab's numeric assignments from a MATLAB parameter script.

    Parameters
    ----------
    text : str
        The script.
    source : str
        Its name, used in messages (``source:LINE``).

    Returns
    -------
    values : dict of str to float
        The lab's parameters found, by their lab names (``Km``, ``Ts``, ...).
    notes : list of str
        One line per statement that was recognised but not used, or not understood.

    Raises
    ------
    ParameterError
        For a malformed assignment, naming ``source:LINE``.
    """
    env: dict[str, float] = {}
    values: dict[str, float] = {}
    notes: list[str] = []
    for no, raw in enumerate(text.splitlines(), 1):
        for stmt in _statements(_strip_comment(raw)):
            where = f"{source}:{no}"
            if _SKIP.match(stmt):
                continue
            if _COMPUTED.search(stmt):
                notes.append(f"{where}: '{stmt}' is computed by ev3drive itself "
                             "(controllers.open_loop_inverse); skipped")
                continue
            m = _ASSIGN.match(stmt)
            if not m:
                notes.append(f"{where}: '{stmt}' is not a numeric assignment; ignored")
                continue
            name, expr = m.groups()
            try:
                value = safe_eval(expr, env)
            except ValueError as exc:
                raise ParameterError(where, stmt, f"malformed assignment: {exc}") from None
            env[name] = value
            if name in LAB_ALIASES:
                values[name] = value
            else:
                notes.append(f"{where}: '{name}' is not a lab parameter ev3drive uses; ignored")
    return values, notes


def load_param_file(path: str | Path) -> ParamFile:
    """Read a ``.toml``, ``.json`` (a run's sidecar) or ``.m`` parameter file.

    Raises
    ------
    Ev3DriveError
        If the file is missing, of an unknown type, or malformed (with the line when known).
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError("--params", str(p), "no such file")
    text = p.read_text()
    suffix = p.suffix.lower()
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError("--params", str(p), f"malformed TOML: {exc}") from None
        return ParamFile(p, data)
    if suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError("--params", str(p), f"malformed JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ParameterError("--params", str(p), "JSON must hold an object of sections")
        return ParamFile(p, data)
    if suffix == ".m":
        values, notes = parse_matlab_script(text, p.name)
        return ParamFile(p, {"lab": values}, tuple(notes))
    raise Ev3DriveError(f"--params = {str(p)!r}: unknown file type {suffix!r} "
                        "(use .toml, .json or the lab's .m script)")
