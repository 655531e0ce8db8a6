"""Real EV3 logs read into :class:`~ev3drive.ident.data.IdentData` (the validated container of one
test, re-exported here) and written back. :func:`read_log` reads

* **Pybricks DataLog** files: ``DataLog('time', 'command', 'angle_left', ...)`` writes the header
  line and then one line per ``log()`` call, values separated by ``", "``, time usually from a
  ``StopWatch`` in milliseconds;
* **plain CSV** with a header naming the columns (``,``, ``;``, tab or blank separated), e.g.
  ``time_s,command_left,command_right,angle_left,angle_right``.

Columns are recognised by name: time (``time``, ``t``, ``timestamp``, ``elapsed``), command
(``command``, ``cmd``, ``u``, ``duty``, ``dc``, ``power``, ``pwm``, ``input``) and angle
(``angle``, ``theta``, ``encoder``, ``enc``, ``position``, ``pos``, ``rotation``), optionally the
motor's own speed reading (``speed``, ``velocity``, ``vel``, ``omega``, ``rate``: deg/s, used only
to check the encoder, e.g. ev3dev's ``speed`` attribute), each optionally
tagged with a wheel (``left``/``l``/``b`` for port B, ``right``/``r``/``c`` for port C) and a
unit (``time_ms``, ``time (s)``, ``angle [deg]``, ``angle_rad``). One command column drives every
angle column. Columns tagged ``model``, ``ref``/``reference``, ``controller``, ``setpoint``,
``target``, ``desired`` or ``predicted`` are not measurements and are ignored, so ev3drive's own
simulation CSVs (``model_angle_left_deg``, ``ref_left_deg``, ...) read back. Time in
milliseconds is detected from the unit tag or, without one, from a median step of 0.5 or more
(no motor test is sampled slower than twice a second).

Real tests come in many shapes: square waves, single steps (the command constant from the first
sample: a step from rest, since the model takes the command before the log as 0), step sequences
with pauses, sines, chirps, PRBS. Any command that is not zero throughout is accepted here; whether
the data support each estimate is judged by :mod:`ev3drive.ident.real`, which says so with numbers.
A log without a command column (ev3dev scripts that write ``position time`` for one duty level
per file) is read with ``command=`` the level. Lines wrapped whole in quotes (a CSV writer fed a
pre-joined string) are unwrapped.

**Time that restarts at every level.** Per-step files concatenated into one (each step logged
with its own clock, e.g. ``position time`` from 0 for each duty level) have a time that drops
back to about 0 where the command changes. :func:`read_log` reads such a log as segments stitched
end to end with a :data:`RESTART_GAP_S` gap between them and says so in
:attr:`IdentData.notes`; :attr:`IdentData.restarts` holds the first sample of every segment after
the first, and the fitters give each segment its own encoder offset and initial speed (the gap's
length is then irrelevant to them: what the motor did between two files is unknown). A drop that
is not back to about 0 (within 5 median steps of the log's first time stamp), or one where the
command does not change, is time going backwards within a level, still an error naming the line.
"""

from __future__ import annotations

import csv
import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.ident.data import (
    MIN_SEGMENT_S,
    REST_S,
    STUCK_SPEED_DEG_S,
    IdentData,
    LeftOut,
    _at_index,
    _check_channel,
    _check_time,
    command_segments,
    rough_gain,
)

__all__ = ["IdentData", "LeftOut", "read_log", "write_log", "is_plain_number",
           "fast_number_block", "rough_gain", "command_segments", "LOG_LAYOUTS", "RESTART_GAP_S",
           "REST_S", "MIN_SEGMENT_S", "STUCK_SPEED_DEG_S"]

#: Layouts :func:`write_log` writes (and :func:`read_log` reads back).
LOG_LAYOUTS = ("pybricks", "csv")

#: Gap, s, put between the segments of a log whose time restarts at every level: longer than
#: any dead time fitted (0.2 s) and than the 0.1 s motion window of the breakaway search, so no
#: estimate reaches across it, and visible as a break in the plots.
RESTART_GAP_S = 1.0
#: A time that drops back to within this many median steps of the log's first time stamp, where
#: the command changes, is a restart.
_RESTART_NEAR_STEPS = 5.0


_ROLES = {
    "time": {"time", "t", "timestamp", "elapsed", "clock", "stopwatch"},
    "command": {"command", "cmd", "u", "duty", "dc", "power", "pwm", "input", "vm"},
    "angle": {"angle", "theta", "encoder", "enc", "position", "pos", "rotation", "th"},
    "speed": {"speed", "velocity", "vel", "omega", "rate"},
}
#: A token that makes a speed-named column the command (ev3dev's ``speed_sp`` set point).
_COMMAND_TAGS = {"sp"}
_WHEELS = {"left": "left", "l": "left", "b": "left", "right": "right", "r": "right",
           "c": "right"}
#: A column with one of these tokens is not the measured angle or the applied command, whatever
#: else it says: ``model_angle_left_deg`` is the green block's angle, ``ref_left_deg`` the
#: reference, ``controller_left_pct`` the unsaturated controller output (ev3drive's own CSVs).
_NOT_MEASURED = {"model", "ref", "reference", "controller", "setpoint", "target", "desired",
                 "predicted"}
_UNITS = {"s", "sec", "ms", "msec", "us", "deg", "degrees", "rad", "pct", "percent", "v"}
_UNIT_SCALE = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "msec": 1e-3, "us": 1e-6}


def _tokens(name: str) -> list[str]:
    s = name.replace("%", " pct ")
    s = re.sub(r"([a-z])([A-Z])", r"\1 \2", s)
    return [tok for tok in re.split(r"[^A-Za-z0-9]+", s.lower()) if tok]


def _classify(name: str) -> tuple[str | None, str | None, str | None]:
    """Return (role, wheel, unit) of a header name."""
    toks = _tokens(name)
    role = next((r for tok in toks for r, vocab in _ROLES.items() if tok in vocab), None)
    if role == "speed" and any(tok in _COMMAND_TAGS for tok in toks):
        role = "command"
    if role in ("angle", "command", "speed") and any(tok in _NOT_MEASURED for tok in toks):
        role = None
    if role is None and toks and toks[0] in {"s", "ms"}:
        role = "time"
    wheel = next((_WHEELS[tok] for tok in toks if tok in _WHEELS), None)
    unit = next((tok for tok in toks[1:] if tok in _UNITS), None)
    if role == "time" and unit is None and toks and toks[0] in {"s", "ms"}:
        unit = toks[0]
    return role, wheel, unit


#: A number in a log's cell: plain ASCII decimal notation, as the options read it (``1_000`` and
#: full-width digits, which Python's ``float`` accepts, are not numbers a logger writes);
#: ``nan``/``inf`` match so that they are refused by name further on.
_PLAIN_NUMBER = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|(?i:nan|inf|infinity))",
                           re.ASCII)


def is_plain_number(s: str) -> bool:
    """Whether the cell ``s`` is a number as a logger writes it (:data:`_PLAIN_NUMBER`)."""
    return _PLAIN_NUMBER.fullmatch(s) is not None


def _unquote(line: str) -> str:
    """``"10, 0.02, 0, 1520"`` -> ``10, 0.02, 0, 1520``: a line quoted whole as one cell."""
    st = line.strip()
    if len(st) >= 2 and st[0] == st[-1] == '"' and '"' not in st[1:-1]:
        return st[1:-1]
    return line


def _delimiter(lines: list[str]) -> str | None:
    """The cell separator of a log's first data lines (None: blanks)."""
    sample = "\n".join(lines[:20])
    for delim in (",", ";", "\t"):
        if delim in sample:
            return delim
    return None


def _cells(line: str, delim: str | None) -> list[str]:
    """The cells of one data line (one line at a time, so a quoted cell cannot swallow line
    breaks and shift the numbers)."""
    if delim is None:
        return line.split()
    return [c.strip() for c in next(csv.reader([line], delimiter=delim), [])]


#: Data lines parsed at a time: a block of text and its numbers, never the whole file's cells.
_CHUNK_LINES = 1 << 14


def fast_number_block(text: str, n: int, delim: str | None, ncol: int) -> np.ndarray | None:
    """The numbers of ``n`` data lines (``text``, each ended by ``\n``) of ``ncol`` plain
    numbers each: the common case, checked and read a block at a time in C loops; None when
    any line is not of that shape (the block is then read line by line, with the line-by-line
    refusals). A cell is read as :data:`_PLAIN_NUMBER` reads it: ASCII only, no ``_`` (which
    ``float`` would accept), anything else ``float`` refuses."""
    if not text.isascii() or "_" in text or '"' in text:
        return None
    b = np.frombuffer(text.encode("ascii"), np.uint8)
    ends = b == 10
    if delim is None:
        gap = np.isin(b, np.frombuffer(b" \t\n", np.uint8))
        starts = ~gap & np.concatenate(([True], gap[:-1]))  # a cell starts after a gap
        per_line = np.diff(np.cumsum(starts)[ends], prepend=0)
        if not (per_line == ncol).all():
            return None
        cells = text.split()
    else:
        per_line = np.diff(np.cumsum(b == ord(delim))[ends], prepend=0)
        if not (per_line == ncol - 1).all() or _blank_in_cell(delim).search(text):
            return None
        cells = text.replace(delim, " ").split()
    if len(cells) != n * ncol:  # an empty cell
        return None
    try:
        return np.array(cells, dtype=float).reshape(n, ncol)
    except ValueError:  # a cell that is not a number: the line-by-line reading names it
        return None


def _blank_in_cell(delim: str) -> re.Pattern[str]:
    """Blanks between two characters of one cell (``1 2,3``: not a number)."""
    d = re.escape(delim)
    return re.compile(f"[^\\s{d}][^\\S\n{d}]+[^\\s{d}]")


class _LogBlocks:
    """The data lines of a log, read a block at a time: header, separator, then numbers."""

    def __init__(self, p: Path) -> None:
        from ev3drive.io.files import iter_user_lines

        self.p = p
        self._blocks = iter_user_lines(p, option="--log", kind="log")
        self._lineno = 0

    def data_lines(self) -> Any:
        """``(numbers, lines)`` of the next non-blank, non-comment lines, a block at a time."""
        for block in self._blocks:
            first = self._lineno + 1
            self._lineno += len(block)
            if all(map(str.strip, block)) and not any("#" in ln for ln in block):
                # no blank or comment line (the common case): the numbers run on
                nos: Any = np.arange(first, first + len(block))
                lines = block
            else:
                keep = [i for i, ln in enumerate(block)
                        if ln.strip() and not ln.lstrip().startswith("#")]
                nos, lines = np.asarray(keep, dtype=np.int64) + first, [block[i] for i in keep]
            if any('"' in ln for ln in lines):
                lines = [_unquote(ln) if '"' in ln else ln for ln in lines]
            for k in range(0, len(lines), _CHUNK_LINES):
                yield nos[k:k + _CHUNK_LINES], lines[k:k + _CHUNK_LINES]


def _parse_block(p: Path, nos: list[int], lines: list[str], delim: str | None, ncol: int,
                 columns: list[str] | None) -> np.ndarray:
    """The numbers of a block of data lines, ``(len(lines), ncol)``; a line that is not
    ``ncol`` numbers is refused naming it."""
    fast = fast_number_block("\n".join(lines) + "\n", len(lines), delim, ncol)
    if fast is not None:
        return fast
    out = np.empty((len(lines), ncol))
    for i, (k, line) in enumerate(zip(nos, lines, strict=True)):
        row = _cells(line, delim)
        row = [c for c in row if c != ""] if len(row) > ncol else row
        if len(row) != ncol:
            if columns is not None:
                raise ParameterError("columns", ",".join(columns), f"names {ncol} columns; "
                                     f"{p.name}:{k} has {len(row)} cells")
            raise ParameterError("log", f"{p.name}:{k}", f"has {len(row)} cells, header {ncol}")
        if not all(is_plain_number(c) for c in row):
            raise ParameterError("log", f"{p.name}:{k}", f"non-numeric cell in {row!r}")
        out[i] = [float(c) for c in row]
    return out


def read_log(path: str | Path, *, columns: list[str] | None = None, time_unit: str = "auto",
             source: str | None = None, command: float | None = None) -> IdentData:
    """Read a motor-test log (Pybricks DataLog or header-named CSV) into :class:`IdentData`.

    Parameters
    ----------
    path : str or Path
        The file.
    columns : list of str, optional
        Names for the columns of a file without a header line (e.g.
        ``["time_ms", "command", "angle_left", "angle_right"]``), or to override the header.
    time_unit : {"auto", "s", "ms"}
        Unit of the time column; ``"auto"`` uses the column's unit tag, else a median step
        >= 0.5 means milliseconds.
    source : str, optional
        Description recorded in results (default: the path).
    command : float, optional
        The command, %, of a log without a command column (one duty level per file, held from
        the first sample: a step from rest). Refused when the log has a command column.

    Returns
    -------
    IdentData
        Wheels named ``left``/``right`` when tagged, else ``motor`` (one) or ``motor1``, ...

    Raises
    ------
    ParameterError
        Unreadable file, missing or ambiguous columns, non-numeric cells, or data that fails the
        checks of :class:`IdentData`.
    """

    p = Path(path)
    # the one reader of user files: regular files only (a FIFO or /dev/zero refused at once),
    # within the size limit of a log, read a block at a time: the text of one block and the
    # numbers of the file are held, never the whole file's text or cells
    blocks = _LogBlocks(p).data_lines()
    first_nos, first = next(blocks, ([], []))
    if not first:
        raise ParameterError("log", str(p), "has no data lines (it is empty, or blank lines "
                             "and # comments only)")
    delim = _delimiter(first)
    row0 = _cells(first[0], delim)
    has_header = not all(is_plain_number(c) for c in row0 if c)
    header = row0 if has_header else None
    if columns is not None:
        header = list(columns)
    if header is None:
        raise ParameterError("log", str(p), "has no header line: name the columns (columns=...)")
    ncol = len(header)
    parts: list[np.ndarray] = []
    line_nos: list[np.ndarray] = []
    skip = 1 if has_header else 0
    # chained, not unpacked: one block of text held at a time
    for nos, lines in itertools.chain([(first_nos[skip:], first[skip:])], blocks):
        if lines:
            parts.append(_parse_block(p, nos, lines, delim, ncol, columns))
            line_nos.append(np.asarray(nos, dtype=np.int32))  # 4 bytes a line
    if not parts:
        raise ParameterError("log", str(p), "has a header but no data rows")
    body_lines = line_nos[0] if len(line_nos) == 1 else np.concatenate(line_nos)
    del line_nos
    start = 0
    for part in parts:
        bad = ~np.isfinite(part)
        if bad.any():
            k = start + int(np.flatnonzero(bad.any(axis=1))[0])
            raise ParameterError("log", f"{p.name}:{body_lines[k]}", f"NaN or infinite value "
                                 f"in {_cells(_line_at(p, int(body_lines[k])), delim)!r}")
        start += part.shape[0]
    arr = _Table(parts)  # the blocks' numbers, joined a column at a time
    del parts
    held = [arr]  # handed over: _assemble drops the table once its columns are taken
    del arr
    return _assemble(held, header, time_unit, source or str(p),
                     at=lambda k: f"{p.name}:{int(body_lines[k])}", command=command)


def _line_at(p: Path, number: int) -> str:
    """Line ``number`` of the log ``p`` (for a refusal that quotes it), read again a block at a
    time."""
    from ev3drive.io.files import iter_user_lines

    seen = 0
    for block in iter_user_lines(p, option="--log", kind="log"):
        if seen + len(block) >= number:
            line = block[number - seen - 1]
            return _unquote(line) if '"' in line else line
        seen += len(block)
    return ""


class _Table:
    """A log's numbers as the blocks read them; ``table[:, j]`` is column ``j`` joined (a new
    array), so the whole table is never held twice."""

    def __init__(self, parts: list[np.ndarray]) -> None:
        self.parts = parts
        self.shape = (sum(q.shape[0] for q in parts), parts[0].shape[1])

    def __getitem__(self, key: tuple[Any, Any]) -> np.ndarray:
        rows, j = key
        if rows != slice(None):
            raise IndexError("a log's table is read a whole column at a time")
        if isinstance(j, list):
            return np.column_stack([self[:, i] for i in j])
        return np.concatenate([q[:, j] for q in self.parts])


def _assemble(table: np.ndarray | _Table | list[np.ndarray | _Table], header: list[str],
              time_unit: str, source: str, at: Any = _at_index, command: float | None = None
              ) -> IdentData:
    """The :class:`IdentData` of a log's numbers ``table`` (rows x columns; or a one-element
    list holding it, which is emptied once its columns are taken, so a long log's table is
    not held beside them)."""
    arr: Any = table.pop() if isinstance(table, list) else table
    found: dict[str, list[tuple[str | None, str | None, int]]] = {r: [] for r in _ROLES}
    for j, name in enumerate(header):
        role, wheel, unit = _classify(name)
        if role is not None:
            found[role].append((wheel, unit, j))
    if command is not None:
        if found["command"]:
            raise ParameterError("command", command, "the log has a command column "
                                 f"({header[found['command'][0][2]]!r}); give one or the other")
        if not math.isfinite(command) or abs(command) > 100:
            raise ParameterError("command", command, "must be a percentage in [-100, 100]")
        arr = np.column_stack([arr[:, list(range(arr.shape[1]))],
                               np.full(arr.shape[0], float(command))])
        header = [*header, "command"]
        found["command"].append((None, None, arr.shape[1] - 1))
    for role in ("time", "command", "angle"):
        if not found[role]:
            hint = ("; a log of one duty level per file has none: give its level with "
                    "--command (read_log(..., command=...))" if role == "command" else "")
            raise ParameterError("log", header, f"no {role} column (named e.g. "
                                 f"{sorted(_ROLES[role])[:4]}){hint}")
    if len(found["time"]) > 1:
        raise ParameterError("log", header, "more than one time column")
    _, tunit, tj = found["time"][0]
    t = arr[:, tj]
    if time_unit not in ("auto", "s", "ms"):
        raise ParameterError("time_unit", time_unit, "must be 'auto', 's' or 'ms'")
    if time_unit != "auto":
        tunit = time_unit
    if tunit is None:
        steps = np.diff(t)
        tunit = "ms" if steps.size and float(np.median(steps)) >= 0.5 else "s"
    if tunit not in _UNIT_SCALE:
        raise ParameterError("log", header[tj], f"time unit {tunit!r} is not s or ms")
    t = t * _UNIT_SCALE[tunit]
    angles = found["angle"]
    cmds = found["command"]
    names = _wheel_names(angles, "angle", header)
    ang = np.empty((t.size, len(angles)))
    for i, (_, unit, j) in enumerate(angles):
        ang[:, i] = arr[:, j] * (180.0 / math.pi if unit == "rad" else 1.0)
    for _, unit, j in cmds:
        if unit == "v":
            raise ParameterError("log", header[j], "command must be in percent of supply, not V")
    if len(cmds) == 1:
        cmd = np.repeat(arr[:, cmds[0][2]][:, None], len(angles), axis=1)
    else:
        by_wheel = {w: j for w, _, j in cmds}
        if len(by_wheel) != len(cmds) or None in by_wheel or set(by_wheel) != set(names):
            raise ParameterError("log", header, "command columns must match the angle columns "
                                 "wheel by wheel (e.g. command_left/angle_left), or be one")
        cmd = np.column_stack([arr[:, by_wheel[w]] for w in names])
    speed = None
    if found["speed"]:
        by_w = {w: j for w, _, j in found["speed"]}
        if len(found["speed"]) == len(angles) == 1:
            speed = arr[:, [found["speed"][0][2]]]
        elif set(by_w) == set(names) and len(by_w) == len(found["speed"]):
            speed = np.column_stack([arr[:, by_w[w]] for w in names])
        # otherwise the speed columns cannot be matched to the wheels: the check goes without
        if speed is not None:
            rad = [u == "rad" for _, u, _ in found["speed"]]
            speed = speed * (180.0 / math.pi if all(rad) else 1.0)
    del arr  # every column taken: the table goes before the checks' temporaries come
    t, rep_notes = _spread_repeats(t, at) if tunit == "ms" else (t, ())
    restarts, notes = _restarts(t, cmd, at)
    # here, on the file's own time stamps, so a bad one is named by its line and its value
    _check_time(t, at, restarts)
    t = _stitch(t, restarts)
    for i, (_, _, j) in enumerate(angles):  # the channels too, naming lines and columns
        _check_channel(t, cmd[:, i], ang[:, i], names[i], restarts, at, header[j])
    for a in (t, cmd, ang, speed):  # this function's own arrays: IdentData keeps, not copies
        if a is not None:
            a.flags.writeable = False
    return IdentData(t, cmd, ang, tuple(names), source, speed, restarts, rep_notes + notes)


def _restarts(t: np.ndarray, cmd: np.ndarray, at: Any) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """The samples where the time restarts (a per-step file joined after the previous one) and
    the notes.

    A restart is a drop of the time where the command changes, back to within half of the
    previous part's duration from the log's first time stamp; a first sample later than
    :data:`_RESTART_NEAR_STEPS` median steps after the clock's start is read too, with a note
    naming its line (the part's start state is measured, not assumed). Any other drop of the
    time is left for :func:`_check_time` to refuse with its line.
    """
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0) + 1
    if back.size == 0:
        return (), ()
    fwd = dt[dt > 0]
    step = float(np.median(fwd)) if fwd.size else 0.0
    near0 = abs(float(t[0])) + _RESTART_NEAR_STEPS * step
    changed = np.any(cmd[1:] != cmd[:-1], axis=1)
    restarts: list[int] = []
    late: list[int] = []
    start = 0
    for k in (int(k) for k in back):
        if not changed[k - 1]:
            continue
        if t[k] <= near0:
            restarts.append(k)
        elif t[k] - t[0] <= 0.5 * (t[k - 1] - t[start]):
            restarts.append(k)
            late.append(k)
        else:
            continue
        start = k
    if not restarts:
        return (), ()
    shown = [f"{at(k)}, {float(t[k]):.6g} s after {float(t[k - 1]):.6g} s"
             for k in restarts[:3]]
    more = f"; and {len(restarts) - 3} more" if len(restarts) > 3 else ""
    notes = [f"time restarts where the command changes ({'; '.join(shown)}{more}): read as "
             f"{len(restarts) + 1} parts stitched end to end with a {RESTART_GAP_S:g} s gap, "
             "each its own experiment from its own measured state (at rest when it starts at "
             "rest) with its own encoder offset in the fits"]
    for k in late:
        notes.append(f"{at(k)}: the first sample after the restart is late, "
                     f"{float(t[k] - t[0]):.4g} s after the clock's start "
                     f"({(t[k] - t[0]) / step:.0f} sample periods; the others start within "
                     f"{_RESTART_NEAR_STEPS:g}): read as a restart, its part's start state "
                     "measured from its own samples")
    return tuple(restarts), tuple(notes)


def _spread_repeats(t: np.ndarray, at: Any) -> tuple[np.ndarray, tuple[str, ...]]:
    """Repeated whole-millisecond stamps of a time column in ms (Pybricks ``DataLog`` with a
    ``StopWatch``, catching up after an overrun, writes two rows within one millisecond) spread
    evenly over that millisecond in row order, with a note; other repeated stamps are left for
    :func:`_check_time` to refuse."""
    ms = t * 1e3  # t in s
    whole = bool(np.all(np.abs(ms - np.round(ms)) < 1e-6))
    rep = np.flatnonzero(np.diff(t) == 0) + 1
    if rep.size == 0 or not whole:
        return t, ()
    out = t.copy()
    one_ms = 1e-3
    k = 0
    while k < rep.size:
        a = int(rep[k]) - 1  # the first row of the run of equal stamps
        b = a + 1
        while b < t.size and t[b] == t[a]:
            b += 1
        n = b - a
        out[a:b] = t[a] + one_ms * np.arange(n) / n
        k = int(np.searchsorted(rep, b))
    shown = ", ".join(at(int(k)) for k in rep[:3]) + (
        f" and {rep.size - 3} more" if rep.size > 3 else "")
    note = (f"{rep.size} repeated time stamps in whole milliseconds ({shown}; a logger catching "
            "up after an overrun writes two rows in one millisecond): read in the order of the "
            "rows, each run of equal stamps spread evenly over its millisecond")
    return out, (note,)


def _stitch(t: np.ndarray, restarts: tuple[int, ...]) -> np.ndarray:
    """Shift each segment to start :data:`RESTART_GAP_S` after the previous one's last sample."""
    out = t.copy()
    for k in restarts:
        out[k:] += out[k - 1] + RESTART_GAP_S - out[k]  # later restarts shift it again
    return out


def _wheel_names(cols: list[tuple[str | None, str | None, int]], role: str,
                 header: list[str]) -> list[str]:
    wheels = [w for w, _, _ in cols]
    if len(cols) == 1:
        return [wheels[0] or "motor"]
    if None in wheels or len(set(wheels)) != len(wheels):
        if None not in wheels:
            raise ParameterError("log", header, f"two {role} columns for the same wheel")
        return [f"motor{i + 1}" for i in range(len(cols))]
    return [str(w) for w in wheels]


def write_log(path: str | Path, data: IdentData, *, layout: str = "pybricks") -> Path:
    """Write ``data`` as a log :func:`read_log` reads back (e.g. a simulated test).

    Parameters
    ----------
    path : str or Path
        Output file.
    data : IdentData
        The test.
    layout : {"pybricks", "csv"}
        ``"pybricks"``: DataLog style, ``", "`` separated, time in integer ms;
        ``"csv"``: plain CSV with ``time_s`` and full precision.

    Returns
    -------
    Path

    Notes
    -----
    A test with :attr:`IdentData.restarts` is written as it was read: each segment's time from
    0 again, so that :func:`read_log` finds the same restarts (where the command changes).
    """
    if layout not in LOG_LAYOUTS:
        raise ParameterError("layout", layout, f"must be one of {LOG_LAYOUTS}")
    p = Path(path)
    names = [f"command_{w}" for w in data.wheels] + [f"angle_{w}" for w in data.wheels]
    seg0 = data.segment_start
    t = data.time_s - data.time_s[seg0]  # each segment from 0 (no restarts: the first sample)
    cols = np.column_stack([data.command_pct, data.angle_deg])
    lines = []
    if layout == "pybricks":
        lines.append(", ".join(["time"] + names))
        for k in range(t.size):
            vals = [f"{round(t[k] * 1000)}"] + [f"{v:g}" for v in cols[k]]
            lines.append(", ".join(vals))
    else:
        lines.append(",".join(["time_s"] + names))
        for k in range(t.size):
            lines.append(",".join([repr(float(t[k]))] + [repr(float(v)) for v in cols[k]]))
    p.write_text("\n".join(lines) + "\n")
    return p
