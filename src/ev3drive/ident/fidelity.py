"""How closely the detailed robot reproduces a real log: MATLAB ``compare``'s fit, per segment.

:func:`replay_fidelity` drives the lifted robot (:func:`ev3drive.ident.calibrate.simulate_log`: the
log's own commands between its own time stamps) and compares the simulated motor with the
measured one, as MATLAB's ``compare`` does, for the angle and for the speed, over the whole log
and over each constant-command segment. The speed of both is the same central difference of
the angle over +/- :data:`SPEED_HALF_WINDOW_S` (the encoder counts whole degrees, so a one-sample
difference would be 200 deg/s of quantisation noise at 5 ms), never a log's own speed column,
so the two are filtered alike.

The residual's structure says what the model misses where:

* **steady speed** per segment (the angle's slope over the segment's second half): a ratio
  away from 1 that follows the command level is a gain or dead-zone error; one that differs
  by direction is a direction asymmetry;
* **start transient**: the RMS speed error over the first :data:`TRANSIENT_S` of each segment
  against the rest: a model whose steady state is right but whose starts are wrong has the
  wrong time constant, breakaway or backlash;
* **drift**: the angle error accumulated over the log (a speed error integrates).

A log of several parts (its time restarts, or the motor rests between tests:
:attr:`~ev3drive.ident.data.IdentData.parts`) is compared part by part, each replayed from rest
and measured from its own first sample, as :func:`ev3drive.ident.calibrate.calibrate_log` fits
it; a stretch :attr:`~ev3drive.ident.data.IdentData.left_out` is left out of every figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive._deprecated import aliases
from ev3drive.display import Item, PlotMixin, Summary, num
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.ident.calibrate import replay_residual, simulate_log
from ev3drive.ident.data import IdentData
from ev3drive.ident.response import fit_percent
from ev3drive.model.params import RobotParams

__all__ = ["SPEED_HALF_WINDOW_S", "TRANSIENT_S", "SegmentFidelity", "Fidelity", "replay_fidelity"]

# the function was called like its module (fidelity.fidelity): its old name warns for one release
__getattr__ = aliases(__name__, {"fidelity": "ident.fidelity:replay_fidelity"})

#: Half-width of the central difference that turns both angles into speeds, s.
SPEED_HALF_WINDOW_S = 0.025
#: The start of a segment judged as its transient, s.
TRANSIENT_S = 0.3
#: A constant-command level shorter than this is not judged on its own (s): too short for a
#: steady speed.
MIN_SEGMENT_S = 0.5
#: The shortest half-cycle judged, s: twice the speed's difference window, so that its peak
#: speed is a difference within the half-cycle.
MIN_HALF_CYCLE_S = 4 * SPEED_HALF_WINDOW_S
#: A steady-speed ratio this far from 1 (relative) is reported as a miss.
SPEED_MISS = 0.05


@dataclass(frozen=True)
class SegmentFidelity:
    """The comparison over one constant-command segment.

    Attributes
    ----------
    kind : {"level", "half-cycle", "window"}
        A constant command, or (a log without one: a sine, a chirp) the stretch between two
        sign changes of the command, or a window of the length the user set.
    start_s, end_s : float
        The segment, s from the log's start.
    command_pct : float
        The level, the half-cycle's peak command, or the window's mean command.
    speed_measured_deg_s, speed_simulated_deg_s : float
        Steady speeds (the angle's slope over the segment's second half), a half-cycle's
        peak speeds, or a window's mean speeds (the angle's slope over it).
    speed_ratio : float
        Simulated over measured steady speed (``nan`` when the motor stands still).
    transient_rms_deg_s, steady_rms_deg_s : float
        RMS speed error over the first :data:`TRANSIENT_S` s and over the rest.
    angle_rms_deg : float
        RMS error of the angle travelled within the segment (both from the segment's start).
    """

    kind: str
    start_s: float
    end_s: float
    command_pct: float
    speed_measured_deg_s: float
    speed_simulated_deg_s: float
    speed_ratio: float
    transient_rms_deg_s: float
    steady_rms_deg_s: float
    angle_rms_deg: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``nan`` as None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


@dataclass(frozen=True, eq=False, repr=False)
class Fidelity(Summary, PlotMixin):
    """The detailed robot against one wheel of a real log.

    Attributes
    ----------
    source, wheel : str
    angle_fit_pct, speed_fit_pct : float
        MATLAB ``compare``'s fit figure over the whole log, %.
    angle_rms_deg, speed_rms_deg_s : float
    final_drift_deg : float
        Simulated minus measured angle at the end of the log (of several parts: at the end of
        the part where it is largest).
    segments : tuple of SegmentFidelity
    misses : tuple of str
        What the residual's structure says the model misses, where (module docstring); empty
        when nothing stands out.
    time_s, measured_deg, simulated_deg : ndarray
        The compared angles (from the log's first sample), for plotting.
    measured_speed_deg_s, simulated_speed_deg_s : ndarray
        The compared speeds (the +/- :data:`SPEED_HALF_WINDOW_S` difference of each angle).
    segment_note : str
        Why the log (or some of its parts) could not be cut into segments ("" when every
        part was): the table is then empty, or lacks those parts, for that reason.
    window_s : float or None
        The window the user set, s (None: levels or half-cycles).
    """

    source: str
    wheel: str
    angle_fit_pct: float
    speed_fit_pct: float
    angle_rms_deg: float
    speed_rms_deg_s: float
    final_drift_deg: float
    segments: tuple[SegmentFidelity, ...]
    misses: tuple[str, ...]
    time_s: np.ndarray
    measured_deg: np.ndarray
    simulated_deg: np.ndarray
    measured_speed_deg_s: np.ndarray
    simulated_speed_deg_s: np.ndarray
    segment_note: str = ""
    window_s: float | None = None

    def _summary_items(self) -> list[Item]:
        return [Item("angle fit", f"{num(self.angle_fit_pct)} %"),
                Item("speed fit", f"{num(self.speed_fit_pct)} %"),
                Item("segments", str(len(self.segments)))]

    def _detail_items(self) -> list[Item]:
        return ([Item("segments", self.segment_note)] if self.segment_note else []) + [
            Item("miss", m) for m in self.misses]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report (no arrays)."""
        return {"source": self.source, "wheel": self.wheel,
                "angle_fit_pct": self.angle_fit_pct, "speed_fit_pct": self.speed_fit_pct,
                "angle_rms_deg": self.angle_rms_deg, "speed_rms_deg_s": self.speed_rms_deg_s,
                "final_drift_deg": self.final_drift_deg,
                "speed_half_window_s": SPEED_HALF_WINDOW_S, "transient_s": TRANSIENT_S,
                "segments": [s.to_dict() for s in self.segments],
                "segment_note": self.segment_note, "window_s": self.window_s,
                "misses": list(self.misses)}


def _speed(t: np.ndarray, y: np.ndarray, half: int) -> np.ndarray:
    """Central difference over +/- ``half`` samples (one-sided within ``half`` of the ends)."""
    n = y.size
    lo = np.clip(np.arange(n) - half, 0, n - 1)
    hi = np.clip(np.arange(n) + half, 0, n - 1)
    return (y[hi] - y[lo]) / (t[hi] - t[lo])


def _segments(t: np.ndarray, u: np.ndarray, window_s: float | None = None
              ) -> tuple[str, list[tuple[int, int]], str]:
    """Cut one part into segments: ``(kind, [(a, b), ...], why none)``.

    With ``window_s``, consecutive windows of that length (the last kept when at least half
    of one). Otherwise constant-command levels lasting :data:`MIN_SEGMENT_S`; a part without
    any (a sine, a chirp) is cut where its command changes sign instead (half-cycles of at
    least :data:`MIN_HALF_CYCLE_S`; a zero command continues the half-cycle it is in, as a
    rounded sine passes zero). ``why none`` says why no segment qualifies ("" when some do).
    """
    n = u.size
    if window_s is not None:
        edges = np.searchsorted(t - t[0], np.arange(window_s, t[-1] - t[0], window_s))
        bounds = np.unique(np.concatenate([[0], edges, [n]]).astype(int))
        cuts = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
                if b - a >= 2 and t[b - 1] - t[a] >= 0.5 * window_s]
        why = "" if cuts else (f"the part lasts {t[-1] - t[0]:.3g} s, shorter than half the "
                               f"--window of {window_s:g} s")
        return "window", cuts, why

    def runs(edges: np.ndarray, shortest: float) -> list[tuple[int, int]]:
        bounds = np.concatenate([[0], edges, [n]]).astype(int)
        return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
                if b - a >= 3 and t[b - 1] - t[a] >= shortest]

    levels = runs(np.flatnonzero(np.diff(u) != 0) + 1, MIN_SEGMENT_S)
    if levels:
        return "level", levels, ""
    sign = np.sign(u)
    nz = np.flatnonzero(sign)
    if nz.size == 0:
        return "half-cycle", [], "the command is zero throughout"
    # a zero takes the sign before it (the first ones the first sign after)
    filled = sign[nz[np.clip(np.searchsorted(nz, np.arange(n), side="right") - 1, 0, None)]]
    changes = np.flatnonzero(np.diff(filled) != 0) + 1
    dur = t[-1] - t[0]
    if changes.size == 0:  # not a sine: a short level or a ramp of one sign
        return "half-cycle", [], (f"no constant command lasting {MIN_SEGMENT_S:g} s and the "
                                  f"command never changes sign in {dur:.3g} s: set --window")
    halves = runs(changes, MIN_HALF_CYCLE_S)
    if halves:
        return "half-cycle", halves, ""
    mean_half = dur / (changes.size + 1)
    return "half-cycle", [], (f"no constant command lasting {MIN_SEGMENT_S:g} s, and its "
                              f"{changes.size} sign changes leave half-cycles of "
                              f"{mean_half:.2g} s on average, under the {MIN_HALF_CYCLE_S:g} s "
                              "a peak speed needs: set --window")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _slope(t: np.ndarray, y: np.ndarray) -> float:
    return float(np.polyfit(t - t[0], y, 1)[0]) if t.size >= 2 else math.nan


def replay_fidelity(data: IdentData, robot: RobotParams, *, wheel: int = 0,
                    window_s: float | None = None) -> Fidelity:
    """Compare the lifted ``robot`` with wheel ``wheel`` of a real log.

    Parameters
    ----------
    data : IdentData
        The log (:func:`ev3drive.ident.logs.read_log`).
    robot : RobotParams
        The robot to judge (a preset's, or one read from a parameter file such as
        ``calibrate``'s ``calibrated.toml``); its left motor drives the replay.
    wheel : int
        Column of ``data``.
    window_s : float, optional
        Cut the log into windows of this length, s, instead of command levels or
        half-cycles.

    Returns
    -------
    Fidelity

    Raises
    ------
    ParameterError
        A wheel the log does not have, or a window that is not a positive number.
    Ev3DriveError
        A command sequence on which the simulated motor diverges.
    """
    if not 0 <= wheel < data.angle_deg.shape[1]:
        raise ParameterError("wheel", wheel, f"the log has {data.angle_deg.shape[1]} column(s)")
    if window_s is not None and not (math.isfinite(window_s) and window_s > 0):
        raise ParameterError("--window", window_s, "must be a positive number of seconds")
    t = np.asarray(data.time_s - data.time_s[0], dtype=float)
    u = np.asarray(data.command_pct[:, wheel], dtype=float)
    sim = np.asarray(simulate_log(robot, data, wheel), dtype=float)
    if not np.all(np.isfinite(sim)):
        raise Ev3DriveError(f"{data.source or 'log'}: the simulated motor diverged on this "
                            "command sequence (non-finite angle)")
    # each part of the log (a restart of its time, a rest between tests) is its own
    # experiment: replayed from rest, its measured angle from its own first sample (and from
    # a fresh offset after a stretch left out, where the angle is nan)
    y = sim - replay_residual(sim, data, wheel)
    kept = np.isfinite(y)
    half = max(1, round(SPEED_HALF_WINDOW_S / data.ts_s))
    v_meas, v_sim = np.full(t.size, math.nan), np.empty(t.size)
    for a, b in data.parts:  # no difference across a part's edge
        v_meas[a:b] = _speed(t[a:b], y[a:b], half)
        v_sim[a:b] = _speed(t[a:b], sim[a:b], half)
    ok = kept & np.isfinite(v_meas)
    angle_fit = fit_percent(y[kept], sim[kept])
    try:
        speed_fit = fit_percent(v_meas[ok], v_sim[ok])
    except Ev3DriveError:
        speed_fit = math.nan  # a log whose speed is constant (cannot happen with a moving motor)
    # the drift at the end of each part; the largest is reported
    ends = [k for k in (b - 1 for _, b in data.parts) if kept[k]]
    drift = max((float(sim[k] - y[k]) for k in ends), key=abs) if ends else math.nan
    segs: list[SegmentFidelity] = []
    cuts_all: list[tuple[int, int]] = []
    kinds, whys = [], []
    for a0, b0 in data.parts:
        kind, cuts, why = _segments(t[a0:b0], u[a0:b0], window_s)
        kinds.append(kind)
        if why:
            whys.append(why)
        # a segment with samples left out is not judged (its angle says nothing)
        good = [(a0 + a, a0 + b) for a, b in cuts if kept[a0 + a:a0 + b].all()]
        if cuts and not good:
            whys.append("every segment has samples left out")
        cuts_all += good
    kind = ("window" if window_s is not None else "level" if "level" in kinds
            else "half-cycle")
    note = ""
    if not cuts_all:
        parts = "" if len(data.parts) == 1 else f" (in each of its {len(data.parts)} parts)"
        note = f"no segments{parts}: " + "; ".join(dict.fromkeys(whys))
    elif whys:  # some parts judged, others not: say which are missing and why
        note = (f"no segments in {len(whys)} of {len(data.parts)} parts: "
                + "; ".join(dict.fromkeys(whys)))
    for a, b in cuts_all:
        ts, ys, ss = t[a:b], y[a:b], sim[a:b]
        if kind == "level":
            mid = a + (b - a) // 2
            vm, vs = _slope(t[mid:b], y[mid:b]), _slope(t[mid:b], sim[mid:b])
            level = float(u[a])
        elif kind == "window":  # the window's mean speed and mean command
            vm, vs = _slope(ts, ys), _slope(ts, ss)
            level = float(np.mean(u[a:b]))
        else:  # the half-cycle's peak speed and peak command, with their sign
            im, js = int(np.argmax(np.abs(v_meas[a:b]))), int(np.argmax(np.abs(v_sim[a:b])))
            vm, vs = float(v_meas[a + im]), float(v_sim[a + js])
            level = float(u[a + int(np.argmax(np.abs(u[a:b])))])
        ratio = vs / vm if abs(vm) > 1.0 else math.nan  # under 1 deg/s: standing still
        tr = ts - ts[0] < TRANSIENT_S
        err_v = v_sim[a:b] - v_meas[a:b]
        segs.append(SegmentFidelity(
            kind, float(ts[0]), float(ts[-1]), level, vm, vs, ratio, _rms(err_v[tr]),
            _rms(err_v[~tr]), _rms((ss - ss[0]) - (ys - ys[0]))))
    return Fidelity(data.source, data.wheels[wheel], angle_fit, speed_fit,
                    _rms((sim - y)[kept]), _rms((v_sim - v_meas)[ok]), drift, tuple(segs),
                    _misses(segs, drift), t, y, sim, v_meas, v_sim, note, window_s)


def _misses(segs: list[SegmentFidelity], drift: float) -> tuple[str, ...]:
    out: list[str] = []
    moving = [s for s in segs if math.isfinite(s.speed_ratio)]
    off = [s for s in moving if abs(s.speed_ratio - 1.0) > SPEED_MISS]
    if off:
        worst = max(off, key=lambda s: abs(s.speed_ratio - 1.0))
        ratios = sorted(s.speed_ratio for s in off)
        levels = (", ".join(f"{s.command_pct:+g} %: x{s.speed_ratio:.3f}" for s in off)
                  if len(off) <= 4 else f"x{ratios[0]:.3f} to x{ratios[-1]:.3f}")
        what = {"level": "steady speed", "window": "mean speed"}.get(moving[0].kind,
                                                                      "peak speed")
        out.append(f"{what} off by more than {100 * SPEED_MISS:g} % in {len(off)} of "
                   f"{len(moving)} moving segments (simulated / measured: {levels}); worst at "
                   f"{worst.command_pct:+g} % ({worst.start_s:.2f}-{worst.end_s:.2f} s)")
        fwd = [s.speed_ratio for s in moving if s.command_pct > 0]
        rev = [s.speed_ratio for s in moving if s.command_pct < 0]
        if fwd and rev and abs(np.mean(fwd) - np.mean(rev)) > SPEED_MISS:
            out.append(f"the error differs by direction (mean ratio forward "
                       f"{np.mean(fwd):.3f}, reverse {np.mean(rev):.3f}): a direction "
                       "asymmetry the model does not have")
        if len(off) >= 3:
            lv = np.array([abs(s.command_pct) for s in moving])
            r = np.array([s.speed_ratio for s in moving])
            if np.ptp(lv) > 0 and abs(np.corrcoef(lv, r)[0, 1]) > 0.8:
                out.append("the speed error follows the command level (correlation "
                           f"{np.corrcoef(lv, r)[0, 1]:+.2f}): a gain or dead-zone error")
    starts = [s for s in segs if math.isfinite(s.transient_rms_deg_s)
              and math.isfinite(s.steady_rms_deg_s) and s.steady_rms_deg_s > 0]
    slow = [s for s in starts if s.transient_rms_deg_s > 3.0 * s.steady_rms_deg_s]
    if starts and starts[0].kind == "level" and len(slow) * 2 > len(starts):
        out.append(f"the speed error sits in the starts: over the first {TRANSIENT_S:g} s of "
                   f"{len(slow)} of {len(starts)} segments it is more than 3 times the rest "
                   "(time constant, breakaway or backlash)")
    if abs(drift) >= 10.0:
        out.append(f"the angle drifts {drift:+.0f} deg by the end of the log (a speed error "
                   "integrates)")
    return tuple(out)
