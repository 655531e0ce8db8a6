"""The linear sampled-data loop of handout section 3: the public import path of its parts.

Each part has a module of its own; the names users import are re-exported here:

* :class:`SampledLoop`, :class:`CommandResponse` (a response to the triangle reference) and the
  loop's shared building blocks: :mod:`ev3drive.model.sampled_loop`;
* :class:`Margins`: :mod:`ev3drive.model.margins`;
* :func:`triangle_reference`, :func:`reference_samples`: :mod:`ev3drive.model.reference`;
* :func:`unit_circle_gains` (the stability limit's exact crossings):
  :mod:`ev3drive.model.unit_circle`;
* :class:`FeedbackAnalysis`, :func:`analyze_feedback`: :mod:`ev3drive.model.feedback`;
* the proportional loop's numbers as functions of ``(Kc, Km, Tm)`` (:func:`stability_limit_kc`,
  :func:`peak_command_pct`, ...): :mod:`ev3drive.model.proportional_loop`;
* the polynomial algebra in ``z^-1``: :mod:`ev3drive.model.polynomials`.
"""

from __future__ import annotations

from ev3drive.model.feedback import FeedbackAnalysis, analyze_feedback
from ev3drive.model.margins import Margins
from ev3drive.model.proportional_loop import (
    closed_loop_poles,
    command_response,
    max_pole_radius,
    peak_command_pct,
    ramp_error_deg,
    stability_limit_kc,
)
from ev3drive.model.reference import reference_samples, triangle_reference
from ev3drive.model.sampled_loop import STABILITY_TOL, CommandResponse, SampledLoop
from ev3drive.model.unit_circle import unit_circle_gains

__all__ = [
    "STABILITY_TOL",
    "Margins",
    "SampledLoop",
    "FeedbackAnalysis",
    "CommandResponse",
    "analyze_feedback",
    "triangle_reference",
    "reference_samples",
    "command_response",
    "peak_command_pct",
    "ramp_error_deg",
    "closed_loop_poles",
    "max_pole_radius",
    "stability_limit_kc",
    "unit_circle_gains",
]
