"""Errors raised by ev3drive for bad input.

Every error names the argument and the value that was refused, so a CLI user can fix the call
without reading a traceback.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["Ev3DriveError", "ParameterError", "check_positive", "check_finite", "check_range"]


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
