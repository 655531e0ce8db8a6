"""Discrete-time controllers evaluated by the simulator once every sample period Ts.

Every controller is a discrete transfer function ``C(z) = (b0 + b1 z^-1 + ...) / (a0 + a1 z^-1 +
...)`` acting on one input: the test voltage (direct command), the angle reference (the lab's
light-blue open-loop block) or the angle error (feedback). Proportional feedback is ``Kc / 1`` on
the error; the direct test voltage is ``1 / 1`` on the test signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ev3drive.errors import ParameterError, check_finite, check_positive

__all__ = [
    "ControllerInput",
    "DiscreteController",
    "MAX_COEFFS",
    "direct_voltage",
    "proportional",
    "discrete_tf",
    "open_loop_inverse",
    "round_half_away",
    "tustin_open_loop_coeffs",
]

ControllerInput = Literal["test", "reference", "error"]
INPUT_CODES: dict[str, int] = {"test": 0, "reference": 1, "error": 2}
#: Longest numerator or denominator the compiled simulator holds (order 7).
MAX_COEFFS = 8


def round_half_away(x):  # noqa: ANN001, ANN201  (compiled by numba and run on the brick)
    """Round ``x`` to the nearest integer, halves away from zero: the firmware's int8 command.

    Exact for every double: ``floor(|x| + 0.5)`` is not (``0.49999999999999994 + 0.5`` rounds
    to 1.0), while ``|x| % 1.0`` and ``|x| - (|x| % 1.0)`` are exact. The simulator compiles this
    function (numba, no fast-math: the same IEEE operations) and the generated Python programs
    carry its source (:mod:`ev3drive.export.python_targets`); the C target writes the same
    operations with ``fmod``. No annotations: the brick's MicroPython runs this text.
    """
    a = abs(x)
    f = a % 1.0
    r = a - f
    if f >= 0.5:
        r += 1.0
    return math.copysign(r, x)


@dataclass(frozen=True)
class DiscreteController:
    """A discrete transfer function in powers of ``z^-1`` on one input signal.

    Parameters
    ----------
    num, den : tuple of float
        Coefficients of ``z^0, z^-1, ...`` (MATLAB ``tfdata(..., 'v')`` order); ``den[0] != 0``.
    input : {"test", "reference", "error"}
        What the controller reads: the test voltage (%), the angle reference (deg) or the angle
        error ``reference - measured`` (deg).
    ff_num : tuple of float
        Feedforward numerator on the reference (powers of ``z^-1``, same ``den``); only with
        ``input="error"``. Empty (the default): no feedforward.
    aw_beta : float
        Back-calculation weight in ``[0, 1]`` (see the module docstring); 0: none.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    input: ControllerInput
    ff_num: tuple[float, ...] = ()
    aw_beta: float = 0.0

    def __post_init__(self) -> None:
        num = tuple(check_finite("num", v) for v in self.num)
        den = tuple(check_finite("den", v) for v in self.den)
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)
        if self.input not in INPUT_CODES:
            raise ParameterError("input", self.input, f"must be one of {list(INPUT_CODES)}")
        for name, c in (("num", num), ("den", den)):
            if not 1 <= len(c) <= MAX_COEFFS:
                raise ParameterError(name, c, f"needs 1 to {MAX_COEFFS} coefficients")
        if den[0] == 0:
            raise ParameterError("den", den, "den[0] (the z^0 coefficient) must be non-zero")
        ff = tuple(check_finite("ff_num", v) for v in self.ff_num)
        object.__setattr__(self, "ff_num", ff)
        if ff and self.input != "error":
            raise ParameterError("ff_num", ff, "a feedforward numerator needs input='error' "
                                 "(it adds the reference path to a feedback law)")
        if len(ff) > MAX_COEFFS:
            raise ParameterError("ff_num", ff, f"needs at most {MAX_COEFFS} coefficients")
        beta = check_finite("aw_beta", self.aw_beta)
        if not 0.0 <= beta <= 1.0:
            raise ParameterError("aw_beta", beta, "must be in [0, 1] (0: no anti-windup)")
        object.__setattr__(self, "aw_beta", float(beta))
        if len(den) > 1:
            # An unstable controller makes the command grow without bound whatever the robot does.
            poles = np.roots(den)
            if np.any(np.abs(poles) > 1 + 1e-9):
                raise ParameterError(
                    "den", den, f"controller is unstable: pole(s) {poles[np.abs(poles) > 1 + 1e-9]}"
                    " outside the unit circle"
                )

    @property
    def input_code(self) -> int:
        """Integer code of the input, as the compiled simulator reads it."""
        return INPUT_CODES[self.input]

    def dc_gain(self) -> float:
        """Return C(1), the steady-state gain (inf for an integrating controller)."""
        d = sum(self.den)
        return float("inf") if d == 0 else sum(self.num) / d


def direct_voltage() -> DiscreteController:
    """The identification scenario: the motor command is the test voltage itself."""
    return DiscreteController((1.0,), (1.0,), "test")


def proportional(kc: float) -> DiscreteController:
    """Proportional feedback ``u = Kc (theta_ref - theta)``, ``kc`` in %/deg (> 0)."""
    return DiscreteController((check_positive("kc", kc),), (1.0,), "error")


def discrete_tf(num: tuple[float, ...] | list[float], den: tuple[float, ...] | list[float],
                on: ControllerInput = "reference") -> DiscreteController:
    """A general discrete transfer function (the lab's light-blue block) on ``on``."""
    return DiscreteController(tuple(num), tuple(den), on)


def tustin_open_loop_coeffs(km0: float | np.ndarray, tm0_s: float | np.ndarray,
                            to_s: float | np.ndarray, ts_s: float | np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Tustin discretisation of ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)``, in closed form.

    Substituting ``s = c (1 - q) / (1 + q)`` with ``c = 2 / Ts`` and ``q = z^-1`` and multiplying
    through by ``(1 + q)^2`` gives numerator ``[Tm0 c^2 + c, -2 Tm0 c^2, Tm0 c^2 - c]`` and
    denominator ``Km0 [To^2 c^2 + 2 To c + 1, 2 - 2 To^2 c^2, To^2 c^2 - 2 To c + 1]``, normalised
    here to ``den[0] = 1`` as MATLAB's ``tfdata`` does. Vectorised over array arguments (last
    axis holds the three coefficients), so a batch can vary Km0, Tm0 or To.

    Returns
    -------
    num, den : ndarray
        Shape ``(..., 3)`` each.
    """
    km0, tm0, to, ts = (np.asarray(x, dtype=float) for x in (km0, tm0_s, to_s, ts_s))
    c = 2.0 / ts
    num = np.stack([tm0 * c**2 + c, -2.0 * tm0 * c**2, tm0 * c**2 - c], axis=-1)
    den = km0[..., None] * np.stack(
        [to**2 * c**2 + 2 * to * c + 1, 2 - 2 * to**2 * c**2, to**2 * c**2 - 2 * to * c + 1],
        axis=-1,
    )
    return num / den[..., :1], den / den[..., :1]


def open_loop_inverse(km0: float, tm0_s: float, to_s: float, ts_s: float) -> DiscreteController:
    """The lab's open-loop controller: Tustin-discretised approximate inverse of G(s).

    Equal to ``c2d(tf([Tm0 1 0], Km0*[To^2 2*To 1]), Ts, 'tustin')`` of ``Robot_model_param.m``.

    Raises
    ------
    ParameterError
        If any argument is not finite and positive, or ``ts_s >= to_s`` (the roll-off would sit
        beyond what the sampling can represent).
    """
    for name, v in (("km0", km0), ("tm0_s", tm0_s), ("to_s", to_s), ("ts_s", ts_s)):
        check_positive(name, v)
    if ts_s >= to_s:
        raise ParameterError("ts_s", ts_s, f"must be smaller than to_s = {to_s}")
    num, den = tustin_open_loop_coeffs(km0, tm0_s, to_s, ts_s)
    return DiscreteController(tuple(num.tolist()), tuple(den.tolist()), "reference")
