"""Polynomials in ``z^-1`` as numpy arrays (ascending powers): the sampled loop's algebra.

Every transfer function of :mod:`ev3drive.model.sampled_loop` is a pair of these arrays; the helpers
here multiply, add and delay them, evaluate them on the unit circle, and cancel the common
factors ``(1 - z^-1)`` of the open-loop series.
"""

from __future__ import annotations

import numpy as np

__all__ = ["add", "cancel_unit_roots", "feedback_char", "freeze", "mul", "pad", "polyval_zi",
           "shift"]


def pad(p: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[: p.size] = p
    return out


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # a one-term factor (a gain, D = 1) is a scale: the one product per coefficient that
    # np.convolve forms, without its call (the design multiplies thousands of these)
    if a.size == 1:
        return a[0] * b
    if b.size == 1:
        return b[0] * a
    return np.convolve(a, b)


def add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.size, b.size)
    return pad(a, n) + pad(b, n)


def shift(p: np.ndarray, d: int) -> np.ndarray:
    return np.concatenate([np.zeros(d), p]) if d else p


def feedback_char(n: np.ndarray, d: np.ndarray, b: np.ndarray, a: np.ndarray, delay: int
                   ) -> np.ndarray:
    """``D A + z^-d N B``: the feedback loop's characteristic polynomial (powers of z^-1)."""
    return add(mul(d, a), shift(mul(n, b), delay))


def cancel_unit_roots(num: np.ndarray, den: np.ndarray, tol: float = 1e-9
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Remove common factors ``(1 - z^-1)`` (roots at ``z = 1``) from a z^-1 fraction."""
    one = np.array([1.0, -1.0])
    while den.size > 1 and num.size > 1:
        if abs(den.sum()) > tol * np.abs(den).sum() or abs(num.sum()) > tol * max(
                np.abs(num).sum(), 1e-300):
            break
        num = np.polydiv(num, one)[0]
        den = np.polydiv(den, one)[0]
    return num, den


def freeze(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def polyval_zi(p: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """Evaluate ``sum p_i z^-i`` at ``zi = z^-1`` (Horner in z^-1)."""
    out = np.zeros_like(zi, dtype=complex)
    for c in p[::-1]:
        out = out * zi + c
    return out
