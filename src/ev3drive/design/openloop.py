"""The open-loop controller of handout 3.1: an approximate inverse of G, Tustin-discretised.

``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)`` and its Tustin discretisation at ``Ts``, with the
coefficients MATLAB's ``c2d(COL, Ts, 'tustin')`` and ``tfdata(..., 'v')`` give (powers of
``z^-1``, ``den[0] = 1``). The coefficients come from the closed form of the substitution
``s = (2/Ts)(z - 1)/(z + 1)`` that the simulator's controller uses too
(:func:`ev3drive.model.controllers.tustin_open_loop_coeffs`; equal to python-control's ``c2d`` to
rounding, tested), so a design that only needs the numbers does not import python-control; the
transfer-function objects are built when first asked for.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from ev3drive._deprecated import aliases
from ev3drive.display import Item, Summary, ms
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.controllers import tustin_open_loop_coeffs

__all__ = ["OpenLoopDesign", "design_open_loop", "ol_controller"]

__getattr__ = aliases(__name__, {
    "tustin_coefficients": "model.controllers:tustin_open_loop_coeffs",
})


def _check_to_ts(to_s: float, ts_s: float) -> None:
    check_positive("to_s", to_s)
    check_positive("ts_s", ts_s)
    if ts_s >= to_s:
        # Sampling must be faster than the time constant the controller imposes, else the
        # Tustin map warps the roll-off beyond recognition (and To loses its meaning).
        raise ParameterError("ts_s", ts_s, f"must be < to_s = {to_s} s (sample faster than To)")


def ol_controller(km0: float, tm0_s: float, to_s: float) -> Any:
    """Return ``C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2)``, the lab's ``COL``.

    Parameters
    ----------
    km0 : float
        Nominal plant gain, deg/(s %).
    tm0_s : float
        Nominal plant time constant, s.
    to_s : float
        Roll-off time constant of the controlled system, s.
    """
    check_positive("km0", km0)
    check_positive("tm0_s", tm0_s)
    check_positive("to_s", to_s)
    return _col(km0, tm0_s, to_s)


def _col(km0: float, tm0_s: float, to_s: float) -> Any:
    # values checked by the caller (ol_controller, or design_open_loop for OpenLoopDesign)
    import control

    # Same polynomial layout as the lab script: tf([Tm0 1 0], Km0*[To*To 2*To 1]).
    return control.tf([tm0_s, 1.0, 0.0], [km0 * to_s**2, km0 * 2.0 * to_s, km0])


def _coeffs(c: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in c) + "]"


@dataclass(frozen=True, repr=False)
class OpenLoopDesign(Summary):
    """The open-loop controller, continuous and Tustin-discretised.

    Attributes
    ----------
    km0, tm0_s, to_s, ts_s : float
        Nominal gain deg/(s %), nominal time constant s, roll-off time constant s, sampling s.
    num_z, den_z : tuple of float
        ``COLnum``, ``COLden``: coefficients in powers of ``z^-1``, ``den_z[0] = 1`` (MATLAB's
        ``tfdata(COLdisc, 'v')``), ready for a discrete-transfer-function block.
    controller : control.TransferFunction
        ``C_OL(s)`` (a property: python-control is imported when it is first read).
    discrete : control.TransferFunction
        ``C_OL(z)`` with the coefficients ``num_z``, ``den_z`` at ``ts_s`` (likewise).
    """

    km0: float
    tm0_s: float
    to_s: float
    ts_s: float
    num_z: tuple[float, ...]
    den_z: tuple[float, ...]

    @functools.cached_property
    def controller(self) -> Any:
        """``C_OL(s)`` as a python-control transfer function."""
        return _col(self.km0, self.tm0_s, self.to_s)

    @functools.cached_property
    def discrete(self) -> Any:
        """``C_OL(z)`` as a python-control transfer function with sampling time ``ts_s``."""
        import control

        return control.tf(list(self.num_z), list(self.den_z), self.ts_s)

    def _summary_items(self) -> list[Item]:
        return [Item("from", f"Km0 {self.km0:g}, Tm0 {self.tm0_s:g} s, To {self.to_s:g} s"),
                Item("Tustin at Ts", ms(self.ts_s)),
                Item("COLnum", _coeffs(self.num_z)), Item("COLden", _coeffs(self.den_z))]

    def _detail_items(self) -> list[Item]:
        return [Item("C_OL(s)", "s (Tm0 s + 1) / (Km0 (To s + 1)^2)"),
                Item("coefficients", "powers of z^-1 (MATLAB tfdata order), full precision "
                                     "in num_z / den_z")]

    def to_dict(self) -> dict[str, object]:
        """Return the numbers as a JSON-ready dict."""
        return {
            "km0": self.km0, "tm0_s": self.tm0_s, "to_s": self.to_s, "ts_s": self.ts_s,
            "num_z": list(self.num_z), "den_z": list(self.den_z),
        }


def design_open_loop(km0: float, tm0_s: float, to_s: float, ts_s: float) -> OpenLoopDesign:
    """Build ``C_OL`` and its Tustin discretisation (``c2d(COL, Ts, 'tustin')``).

    Parameters
    ----------
    km0 : float
        Nominal plant gain, deg/(s %).
    tm0_s : float
        Nominal plant time constant, s.
    to_s : float
        Roll-off time constant, s; must be > 0.
    ts_s : float
        Sampling period, s; must be > 0 and < ``to_s``.

    Returns
    -------
    OpenLoopDesign

    Raises
    ------
    ParameterError
        For a non-positive argument or ``ts_s >= to_s``.
    """
    # the user's raw numbers: checked here, in the order the messages have always named them
    _check_to_ts(to_s, ts_s)
    check_positive("km0", km0)
    check_positive("tm0_s", tm0_s)
    num, den = tustin_open_loop_coeffs(km0, tm0_s, to_s, ts_s)
    return OpenLoopDesign(float(km0), float(tm0_s), float(to_s), float(ts_s),
                          tuple(num.tolist()), tuple(den.tolist()))
