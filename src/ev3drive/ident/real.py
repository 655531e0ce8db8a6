"""Real EV3 logs: per-direction Km, Tm, dead zone and dead time, and what the data cannot support.

:func:`analyse_log` takes any informative test (square waves, single steps, step sequences with
braked or coasting pauses, sines, chirps, PRBS) and fits, per wheel, a Hammerstein model: a
static dead zone per direction followed by the handout's linear block,

.. math::

    u_e = \\begin{cases} K_m^+ (u - u_0^+) & u > u_0^+ \\\\ K_m^- (u + u_0^-) & u < -u_0^- \\\\
    0 & \\text{otherwise} \\end{cases}, \\qquad
    \\theta(s) = \\frac{e^{-s T_d}}{s (T_m s + 1)} u_e(s),

so ``Km+``/``Km-`` are the gains per direction in deg/(s %), ``u0+``/``u0-`` the running dead
zone per direction in % (|command|; negative when the firmware's duty offset outweighs
friction), ``Tm`` the time constant and ``Td`` the dead time. For fixed ``Tm``, ``Td`` and dead
zones the angle is linear in the gains and the encoder offsets, so a grid with those profiled out
starts a bounded least-squares refinement; intervals are 95 % Student t with Newey-West standard
errors (as :mod:`ev3drive.ident.fit`).

A dead zone is fitted only in a direction with command levels that differ (a single level cannot
separate ``Km`` from ``u0``: ``Km (u - u0)`` is one number). Each constant-command segment of at
least :data:`MIN_SEGMENT_S` is also fitted on its own (``Km``, ``Tm``, with the dead time of the
whole fit), and the **breakaway** command (what starts the wheel from rest) is bracketed by the
data: the smallest |command| that started it from rest, and the largest |command| held without a
start.

Whatever the data cannot support is a :class:`Flag`, with its numbers: a parameter at a fitter
bound, an interval that includes zero (or cannot be computed), a stuck encoder while the speed
column moves (that segment is left out of the fit, with a fresh encoder offset after it), a
saturated sensor, a direction whose command never leaves the dead zone, and a dead-zone interval
through zero where that direction's Km is not supported either. ``ev3drive identify --log
--strict`` exits 1 on any flag.

Two findings are **notes** (same form, in ``notes``, never failing ``--strict``), because no
estimate is wrong for them:

* too few reversals (fewer than 2, e.g. a -100..100 sweep that reverses once): the model has no
  reversal term (backlash, friction changing sign), so no estimate depends on the count; it only
  says what the test cannot show;
* a running dead zone whose interval changes sign while its direction's Km is supported (its
  interval excludes zero): the dead zone is then consistent with none, i.e. friction and the
  firmware's duty offset cancel to within the interval, and Km holds either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize

from ev3drive.display import Item, Summary, num
from ev3drive.encoding import finite_or_none
from ev3drive.ident.data import MIN_SEGMENT_S, STUCK_SPEED_DEG_S, IdentData, command_segments
from ev3drive.ident.fit import (
    IdentResult,
    _newey_west_cov,
    _quantisation_cov,
    part_nuisance,
    part_response,
    t_quantile_975,
)
from ev3drive.ident.response import _frozen, fit_percent

__all__ = ["Flag", "SegmentFit", "DirectionFit", "WheelAnalysis", "LogAnalysis", "analyse_log",
           "linear_fit_flags", "headline_flags",
           "MIN_SEGMENT_S", "TM_BOUNDS_S", "U0_BOUNDS_PCT", "STUCK_SPEED_DEG_S"]

#: Bounds of Tm in the fits, s (a value on a bound is flagged).
TM_BOUNDS_S = (1e-3, 5.0)
#: Bounds of the running dead zone, % (negative: the firmware offset outweighs friction).
U0_BOUNDS_PCT = (-20.0, 60.0)
_MOVE_DEG = 2.0  # encoder counts (deg) that count as motion, above 1-count jitter
_MOVE_WINDOW_S = 0.1
_MIN_REVERSALS = 2
_BOUND_RTOL = 1e-3
#: Estimates whose correlation exceeds this in magnitude are not separated by the test (a
#: good step test correlates Tm with the dead time by -0.97 and still pins both to 1 %).
CORRELATED = 0.99


@dataclass(frozen=True)
class Flag:
    """An estimate the data do not support, with the numbers that say so (a flag), or, with the
    same fields, what the test cannot show while no estimate is wrong for it (a note: the
    reasons ``too_few_reversals``, and ``interval_changes_sign`` of a dead zone whose direction's
    Km is supported).

    Attributes
    ----------
    wheel : str
        The wheel (or ``"log"``).
    subject : str
        What is flagged: a parameter (``Tm``, ``Km+``, ``u0-``, ``delay``), ``segment 3``,
        ``encoder``, ``speed sensor``, ``reversals``, ``direction -``.
    reason : str
        One of ``at_bound``, ``interval_includes_zero``, ``interval_changes_sign``,
        ``no_interval``, ``stuck_encoder``, ``saturated_sensor``, ``too_few_reversals``,
        ``never_leaves_dead_zone``, ``not_separable``, ``negative_estimate``,
        ``no_measurable_dead_time`` (a note), ``models_disagree`` (the headline G(s) against
        this model, :func:`headline_flags`).
    message : str
        The sentence with the numbers.
    """

    wheel: str
    subject: str
    reason: str
    message: str

    def to_dict(self) -> dict[str, str]:
        """JSON-ready form."""
        return {"wheel": self.wheel, "subject": self.subject, "reason": self.reason,
                "message": self.message}


@dataclass(frozen=True, eq=False, repr=False)
class SegmentFit(Summary):
    """One constant-command stretch fitted on its own (``excluded``: left out of every fit)."""

    index: int
    start_s: float
    stop_s: float
    command_pct: float
    n_samples: int
    km: float
    km_ci95: tuple[float, float]
    tm_s: float
    tm_ci95_s: tuple[float, float]
    fit_pct: float
    excluded: bool = False

    def _summary_items(self) -> list[Item]:
        return [Item("segment", str(self.index), False),
                Item("command", f"{self.command_pct:g} %"),
                Item("Km", f"{num(self.km, 4)}"), Item("Tm", f"{num(self.tm_s)} s")]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (undefined values become ``None``)."""
        f = finite_or_none
        return {"index": self.index, "start_s": self.start_s, "stop_s": self.stop_s,
                "command_pct": self.command_pct, "n_samples": self.n_samples,
                "km": f(self.km), "km_ci95": [f(v) for v in self.km_ci95],
                "tm_s": f(self.tm_s), "tm_ci95_s": [f(v) for v in self.tm_ci95_s],
                "fit_pct": f(self.fit_pct), "excluded": self.excluded}


@dataclass(frozen=True, eq=False, repr=False)
class DirectionFit(Summary):
    """Gain and dead zone of one direction (``+``: positive commands).

    ``u0_pct`` is ``nan`` (and ``u0_fitted`` False) where a single command level cannot separate
    it from Km; ``breakaway_pct`` is the smallest |command| that started the wheel from rest
    (``nan`` without a start) and ``held_still_pct`` the largest |command| held at least 0.2 s
    without one: the breakaway command lies between them.
    """

    direction: str
    n_samples: int
    levels_pct: tuple[float, float]
    km: float
    km_ci95: tuple[float, float]
    u0_pct: float
    u0_ci95: tuple[float, float]
    u0_fitted: bool
    breakaway_pct: float
    breakaway_starts: int
    held_still_pct: float

    def _summary_items(self) -> list[Item]:
        return [Item("direction", self.direction, False), Item("Km", num(self.km, 4)),
                Item("u0", f"{num(self.u0_pct)} %"),
                Item("breakaway", f"{num(self.breakaway_pct)} %")]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (undefined values become ``None``)."""
        f = finite_or_none
        return {"direction": self.direction, "n_samples": self.n_samples,
                "abs_command_range_pct": list(self.levels_pct),
                "km": f(self.km), "km_ci95": [f(v) for v in self.km_ci95],
                "u0_pct": f(self.u0_pct), "u0_ci95": [f(v) for v in self.u0_ci95],
                "u0_fitted": self.u0_fitted, "breakaway_pct": f(self.breakaway_pct),
                "breakaway_starts": self.breakaway_starts,
                "held_still_pct": f(self.held_still_pct)}


@dataclass(frozen=True, eq=False, repr=False)
class WheelAnalysis(Summary):
    """The Hammerstein fit of one wheel, its segments, and its flags."""

    wheel: str
    directions: tuple[DirectionFit, ...]
    tm_s: float
    tm_ci95_s: tuple[float, float]
    delay_s: float
    delay_ci95_s: tuple[float, float]
    fit_pct: float
    rms_deg: float
    n_reversals: int
    segments: tuple[SegmentFit, ...]
    flags: tuple[Flag, ...]
    model_angle_deg: np.ndarray = field(repr=False)
    used: np.ndarray = field(repr=False)
    notes: tuple[Flag, ...] = ()

    def direction(self, sign: str) -> DirectionFit:
        """Return the fit of direction ``"+"`` or ``"-"``."""
        for d in self.directions:
            if d.direction == sign:
                return d
        raise KeyError(sign)

    def _summary_items(self) -> list[Item]:
        items = [Item("wheel", self.wheel, False)]
        items += [Item(f"Km{d.direction}", num(d.km, 4)) for d in self.directions]
        items += [Item("Tm", f"{num(self.tm_s)} s"), Item("fit", f"{self.fit_pct:.1f} %"),
                  Item("flags", str(len(self.flags)))]
        return items

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (no arrays)."""
        f = finite_or_none
        return {"directions": {d.direction: d.to_dict() for d in self.directions},
                "tm_s": f(self.tm_s), "tm_ci95_s": [f(v) for v in self.tm_ci95_s],
                "delay_s": f(self.delay_s), "delay_ci95_s": [f(v) for v in self.delay_ci95_s],
                "fit_pct": f(self.fit_pct), "rms_residual_deg": f(self.rms_deg),
                "n_reversals": self.n_reversals,
                "samples_used": int(np.count_nonzero(self.used)),
                "segments": [s.to_dict() for s in self.segments],
                "flags": [fl.to_dict() for fl in self.flags],
                "notes": [fl.to_dict() for fl in self.notes]}


@dataclass(frozen=True, eq=False, repr=False)
class LogAnalysis(Summary):
    """:func:`analyse_log`'s result: one :class:`WheelAnalysis` per wheel and every flag."""

    data: IdentData = field(repr=False)
    wheels: tuple[WheelAnalysis, ...]
    log_flags: tuple[Flag, ...] = ()

    @property
    def flags(self) -> tuple[Flag, ...]:
        """Every flag of the log and of its wheels."""
        return self.log_flags + tuple(fl for w in self.wheels for fl in w.flags)

    @property
    def notes(self) -> tuple[Flag, ...]:
        """Every note of the wheels: what the test cannot show, with no estimate wrong for it."""
        return tuple(n for w in self.wheels for n in w.notes)

    @property
    def supported(self) -> bool:
        """Whether every estimate is supported by the data (no flag; notes do not count)."""
        return not self.flags

    def wheel(self, name: str) -> WheelAnalysis:
        """Return the analysis of the wheel called ``name``."""
        for w in self.wheels:
            if w.wheel == name:
                return w
        raise KeyError(name)

    def _summary_items(self) -> list[Item]:
        items: list[Item] = []
        for w in self.wheels:
            dirs = ", ".join(f"Km{d.direction} {num(d.km, 3)}" for d in w.directions)
            items.append(Item(w.wheel, f"{dirs}, Tm {num(w.tm_s)} s, fit {w.fit_pct:.1f} %"))
        items.append(Item("flags", str(len(self.flags))))
        return items

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: per wheel, the flags, and ``supported``."""
        return {"model": "Hammerstein: dead zone per direction, then Km/(s(Tm s+1)) with a "
                         "dead time",
                "wheels": {w.wheel: w.to_dict() for w in self.wheels},
                "flags": [fl.to_dict() for fl in self.flags],
                "notes": [fl.to_dict() for fl in self.notes],
                "supported": self.supported}

    def text(self) -> str:
        """The account as lines: per wheel and direction the estimates, then every flag."""
        lines = []
        for w in self.wheels:
            for d in w.directions:
                u0 = (f"running dead zone u0 {d.u0_pct:+.1f} % {_ci(d.u0_ci95, 1)}"
                      if d.u0_fitted else "running dead zone not separable from Km (one "
                      f"command level, {d.levels_pct[1]:g} %)")
                brk = (f"breakaway <= {d.breakaway_pct:g} % (smallest of {d.breakaway_starts} "
                       "starts from rest)" if d.breakaway_starts else "no start from rest")
                if math.isfinite(d.held_still_pct):
                    brk += f", held still at {d.held_still_pct:g} %"
                lines.append(f"- {w.wheel} {d.direction}: Km {d.km:.3f} {_ci(d.km_ci95, 3)} "
                             f"deg/(s %) over |u| {d.levels_pct[0]:g}-{d.levels_pct[1]:g} %; "
                             f"{u0}; {brk}")
            d_ms = _ci(tuple(1000 * v for v in w.delay_ci95_s), 1)
            # the dead time of this model, labelled apart from the G(s) table's delay
            lines.append(f"- {w.wheel}: Tm {w.tm_s:.4f} s {_ci(w.tm_ci95_s, 4)}, dead time "
                         "(dead-zone model) "
                         f"{1000 * w.delay_s:.1f} ms {d_ms}"
                         f", fit {w.fit_pct:.1f} %, {len(w.segments)} segments, "
                         f"{w.n_reversals} reversals")
        for fl in self.notes:
            lines.append(f"- NOTE {fl.wheel} {fl.subject}: {fl.message}")
        for fl in self.flags:
            lines.append(f"- FLAG {fl.wheel} {fl.subject}: {fl.message}")
        if not self.flags:
            lines.append("- every estimate is supported by the data (no flag)")
        return "\n".join(lines)


def _ci(ci: tuple[float, ...], digits: int) -> str:
    lo, hi = ci[0], ci[1]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "(no interval)"
    return f"({lo:.{digits}f}, {hi:.{digits}f})"


# --------------------------------------------------------------------------------------------
# Pieces of the data
# --------------------------------------------------------------------------------------------


def _reversals(u: np.ndarray) -> int:
    """Changes of the sign of the nonzero command (a pause at 0 in between still counts)."""
    s = np.sign(u[u != 0])
    return int(np.count_nonzero(s[1:] != s[:-1]))


def _moving(t: np.ndarray, y: np.ndarray, seg0: np.ndarray) -> np.ndarray:
    """Per sample: the sign of the encoder's change over the last 0.1 s (0: at rest), never
    looking back past the start ``seg0`` of the sample's segment (a restart of the log)."""
    j = np.maximum(np.searchsorted(t, t - _MOVE_WINDOW_S), seg0)
    dy = y - y[j]
    return np.where(np.abs(dy) >= _MOVE_DEG, np.sign(dy), 0.0)


def _breakaway(t: np.ndarray, u: np.ndarray, y: np.ndarray, sign: float, used: np.ndarray,
               seg0: np.ndarray) -> tuple[float, int, float]:
    """(smallest |u| in direction ``sign`` that started the wheel from rest, number of such
    starts, largest |u| of that sign held >= 0.2 s at rest).

    A start is the first sample whose encoder has moved by 2 deg over the last 0.1 s after at
    least 0.1 s at rest (or one within the first 0.1 s of the log, or of a segment after a
    restart of its time: per-step files start from rest); the command that started it is the |u|
    of that sign at that sample. Samples left out (a stuck encoder) are neither at rest nor
    moving.
    """
    mv = np.where(used, _moving(t, y, seg0), np.nan)
    rest = mv == 0
    starts = []
    for k in range(t.size):
        if mv[k] != sign or sign * u[k] <= 0:
            continue
        a = k
        while a > seg0[k] and rest[a - 1]:
            a -= 1
        if a == seg0[k] or t[k - 1] - t[a] >= _MOVE_WINDOW_S:  # at rest since the start, or long
            starts.append(abs(float(u[k])))
    held = -math.inf
    same = (np.sign(u) == sign) & rest
    k = 0
    while k < t.size:
        if same[k]:
            b = k
            while b + 1 < t.size and same[b + 1] and u[b + 1] == u[k] and seg0[b + 1] == seg0[k]:
                b += 1
            if t[b] - t[k] >= MIN_SEGMENT_S:
                held = max(held, abs(float(u[k])))
            k = b + 1
        else:
            k += 1
    brk = float(min(starts)) if starts else math.nan
    return brk, len(starts), held if math.isfinite(held) else math.nan


def _stuck_and_saturated(data: IdentData, i: int, segs: list[tuple[int, int]]
                         ) -> tuple[list[Flag], np.ndarray, list[int]]:
    """Flags for a stuck encoder (with the speed column) and saturated sensors; the mask of
    samples to use and the indices of the segments left out."""
    t, y = data.time_s, data.angle_deg[:, i]
    w = data.wheels[i]
    flags: list[Flag] = []
    out: list[int] = []
    v = None if data.speed_deg_s is None else np.asarray(data.speed_deg_s[:, i])
    used = np.array(data.kept[:, i], copy=True)
    for lo in data.left_out:
        if lo.wheel != w:
            continue
        n = segs.index((lo.start, lo.stop))  # the reader cuts the same command segments
        out.append(n)
        flags.append(Flag(w, f"segment {n}", lo.reason,
                          f"{lo.message}: its {lo.n_samples} samples are left out of every "
                          "fit, the dead zone, the mismatch account and the figures"))
    if v is not None:
        vmax = float(np.max(np.abs(v)))
        top = np.abs(v) == vmax
        # held at a limit: the encoder's own speed runs past the reading there; a steady speed
        # that repeats in integer readings matches the encoder's and is no saturation
        enc = np.abs(np.gradient(y, t))
        past = top & used & (enc > 1.1 * vmax + 10.0)
        at_max = int(np.count_nonzero(top))
        if vmax > 0 and at_max >= max(5, 0.05 * t.size) and \
                np.count_nonzero(past) >= 0.5 * np.count_nonzero(top & used):
            flags.append(Flag(w, "speed sensor", "saturated_sensor",
                              f"the speed column sits at its extreme {vmax:g} deg/s in "
                              f"{at_max} of {t.size} samples: saturated, not a measurement"))
    lim = 2 ** 31 - 1 if abs(float(np.max(np.abs(y)))) > 32767 else 32767
    pinned = int(np.count_nonzero(np.abs(y) >= lim))
    if pinned:
        flags.append(Flag(w, "encoder", "saturated_sensor",
                          f"the angle sits at the counter limit {lim} in {pinned} samples"))
    return flags, used, out


# --------------------------------------------------------------------------------------------
# The Hammerstein fit
# --------------------------------------------------------------------------------------------


def _lstsq(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares by the column-scaled normal equations (a few well-scaled columns: far
    cheaper than an SVD on a busy machine), the SVD where they are singular."""
    nrm = np.linalg.norm(a, axis=0)
    nrm[nrm == 0] = 1.0
    b = a / nrm
    try:
        return np.linalg.solve(b.T @ b, b.T @ y) / nrm
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a, y, rcond=None)[0]


class _Hammerstein:
    """Residual over p = [Km per direction, Tm, (delay), (u0 per fitted direction)] with the
    encoder offsets (one per block between left-out segments) profiled out."""

    def __init__(self, data: IdentData, i: int, used: np.ndarray, dirs: list[float],
                 fit_u0: list[bool], fit_delay: bool) -> None:
        self.t = np.asarray(data.time_s)
        self.u = np.asarray(data.command_pct[:, i])
        self.y = np.asarray(data.angle_deg[:, i])
        self.ts, self.uniform = data.ts_s, data.uniform
        self.used = used
        self.dirs = dirs
        self.fit_u0 = fit_u0
        self.fit_delay = fit_delay
        self.data, self.i = data, i

    def split(self, p: np.ndarray) -> tuple[np.ndarray, float, float, list[float]]:
        nd = len(self.dirs)
        km = p[:nd]
        tm = float(p[nd])
        k = nd + 1
        d = float(p[k]) if self.fit_delay else 0.0
        k += self.fit_delay
        u0 = []
        for f in self.fit_u0:
            u0.append(float(p[k]) if f else 0.0)
            k += f
        return km, tm, d, u0

    def inputs(self, u0: list[float]) -> list[np.ndarray]:
        out = []
        for s, z in zip(self.dirs, u0, strict=True):
            a = s * self.u  # |u| in this direction
            out.append(np.where(a > z, s * (a - z), 0.0) * (a > 0))
        return out

    def basis(self, tm: float, d: float, u0: list[float]) -> np.ndarray:
        cols = [part_response(self.data, ue, tm, d) for ue in self.inputs(u0)]
        return np.column_stack(cols)

    def nuisance(self, tm: float) -> np.ndarray:
        """The profiled-out columns: each part's own start state (an encoder offset, a fresh
        one after a stretch left out, and an initial speed where it starts in motion)."""
        return part_nuisance(self.data, self.i, tm, rows=self.used)[0]

    def model(self, p: np.ndarray) -> np.ndarray:
        km, tm, d, u0 = self.split(p)
        s = self.basis(tm, d, u0) @ km
        nui = self.nuisance(tm)
        off = _lstsq(nui[self.used], (self.y - s)[self.used])
        return s + nui @ off

    def residual(self, p: np.ndarray) -> np.ndarray:
        return (self.model(p) - self.y)[self.used]

    def profile(self, tm: float, d: float, u0: list[float]) -> tuple[float, np.ndarray]:
        a = np.column_stack([self.basis(tm, d, u0), self.nuisance(tm)])[self.used]
        coef = _lstsq(a, self.y[self.used])
        r = a @ coef - self.y[self.used]
        return float(r @ r), coef[:len(self.dirs)]


def _tq(n: int, npar: int) -> float:
    return t_quantile_975(n - npar)


def _fit_wheel(data: IdentData, i: int, fit_delay: bool, max_delay_s: float
               ) -> WheelAnalysis:
    t, u, y = data.time_s, data.command_pct[:, i], data.angle_deg[:, i]
    w = data.wheels[i]
    segs = command_segments(t, u, data.restarts)
    seg0 = data.segment_start
    flags, used, left_out = _stuck_and_saturated(data, i, segs)
    dirs: list[float] = []
    fit_u0: list[bool] = []
    levels: list[tuple[float, float]] = []
    never: list[tuple[float, float, float]] = []
    for s in (1.0, -1.0):
        sel = (np.sign(u) == s) & used
        if np.count_nonzero(sel) < 10:
            continue
        a = np.abs(u[sel])
        # the net travel along this direction over each stretch it is commanded (encoder
        # jitter cancels; a coast-down from the other direction runs against it, counts 0)
        travel = _net_travel(y, sel, s, data.restarts)
        if travel < 5.0:
            never.append((s, float(a.max()), travel))
            continue
        dirs.append(s)
        levels.append((float(a.min()), float(a.max())))
        # a dead zone is separable from Km only with levels that differ (by 2 % or more)
        fit_u0.append(float(a.max() - a.min()) >= 2.0)
    for s, amax, travel in never:
        flags.append(Flag(w, f"direction {'+' if s > 0 else '-'}", "never_leaves_dead_zone",
                          f"the command never leaves the dead zone in this direction (|u| <= "
                          f"{amax:g} %, travel along it {travel:g} deg < 5 deg): no Km"))
    prob = _Hammerstein(data, i, used, dirs, fit_u0, fit_delay)
    ts = data.ts_s
    tms = np.geomspace(max(2 * TM_BOUNDS_S[0], 0.5 * ts), 1.0, 10)
    delays = [0.0, 2.0 * ts, 6.0 * ts] if fit_delay else [0.0]
    delays = [min(d, 0.5 * max_delay_s) for d in delays]
    u0_grid = [0.0, 3.0, 8.0]
    best: tuple[float, float, float, list[float], np.ndarray] = (
        math.inf, 0.1, 0.0, [0.0] * len(dirs), np.ones(len(dirs)))
    for tm in tms:
        for d in delays:
            for combo in _u0_combos(fit_u0, u0_grid):
                cost, km = prob.profile(float(tm), d, combo)
                if cost < best[0] and np.all(km > 0):
                    best = (cost, float(tm), d, combo, km)
    _, tm0, d0, u00, km0 = best
    p0 = list(np.maximum(km0, 1e-3)) + [tm0] + ([max(d0, 1e-6)] if fit_delay else []) + [
        z for z, f in zip(u00, fit_u0, strict=True) if f]
    nd = len(dirs)
    lo = [0.0] * nd + [TM_BOUNDS_S[0]] + ([0.0] if fit_delay else []) + [
        U0_BOUNDS_PCT[0]] * sum(fit_u0)
    hi = [200.0] * nd + [TM_BOUNDS_S[1]] + ([max_delay_s] if fit_delay else []) + [
        U0_BOUNDS_PCT[1]] * sum(fit_u0)
    p0 = np.clip(np.array(p0, float), np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    sol = optimize.least_squares(prob.residual, p0, bounds=(lo, hi), method="trf",
                                 x_scale="jac", diff_step=1e-4, max_nfev=300)
    p = sol.x
    r = prob.residual(p)
    n = r.size
    # the covariance with the offsets' columns too, which the profile hides
    jac = np.column_stack([sol.jac, prob.nuisance(float(p[len(dirs)]))[used]])
    tq = _tq(n, jac.shape[1])
    dof = max(n - jac.shape[1], 1)
    se = np.full(p.size, math.nan)
    se_ols = np.full(p.size, math.nan)
    corr = np.full((p.size, p.size), math.nan)
    try:
        cov = _newey_west_cov(jac, r, dof)[:p.size, :p.size]
        var = np.diag(cov)
        if np.all(y[used] == np.round(y[used])):
            # whole-degree counts: the rounding is no white noise but a pattern fixed by
            # the angle itself, which the residual's autocovariance under-counts; its own
            # share of each variance is added (the spread of the estimates over the
            # encoder's unknown sub-count phase); the correlations stay the data's
            var = var + np.diag(_quantisation_cov(jac, r + y[used], p.size))
        se = np.sqrt(np.clip(var, 0, None))
        se_nw = np.sqrt(np.clip(np.diag(cov), 0, None))
        ols = np.diag(np.linalg.pinv(jac.T @ jac))[:p.size] * float(r @ r) / dof
        se_ols = np.sqrt(np.clip(ols, 0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(se_nw, se_nw)
    except np.linalg.LinAlgError:  # pragma: no cover - pinv converges for finite input
        pass
    # at a bound: within 0.1 % of the parameter's range from it
    at_bound = [min(abs(p[k] - lo[k]), abs(p[k] - hi[k])) <= _BOUND_RTOL * (hi[k] - lo[k])
                for k in range(p.size)]
    names = [f"Km{'+' if s > 0 else '-'}" for s in dirs] + ["Tm"] + (
        ["delay"] if fit_delay else []) + [
        f"u0{'+' if s > 0 else '-'}" for s, f in zip(dirs, fit_u0, strict=True) if f]
    units = ["deg/(s %)"] * nd + ["s"] + (["s"] if fit_delay else []) + ["%"] * sum(fit_u0)
    pairs = _inseparable(names, corr, data, i, segs)
    cis: dict[int, tuple[float, float]] = {}
    # profile intervals where a Wald interval cannot mean what it says: a pair the test cannot
    # separate, a dead time (bounded at 0), a parameter at a bound
    profiled = sorted(({names.index(a) for a, _, _ in pairs}
                       | {names.index(b) for _, b, _ in pairs}
                       | ({nd + 1} if fit_delay else set())) - {
        k for k in range(p.size) if at_bound[k] and not (fit_delay and k == nd + 1)})
    cost0 = float(r @ r)
    for k in profiled:
        # the Newey-West inflation of the variance scales the threshold, so that the profile
        # interval of a linear problem is the Wald one
        ok = math.isfinite(se[k]) and se_ols[k] > 0
        kappa = max((se[k] / se_ols[k]) ** 2, 1.0) if ok else 1.0
        step = se[k] if ok and se[k] > 0 else 0.02 * (hi[k] - lo[k])
        cis[k] = _profile_ci(prob, p, k, lo, hi, cost0, tq ** 2 * cost0 / dof * kappa, step)

    def ci(k: int) -> tuple[float, float]:
        if k in cis:
            return cis[k]
        if at_bound[k] or not math.isfinite(se[k]) or se[k] == 0:
            return (math.nan, math.nan)
        return (float(p[k] - tq * se[k]), float(p[k] + tq * se[k]))

    notes: list[Flag] = []
    for k, name in enumerate(names):
        if name == "delay":
            found, noted = _delay_findings(w, "delay", float(p[k]), ci(k), lo[k], hi[k])
            flags += found
            notes += noted
            continue
        found = _param_flags(w, name, float(p[k]), ci(k), at_bound[k], lo[k], hi[k], units[k])
        if name.startswith("u0"):
            j = dirs.index(1.0 if name.endswith("+") else -1.0)  # the dead zone's direction
            found, noted = _dead_zone_notes(found, ci(j), at_bound[j])
            notes += noted
        flags += found
    for a_, b_, why in pairs:
        ka, kb = names.index(a_), names.index(b_)
        flags.append(Flag(w, f"{a_} with {b_}", "not_separable",
                          f"{a_} and {b_} are not separable by this test ({why}; correlation "
                          f"of the estimates {corr[ka, kb]:+.2f}): {a_} = "
                          f"{_fmt(p[ka], units[ka])} {_ci_u(ci(ka), units[ka])}, {b_} = "
                          f"{_fmt(p[kb], units[kb])} {_ci_u(ci(kb), units[kb])} (profile "
                          "intervals); the data trade one for the other"))
    km, tm, d, u0 = prob.split(p)
    yhat = prob.model(p)
    fitp = fit_percent(y[used], yhat[used])
    directions = []
    k_u0 = nd + 1 + fit_delay
    for j, s in enumerate(dirs):
        brk, nst, held = _breakaway(t, u, y, s, used, seg0)
        if fit_u0[j]:
            u0ci, k_u0 = ci(k_u0), k_u0 + 1
        else:
            u0ci = (math.nan, math.nan)
        directions.append(DirectionFit("+" if s > 0 else "-", int(np.count_nonzero(
            (np.sign(u) == s) & used)), levels[j], float(km[j]), ci(j),
            float(u0[j]) if fit_u0[j] else math.nan, u0ci, fit_u0[j], brk, nst, held))
    nrev = _reversals(u)
    if len(dirs) == 2 and nrev < _MIN_REVERSALS:
        notes.append(Flag(w, "reversals", "too_few_reversals",
                          f"{nrev} reversal of the command (need >= {_MIN_REVERSALS}): the "
                          "reversal effects (backlash, friction changing sign) are not "
                          "estimated from this test (the model has none; no estimate "
                          "depends on them)"))
    seg_fits = tuple(_fit_segment(data, i, n_, a, b, d, n_ in left_out)
                     for n_, (a, b) in enumerate(segs))
    for sf in seg_fits:
        if sf.excluded or np.sign(sf.command_pct) not in dirs:
            continue  # a direction that never moves is flagged once, above
        flags += _segment_flags(w, sf)
    tm_ci = ci(nd)
    d_ci = ci(nd + 1) if fit_delay else (0.0, 0.0)
    return WheelAnalysis(w, tuple(directions), tm, tm_ci, d, d_ci, fitp,
                         float(np.sqrt(np.mean(r ** 2))), nrev, seg_fits, tuple(flags),
                         _frozen(yhat), _frozen_bool(used), tuple(notes))


def _net_travel(y: np.ndarray, sel: np.ndarray, sign: float, restarts: tuple[int, ...] = ()
                ) -> float:
    """Sum over the runs of ``sel`` of ``max(0, sign * (y_end - y_start))``, deg; a restart
    (the encoder reset between two files) ends a run."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sel.astype(int), [0]])))
    if restarts:
        # split each run at the restarts inside it: end one run before, start one at it
        cut = [k for k in restarts if sel[k] and sel[k - 1]]
        edges = np.sort(np.concatenate([edges, np.asarray(cut + cut, dtype=int)]))
    return float(sum(max(0.0, sign * (y[b - 1] - y[a])) for a, b in zip(edges[::2], edges[1::2],
                                                                       strict=True)))


def _frozen_bool(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=bool, copy=True)
    out.flags.writeable = False
    return out


def _u0_combos(fit_u0: list[bool], grid: list[float]) -> list[list[float]]:
    combos: list[list[float]] = [[]]
    for f in fit_u0:
        combos = [c + [z] for c in combos for z in (grid if f else [0.0])]
    return combos


def _dead_zone_notes(found: list[Flag], km_ci: tuple[float, float], km_at_bound: bool
                     ) -> tuple[list[Flag], list[Flag]]:
    """Split a dead zone's findings into (flags, notes): an interval that changes sign is a note
    when the direction's Km is supported (not at a bound, interval clear of zero), since the
    gain then holds whatever the dead zone; otherwise it stays a flag."""
    km_ok = not km_at_bound and math.isfinite(km_ci[0]) and km_ci[0] > 0
    notes = [f for f in found if f.reason == "interval_changes_sign" and km_ok]
    return [f for f in found if f not in notes], notes


def _fmt(v: float, unit: str) -> str:
    return f"{1000 * v:.1f} ms" if unit == "s" and abs(v) < 0.5 and v != 0 else f"{v:.4g} {unit}"


def _ci_u(ci: tuple[float, float], unit: str) -> str:
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return "(no interval)"
    if unit == "s":
        return f"({1000 * ci[0]:.1f}, {1000 * ci[1]:.1f}) ms"
    return f"({ci[0]:.4g}, {ci[1]:.4g})"


def one_frequency_hz(t: np.ndarray, u: np.ndarray) -> float | None:
    """The frequency of a command that is one sinusoid (90 % or more of its power, about its
    mean, within one frequency bin of the strongest), else None: at one frequency the phase lag
    is one number, which Tm and a dead time share."""
    uc = np.asarray(u, float) - float(np.mean(u))
    pw = np.abs(np.fft.rfft(uc)) ** 2
    if pw.size < 4 or pw[1:].sum() <= 0:
        return None
    k = int(np.argmax(pw[1:])) + 1
    share = float(pw[max(k - 1, 1):k + 2].sum() / pw[1:].sum())
    return k / float(t[-1] - t[0]) if share >= 0.9 else None


def _inseparable(names: list[str], corr: np.ndarray, data: IdentData, i: int,
                 segs: list[tuple[int, int]]) -> list[tuple[str, str, str]]:
    """The pairs of estimates this test cannot separate, with the reason: by the kind of test
    (so every log of that kind is judged alike), then any pair whose estimates correlate by
    more than :data:`CORRELATED`."""
    u, t = data.command_pct[:, i], data.time_s
    out: list[tuple[str, str, str]] = []
    for name in names:
        if not name.startswith("u0"):
            continue
        sign = 1.0 if name.endswith("+") else -1.0
        lv = {round(abs(float(u[a])), 6) for a, _ in segs if np.sign(u[a]) == sign}
        if len(lv) < 2:
            held = "no command level" if not lv else f"one command level ({min(lv):g} %)"
            out.append((f"Km{name[2]}", name, f"{held} held >= {MIN_SEGMENT_S:g} s in this "
                        "direction: the dead zone and the gain are one steady speed per level"))
    f = one_frequency_hz(t, u)
    if "delay" in names and f is not None:
        out.append(("Tm", "delay", f"one frequency, {f:.3g} Hz: its phase lag is one number"))
    seen = {(a, b) for a, b, _ in out}
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            c = corr[a, b]
            if math.isfinite(c) and abs(c) > CORRELATED and (names[a], names[b]) not in seen:
                out.append((names[a], names[b], "the estimates correlate"))
    return out


def _profile_ci(prob: _Hammerstein, p: np.ndarray, k: int, lo: list[float], hi: list[float],
                cost0: float, thresh: float, step: float) -> tuple[float, float]:
    """95 % profile interval of parameter ``k``: the values for which the squared residual,
    the other parameters re-fitted, rises by at most ``thresh``; an end at a fitter bound is
    the bound (the data do not close the interval there)."""
    free = [j for j in range(p.size) if j != k]
    lo_f = np.array([lo[j] for j in free])
    hi_f = np.array([hi[j] for j in free])

    def prof(v: float, start: np.ndarray) -> tuple[float, np.ndarray]:
        x = start.copy()
        x[k] = v

        def res(z: np.ndarray) -> np.ndarray:
            x[free] = z
            return prob.residual(x)

        z0 = np.clip(start[free], lo_f + 1e-9, hi_f - 1e-9)
        sol = optimize.least_squares(res, z0, bounds=(lo_f, hi_f), x_scale="jac",
                                     diff_step=1e-4, max_nfev=12)
        x[free] = sol.x
        return 2.0 * float(sol.cost), x.copy()

    ends = []
    for sgn, bound in ((-1.0, lo[k]), (1.0, hi[k])):
        prev_v, prev_c, start = float(p[k]), cost0, p.copy()
        h = 1.5 * step
        end = math.nan
        for _ in range(10):
            v = prev_v + sgn * h
            if (v - bound) * sgn >= 0:
                v = bound
            c, x = prof(v, start)
            if c - cost0 > thresh:
                a_, b_ = prev_v, v  # crossed between: two bisections, then interpolate
                ca, cb = prev_c, c
                for _ in range(2):
                    m_ = 0.5 * (a_ + b_)
                    cm, xm = prof(m_, start)
                    if cm - cost0 > thresh:
                        b_, cb = m_, cm
                    else:
                        a_, ca, start = m_, cm, xm
                frac = (thresh - (ca - cost0)) / max(cb - ca, 1e-300)
                end = a_ + min(max(frac, 0.0), 1.0) * (b_ - a_)
                break
            if v == bound:
                end = bound
                break
            prev_v, prev_c, start = v, max(c, cost0), x
            h *= 2.0
        ends.append(float(end))
    return ends[0], ends[1]


def _delay_findings(w: str, name: str, v: float, ci: tuple[float, float], lo: float,
                    hi: float) -> tuple[list[Flag], list[Flag]]:
    """One rule for a dead time: an interval down to 0 is no measurable dead time, at most its
    upper end (a note); at the upper bound of the fit, a flag."""
    top = ci[1]
    if math.isfinite(top) and top >= hi - _BOUND_RTOL * (hi - lo) or v >= hi - _BOUND_RTOL * (
            hi - lo):
        return [Flag(w, name, "at_bound", f"{name} = {1000 * v:.1f} ms reaches the fitter's "
                     f"bound {1000 * hi:g} ms: not estimated")], []
    if not math.isfinite(ci[0]) or ci[0] <= lo + _BOUND_RTOL * (hi - lo):
        most = f"at most {1000 * top:.1f} ms" if math.isfinite(top) else "no upper limit"
        return [], [Flag(w, name, "no_measurable_dead_time",
                         f"no measurable dead time in the dead-zone model: {name} = "
                         f"{1000 * v:.1f} ms, its 95 % "
                         f"profile interval reaches 0 ({most})")]
    return [], []


def _param_flags(w: str, name: str, v: float, ci: tuple[float, float], at_bound: bool,
                 lo: float, hi: float, unit: str) -> list[Flag]:
    if at_bound:
        b = lo if abs(v - lo) <= abs(v - hi) else hi
        return [Flag(w, name, "at_bound", f"{name} = {v:.4g} {unit} sits at the fitter's bound "
                     f"{b:g} {unit}: not estimated, no interval")]
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return [Flag(w, name, "no_interval", f"{name} = {v:.4g} {unit} has no interval (the "
                     "data do not constrain it)")]
    if name.startswith("u0") and ci[1] < 0:
        return [Flag(w, name, "negative_estimate", f"{name} = {v:+.2f} {unit} with 95 % "
                     f"interval ({ci[0]:+.2f}, {ci[1]:+.2f}): a negative dead zone, a motor "
                     "that runs faster than its command allows; impossible where the driver "
                     "passes the duty through (ev3dev), and lms2012's +5 % duty offset "
                     "explains no more than -5.3 %: not supported")]
    if name.startswith("u0") and ci[0] < 0 < ci[1]:
        return [Flag(w, name, "interval_changes_sign", f"{name} = {v:+.2f} {unit} with 95 % "
                     f"interval ({ci[0]:+.2f}, {ci[1]:+.2f}): changes sign, so the data cannot "
                     "tell friction from the firmware offset (consistent with no dead zone)")]
    if not name.startswith("u0") and ci[0] <= 0:
        return [Flag(w, name, "interval_includes_zero", f"{name} = {v:.4g} {unit} with 95 % "
                     f"interval ({ci[0]:.4g}, {ci[1]:.4g}): includes zero")]
    return []


def _fit_segment(data: IdentData, i: int, n: int, a: int, b: int, delay: float,
                 excluded: bool) -> SegmentFit:
    """Km, Tm of one constant-command stretch: a step from the state at its start (angle and
    speed fitted, the whole fit's dead time held)."""
    t = np.asarray(data.time_s[a:b]) - float(data.time_s[a])
    y = np.asarray(data.angle_deg[a:b, i])
    uc = float(data.command_pct[a, i])
    nan2 = (math.nan, math.nan)
    if excluded:
        return SegmentFit(n, float(data.time_s[a]), float(data.time_s[b - 1]), uc, b - a,
                          math.nan, nan2, math.nan, nan2, math.nan, True)
    tau = np.clip(t - delay, 0.0, None)

    def basis(tm: float) -> np.ndarray:
        e = -np.expm1(-tau / tm)
        # theta0, initial speed w0 (decays with Tm), final speed v
        return np.column_stack([np.ones_like(t), tm * (-np.expm1(-t / tm)), tau - tm * e])

    def cost(log_tm: float) -> float:
        a_ = basis(math.exp(log_tm))
        c, *_ = np.linalg.lstsq(a_, y, rcond=None)
        r = a_ @ c - y
        return float(r @ r)

    lo, hi = math.log(TM_BOUNDS_S[0]), math.log(min(TM_BOUNDS_S[1], max(t[-1], 2e-3)))
    grid = np.linspace(lo, hi, 25)
    g0 = float(grid[int(np.argmin([cost(g) for g in grid]))])
    sol = optimize.minimize_scalar(cost, bounds=(max(lo, g0 - 0.3), min(hi, g0 + 0.3)),
                                   method="bounded", options={"xatol": 1e-6})
    tm = math.exp(float(sol.x))
    a_ = basis(tm)
    coef, *_ = np.linalg.lstsq(a_, y, rcond=None)
    r = a_ @ coef - y
    km = float(coef[2] / uc)
    h = 1e-4 * tm
    dtm = (basis(tm + h) - basis(tm - h)) / (2 * h) @ coef
    jac = np.column_stack([a_, dtm])
    nn = r.size
    tq = _tq(nn, 4)
    at_b = tm <= TM_BOUNDS_S[0] * (1 + _BOUND_RTOL) or tm >= math.exp(hi) * (1 - _BOUND_RTOL)
    try:
        cov = _newey_west_cov(jac, r, nn - 4)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        se = np.full(4, math.nan)
    kse = float(se[2] / abs(uc))
    km_ci = (km - tq * kse, km + tq * kse) if kse > 0 else nan2
    tm_ci = nan2 if at_b or not se[3] > 0 else (tm - tq * float(se[3]), tm + tq * float(se[3]))
    den = float(np.linalg.norm(y - y.mean()))
    fitp = 100.0 * (1 - float(np.linalg.norm(r)) / den) if den > 0 else math.nan
    return SegmentFit(n, float(data.time_s[a]), float(data.time_s[b - 1]), uc, b - a, km,
                      km_ci, tm, tm_ci, fitp, False)


def _segment_flags(w: str, sf: SegmentFit) -> list[Flag]:
    subj = f"segment {sf.index}"
    at = f"at {sf.command_pct:g} % ({sf.start_s:.2f}-{sf.stop_s:.2f} s)"
    ci = sf.tm_ci95_s
    if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
        return [Flag(w, subj, "at_bound" if sf.tm_s <= TM_BOUNDS_S[0] * (1 + _BOUND_RTOL)
                     else "no_interval",
                     f"Tm = {sf.tm_s:.4g} s {at} has no interval (at the fitter's bound "
                     f"{TM_BOUNDS_S[0]:g} s or unconstrained)")]
    if ci[0] <= 0:
        return [Flag(w, subj, "interval_includes_zero", f"Tm = {sf.tm_s:.4g} s {at} with 95 % "
                     f"interval ({ci[0]:.4g}, {ci[1]:.4g}): includes zero")]
    if not (sf.km_ci95[0] > 0):
        return [Flag(w, subj, "interval_includes_zero", f"Km = {sf.km:.4g} {at} with 95 % "
                     f"interval ({sf.km_ci95[0]:.4g}, {sf.km_ci95[1]:.4g}): includes zero")]
    return []


def analyse_log(data: IdentData, *, fit_delay: bool = True, max_delay_s: float = 0.2
                ) -> LogAnalysis:
    """Fit every wheel of a real test and flag what the data cannot support.

    Parameters
    ----------
    data : IdentData
        The test (any command that is not zero throughout; a constant one is a step from rest).
    fit_delay : bool
        Estimate a dead time in ``[0, max_delay_s]`` (otherwise 0).
    max_delay_s : float
        Upper bound of the dead time, s.

    Returns
    -------
    LogAnalysis
        Per wheel and direction Km, the running dead zone and the breakaway command; Tm and the
        dead time; per segment Km and Tm; every :class:`Flag`.
    """
    wheels = tuple(_fit_wheel(data, i, fit_delay, max_delay_s)
                   for i in range(len(data.wheels)))
    return LogAnalysis(data, wheels)



def linear_fit_flags(result: IdentResult) -> list[Flag]:
    """Flags for the linear fit of :func:`ev3drive.ident.fit.identify` (one Km, Tm per wheel):
    Tm or Km at a fitter bound or without an interval, an interval that includes zero.

    Parameters
    ----------
    result : IdentResult
        The fit.

    Returns
    -------
    list of Flag
        Subjects ``linear Km`` / ``linear Tm``.
    """
    out = []
    for w in result.wheels:
        for name, v, ci, unit in (("linear Km", w.km, w.km_ci95, "deg/(s %)"),
                                  ("linear Tm", w.tm_s, w.tm_ci95_s, "s")):
            if not (math.isfinite(ci[0]) and math.isfinite(ci[1])):
                out.append(Flag(w.wheel, name, "no_interval", f"{name} = {v:.4g} {unit} has no "
                                "interval (at a fitter bound or unconstrained)"))
            elif ci[0] <= 0:
                out.append(Flag(w.wheel, name, "interval_includes_zero",
                                f"{name} = {v:.4g} {unit} with 95 % interval ({ci[0]:.4g}, "
                                f"{ci[1]:.4g}): includes zero"))
    return out


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]


def _span(v: float, ci: tuple[float, float]) -> tuple[float, float]:
    """The interval, or the point where there is none."""
    return ci if math.isfinite(ci[0]) and math.isfinite(ci[1]) else (v, v)


def headline_flags(result: IdentResult, analysis: LogAnalysis) -> list[Flag]:
    """:func:`linear_fit_flags`, then where the headline G(s) (no dead zone, one Km) and the
    per-direction dead-zone model of the same log disagree beyond their 95 % intervals: Tm, the
    dead time, and Km against the gains the dead-zone model gives over the log's command levels
    (``Km (1 - u0/|u|)`` per direction, at its lowest and highest |u|, with Km's interval).

    Parameters
    ----------
    result : IdentResult
        The headline fit.
    analysis : LogAnalysis
        :func:`analyse_log` of the same data.

    Returns
    -------
    list of Flag
        Subjects ``linear Km`` / ``linear Tm`` (their own flags), ``G(s) vs dead-zone model``
        (reason ``models_disagree``).
    """
    out = linear_fit_flags(result)
    subj = "G(s) vs dead-zone model"
    for lw in result.wheels:
        try:
            rw = analysis.wheel(lw.wheel)
        except KeyError:
            continue
        for name, v1, c1, v2, c2 in (
                ("Tm", lw.tm_s, lw.tm_ci95_s, rw.tm_s, rw.tm_ci95_s),
                ("dead time", lw.delay_s, lw.delay_ci95_s, rw.delay_s, rw.delay_ci95_s)):
            a, b = _span(v1, c1), _span(v2, c2)
            # only two intervals can disagree beyond each other (an estimate without one, at
            # a bound, has its own flag or note)
            if a[0] < a[1] and b[0] < b[1] and not _overlap(a, b):
                out.append(Flag(lw.wheel, subj, "models_disagree", (
                    f"the G(s) table's {name} = {1000 * v1:.1f} ms ({1000 * a[0]:.1f}, "
                    f"{1000 * a[1]:.1f}) and the dead-zone model's {name} = {1000 * v2:.1f} ms "
                    f"({1000 * b[0]:.1f}, {1000 * b[1]:.1f}) disagree beyond their 95 % "
                    "intervals (the linear model has no dead zone: what a dead zone does to "
                    "the response it puts into its Tm, delay and Km)")))
        gains = []
        for d in rw.directions:
            u0 = d.u0_pct if d.u0_fitted else 0.0
            k_lo, k_hi = _span(d.km, d.km_ci95)
            for lv in d.levels_pct:
                if lv > 0:
                    gains += [k_lo * (1 - u0 / lv), k_hi * (1 - u0 / lv)]
        if gains:
            g = (min(gains), max(gains))
            a = _span(lw.km, lw.km_ci95)
            if not _overlap(a, g):
                out.append(Flag(lw.wheel, subj, "models_disagree", (
                    f"the G(s) table's Km = {lw.km:.3f} ({a[0]:.3f}, {a[1]:.3f}) deg/(s %) lies "
                    f"outside the gains the dead-zone model gives over this log's command "
                    f"levels, {g[0]:.3f} to {g[1]:.3f} deg/(s %) (Km (1 - u0/|u|) per "
                    "direction, with Km's 95 % interval): the two models disagree")))
    return out
