"""Motor-test data: the validated container and readers of real EV3 logs.

:class:`IdentData` holds one test (time, command and encoder angle of each wheel) and refuses
data that cannot be identified, naming the problem. :func:`read_log` reads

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
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError

__all__ = ["IdentData", "LeftOut", "read_log", "write_log", "rough_gain", "command_segments",
           "LOG_LAYOUTS", "RESTART_GAP_S", "REST_S", "MIN_SEGMENT_S", "STUCK_SPEED_DEG_S"]

#: Layouts :func:`write_log` writes (and :func:`read_log` reads back).
LOG_LAYOUTS = ("pybricks", "csv")

#: Plausible gains of an EV3 motor in deg/(s %); outside them the units must be wrong.
_KM_PLAUSIBLE = (0.3, 100.0)
_MIN_TRAVEL_DEG = 5.0
#: Commands up to this |u|, %, may not turn an EV3 motor from rest (its dead zone).
_DEAD_ZONE_PCT = 10.0
_UNIFORM_RTOL = 1e-3
#: Gap, s, put between the segments of a log whose time restarts at every level: longer than
#: any dead time fitted (0.2 s) and than the 0.1 s motion window of the breakaway search, so no
#: estimate reaches across it, and visible as a break in the plots.
RESTART_GAP_S = 1.0
#: A stretch of at least this long with every encoder still (within 1 count) before the
#: command changes is a rest between two tests, s.
REST_S = 0.2
_MOVE_DEG = 2.0  # encoder counts that count as motion, above 1-count jitter
#: Shortest constant-command stretch judged (and fitted) on its own, s.
MIN_SEGMENT_S = 0.2
#: A constant-command stretch whose encoder moves less than 1 deg while the speed column reads
#: more than this (deg/s, mean magnitude) has a stuck encoder: it is left out of every output.
STUCK_SPEED_DEG_S = 20.0
#: A time that drops back to within this many median steps of the log's first time stamp, where
#: the command changes, is a restart.
_RESTART_NEAR_STEPS = 5.0


def _frozen(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float, copy=True)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class LeftOut:
    """A stretch of one wheel's samples that every fit, account and figure leaves out.

    Attributes
    ----------
    wheel : str
        The wheel.
    start, stop : int
        The samples ``[start, stop)``.
    start_s, stop_s : float
        Their first and last time stamps, s.
    reason : str
        ``stuck_encoder``: the encoder held still while the speed column read motion.
    message : str
        The finding, with its numbers.
    """

    wheel: str
    start: int
    stop: int
    start_s: float
    stop_s: float
    reason: str
    message: str

    @property
    def n_samples(self) -> int:
        """Number of samples left out."""
        return self.stop - self.start

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"wheel": self.wheel, "start_s": self.start_s, "stop_s": self.stop_s,
                "n_samples": self.n_samples, "reason": self.reason, "message": self.message}


@dataclass(frozen=True, eq=False)
class IdentData:
    """A motor test: time stamps, the command of each wheel and its encoder angle.

    Construction validates the data and raises :class:`~ev3drive.errors.ParameterError` naming
    the problem: NaN or infinite values, time stamps that are not strictly increasing (repeated or
    going back), a command that is zero throughout, an angle that never moves (< 5 deg), or a gain
    outside 0.3-100 deg/(s %) or negative, meaning wrong units (radians, a fraction, ms read as s)
    or reversed polarity. A command constant from the first sample is a step from rest and is
    accepted; how much each test supports is judged by :func:`ev3drive.ident.real.analyse_log`.

    Parameters
    ----------
    time_s : array_like, shape (K,)
        Sample times in seconds (any origin), strictly increasing, K >= 20.
    command_pct : array_like, shape (K,) or (K, M)
        Command in percent of supply, held from ``t_k`` to ``t_{k+1}``; one column drives all.
    angle_deg : array_like, shape (K,) or (K, M)
        Encoder angle at ``t_k`` in degrees.
    wheels : sequence of str
        Names of the M wheels; default ``("left", "right")`` for two, ``("motor",)`` for one.
    source : str
        Where the data came from (recorded in results).
    speed_deg_s : array_like, shape (K, M), optional
        The motor's own speed reading (ev3dev ``speed``), deg/s; only used to check the encoder.
    restarts : sequence of int
        First sample of every segment after the first of a log whose time restarted (stitched
        by :func:`read_log`); each segment gets its own encoder offset and initial speed in the
        fits, and no increment across a restart is used as data.
    notes : sequence of str
        What the reader did that the user should know (e.g. the stitching).

    Attributes
    ----------
    ts_s : float
        Median sample period, s.
    uniform : bool
        Whether every step is within 0.1 % of ``ts_s`` (then the ZOH transfer function is used).
    left_out : tuple of LeftOut
        Stretches every output leaves out (a stuck encoder while the speed column moves): the
        fits, the dead zone, the mismatch account and the figures use :attr:`kept` alike; a
        note says how many samples were dropped and why.
    kept : ndarray of bool, shape (K, M)
        Per sample and wheel: False in a stretch :attr:`left_out`.
    """

    time_s: np.ndarray
    command_pct: np.ndarray
    angle_deg: np.ndarray
    wheels: tuple[str, ...] = ()
    source: str = ""
    speed_deg_s: np.ndarray | None = None
    restarts: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    ts_s: float = field(init=False)
    uniform: bool = field(init=False)
    parts: tuple[tuple[int, int], ...] = field(init=False)
    moving_start: np.ndarray = field(init=False, repr=False)
    left_out: tuple[LeftOut, ...] = field(init=False)
    kept: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = _as_float("time_s", self.time_s)
        if t.ndim != 1:
            raise ParameterError("time_s", t.shape, "must be one-dimensional")
        u = _as_float("command_pct", self.command_pct)
        y = _as_float("angle_deg", self.angle_deg)
        u = u[:, None] if u.ndim == 1 else u
        y = y[:, None] if y.ndim == 1 else y
        for name, a in (("angle_deg", y), ("command_pct", u)):
            if a.ndim != 2 or a.shape[0] != t.size:
                raise ParameterError(name, a.shape, f"must have {t.size} rows like time_s")
        if u.shape[1] == 1 and y.shape[1] > 1:
            u = np.repeat(u, y.shape[1], axis=1)
        if u.shape != y.shape:
            raise ParameterError("command_pct", u.shape, f"must match angle_deg {y.shape}")
        m = y.shape[1]
        default = ("left", "right") if m == 2 else ("motor",) if m == 1 else tuple(
            f"motor{i + 1}" for i in range(m))
        wheels = tuple(self.wheels) or default
        if len(wheels) != m:
            raise ParameterError("wheels", wheels, f"must name the {m} angle columns")
        restarts = tuple(int(k) for k in self.restarts)
        if any(not 1 <= k < t.size for k in restarts) or any(
                b <= a for a, b in zip(restarts, restarts[1:], strict=False)):
            raise ParameterError("restarts", restarts,
                                 f"must be increasing sample indices in [1, {t.size - 1}]")
        object.__setattr__(self, "restarts", restarts)
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        ts, uniform = _check_time(t, restarts=restarts)
        for i, w in enumerate(wheels):
            _check_channel(t, u[:, i], y[:, i], w, restarts)
        object.__setattr__(self, "time_s", _frozen(t))
        object.__setattr__(self, "command_pct", _frozen(u))
        object.__setattr__(self, "angle_deg", _frozen(y))
        object.__setattr__(self, "wheels", wheels)
        if self.speed_deg_s is not None:
            v = _as_float("speed_deg_s", self.speed_deg_s)
            v = v[:, None] if v.ndim == 1 else v
            if v.shape != y.shape:
                raise ParameterError("speed_deg_s", v.shape, f"must match angle_deg {y.shape}")
            object.__setattr__(self, "speed_deg_s", _frozen(v))
        object.__setattr__(self, "ts_s", ts)
        object.__setattr__(self, "uniform", uniform)
        left = _find_left_out(t, u, y, self.speed_deg_s, wheels, restarts)
        object.__setattr__(self, "left_out", left)
        kept = np.ones(y.shape, bool)
        for lo in left:
            kept[lo.start:lo.stop, wheels.index(lo.wheel)] = False
        kept.flags.writeable = False
        object.__setattr__(self, "kept", kept)
        parts, rests = _find_parts(t, u, y, restarts, kept)
        moving = np.array([[_moving_at_start(t, y[:, i], a, b) and a not in rests
                            for i in range(m)] for a, b in parts], dtype=bool)
        moving.flags.writeable = False
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "moving_start", moving)
        if rests and not any(n.startswith("the motor rests") for n in self.notes):
            ts_ = ", ".join(f"{float(t[k]):.3g} s" for k in rests[:4]) + (
                f" and {len(rests) - 4} more" if len(rests) > 4 else "")
            object.__setattr__(self, "notes", (*self.notes, (
                f"the motor rests (every encoder still for >= {REST_S:g} s) before the command "
                f"changes at {ts_}: each is the start of its own experiment, at rest, with its "
                "own encoder offset in the fits")))
        for lo in left:
            object.__setattr__(self, "notes", (*self.notes, (
                f"{lo.wheel}: {lo.n_samples} of {t.size} samples ({lo.start_s:.2f}-"
                f"{lo.stop_s:.2f} s) left out of every fit, the dead zone, the mismatch account "
                f"and the figures: {lo.message}")))

    @classmethod
    def from_sim(cls, res: Any, *, source: str = "simulator") -> IdentData:
        """Build from a simulator result (``time_s``, ``command_pct``, ``angle_deg`` (K, 2))."""
        return cls(res.time_s, res.command_pct, res.angle_deg, ("left", "right"), source)

    @property
    def segment_start(self) -> np.ndarray:
        """Per sample, the index of the first sample of its segment (all 0 without restarts)."""
        starts = np.zeros(self.n_samples, dtype=int)
        for k in self.restarts:
            starts[k:] = k
        return starts

    @property
    def continuous(self) -> np.ndarray:
        """Per interval ``[t_k, t_{k+1})``, shape (K-1,): False where ``k+1`` is a restart (the
        stitched gap, across which the data say nothing)."""
        ok = np.ones(max(self.n_samples - 1, 0), dtype=bool)
        ok[[k - 1 for k in self.restarts]] = False
        return ok

    @property
    def part_index(self) -> np.ndarray:
        """Per sample, the index of its part in :attr:`parts`."""
        out = np.zeros(self.n_samples, dtype=int)
        for j, (a, _) in enumerate(self.parts[1:], 1):
            out[a:] = j
        return out

    @property
    def n_samples(self) -> int:
        """Number of samples K."""
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.time_s[-1] - self.time_s[0])


def command_segments(t: np.ndarray, u: np.ndarray, restarts: tuple[int, ...] = ()
                     ) -> list[tuple[int, int]]:
    """Index ranges [a, b) of one nonzero command held at least :data:`MIN_SEGMENT_S` (and 10
    samples); a restart of the log's time ends one too."""
    edges = np.union1d(np.flatnonzero(np.diff(u) != 0) + 1, np.asarray(restarts, dtype=int))
    bounds = np.concatenate([[0], edges, [u.size]])
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        a, b = int(a), int(b)
        if u[a] != 0 and b - a >= 10 and t[b - 1] - t[a] >= MIN_SEGMENT_S:
            out.append((a, b))
    return out


def _find_left_out(t: np.ndarray, u: np.ndarray, y: np.ndarray, v: np.ndarray | None,
                   wheels: tuple[str, ...], restarts: tuple[int, ...]) -> tuple[LeftOut, ...]:
    """The constant-command stretches whose encoder is stuck (moves < 1 deg) while the speed
    column reads more than :data:`STUCK_SPEED_DEG_S` (mean magnitude)."""
    if v is None:
        return ()
    vv = np.asarray(v, dtype=float).reshape(y.shape)
    out = []
    for i, w in enumerate(wheels):
        for a, b in command_segments(t, u[:, i], restarts):
            travel = float(np.ptp(y[a:b, i]))
            vmean = float(np.mean(np.abs(vv[a:b, i])))
            if travel < 1.0 and vmean > STUCK_SPEED_DEG_S:
                out.append(LeftOut(w, a, b, float(t[a]), float(t[b - 1]), "stuck_encoder",
                                   f"encoder stuck at {y[a, i]:g} deg for {t[b - 1] - t[a]:.2f} "
                                   f"s at {u[a, i]:g} % while the speed column reads "
                                   f"{vmean:.0f} deg/s (mean)"))
    return tuple(out)


def _find_parts(t: np.ndarray, u: np.ndarray, y: np.ndarray, restarts: tuple[int, ...],
                kept: np.ndarray | None = None
                ) -> tuple[tuple[tuple[int, int], ...], tuple[int, ...]]:
    """The experiments of a log, as index ranges ``[a, b)``, and the starts that follow a rest.

    A part ends at a restart of the time and where the command changes after every encoder
    has been still (within 1 count) for :data:`REST_S` following motion in the part: the motor
    rests between two tests, so the next one starts from rest whatever a model carried over.
    """
    bounds = set(restarts)
    rests: list[int] = []
    seg0 = np.zeros(t.size, dtype=int)
    for k in restarts:
        seg0[k:] = k
    changes = np.flatnonzero(np.any(u[1:] != u[:-1], axis=1)) + 1
    start = 0
    for k in (int(k) for k in changes):
        if k in bounds:
            start = k
            continue
        start = max(start, int(seg0[k]))
        j = int(np.searchsorted(t, t[k] - REST_S, side="right")) - 1
        if j < start or t[k] - t[j] < REST_S:
            continue
        # a stuck encoder is still, but says nothing of the motor: never a rest
        still = (np.ptp(y[j:k + 1], axis=0) <= 1.0) & (True if kept is None else
                                                         kept[j:k + 1].all(axis=0))
        moved = np.ptp(y[start:j + 1], axis=0) > _MOVE_DEG if j > start else np.zeros(1, bool)
        if still.all() and moved.any():
            bounds.add(k)
            rests.append(k)
            start = k
    edges = [0, *sorted(bounds), t.size]
    return tuple((a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)), tuple(rests)


def _moving_at_start(t: np.ndarray, y: np.ndarray, a: int, b: int) -> bool:
    """Whether the encoder is moving at sample ``a`` of the part ``[a, b)``: over its first
    two intervals it moves by ``_MOVE_DEG`` or more and at 30 % or more of the part's top speed
    (a start from rest creeps: at 1/8 of its speed after one eighth of a time constant)."""
    if b - a < 4:
        return False
    w = a + 2
    dy = abs(float(y[w] - y[a]))
    if dy < _MOVE_DEG or t[w] <= t[a]:
        return False
    lag = np.searchsorted(t[a:b], t[a:b] - 0.1)
    idx = np.arange(b - a)
    span = t[a:b][idx] - t[a:b][lag]
    ok = span > 0
    vmax = float(np.max(np.abs(y[a:b][idx[ok]] - y[a:b][lag[ok]]) / span[ok])) if ok.any() else 0.0
    return dy / float(t[w] - t[a]) >= 0.3 * vmax


def _as_float(name: str, a: Any) -> np.ndarray:
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(name, "<array>", "must contain numbers only") from None
    if arr.size == 0:
        raise ParameterError(name, "[]", "is empty")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))[0])
        raise ParameterError(name, f"row {row}", f"NaN or infinite values ({int(bad.sum())})")
    return arr


def _at_index(k: int) -> str:
    return f"row {k}"  # of the arrays, counted from 0


def _check_time(t: np.ndarray, at: Any = _at_index, restarts: tuple[int, ...] = ()
                ) -> tuple[float, bool]:
    """Median step and uniformity of ``t``; ``at(k)`` names sample ``k`` in messages (its index
    in an array, its line in a file). The stitched gaps before ``restarts`` are neither steps of
    the loop nor a break of uniformity."""
    if t.size < 20:
        raise ParameterError("time_s", f"{t.size} samples", "too few samples (need >= 20)")
    dt = np.diff(t)
    if restarts:
        dt = dt.copy()
        dt[[k - 1 for k in restarts]] = np.nan  # compares False: a restart is not a step
    if (dt == 0).any():
        k = int(np.flatnonzero(dt == 0)[0]) + 1
        raise ParameterError("time_s", f"{at(k)}: {float(t[k])!r}", "repeated time stamp")
    if (dt < 0).any():
        k = int(np.flatnonzero(dt < 0)[0]) + 1
        raise ParameterError("time_s", f"{at(k)}: {float(t[k])!r} after {float(t[k - 1])!r}",
                             "time stamps go backwards (not monotonic)")
    dt = dt[np.isfinite(dt)]
    ts = float(np.median(dt))
    uniform = bool(np.max(np.abs(dt - ts)) <= _UNIFORM_RTOL * ts)
    return float(f"{ts:.12g}"), uniform


def _check_channel(t: np.ndarray, u: np.ndarray, y: np.ndarray, wheel: str,
                   restarts: tuple[int, ...] = (), at: Any = _at_index,
                   column: str | None = None) -> None:
    """Refuse a channel that cannot be identified, naming the real cause (``at(k)`` names
    sample ``k``, ``column`` the angle's column in the file)."""
    name = column or f"angle_deg[{wheel}]"
    span = float(u.max() - u.min())
    if span == 0.0 and u[0] == 0.0:
        raise ParameterError(f"command_pct[{wheel}]", 0.0,
                             "command is zero throughout: nothing to identify from")
    travel = float(y.max() - y.min())
    umax = float(np.max(np.abs(u)))
    if travel < _MIN_TRAVEL_DEG:
        if umax <= _DEAD_ZONE_PCT:
            raise ParameterError(name, f"range {travel:g}", (
                f"the command never leaves the dead zone: |u| <= {umax:g} % and the angle moves "
                f"{travel:g} deg (< {_MIN_TRAVEL_DEG:g} deg); an EV3 motor needs about "
                f"{_DEAD_ZONE_PCT:g} % to turn: test at higher commands"))
        k = int(np.argmax(np.abs(u) >= 0.5 * umax))
        how = (f"is constant at {u[0]:g} %" if span == 0.0 else
               f"reaches {umax:g} % (from {at(k)})")
        raise ParameterError(name, f"range {travel:g}", (
            f"the motor does not turn: the angle stays within {travel:g} deg while the command "
            f"{how}: a blocked motor, or not this motor's encoder"))
    km = rough_gain(t, u, y, restarts)
    if km < 0:
        raise ParameterError(name, f"gain {km:.3g} deg/(s %)",
                             "angle falls for a positive command: encoder polarity reversed?")
    if not _KM_PLAUSIBLE[0] <= km <= _KM_PLAUSIBLE[1]:
        stall = _stall(t, u, y)
        if stall is not None:
            a, b = stall
            raise ParameterError(name, f"gain {km:.3g} deg/(s %)", (
                f"the motor stalls: the angle holds at {y[a]:g} deg from {at(a)} to {at(b)} "
                f"({t[b] - t[a]:.2f} s) while the command is {u[a]:g} %: a blocked motor, "
                "nothing to identify there"))
        raise ParameterError(
            name, f"gain {km:.3g} deg/(s %)",
            f"implausible units: an EV3 motor gives {_KM_PLAUSIBLE[0]:g}-{_KM_PLAUSIBLE[1]:g} "
            "deg/(s %); check angle in degrees, command in percent, time in s or ms")


def _stall(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[int, int] | None:
    """The longest stretch (first and last sample) with |command| above the dead zone and the
    angle within 2 counts, if it covers a third of the log or more: a blocked motor."""
    best: tuple[int, int] | None = None
    a = 0
    while a < t.size:
        if abs(u[a]) <= _DEAD_ZONE_PCT:
            a += 1
            continue
        b = a
        while b + 1 < t.size and abs(u[b + 1]) > _DEAD_ZONE_PCT and abs(y[b + 1] - y[a]) <= 2.0:
            b += 1
        if best is None or t[b] - t[a] > t[best[1]] - t[best[0]]:
            best = (a, b)
        a = b + 1
    if best is not None and t[best[1]] - t[best[0]] >= (t[-1] - t[0]) / 3:
        return best
    return None


def rough_gain(t: np.ndarray, u: np.ndarray, y: np.ndarray, restarts: tuple[int, ...] = ()
               ) -> float:
    """Return a rough Km in deg/(s %): the angle's speed regressed on the command (no dynamics);
    the increments across ``restarts`` (an encoder reset between two files) are left out."""
    keep = np.ones(t.size - 1, dtype=bool)
    keep[[k - 1 for k in restarts]] = False
    v = (np.diff(y) / np.diff(t))[keep]
    uu = u[:-1][keep]
    den = float(uu @ uu)
    return float(v @ uu) / den if den > 0 else 0.0


# --------------------------------------------------------------------------------------------
# Reading logs
# --------------------------------------------------------------------------------------------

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


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _unquote(line: str) -> str:
    """``"10, 0.02, 0, 1520"`` -> ``10, 0.02, 0, 1520``: a line quoted whole as one cell."""
    st = line.strip()
    if len(st) >= 2 and st[0] == st[-1] == '"' and '"' not in st[1:-1]:
        return st[1:-1]
    return line


def _split_rows(text: str) -> tuple[list[list[str]], list[int]]:
    """The cells of each data line and the line's number in the file (blank and ``#`` comment
    lines are skipped, so the two differ)."""
    numbered = [(no, ln) for no, ln in enumerate(text.splitlines(), 1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise ParameterError("log", "empty", "no data lines")
    numbers = [no for no, _ in numbered]
    lines = [_unquote(ln) for _, ln in numbered]
    sample = "\n".join(lines[:20])
    if "," in sample:
        delim = ","
    elif ";" in sample:
        delim = ";"
    elif "\t" in sample:
        delim = "\t"
    else:
        return [ln.split() for ln in lines], numbers
    # one line at a time, so a quoted cell cannot swallow line breaks and shift the numbers
    rows = [[c.strip() for c in next(csv.reader([ln], delimiter=delim), [])] for ln in lines]
    return rows, numbers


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
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError("log", str(p), f"cannot be read ({exc.__class__.__name__})") from None
    rows, numbers = _split_rows(text)
    has_header = not all(_is_number(c) for c in rows[0] if c)
    header = rows[0] if has_header else None
    body = rows[1:] if has_header else rows
    body_lines = numbers[1:] if has_header else numbers
    if columns is not None:
        header = list(columns)
    if header is None:
        raise ParameterError("log", str(p), "has no header line: name the columns (columns=...)")
    ncol = len(header)
    data = []
    for k, row in zip(body_lines, body, strict=True):
        row = [c for c in row if c != ""] if len(row) > ncol else row
        if len(row) != ncol:
            raise ParameterError("log", f"{p.name}:{k}", f"has {len(row)} cells, header {ncol}")
        try:
            data.append([float(c) for c in row])
        except ValueError:
            raise ParameterError("log", f"{p.name}:{k}", f"non-numeric cell in {row!r}") from None
    if not data:
        raise ParameterError("log", str(p), "has a header but no data rows")
    arr = np.array(data)
    bad = ~np.isfinite(arr)
    if bad.any():
        k = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ParameterError("log", f"{p.name}:{body_lines[k]}", f"NaN or infinite value in "
                             f"{body[k]!r}")
    return _assemble(arr, header, time_unit, source or str(p),
                     at=lambda k: f"{p.name}:{body_lines[k]}", command=command)


def _assemble(arr: np.ndarray, header: list[str], time_unit: str, source: str,
              at: Any = _at_index, command: float | None = None) -> IdentData:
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
        arr = np.column_stack([arr, np.full(arr.shape[0], float(command))])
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
    t, rep_notes = _spread_repeats(t, at) if tunit == "ms" else (t, ())
    restarts, notes = _restarts(t, cmd, at)
    # here, on the file's own time stamps, so a bad one is named by its line and its value
    _check_time(t, at, restarts)
    t = _stitch(t, restarts)
    for i, (_, _, j) in enumerate(angles):  # the channels too, naming lines and columns
        _check_channel(t, cmd[:, i], ang[:, i], names[i], restarts, at, header[j])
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
