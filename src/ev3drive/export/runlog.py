"""A real run judged: an exported control loop's ``control.csv`` against the three specs.

:func:`read_control_log` reads the log every exported control loop writes (columns
:data:`~ev3drive.export.program_core.CONTROL_COLUMNS`, time in s or ms, the last line
``# end: ...``); :func:`read_manifest` reads the ``export.json`` written beside the programs
(controller, Ts, reference, delay, limit, synchronisation layer). :func:`judge_log` measures the
log the way :mod:`ev3drive.specs.judge` measures a simulated run and gives the verdicts of
:func:`~ev3drive.specs.judge.judge_robot` (the one judge); with the manifest it simulates the
same controller on the same reference and Ts and judges that run, measured the same way, beside
it. :func:`loop_timing` gives the loop-time statistics (median, 95th percentile and longest
period, late samples, grid samples skipped after them).

What a log can judge depends on its reference (the sample times are the grid's, ``k Ts``):

* spec 3 (no saturation) on the lab's triangle (ThDotRef, SqWaveFreq) covering at least one
  period: the peak controller output before the clamp, and the first instant it passes the
  limit;
* spec 2 (ramp error) on a ramp of ThDotRef reaching :data:`~ev3drive.specs.judge.RAMP_DURATION_S`
  (the mean error from :data:`~ev3drive.specs.judge.RAMP_WINDOW_S`, as the simulated ramp run),
  or on the triangle's own ramps: the mean error over the second half of every complete
  half-period, signed along the slope (:data:`TRIANGLE_RAMP_WINDOW`);
* spec 1 (stable) when the reference holds still for at least
  :data:`~ev3drive.specs.judge.HOLD_S` at the end (``export --reference triangle-hold``): the
  reversals and the error band over the last :data:`~ev3drive.specs.judge.SETTLE_S`.

A spec the log cannot judge is named with the reason. Without a hold, specs 2 and 3 are judged
on the log's evidence alone: that the motion converges is what spec 1 would show, and the
verdicts say it is not shown.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.display import Item, Summary
from ev3drive.encoding import finite_or_none
from ev3drive.errors import ParameterError
from ev3drive.export.program_core import CONTROL_COLUMNS, END_MARK
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.params import FeedbackSpecs, LabParams, RobotParams
from ev3drive.model.signals import Signal, ramp, triangle_wave
from ev3drive.sim.channels import SUMMARY
from ev3drive.specs.judge import (
    HOLD_S,
    RAMP_DURATION_S,
    RAMP_WINDOW_S,
    SETTLE_S,
    SPEC_TITLES,
    SpecCheck,
    judge_robot,
)
from ev3drive.validate.verify import triangle_run

__all__ = ["ControlLog", "LoopTiming", "Manifest", "RunJudgement", "TRIANGLE_RAMP_WINDOW",
           "beside_config", "is_program_log", "judge_log", "loop_timing", "read_control_log",
           "read_manifest"]

WHEELS = ("left", "right")
#: Spec 2 on the triangle: the error is averaged over this last fraction of every complete
#: half-period (a ramp of the triangle), as the ramp run's error from 3 s of 6 s.
TRIANGLE_RAMP_WINDOW = RAMP_WINDOW_S / RAMP_DURATION_S
#: Grid instants closer than this to a window's edge count as inside (k Ts rounding).
_EDGE = 1e-9


# --- reading ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ControlLog:
    """The rows of an exported control loop's log.

    Attributes
    ----------
    source : str
        The file.
    sample : ndarray of int, shape (K,)
        The sample index ``k`` on the Ts grid of each row.
    time_s : ndarray, shape (K,)
        When the sample's work began, s from the start of the run.
    ref_deg, controller_pct, command_pct, angle_deg : ndarray, shape (K, 2)
        Reference, controller output (before the clamp), command and encoder angle per wheel.
    overrun : ndarray of int, shape (K,)
        Grid samples skipped after each row (0: on time).
    battery_v : ndarray, shape (K,)
    end : str
        The program's last line after ``# end: `` (``""``: the log stops without one, e.g. the
        brick lost power).
    lines : ndarray of int, shape (K,)
        Each row's line in the file (for messages).
    """

    source: str
    sample: np.ndarray
    time_s: np.ndarray
    ref_deg: np.ndarray
    controller_pct: np.ndarray
    command_pct: np.ndarray
    angle_deg: np.ndarray
    overrun: np.ndarray
    battery_v: np.ndarray
    end: str
    lines: np.ndarray

    @property
    def n_rows(self) -> int:
        """Rows K."""
        return int(self.sample.size)

    @property
    def outcome(self) -> str:
        """``completed``, ``aborted``, ``interrupted``, ``error`` or ``cut`` (no end line)."""
        if not self.end:
            return "cut"
        return self.end.split(":", 1)[0].split(" ", 1)[0]

    def at(self, k: int) -> str:
        """``file:line`` of row ``k``."""
        return f"{Path(self.source).name}:{int(self.lines[k])}"


def is_program_log(path: str | Path) -> bool:
    """Whether ``path`` starts with the header of an exported control loop's (or loop
    probe's) log (its ``sample`` and ``overrun`` columns)."""
    import stat

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return False  # a pipe or a device: the reader of logs refuses it, naming it
        with open(path, encoding="utf-8-sig") as fh:
            head = fh.readline(4096)
    except (OSError, UnicodeDecodeError):
        return False
    cols = {c.strip() for c in head.split(",")}
    return {"sample", "overrun"} <= cols


def read_control_log(path: str | Path) -> ControlLog:
    """Read an exported control loop's ``control.csv``.

    Parameters
    ----------
    path : str or Path
        The log (Pybricks: ``", "`` separated, time in ms; ev3dev2: ``,``, time in s).

    Returns
    -------
    ControlLog

    Raises
    ------
    ParameterError
        Naming ``--log`` and ``file:line`` (or the missing column): unreadable file, a column
        missing, a row with the wrong number of cells or a non-number, sample indices that do
        not count the grid (each row's ``overrun`` is the gap to the next row's sample), time
        stamps that do not increase.
    """
    p = Path(path)
    header, head_no, parts, nos_parts, end = _control_rows(p)
    if header is None:
        raise ParameterError("--log", str(p), "is empty")
    if not parts:
        raise ParameterError("--log", str(p), "has a header but no rows")
    unit = "ms" if "time_ms" in header else "s"
    col = {c: header.index(c) for c in _wanted(header)}
    a = np.concatenate(parts)
    nos: Any = np.concatenate(nos_parts)
    name = p.name
    scale = 1e-3 if unit == "ms" else 1.0
    sample = a[:, col["sample"]]
    overrun = a[:, col["overrun"]]
    for arr, c in ((sample, "sample"), (overrun, "overrun")):
        bad_i = np.flatnonzero((arr != np.round(arr)) | (arr < 0))
        if bad_i.size:
            raise ParameterError("--log", f"{name}:{nos[bad_i[0]]}",
                                 f"{c} must be a whole number >= 0, not {arr[bad_i[0]]!r}")
    gap = np.diff(sample) - 1
    off = np.flatnonzero(gap != overrun[:-1])
    if off.size:
        i = int(off[0])
        raise ParameterError("--log", f"{name}:{nos[i + 1]}", f"sample {int(sample[i + 1])} "
                             f"after {int(sample[i])} whose overrun is {int(overrun[i])}: the "
                             "sample index must count the Ts grid")
    t = a[:, col[f"time_{unit}"]] * scale
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise ParameterError("--log", f"{name}:{nos[i]}", f"time {t[i] / scale!r} after "
                             f"{t[i - 1] / scale!r}: time stamps must increase")

    def pair(stem: str, u: str) -> np.ndarray:
        return a[:, [col[f"{stem}_left_{u}"], col[f"{stem}_right_{u}"]]]

    return ControlLog(str(p), sample.astype(int), t, pair("ref", "deg"),
                      pair("controller", "pct"), pair("command", "pct"), pair("angle", "deg"),
                      overrun.astype(int), a[:, col["battery_v"]], end, nos)


def _wanted(header: list[str]) -> list[str]:
    """The columns a control log must have, with the time unit of its ``header``."""
    unit = "ms" if "time_ms" in header else "s"
    return [f"{c}_{unit}" if c in ("time", "period") else c for c in CONTROL_COLUMNS]


def _control_rows(p: Path) -> tuple[list[str] | None, int, list[np.ndarray], list[np.ndarray],
                                    str]:
    """The header, its line, the rows' numbers and line numbers a block at a time, and the end
    line of the control log ``p``, read through the one reader of user files (its size limit,
    regular files only, a block of text held at a time) and parsed by the log reader's number
    rules (plain ASCII numbers: no ``1_000``, no full-width digits)."""
    from ev3drive.ident.logs import fast_number_block, is_plain_number
    from ev3drive.io.files import iter_user_lines

    name = p.name
    end_mark = END_MARK.strip()
    header: list[str] | None = None
    head_no = lineno = 0
    finite: list[int] = []
    parts: list[np.ndarray] = []
    nos_parts: list[np.ndarray] = []
    end = ""
    for block in iter_user_lines(p, option="--log", kind="log"):
        first = lineno + 1
        lineno += len(block)
        if header is not None and not end and all(map(str.strip, block)) and \
                not any("#" in ln for ln in block):
            lines, nos = block, np.arange(first, first + len(block))  # rows only: the common case
        else:
            lines, keep = [], []
            for i, ln in enumerate(block):
                st = ln.strip()
                if not st:
                    continue
                if header is None:
                    header, head_no = [c.strip() for c in st.split(",")], first + i
                    want = _wanted(header)
                    missing = [c for c in want if c not in header]
                    if missing:
                        what = ("the columns of an exported control_loop's control.csv are "
                                + ", ".join(want))
                        raise ParameterError("--log", f"{name}:{head_no}", f"has no column "
                                             f"{missing[0]!r}: {what}")
                    finite = [header.index(c) for c in want if c != "battery_v"]
                    continue
                if st.startswith("#"):
                    if st.startswith(end_mark):
                        end = st[len(end_mark):].strip()
                    continue
                if end:
                    raise ParameterError("--log", f"{name}:{first + i}", "a row after the end "
                                         f"line ({end_mark} {end})")
                lines.append(st)
                keep.append(first + i)
            nos = np.asarray(keep, dtype=np.int64)
        if not lines:
            continue
        assert header is not None
        ncol = len(header)
        rows = fast_number_block("\n".join(lines) + "\n", len(lines), ",", ncol)
        if rows is None:  # not all plain numbers in the right count: the line that is not
            rows = np.empty((len(lines), ncol))
            for k, (no, ln) in enumerate(zip(nos, lines, strict=True)):
                cells = [c.strip() for c in ln.strip().split(",")]
                if len(cells) != ncol:
                    raise ParameterError("--log", f"{name}:{no}", f"has {len(cells)} cells, "
                                         f"the header {ncol}")
                if not all(map(is_plain_number, cells)):
                    raise ParameterError("--log", f"{name}:{no}", "non-numeric cell in "
                                         f"{ln.strip()!r}")
                rows[k] = [float(c) for c in cells]
                _check_finite(rows[k:k + 1], nos[k:k + 1], finite, header, name)
        _check_finite(rows, nos, finite, header, name)
        parts.append(rows)
        nos_parts.append(nos)
    return header, head_no, parts, nos_parts, end


def _check_finite(rows: np.ndarray, nos: np.ndarray, finite: list[int], header: list[str],
                  name: str) -> None:
    """Refuse the first row whose columns other than ``battery_v`` are not all finite."""
    bad = np.flatnonzero(~np.isfinite(rows[:, finite]).all(axis=1))
    if bad.size:
        k = int(bad[0])
        c = next(header[j] for j in finite if not math.isfinite(rows[k, j]))
        raise ParameterError("--log", f"{name}:{nos[k]}", f"column {c} is not finite")


@dataclass(frozen=True)
class Manifest:
    """What the simulation beside a log needs from the program's ``export.json``."""

    source: str
    controller: DiscreteController
    ts_s: float
    reference: Signal
    duration_s: float
    delay_samples: int
    command_limit_pct: float
    sync_kp: float
    sync_ki: float
    target: str


def read_manifest(path: str | Path) -> Manifest:
    """Read the ``export.json`` of ``ev3drive export`` (a file, or the folder holding it).

    Raises
    ------
    ParameterError
        Naming ``--export`` and the file's key at fault.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "export.json"
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise ParameterError("--export", str(p), f"cannot be read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError("--export", str(p), f"is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("kind") != "ev3drive.export":
        raise ParameterError("--export", str(p), "is not the export.json of `ev3drive export`")

    def get(key: str, kind: type | tuple[type, ...], where: Mapping[str, Any] = doc,
            prefix: str = "") -> Any:
        v = where.get(key)
        if not isinstance(v, kind) or isinstance(v, bool):
            raise ParameterError("--export", f"{p.name}: {prefix}{key}", f"missing or not a "
                                 f"{getattr(kind, '__name__', 'number')}")
        return v

    def exact(c: Mapping[str, Any], key: str) -> tuple[float, ...]:
        hexes = c.get(f"{key}_hex")
        if isinstance(hexes, list) and all(isinstance(h, str) for h in hexes):
            try:
                return tuple(float.fromhex(h) for h in hexes)
            except ValueError:
                raise ParameterError("--export", f"{p.name}: controller.{key}_hex",
                                     "not hexadecimal floats") from None
        vals = get(key, list, c, "controller.")
        return tuple(float(v) for v in vals)

    c = get("controller", dict)
    r = get("reference", dict)
    try:
        ctrl = DiscreteController(exact(c, "num"), exact(c, "den"), c.get("input", ""),
                                  ff_num=exact(c, "ff_num") if c.get("ff_num") else (),
                                  aw_beta=float(c.get("aw_beta", 0.0) or 0.0))
        hold = r.get("hold_s")
        ref = Signal(get("kind", str, r, "reference."),
                     float(get("amplitude", (int, float), r, "reference.")),
                     float(get("freq_hz", (int, float), r, "reference.")),
                     float(r.get("start_s", 0.0)), math.inf if hold is None else float(hold))
    except ParameterError as exc:
        raise ParameterError("--export", f"{p.name}: {exc.name}", exc.reason) from None
    sync = doc.get("sync", {}) if isinstance(doc.get("sync"), dict) else {}
    return Manifest(str(p), ctrl, float(get("ts_s", (int, float))), ref,
                    float(get("duration_s", (int, float))), int(get("delay_samples", int)),
                    float(get("command_limit_pct", (int, float))),
                    float(sync.get("kp", 0.0)), float(sync.get("ki", 0.0)),
                    str(doc.get("target", "")))


# --- loop timing -----------------------------------------------------------------------------


@dataclass(frozen=True, repr=False)
class LoopTiming(Summary):
    """How the program's loop kept time.

    Attributes
    ----------
    rows : int
        Samples run.
    ts_s : float
        The grid's period.
    median_ms, p95_ms, max_ms : float
        Median, 95th percentile and longest interval between two rows, ms.
    late : int
        Rows whose work ended after the next grid sample's instant.
    skipped : int
        Grid samples skipped after them (the program does not catch up).
    max_lag_ms : float
        Longest delay of a row's start after its grid instant ``k Ts``, ms.
    """

    rows: int
    ts_s: float
    median_ms: float
    p95_ms: float
    max_ms: float
    late: int
    skipped: int
    max_lag_ms: float

    def _summary_items(self) -> list[Item]:
        return [Item("rows", str(self.rows), False),
                Item("period", f"median {self.median_ms:.2f} ms, p95 {self.p95_ms:.2f} ms, "
                     f"max {self.max_ms:.2f} ms (Ts {self.ts_s * 1e3:g} ms)", False),
                Item("overruns", f"{self.late} late, {self.skipped} samples skipped")]

    def _detail_items(self) -> list[Item]:
        return [Item("max lag", f"{self.max_lag_ms:.2f} ms after k Ts")]

    def text(self) -> str:
        """One line for the table."""
        return (f"{self.rows} samples at Ts {self.ts_s * 1e3:g} ms: period median "
                f"{self.median_ms:.2f} ms, p95 {self.p95_ms:.2f} ms, max {self.max_ms:.2f} ms; "
                f"{self.late} late, {self.skipped} samples skipped; start up to "
                f"{self.max_lag_ms:.2f} ms after its grid instant")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {k: finite_or_none(v) for k, v in dataclasses.asdict(self).items()}


def loop_timing(log: ControlLog, ts_s: float) -> LoopTiming:
    """The loop-time statistics of ``log`` on the grid of period ``ts_s``.

    Raises
    ------
    ParameterError
        If a row starts before its grid instant (the log was not written at this Ts).
    """
    lag = log.time_s - log.sample * ts_s
    early = np.flatnonzero(lag < -1e-3)  # a ms clock starts a sample on its deadline or later
    if early.size:
        i = int(early[0])
        raise ParameterError("--log", log.at(i), f"sample {int(log.sample[i])} starts at "
                             f"{log.time_s[i]:.6g} s, before its instant {log.sample[i]} x Ts "
                             f"= {log.sample[i] * ts_s:.6g} s: the log was not run at Ts = "
                             f"{ts_s:g} s (give the program's export.json)")
    dt = np.diff(log.time_s) * 1e3 if log.n_rows > 1 else np.array([math.nan])
    return LoopTiming(log.n_rows, ts_s, float(np.median(dt)), float(np.percentile(dt, 95)),
                      float(np.max(dt)), int(np.count_nonzero(log.overrun)),
                      int(log.overrun.sum()), float(max(lag.max(), 0.0) * 1e3))


# --- measuring a run the way the judge's runs are measured -----------------------------------


def _reference_kind(ref: Signal, specs: FeedbackSpecs) -> str:
    def same(a: float, b: float) -> bool:
        return math.isclose(a, b, rel_tol=1e-9)

    if ref.start_s == 0.0 and same(ref.amplitude, specs.speed_deg_s):
        if ref.kind == "triangle" and same(ref.freq_hz, specs.sq_wave_freq_hz):
            return "triangle"
        if ref.kind == "ramp":
            return "ramp"
    return "other"


def _describe(ref: Signal) -> str:
    what = (f"triangle {ref.amplitude:g} deg/s at {ref.freq_hz:.4g} Hz" if ref.kind == "triangle"
            else f"ramp {ref.amplitude:g} deg/s" if ref.kind == "ramp" else ref.kind)
    if ref.start_s:
        what += f" from {ref.start_s:g} s"
    if math.isfinite(ref.hold_s):
        what += f", held from {ref.hold_s:g} s"
    return what


@dataclass(frozen=True)
class _Measured:
    triangle: dict[str, float]
    ramp: dict[str, float]
    judged: dict[str, str]  # spec -> what was measured (judged) ...
    not_judged: dict[str, str]  # ... or why it cannot be


def _holds_to_the_end(reference: Signal, t_end: float, ts: float) -> bool:
    """Whether spec 1 can be judged: a hold of at least HOLD_S at the end of the run."""
    hold = reference.hold_s
    return math.isfinite(hold) and t_end - max(hold, reference.start_s) >= HOLD_S - ts / 2


def _measure(k: np.ndarray, ts: float, ref: np.ndarray, u: np.ndarray, angle: np.ndarray,
             reference: Signal, specs: FeedbackSpecs, lim: float, n_planned: int,
             engine: Mapping[str, float] | None = None) -> _Measured:
    """The summary entries :func:`judge_robot` reads, from traces on the grid samples ``k``.

    A simulated run gives its ``engine`` summary: the peak controller output, the first
    saturation and the settling window's statistics are then the engine's own (the run set its
    settling window at the last SETTLE_S s); a log, which has no engine, is measured here the
    same way. The ramp error over the triangle's ramps is measured here for both.
    """
    t = k * ts
    t_end = float(t[-1])
    e = ref - angle
    tri = {s: math.nan for s in SUMMARY}
    rmp = dict(tri)
    tri["diverged"] = rmp["diverged"] = 0.0 if engine is None else float(engine["diverged"])
    judged: dict[str, str] = {}
    no: dict[str, str] = {}
    kind = _reference_kind(reference, specs)
    hold = reference.hold_s
    f = specs.sq_wave_freq_hz
    short = (f" (the run stops at {t_end:g} s of {n_planned * ts:g} s)"
             if k[-1] < n_planned else "")
    # spec 1: the last SETTLE_S s of a hold of at least HOLD_S at the end
    if _holds_to_the_end(reference, t_end, ts):
        win = t >= t_end - SETTLE_S - _EDGE
        for w, side in enumerate(WHEELS):
            keys = (f"settle_error_min_{side}_deg", f"settle_error_max_{side}_deg",
                    f"settle_reversals_{side}")
            if engine is not None:
                tri.update({key: float(engine[key]) for key in keys})
                continue
            ew = e[win, w]
            tri[keys[0]], tri[keys[1]] = float(ew.min()), float(ew.max())
            tri[keys[2]] = _reversals(angle[win, w])
        judged["stable"] = (f"over the last {SETTLE_S:g} s of a {t_end - hold:g} s hold")
    else:
        no["stable"] = ("the reference does not hold still for "
                        f"{HOLD_S:g} s at the end (export --reference triangle-hold)" + short)
        for side in WHEELS:  # neutral: specs 2 and 3 judged on the log's evidence alone
            tri[f"settle_error_min_{side}_deg"] = tri[f"settle_error_max_{side}_deg"] = 0.0
            tri[f"settle_reversals_{side}"] = 0.0
    # spec 3: the lab's triangle over at least one period
    tri_end = min(t_end, hold)
    if kind == "triangle" and tri_end * f >= 1.0 - 1e-9:
        for w, side in enumerate(WHEELS):
            peak, first = f"max_abs_controller_{side}_pct", f"first_saturation_{side}_s"
            if engine is not None:
                tri[peak], tri[first] = float(engine[peak]), float(engine[first])
                continue
            au = np.abs(u[:, w])
            tri[peak] = float(au.max())
            over = np.flatnonzero(au > lim)
            tri[first] = float(t[over[0]]) if over.size else math.nan
        judged["no_saturation"] = (f"peak |controller output| (before the clamp) over "
                                   f"{tri_end * f:.2f} periods of the triangle")
    else:
        no["no_saturation"] = (
            f"the reference is not the spec's triangle ({specs.speed_deg_s:g} deg/s at "
            f"{f:.4g} Hz)" if kind != "triangle" else
            f"the triangle covers {tri_end * f:.2f} of a period (needs 1){short}")
    # spec 2: the ramp run's window, or the steady half of each ramp of the triangle
    if kind == "ramp" and t_end >= RAMP_DURATION_S - ts / 2 and hold >= RAMP_DURATION_S:
        win = (t >= RAMP_WINDOW_S - _EDGE) & (t <= RAMP_DURATION_S + _EDGE)
        sign = np.ones(win.sum())
        judged["ramp_error"] = (f"mean error from {RAMP_WINDOW_S:g} s to {RAMP_DURATION_S:g} s "
                                f"of the {specs.speed_deg_s:g} deg/s ramp")
    elif kind == "triangle":
        half = 0.5 / f
        seg = np.floor(t / half + _EDGE).astype(int)
        into = t - seg * half
        complete = (seg + 1) * half <= tri_end + _EDGE
        win = complete & (into >= (1.0 - TRIANGLE_RAMP_WINDOW) * half - _EDGE)
        sign = np.where(seg[win] % 2 == 0, 1.0, -1.0)
        n_seg = len(set(seg[win].tolist()))
        if n_seg:
            judged["ramp_error"] = (
                f"mean error (along the slope) over the last {TRIANGLE_RAMP_WINDOW:.0%} of "
                f"each of the triangle's {n_seg} ramps of {specs.speed_deg_s:g} deg/s")
        else:
            no["ramp_error"] = f"no complete ramp of the triangle{short}"
    else:
        win = np.zeros(t.size, dtype=bool)
        sign = np.ones(0)
        no["ramp_error"] = (f"the reference is neither the spec's ramp ({specs.speed_deg_s:g} "
                            f"deg/s) reaching {RAMP_DURATION_S:g} s nor its triangle" + short)
    if "ramp_error" in judged:
        for w, side in enumerate(WHEELS):
            ew = e[win, w]
            rmp[f"mean_error_{side}_deg"] = float(np.mean(ew * sign))
            rmp[f"max_abs_error_{side}_deg"] = float(np.max(np.abs(ew)))
    else:
        for side in WHEELS:
            rmp[f"mean_error_{side}_deg"] = rmp[f"max_abs_error_{side}_deg"] = 0.0
    for side in WHEELS:
        for key in (f"max_abs_controller_{side}_pct", f"first_saturation_{side}_s"):
            if "no_saturation" not in judged:
                tri[key] = 0.0 if key.startswith("max") else math.nan
    return _Measured(tri, rmp, judged, no)


def _reversals(a: np.ndarray) -> float:
    """Direction reversals of the encoder, counted as the engine counts them (a change of
    sign between non-zero increments)."""
    d = np.diff(a)
    s = np.sign(d[d != 0])
    return float(np.count_nonzero(s[1:] != s[:-1]))


def _checks(m: _Measured, specs: FeedbackSpecs, lim: float, *, caveat: bool
            ) -> tuple[SpecCheck, ...]:
    out = []
    for c in judge_robot(m.triangle, m.ramp, specs=specs, u_limit_pct=lim):
        if c.spec not in m.judged:
            continue
        detail = c.detail
        if c.status != "not meaningful" and c.spec != "stable":
            head = (f"first saturation at {m.triangle[f'first_saturation_{c.wheel}_s']:.3f} s: "
                    if c.spec == "no_saturation" and not c.passed else "")
            detail = head + m.judged[c.spec]
            if caveat:
                detail += " (convergence not shown: no hold)"
        out.append(dataclasses.replace(c, detail=detail))
    return tuple(out)


@dataclass(frozen=True, repr=False)
class RunJudgement(Summary):
    """A real run's log judged, with the simulation of the same controller beside it.

    Attributes
    ----------
    source : str
        The log.
    reference : str
        The reference the log ran, in words.
    checks : tuple of SpecCheck
        The verdicts on the log (only the specs it can judge).
    not_judged : dict of str to str
        Spec -> why this log cannot judge it.
    sim_checks : tuple of SpecCheck
        The same specs on the simulation of the same controller, reference and Ts, measured the
        same way (empty without a manifest).
    sim_note : str
        What was simulated, or why nothing was.
    timing : LoopTiming
    end : str
        The program's end line (``""``: none).
    outcome : str
        ``completed``, ``aborted``, ``interrupted``, ``error`` or ``cut``.
    """

    source: str
    reference: str
    checks: tuple[SpecCheck, ...]
    not_judged: dict[str, str]
    sim_checks: tuple[SpecCheck, ...]
    sim_note: str
    timing: LoopTiming
    end: str
    outcome: str

    @property
    def passed(self) -> bool:
        """Every judged spec passes and the program did not abort or fail."""
        return (all(c.passed for c in self.checks)
                and self.outcome not in ("aborted", "error"))

    def sim_check(self, c: SpecCheck) -> SpecCheck | None:
        """The simulation's verdict of the same spec and wheel as ``c``."""
        return next((s for s in self.sim_checks if (s.spec, s.wheel) == (c.spec, c.wheel)),
                    None)

    def _summary_items(self) -> list[Item]:
        return [Item("log", Path(self.source).name, False),  # the path is in the details
                Item("verdict", "PASS" if self.passed else "FAIL", False),
                Item("judged", ", ".join(SPEC_TITLES[s] for s in dict.fromkeys(
                    c.spec for c in self.checks)) or "none"),
                Item("timing", f"median {self.timing.median_ms:.2f} ms, "
                               f"{self.timing.skipped} skipped")]

    def _detail_items(self) -> list[Item]:
        return [Item("log", self.source), Item("timing", self.timing.text())] + [
                Item(f"{SPEC_TITLES[c.spec]}, {c.wheel}", f"{c.status}: {c.detail}")
                for c in self.checks] + [Item(f"{SPEC_TITLES[s]}", f"not judged: {why}")
                                         for s, why in self.not_judged.items()]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"log": self.source, "reference": self.reference, "passed": self.passed,
                "outcome": self.outcome, "end": self.end,
                "checks": [c.to_dict() for c in self.checks],
                "not_judged": dict(self.not_judged),
                "simulation": {"note": self.sim_note,
                               "checks": [c.to_dict() for c in self.sim_checks]},
                "timing": self.timing.to_dict()}


def judge_log(log: ControlLog, *, lab: LabParams | None = None, manifest: Manifest | None = None,
              robot: RobotParams | None = None, simulate_beside: bool = True) -> RunJudgement:
    """Judge a real run's log with :func:`~ev3drive.specs.judge.judge_robot`, and the
    simulation of the same controller beside it.

    Parameters
    ----------
    log : ControlLog
    lab : LabParams, optional
        The specs' ThDotRef and SqWaveFreq, and (without a manifest) Ts.
    manifest : Manifest, optional
        The program's ``export.json``: its Ts, reference and limit, and the controller, delay
        and synchronisation layer the simulation runs. Without it the reference is recognised
        from the log's own column (the lab's triangle, the triangle with the verify hold, or
        the ramp) and nothing is simulated.
    robot : RobotParams, optional
        The detailed robot simulated beside (default: the built-in one).
    simulate_beside : bool
        Run the simulation (with a manifest).

    Raises
    ------
    ParameterError
        If the log does not fit the manifest (its reference column differs from the program's
        reference at ``k Ts``, or its time stamps from Ts), or it can judge none of the specs
        (a loop probe's log, reference 0 throughout, gives its loop timing and no verdict).
    """
    lab = lab or LabParams()
    robot = robot or RobotParams()
    ts = manifest.ts_s if manifest is not None else lab.ts_s
    lab = dataclasses.replace(lab, ts_s=ts)
    specs = FeedbackSpecs.from_lab(lab)
    timing = loop_timing(log, ts)
    t = log.sample * ts
    if not np.any(log.ref_deg):  # the loop-time probe (loop_probe.py): timing only
        return RunJudgement(log.source, "0 (a loop-time probe: the wheels held still)", (),
                            {s: "a loop-time probe judges no spec" for s in SPEC_TITLES}, (),
                            "nothing simulated (a loop-time probe)", timing, log.end,
                            log.outcome)
    if manifest is not None:
        reference = manifest.reference
        _check_reference(log, reference, t, f"the reference of {Path(manifest.source).name} "
                         f"({_describe(reference)})")
        lim = manifest.command_limit_pct
        n_planned = round(manifest.duration_s / ts)
    else:
        reference = _recognise(log, t, lab)
        lim = robot.firmware.command_limit_pct
        n_planned = int(log.sample[-1])
    m = _measure(log.sample, ts, log.ref_deg, log.controller_pct, log.angle_deg, reference,
                 specs, lim, n_planned)
    if not m.judged:
        raise ParameterError("--log", log.source, "judges none of the three specs: " + "; ".join(
            f"{SPEC_TITLES[s]}: {why}" for s, why in m.not_judged.items()))
    caveat = "stable" not in m.judged
    checks = _checks(m, specs, lim, caveat=caveat)
    sim_checks: tuple[SpecCheck, ...] = ()
    if manifest is None:
        note = "no export.json: nothing simulated (give --export)"
    elif not simulate_beside:
        note = "not simulated"
    else:
        sim_checks, note = _simulate_beside(manifest, lab, robot, specs, m)
    return RunJudgement(log.source, _describe(reference), checks, m.not_judged, sim_checks,
                        note, timing, log.end, log.outcome)


def _check_reference(log: ControlLog, reference: Signal, t: np.ndarray, what: str) -> None:
    want = reference(t)
    bad = np.flatnonzero(np.abs(log.ref_deg - want[:, None]).max(axis=1)
                         > 1e-9 * (1.0 + np.abs(want)))
    if bad.size:
        i = int(bad[0])
        raise ParameterError("--log", log.at(i), f"reference {log.ref_deg[i, 0]!r} deg at sample "
                             f"{int(log.sample[i])} is not {what}: {want[i]!r} deg at "
                             f"{t[i]:.6g} s")


def _recognise(log: ControlLog, t: np.ndarray, lab: LabParams) -> Signal:
    cands = [triangle_run(lab)[0],
             triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz), ramp(lab.thdot_ref_deg_s)]
    for ref in cands:
        want = ref(t)
        if np.all(np.abs(log.ref_deg - want[:, None]) <= 1e-9 * (1.0 + np.abs(want[:, None]))):
            return ref
    raise ParameterError("--log", log.source, "its reference is not the lab's triangle "
                         f"(ThDotRef {lab.thdot_ref_deg_s:g} deg/s, SqWaveFreq "
                         f"{lab.sq_wave_freq_hz:.4g} Hz, Ts {lab.ts_s:g} s) nor the ramp: give "
                         "the program's export.json (--export)")


def _simulate_beside(manifest: Manifest, lab: LabParams, robot: RobotParams,
                     specs: FeedbackSpecs, m_log: _Measured) -> tuple[tuple[SpecCheck, ...], str]:
    from ev3drive.sim.run import simulate_batch

    cfg = beside_config(manifest, lab, robot)
    run = simulate_batch(cfg).run(0)  # a batch of one marks a diverged run instead of raising
    n = run.time_s.size
    k = np.arange(n)
    m = _measure(k, lab.ts_s, run.ref_deg, run.controller_pct, run.angle_deg,
                 manifest.reference, specs, manifest.command_limit_pct, n - 1,
                 engine=run.summary)
    checks = _checks(m, specs, manifest.command_limit_pct, caveat="stable" not in m.judged)
    keep = tuple(s for s in checks if s.spec in m_log.judged)
    return keep, (f"the detailed robot, same controller, reference and Ts "
                  f"({manifest.duration_s:g} s, fixed timing)")


def beside_config(manifest: Manifest, lab: LabParams, robot: RobotParams) -> Any:
    """The simulation of a program's run (its controller, reference, Ts, delay, limit and
    synchronisation layer on the detailed robot, fixed timing) that :func:`judge_log` puts
    beside a log: a :class:`~ev3drive.sim.config.SimConfig`. ``lab`` carries the program's Ts."""
    from ev3drive.sim.config import SimConfig

    c = manifest.controller
    robot = dataclasses.replace(robot, firmware=dataclasses.replace(
        robot.firmware, command_limit_pct=manifest.command_limit_pct))
    n_steps = round(manifest.duration_s / lab.ts_s)
    t_end = n_steps * lab.ts_s
    # the engine's settling statistics over the window the log's are taken on
    settle = (max(0.0, t_end - SETTLE_S) if _holds_to_the_end(manifest.reference, t_end, lab.ts_s)
              else math.inf)
    return SimConfig(mode="closed-loop" if c.input == "error" else "open-loop", robot=robot,
                     lab=lab, duration_s=manifest.duration_s,
                     delay_samples=manifest.delay_samples, reference=manifest.reference,
                     controller_left=c, controller_right=c, sync_kp=manifest.sync_kp,
                     sync_ki=manifest.sync_ki, settle_window_start_s=settle)
