"""Step characteristics of a response trace: overshoot, rise and settling time, final error.

:func:`step_characteristics` measures a trace with :func:`control.step_info` (2 % settling,
10-90 % rise), after the step's start, and says when the trace diverged instead;
:func:`step_reference` samples the step a linear loop responds to.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["StepCharacteristics", "step_characteristics", "step_reference"]

#: A trace beyond this multiple of the step's final value has diverged.
DIVERGED_MULTIPLE = 1e3


@dataclass(frozen=True)
class StepCharacteristics:
    """What one step response did.

    Attributes
    ----------
    diverged : bool
        The trace holds a non-finite sample or exceeds :data:`DIVERGED_MULTIPLE` times the
        final value (or has fewer than 3 samples after the step): the other fields are None.
    overshoot_pct, rise_s, settling_s : float or None
        :func:`control.step_info`'s ``Overshoot`` (% of the final value), ``RiseTime`` (10 to
        90 %) and ``SettlingTime`` (2 %); None when the trace never reaches 90 % of the step.
    peak : float or None
        The largest sample after the step (the trace's unit).
    final_error : float or None
        The final value less the last sample.
    """

    diverged: bool
    overshoot_pct: float | None = None
    rise_s: float | None = None
    settling_s: float | None = None
    peak: float | None = None
    final_error: float | None = None


def step_characteristics(t: Sequence[float | None] | np.ndarray,
                         y: Sequence[float | None] | np.ndarray, final: float,
                         start_s: float = 0.0) -> StepCharacteristics:
    """Measure the step response ``y(t)`` to a step of height ``final`` at ``start_s``.

    Parameters
    ----------
    t, y : array_like
        Time (s) and response; ``None`` entries (a trace's gaps) count as ``nan``.
    final : float
        The step's height: the value the response should settle at.
    start_s : float
        When the step comes; earlier samples are left out and the time axis starts there.

    Returns
    -------
    StepCharacteristics
    """
    import control

    tt = np.array([np.nan if v is None else v for v in t], dtype=float)
    yy = np.array([np.nan if v is None else v for v in y], dtype=float)
    keep = tt >= start_s
    tt, yy = tt[keep] - start_s, yy[keep]
    if tt.size < 3 or not np.all(np.isfinite(yy)) or \
            np.max(np.abs(yy)) > DIVERGED_MULTIPLE * final:
        return StepCharacteristics(diverged=True)
    final_error = final - float(yy[-1])
    try:
        info = control.step_info(yy, T=tt, yfinal=final)
    except IndexError:  # python-control: the trace never reaches 90 % of the step
        return StepCharacteristics(False, peak=float(np.max(yy)), final_error=final_error)
    return StepCharacteristics(False, float(info["Overshoot"]), float(info["RiseTime"]),
                               float(info["SettlingTime"]), float(info["Peak"]), final_error)


def step_reference(height: float, start_s: float, ts_s: float, duration_s: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Samples ``(t_s, r)`` of a step of ``height`` at ``start_s``, at ``k Ts`` up to the
    whole number of samples nearest ``duration_s`` (:func:`ev3drive.model.signals.step`).

    Returns
    -------
    t_s, r : ndarray
    """
    from ev3drive.model.signals import step

    t = np.arange(round(duration_s / ts_s) + 1) * ts_s
    return t, step(height, start_s)(t)
