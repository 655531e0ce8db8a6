"""Errors raised by ev3drive for bad input.

Every error names the argument and the value that was refused, so a CLI user can fix the call
without reading a traceback.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["Ev3DriveError", "ParameterError", "DivergenceError", "check_positive", "check_finite",
           "check_range"]


class Ev3DriveError(ValueError):
    """Base class of every error ev3drive raises for bad input."""


class ParameterError(Ev3DriveError):
    """A parameter (argument, option or file entry) has a value that cannot be used.

    Parameters
    ----------
    name : str
        The argument's name as the user wrote it (``tm_s``, ``--kc``, ``Robot_model_param.m:12``).
    value : Any
        The refused value.
    reason : str
        Why it is refused, e.g. ``"must be > 0"``.
    """

    def __init__(self, name: str, value: Any, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"{name} = {value!r}: {reason}")


class DivergenceError(Ev3DriveError):
    """A simulation left the physically plausible range (or became non-finite).

    Parameters
    ----------
    time_s : float
        Time of the first implausible state (s).
    wheel : str
        ``"left"``, ``"right"`` or ``"body"``.
    state : str
        Which state, e.g. ``"motor speed"``.
    value : float
        Its value (NaN when it was not finite).
    detail : str
        What the plausible range was.
    cause : str
        The likely cause (the largest push, or the parameter nearest its stability limit).
    unit : str
        Unit of ``value``.
    """

    def __init__(self, time_s: float, wheel: str, state: str, value: float, detail: str,
                 cause: str, unit: str = "") -> None:
        self.time_s = time_s
        self.wheel = wheel
        self.state = state
        self.value = value
        self.detail = detail
        self.cause = cause
        self.unit = unit
        what = f"the {wheel} {state}" if wheel != "body" else f"the robot's {state}"
        got = (f"became {value!r}" if not math.isfinite(value)
               else f"reached {value:.4g}{' ' + unit if unit else ''}")
        super().__init__(f"the simulation diverged at t = {time_s:.6g} s: {what} {got}"
                         f"{', ' + detail if detail else ''}; likely cause: {cause}")


def check_finite(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :class:`ParameterError` if it is not finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None
    if not math.isfinite(v):
        raise ParameterError(name, value, "must be finite")
    return v


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``float(value)`` or raise unless it is finite and > 0 (>= 0 with ``allow_zero``)."""
    v = check_finite(name, value)
    if v < 0 or (v == 0 and not allow_zero):
        raise ParameterError(name, value, "must be >= 0" if allow_zero else "must be > 0")
    return v


def check_range(name: str, value: float, lo: float, hi: float) -> float:
    """Return ``float(value)`` or raise unless ``lo <= value <= hi``."""
    v = check_finite(name, value)
    if not lo <= v <= hi:
        raise ParameterError(name, value, f"must be in [{lo}, {hi}]")
    return v
