"""Test and reference signals: square-wave voltage, triangle-wave angle, ramp, step.

A :class:`Signal` is data; :func:`signal_value` evaluates it at a time. The simulator's
compiled loop evaluates signals itself with it (``sim/engine.py`` compiles it) instead of
reading pre-computed arrays (a batch of 10,000 runs would otherwise need gigabytes of signal
samples). This module does not import numba, so a configuration or a result loads without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ev3drive.errors import ParameterError, check_finite, check_positive

__all__ = [
    "Signal",
    "SignalKind",
    "SIGNAL_CODES",
    "signal_value",
    "square_wave",
    "triangle_wave",
    "ramp",
    "step",
    "zero",
]

SignalKind = Literal["zero", "step", "ramp", "square", "triangle"]
SIGNAL_CODES: dict[str, int] = {"zero": 0, "step": 1, "ramp": 2, "square": 3, "triangle": 4}

# A sample that falls on a switching instant of the square wave (t = 3 s for 1/6 Hz) must land
# on the same side in every run whatever the floating-point rounding of k * Ts; shifting the
# phase by 1e-9 periods puts it after the switch.
_PHASE_EPS = 1e-9


@dataclass(frozen=True)
class Signal:
    """A scalar signal of time.

    Parameters
    ----------
    kind : {"zero", "step", "ramp", "square", "triangle"}
        ``step``: ``amplitude`` after ``start_s``. ``ramp``: slope ``amplitude`` per second after
        ``start_s``. ``square``: ``+amplitude`` for the first half period, ``-amplitude`` for the
        second. ``triangle``: the integral of a square wave of speed ``amplitude`` (per second):
        it rises for half a period to ``amplitude / (2 freq_hz)`` and falls back to 0.
    amplitude : float
        Units of the signal (percent for a test voltage, deg or deg/s for a reference).
    freq_hz : float
        Repetition frequency of ``square`` and ``triangle``; ignored otherwise.
    start_s : float
        The signal is 0 before this time.
    hold_s : float
        From this time on the signal keeps the value it had at ``hold_s`` (``inf``: never
        held). ``triangle_wave(210, 1/6, hold_s=12.0)`` is two periods of the triangle, then
        the hold. Must be >= ``start_s``.
    """

    kind: SignalKind = "zero"
    amplitude: float = 0.0
    freq_hz: float = 1.0
    start_s: float = 0.0
    hold_s: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in SIGNAL_CODES:
            raise ParameterError("signal.kind", self.kind, f"must be one of {list(SIGNAL_CODES)}")
        check_finite("signal.amplitude", self.amplitude)
        check_positive("signal.freq_hz", self.freq_hz)
        check_positive("signal.start_s", self.start_s, allow_zero=True)
        try:
            hold = float(self.hold_s)
        except (TypeError, ValueError):
            raise ParameterError("signal.hold_s", self.hold_s, "must be a number") from None
        if math.isnan(hold) or hold < self.start_s:
            raise ParameterError("signal.hold_s", self.hold_s,
                                 f"must be >= signal.start_s = {self.start_s!r} (inf: no hold)")

    @property
    def code(self) -> int:
        """Integer code of the kind, as the compiled simulator reads it."""
        return SIGNAL_CODES[self.kind]

    def __call__(self, t_s: np.ndarray | float) -> np.ndarray:
        """Evaluate the signal at times ``t_s`` (s)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        out = np.empty_like(t)
        for i in range(t.size):
            out.flat[i] = signal_value(self.code, self.amplitude, self.freq_hz, self.start_s,
                                       t.flat[i], self.hold_s)
        return out if np.ndim(t_s) else out[0]


def signal_value(code: int, amp: float, freq: float, start: float, t: float,
                 hold: float = math.inf) -> float:
    """Value of a signal given by its code and parameters at time ``t``.

    Plain Python here; the simulator's loop calls the compiled copy of ``sim/engine.py``
    (the same function, compiled by numba without fast-math: the same IEEE operations).

    From ``hold`` on the value is the one at ``hold``. ``hold`` comes last, after ``t``, so
    callers that predate it (five arguments) keep working.
    """
    if t > hold:
        t = hold
    if code == 0 or t < start:
        return 0.0
    tau = t - start
    if code == 1:
        return amp
    if code == 2:
        return amp * tau
    if code == 3:
        phase = (tau * freq + _PHASE_EPS) % 1.0
        return amp if phase < 0.5 else -amp
    # triangle: integral of the square wave of speed amp; continuous, so no phase shift needed
    phase = (tau * freq) % 1.0
    if phase < 0.5:
        return amp * phase / freq
    return amp * (1.0 - phase) / freq


def square_wave(amplitude: float, freq_hz: float, start_s: float = 0.0, *,
                hold_s: float = math.inf) -> Signal:
    """The handout's motor test voltage: ``+/-amplitude`` (%) at ``freq_hz``, held from
    ``hold_s``."""
    return Signal("square", amplitude, freq_hz, start_s, hold_s)


def triangle_wave(speed: float, freq_hz: float, start_s: float = 0.0, *,
                  hold_s: float = math.inf) -> Signal:
    """The handout's angle reference: integral of a square wave of ``speed`` (deg/s), held
    from ``hold_s``."""
    return Signal("triangle", speed, freq_hz, start_s, hold_s)


def ramp(slope: float, start_s: float = 0.0, *, hold_s: float = math.inf) -> Signal:
    """A ramp of ``slope`` per second from ``start_s``, held from ``hold_s``."""
    return Signal("ramp", slope, 1.0, start_s, hold_s)


def step(amplitude: float, start_s: float = 0.0, *, hold_s: float = math.inf) -> Signal:
    """A step of ``amplitude`` at ``start_s`` (``hold_s`` is accepted for symmetry)."""
    return Signal("step", amplitude, 1.0, start_s, hold_s)


def zero() -> Signal:
    """The zero signal."""
    return Signal()
