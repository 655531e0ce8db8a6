"""One motor test as a validated container: :class:`IdentData` and the checks that refuse data
that cannot be identified.

:class:`IdentData` holds one test (time, command and encoder angle of each wheel, optionally the
motor's own speed reading) and refuses, naming the problem, data that cannot be identified: NaN
or infinite values, time that does not increase, a command that is zero throughout, an angle that
never moves, a gain in implausible units. Any command that is not zero throughout is accepted;
whether the data support each estimate is judged by :mod:`ev3drive.ident.real`. The files it is
read from are :mod:`ev3drive.ident.logs`'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError

__all__ = ["IdentData", "LeftOut", "rough_gain", "command_segments", "REST_S", "MIN_SEGMENT_S",
           "STUCK_SPEED_DEG_S"]

#: Plausible gains of an EV3 motor in deg/(s %); outside them the units must be wrong.
_KM_PLAUSIBLE = (0.3, 100.0)
_MIN_TRAVEL_DEG = 5.0
#: Commands up to this |u|, %, may not turn an EV3 motor from rest (its dead zone).
_DEAD_ZONE_PCT = 10.0
_UNIFORM_RTOL = 1e-3
#: A stretch of at least this long with every encoder still (within 1 count) before the
#: command changes is a rest between two tests, s.
REST_S = 0.2
_MOVE_DEG = 2.0  # encoder counts that count as motion, above 1-count jitter
#: Shortest constant-command stretch judged (and fitted) on its own, s.
MIN_SEGMENT_S = 0.2
#: A constant-command stretch whose encoder moves less than 1 deg while the speed column reads
#: more than this (deg/s, mean magnitude) has a stuck encoder: it is left out of every output.
STUCK_SPEED_DEG_S = 20.0


def _frozen(a: Any) -> np.ndarray:
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.owndata \
            and not a.flags.writeable:
        return a  # already frozen (a log's columns): a long log's arrays are not held twice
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

    def part_data(self, j: int) -> IdentData:
        """Part ``j`` of :attr:`parts` as a log of its own (its time, command, angle and speed
        column), named ``SOURCE part J (A-B s)`` with the times from the log's start.

        Raises
        ------
        ParameterError
            ``j`` is not a part, or the part alone is not a log (e.g. too short).
        """
        if not 0 <= j < len(self.parts):
            raise ParameterError("part", j, f"the log has {len(self.parts)} part(s)")
        a, b = self.parts[j]
        t0 = float(self.time_s[0])
        name = (f"{self.source or 'log'} part {j + 1} ({float(self.time_s[a]) - t0:.3g}-"
                f"{float(self.time_s[b - 1]) - t0:.3g} s)")
        return IdentData(self.time_s[a:b], self.command_pct[a:b], self.angle_deg[a:b],
                         wheels=self.wheels, source=name,
                         speed_deg_s=None if self.speed_deg_s is None else
                         self.speed_deg_s[a:b])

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
    # the part's travel so far, y's range over [start, scanned): extended as j grows, so a long
    # log without rests costs one pass, not one pass per command change
    scan_from, scanned = -1, 0
    lo = hi = np.empty(0)

    def travel(j: int) -> np.ndarray:
        nonlocal scan_from, scanned, lo, hi
        if scan_from != start:
            scan_from, scanned = start, start
            lo, hi = np.full(y.shape[1], np.inf), np.full(y.shape[1], -np.inf)
        if j + 1 > scanned:
            seg = y[scanned:j + 1]
            lo, hi = np.minimum(lo, seg.min(axis=0)), np.maximum(hi, seg.max(axis=0))
            scanned = j + 1
        return hi - lo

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
        if not still.all():
            continue
        moved = travel(j) > _MOVE_DEG if j > start else np.zeros(1, bool)
        if moved.any():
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
    tp, yp = t[a:b], y[a:b]
    vmax = 0.0
    step = 1 << 16  # a block of the part at a time: a long log's part needs no n-sized temporaries
    for c in range(0, b - a, step):
        idx = np.arange(c, min(c + step, b - a))
        lag = np.searchsorted(tp, tp[idx] - 0.1)
        span = tp[idx] - tp[lag]
        ok = span > 0
        if ok.any():
            vmax = max(vmax, float(np.max(np.abs(yp[idx[ok]] - yp[lag[ok]]) / span[ok])))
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
