"""The proportional loop analysed, continuous and sampled: :func:`analyze_feedback`.

The numbers come from :class:`~ev3drive.model.sampled_loop.SampledLoop` and
:mod:`ev3drive.model.margins`; :class:`FeedbackAnalysis` adds the continuous closed loop's
poles, natural frequency and damping, and the python-control transfer functions the plots draw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.model.margins import Margins
from ev3drive.model.sampled_loop import SampledLoop

__all__ = ["FeedbackAnalysis", "analyze_feedback"]


@dataclass(frozen=True, eq=False, repr=False)
class FeedbackAnalysis(Summary, PlotMixin):
    """The proportional loop for one ``(Kc, Km, Tm)``, continuous and sampled-data.

    ``repr`` gives the sampled loop's margins; ``.plot()`` its Bode diagram.

    Numbers come from :class:`SampledLoop` (``loop``); the python-control transfer functions
    the plots draw (``loop_tf``, ``sensitivity``, ...) are built on first access.

    Attributes
    ----------
    sampled : SampledLoop
    speed_deg_s : float
        Ramp speed for ``ramp_error_deg``.
    margins, margins_d : Margins
        Continuous ``Kc G(s)`` and sampled ``Kc z^-d Gd(z)``.
    """

    sampled: SampledLoop
    speed_deg_s: float
    margins: Margins
    margins_d: Margins

    kc = property(lambda self: float(self.sampled.kc))
    km = property(lambda self: self.sampled.km)
    tm_s = property(lambda self: self.sampled.tm_s)
    ts_s = property(lambda self: self.sampled.ts_s)
    delay_samples = property(lambda self: self.sampled.delay_samples)

    @cached_property
    def _tfs(self) -> dict[str, Any]:
        return self.sampled.transfer_functions()

    loop = property(lambda self: self._tfs["Lc"], doc="Continuous ``L = Kc G``.")
    sensitivity = property(lambda self: self._tfs["Sc"], doc="Continuous ``S``.")
    complementary = property(lambda self: self._tfs["Tc"], doc="Continuous ``T``.")
    loop_d = property(lambda self: self._tfs["L"], doc="Sampled ``L``.")
    sensitivity_d = property(lambda self: self._tfs["S"], doc="Sampled ``S``.")
    complementary_d = property(lambda self: self._tfs["T"], doc="Sampled ``T``.")

    @property
    def ramp_error_deg(self) -> float:
        """Steady ramp error, deg (``speed / (Kc Km)`` when stable)."""
        return self.sampled.ramp_error_deg(self.speed_deg_s)

    @property
    def poles(self) -> np.ndarray:
        """Continuous closed-loop poles, roots of ``Tm s^2 + s + Kc Km``."""
        return np.roots([self.tm_s, 1.0, self.kc * self.km]).astype(complex)

    @property
    def poles_d(self) -> np.ndarray:
        """Sampled closed-loop poles (z-plane)."""
        return self.sampled.poles

    @property
    def natural_freq_rad_s(self) -> float:
        """``sqrt(Kc Km / Tm)`` of the continuous closed loop."""
        return math.sqrt(self.kc * self.km / self.tm_s)

    @property
    def damping(self) -> float:
        """Damping ratio ``1 / (2 Tm wn)`` of the continuous closed loop."""
        return 1.0 / (2.0 * self.tm_s * self.natural_freq_rad_s)

    @property
    def stability_limit_kc(self) -> float:
        """The largest stable ``Kc`` of the sampled-data loop."""
        return self.kc * self.sampled.gain_limit

    @property
    def stable(self) -> bool:
        """Continuous closed loop stable (always, for ``Kc > 0``)."""
        return bool(np.all(self.poles.real < 0))

    @property
    def stable_d(self) -> bool:
        """Sampled-data closed loop stable."""
        return self.sampled.stable

    def _summary_items(self) -> list[Item]:
        m = self.margins_d
        items = [Item("Kc", f"{self.kc:.4g}"),
                 Item("on", f"Km {self.km:.4g}, Tm {self.tm_s:.4g} s"),
                 Item("at Ts", ms(self.ts_s))]
        if self.delay_samples:
            items.append(Item("delay", f"{self.delay_samples} samples"))
        items += [Item("GM", f"{num(m.gain_margin_db)} dB"),
                  Item("PM", f"{num(m.phase_margin_deg)} deg"),
                  Item("crossover", f"{num(m.gain_crossover_rad_s)} rad/s")]
        return items

    def _detail_items(self) -> list[Item]:
        m, c = self.margins_d, self.margins
        return [Item("sampled bandwidth", f"{num(m.bandwidth_rad_s)} rad/s"),
                Item("sampled max |S|", num(m.peak_sensitivity)),
                Item("continuous Kc G(s)", f"PM {num(c.phase_margin_deg)} deg, crossover "
                                           f"{num(c.gain_crossover_rad_s)} rad/s"),
                Item("continuous closed loop", f"wn {num(self.natural_freq_rad_s)} rad/s, "
                                               f"damping {num(self.damping)}")]

    def to_dict(self) -> dict[str, object]:
        """Return the numbers as a JSON-ready dict."""
        return {
            "kc": self.kc, "km": self.km, "tm_s": self.tm_s, "ts_s": self.ts_s,
            "delay_samples": self.delay_samples, "margins": self.margins.to_dict(),
            "margins_sampled": self.margins_d.to_dict(),
            "ramp_error_deg": _fin(self.ramp_error_deg),
            "natural_freq_rad_s": self.natural_freq_rad_s, "damping": self.damping,
            "stable": self.stable, "stable_sampled": self.stable_d,
            "stability_limit_kc": self.stability_limit_kc,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "poles_sampled": [[float(p.real), float(p.imag)] for p in self.poles_d],
        }


def analyze_feedback(
    kc: float, km: float, tm_s: float, ts_s: float = 0.005, delay_samples: int = 0,
    speed_deg_s: float = 210.0,
) -> FeedbackAnalysis:
    """Analyse ``C = Kc`` on ``G = Km / (s (Tm s + 1))``, continuous and sampled at ``ts_s``.

    Parameters
    ----------
    kc : float
        Gain, %/deg (> 0).
    km, tm_s : float
        Plant, deg/(s %) and s.
    ts_s : float
        Sampling period, s.
    delay_samples : int
        Computation delay of the controller, samples.
    speed_deg_s : float
        Ramp speed for the ramp error, deg/s.
    """
    loop = SampledLoop.proportional(kc, km, tm_s, ts_s, delay_samples)
    return FeedbackAnalysis(loop, float(speed_deg_s), loop.continuous_margins(), loop.margins())


