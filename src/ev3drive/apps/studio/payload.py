"""The page's JSON numbers: the library's floats and arrays as the studio sends them.

Every number the studio answers passes through :func:`num` (a float rounded to significant
digits, ``None`` for inf/nan) or :func:`arr` (a trace decimated to at most :data:`MAX_POINTS`
samples, rounded, diverged samples as gaps). This is the studio's one module that imports numpy:
it shapes arrays the library computed, and computes nothing.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_POINTS", "SHOWN_MAX", "num", "arr", "stride", "points"]

MAX_POINTS = 1200  # per trace sent to the page (a plot is narrower than that in pixels)
SHOWN_MAX = 1e9  # beyond this a trace has diverged; the page gets a gap, not 1e300


def num(v: float | None, digits: int = 6) -> float | None:
    """A JSON-safe number: ``None`` for inf/nan, rounded to ``digits`` significant digits."""
    if v is None or not math.isfinite(v):
        return None
    return float(f"{v:.{digits}g}")


def arr(a: np.ndarray, step: int = 1, decimals: int = 4) -> list[float | None]:
    """A trace for the page: every ``step``-th sample, rounded, diverged values as ``None``."""
    x = np.asarray(a, dtype=float)[::step]
    bad = ~(np.abs(x) <= SHOWN_MAX)  # also catches nan and inf
    if not bad.any():
        return np.round(x, decimals).tolist()
    out = np.round(np.where(bad, 0.0, x), decimals).tolist()
    return [None if b else v for v, b in zip(out, bad.tolist(), strict=True)]


def stride(n: int) -> int:
    """The decimation that keeps a trace of ``n`` samples within :data:`MAX_POINTS`."""
    return max(1, math.ceil(n / MAX_POINTS))


def points(z: np.ndarray) -> list[list[float | None]]:
    """Complex values as ``[re, im]`` pairs of :func:`num`."""
    return [[num(v.real), num(v.imag)] for v in z]
