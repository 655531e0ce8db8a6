"""What :func:`~ev3drive.ident.real.analyse_log` reports: the fits per wheel, direction and
segment, the lag after reversals (:class:`ReversalLag`), and the :class:`Flag` of an estimate
the data do not support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev3drive.display import Item, Summary, num
from ev3drive.encoding import finite_or_none
from ev3drive.ident.data import IdentData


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
        ``no_measurable_dead_time`` (a note), ``gear_play`` and ``not_gear_play`` (notes: a
        lag after reversals beyond the lag after starts that keep the direction, or the same
        lag after both), ``models_disagree`` (the headline G(s) against this model,
        :func:`~ev3drive.ident.real.headline_flags`).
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



@dataclass(frozen=True)
class ReversalLag:
    """What a model's residual does after each reversal of the command, against after each
    start that keeps the direction, and what that credits.

    A lag is the residual's step over ``window_s`` after the command changes, along the new
    direction (positive: the measured angle ends ahead of the model). A dead zone or static
    friction lags every start, so it shows after both kinds; gear play shows only after a
    reversal (a start that keeps the direction finds the gears engaged). The excess is taken
    per new direction (friction differs between them) over the directions that have both
    kinds, and credited to gear play only when it exceeds one encoder count and twice its
    standard error.

    Attributes
    ----------
    window_s : float
        The window after each change, s.
    after_reversal, after_same : tuple of (str, float)
        ``(new direction "+"/"-", lag deg)`` per reversal / start that keeps the direction,
        measured within one experiment.
    n_reversals : int
        Reversals of the command (measured or not).
    excess_deg : float
        Mean over the directions with both kinds of (reversal lag - same-direction lag), deg;
        nan when no direction has both.
    excess_se_deg : float
        Its standard error from the scatter of the lags (nan with one lag of a kind).
    verdict : str
        ``gear_play`` (a reversal lag beyond the starts'), ``start_lag`` (the same lag after
        the starts that keep the direction: friction or a dead zone, not gear play), ``none``
        (no lag beyond one count), ``cannot_tell`` (a reversal lag, but no start that keeps the
        direction to compare), ``not_measured`` (no reversal within one experiment).
    """

    window_s: float
    after_reversal: tuple[tuple[str, float], ...]
    after_same: tuple[tuple[str, float], ...]
    n_reversals: int
    excess_deg: float
    excess_se_deg: float
    verdict: str

    def mean(self, kind: str, direction: str | None = None) -> float:
        """Mean lag (deg) of ``kind`` (``"reversal"`` or ``"same"``), in one direction or all;
        nan without one."""
        rows = self.after_reversal if kind == "reversal" else self.after_same
        v = [x for d, x in rows if direction is None or d == direction]
        return float(np.mean(v)) if v else math.nan

    @property
    def play_deg(self) -> float:
        """The gear play credited, deg (the magnitude of the excess), or nan if none is."""
        return abs(self.excess_deg) if self.verdict == "gear_play" else math.nan

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        f = finite_or_none
        return {"window_s": self.window_s, "n_reversals": self.n_reversals,
                "verdict": self.verdict,
                "after_reversal_deg": {d: f(self.mean("reversal", d)) for d in "+-"},
                "after_same_direction_start_deg": {d: f(self.mean("same", d)) for d in "+-"},
                "n_after_reversal": len(self.after_reversal),
                "n_after_same_direction_start": len(self.after_same),
                "excess_deg": f(self.excess_deg), "excess_se_deg": f(self.excess_se_deg),
                "gear_play_deg": f(self.play_deg)}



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
    reversal: ReversalLag | None = None
    #: ``(name, bound)`` of each estimate at a fitter bound (``Km+``, ``Tm``, ``delay``,
    #: ``u0-``...): not an estimate, never shown as one.
    at_bound: tuple[tuple[str, float], ...] = ()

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
                "notes": [fl.to_dict() for fl in self.notes],
                "reversal_lag": None if self.reversal is None else self.reversal.to_dict(),
                "at_bound": {n: b for n, b in self.at_bound}}



@dataclass(frozen=True, eq=False, repr=False)
class LogAnalysis(Summary):
    """The result of :func:`~ev3drive.ident.real.analyse_log`: one :class:`WheelAnalysis` per wheel
    and every flag."""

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
            bound = dict(w.at_bound)
            for d in w.directions:
                u0n = f"u0{d.direction}"
                u0 = (f"running dead zone {_at(u0n, bound[u0n], '%')}" if u0n in bound else
                      f"running dead zone u0 {d.u0_pct:+.1f} % {_ci(d.u0_ci95, 1)}"
                      if d.u0_fitted else "running dead zone not separable from Km (one "
                      f"command level, {d.levels_pct[1]:g} %)")
                brk = (f"breakaway <= {d.breakaway_pct:g} % (smallest of {d.breakaway_starts} "
                       "starts from rest)" if d.breakaway_starts else "no start from rest")
                if math.isfinite(d.held_still_pct):
                    brk += f", held still at {d.held_still_pct:g} %"
                kmn = f"Km{d.direction}"
                km = (_at(kmn, bound[kmn], "deg/(s %)") if kmn in bound else
                      f"Km {d.km:.3f} {_ci(d.km_ci95, 3)} deg/(s %)")
                lines.append(f"- {w.wheel} {d.direction}: {km} over |u| "
                             f"{d.levels_pct[0]:g}-{d.levels_pct[1]:g} %; {u0}; {brk}")
            tm = (_at("Tm", bound["Tm"], "s") if "Tm" in bound else
                  f"Tm {w.tm_s:.4f} s {_ci(w.tm_ci95_s, 4)}")
            # the dead time of this model, labelled apart from the G(s) table's delay
            dt = ("dead time (dead-zone model) " + (
                _at("", bound["delay"], "s").lstrip() if "delay" in bound else
                f"{1000 * w.delay_s:.1f} ms {_ci(tuple(1000 * v for v in w.delay_ci95_s), 1)}"))
            lines.append(f"- {w.wheel}: {tm}, {dt}, fit {w.fit_pct:.1f} %, "
                         f"{len(w.segments)} segments, {w.n_reversals} reversals")
        for fl in self.notes:
            lines.append(f"- NOTE {fl.wheel} {fl.subject}: {fl.message}")
        for fl in self.flags:
            lines.append(f"- FLAG {fl.wheel} {fl.subject}: {fl.message}")
        if not self.flags:
            lines.append("- every estimate is supported by the data (no flag)")
        return "\n".join(lines)



def _at(name: str, bound: float, unit: str) -> str:
    """An estimate at a fitter bound: the bound, never a value with an interval."""
    b = f"{1000 * bound:g} ms" if unit == "s" and bound < 0.5 else f"{bound:g} {unit}"
    return f"{name} at the fitter's bound {b} (not estimated)"



def _ci(ci: tuple[float, ...], digits: int) -> str:
    lo, hi = ci[0], ci[1]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "(no interval)"
    return f"({lo:.{digits}f}, {hi:.{digits}f})"
