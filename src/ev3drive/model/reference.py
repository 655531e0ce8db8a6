"""The handout's triangle reference, sampled: what the feedback specs drive the loop with.

``theta_ref`` is the integral of a square wave of speed ``+speed`` then ``-speed``: a triangle
from 0 up to ``speed / (2 f)`` and back each period, exact at the samples ``k Ts``.
"""

from __future__ import annotations

import functools

import numpy as np

from ev3drive.errors import check_positive
from ev3drive.model.params import FeedbackSpecs
from ev3drive.model.polynomials import freeze

__all__ = ["reference_samples", "triangle_reference"]


def triangle_reference(
    ts_s: float, speed_deg_s: float, freq_hz: float, periods: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Return samples ``(t_s, theta_ref_deg)`` of the handout's triangle reference.

    ``theta_ref`` is the integral of a square wave of speed ``+speed`` for the first half period
    and ``-speed`` for the second, starting at 0 at ``t = 0``: it rises to
    ``speed / (2 f)`` and falls back to 0 each period (exact at the samples ``k Ts``).

    Raises
    ------
    ParameterError
        If ``ts_s``, ``speed_deg_s`` or ``freq_hz`` is not finite and positive.
    """
    check_positive("ts_s", ts_s)
    check_positive("speed_deg_s", speed_deg_s)
    check_positive("freq_hz", freq_hz)
    return _triangle(ts_s, speed_deg_s, freq_hz, periods)


def _triangle(ts_s: float, speed_deg_s: float, freq_hz: float, periods: int
              ) -> tuple[np.ndarray, np.ndarray]:
    period = 1.0 / freq_hz
    n = int(round(periods * period / ts_s)) + 1
    t = np.arange(n) * ts_s
    phase = np.mod(t, period)
    return t, speed_deg_s * (period / 2.0 - np.abs(phase - period / 2.0))


@functools.lru_cache(maxsize=64)
def reference_samples(specs: FeedbackSpecs) -> np.ndarray:
    """The triangle reference of ``specs`` (cached, read-only; ``specs`` checked when built)."""
    return freeze(_triangle(specs.ts_s, specs.speed_deg_s, specs.sq_wave_freq_hz,
                            specs.periods)[1])
