"""The handout's proportional loop ``C_CL = Kc`` as functions of ``(Kc, Km, Tm)``.

Each is a :class:`~ev3drive.model.sampled_loop.SampledLoop` question asked with raw numbers, for the
design and the studio, which ask them over grids of gains and robots. One is a documented fast
path: :func:`peak_command_pct` builds the loop's command polynomials and filters the reference
with the very functions :class:`~ev3drive.model.sampled_loop.SampledLoop` uses
(:func:`~ev3drive.model.sampled_loop.plant_polynomials`,
:func:`~ev3drive.model.sampled_loop.command_polynomials`,
:func:`~ev3drive.model.sampled_loop.command_peak`),
without building the loop object: the design calls it thousands of times, and the object's
construction would double its cost (``benchmarks/bench_loop.py``).
"""

from __future__ import annotations

import numpy as np

from ev3drive.errors import check_positive
from ev3drive.model.params import FeedbackSpecs
from ev3drive.model.polynomials import freeze
from ev3drive.model.reference import reference_samples
from ev3drive.model.sampled_loop import (
    CommandResponse,
    SampledLoop,
    command_peak,
    command_polynomials,
    plant_polynomials,
)

__all__ = ["closed_loop_poles", "command_response", "max_pole_radius", "peak_command_pct",
           "ramp_error_deg", "stability_limit_kc", "trusted_peak_command_pct"]

_ONE = freeze([1.0])


def closed_loop_poles(kc: float, km: float, tm_s: float, ts_s: float,
                      delay_samples: int = 0) -> np.ndarray:
    """Return the poles (z-plane) of the sampled-data proportional loop."""
    return SampledLoop.proportional(kc, km, tm_s, ts_s, delay_samples).poles


def max_pole_radius(kc: float, km: float, tm_s: float, ts_s: float,
                    delay_samples: int = 0) -> float:
    """Return the largest ``|z|`` of the sampled-data closed-loop poles (stable iff < 1)."""
    return SampledLoop.proportional(kc, km, tm_s, ts_s, delay_samples).max_pole_radius


def stability_limit_kc(km: float, tm_s: float, ts_s: float, delay_samples: int = 0) -> float:
    """Return the ``Kc`` at which the sampled-data P loop reaches the unit circle (spec 1).

    Equal to the gain margin of ``z^-d Gd(z)``; the loop is stable for ``0 < Kc <`` this.
    """
    return SampledLoop.proportional(1.0, km, tm_s, ts_s, delay_samples).gain_limit


def command_response(kc: float, km: float, tm_s: float, specs: FeedbackSpecs
                     ) -> CommandResponse:
    """The sampled-data P loop on the triangle reference of ``specs`` from rest."""
    loop = SampledLoop.proportional(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    return loop.triangle_response(specs.speed_deg_s, specs.sq_wave_freq_hz, specs.periods)


def peak_command_pct(kc: float, km: float, tm_s: float, specs: FeedbackSpecs) -> float:
    """Return ``max |u|`` (%) of the sampled-data P loop on the triangle reference (spec 3).

    ``SampledLoop.proportional(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    .peak_command_pct(reference_samples(specs))``, computed by the same functions without
    building the loop object (see the module docstring).

    Raises
    ------
    ParameterError
        If ``kc``, ``km`` or ``tm_s`` is not finite and positive (``specs`` is checked when
        it is built).
    """
    return trusted_peak_command_pct(check_positive("kc", kc), check_positive("km", km),
                                    check_positive("tm_s", tm_s), specs)


def trusted_peak_command_pct(kc: float, km: float, tm_s: float, specs: FeedbackSpecs
                             ) -> float:
    """:func:`peak_command_pct` for values validated where they entered.

    The design's searches call it thousands of times with a corner of a checked
    :class:`~ev3drive.model.params.ModelRanges` box and a gain of their own search, so the
    values are not checked again here.
    """
    b, a = plant_polynomials(km, tm_s, float(specs.ts_s))
    n = np.array([kc], dtype=float)
    return command_peak(*command_polynomials(n, n, _ONE, b, a, specs.delay_samples),
                        reference_samples(specs))


def ramp_error_deg(kc: float, km: float, speed_deg_s: float) -> float:
    """Return the steady ramp error ``speed / (Kc Km)``, deg, of a stable P loop.

    Spec 2's closed form: it holds for the continuous and the sampled-data loop alike (ZOH keeps
    the velocity constant ``Kc Km`` and a delay ``z^-d`` is 1 at ``z = 1``), so it needs neither
    ``Ts`` nor ``Tm``; whether the loop is stable is not its question.
    :meth:`ev3drive.model.sampled_loop.SampledLoop.ramp_error_deg` answers for any
    controller from the final-value theorem (``inf`` for an unstable loop).
    """
    check_positive("kc", kc)
    check_positive("km", km)
    check_positive("speed_deg_s", speed_deg_s)
    return speed_deg_s / (kc * km)
