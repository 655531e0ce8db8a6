"""The proportional loop of handout 3.2 on the linear sampled-data model, and its three specs.

``C_CL = Kc`` on ``G(s) = Km / (s (Tm s + 1))``, with G discretised by zero-order hold at ``Ts``
(exact at the sampling instants because the command is held), the error sampled every ``Ts`` and
optionally ``d`` samples of computation delay:

1. stability: every closed-loop pole inside the unit circle (:func:`stability_limit_kc`);
2. ramp error: ``e_ss = speed / (Kc Km) < 0.05 * speed * 1 s`` (:func:`ramp_error_deg`);
3. no saturation: ``max |u| <= 100 %`` on the triangle reference (:func:`peak_command_pct`,
   :func:`saturation_limit_kc`).

:mod:`ev3drive.design` certifies these over a box of plants.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq
from scipy.signal import lfilter

from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.params import LabParams

__all__ = [
    "FeedbackSpecs",
    "CommandResponse",
    "plant",
    "plant_zoh",
    "triangle_reference",
    "command_response",
    "peak_command_pct",
    "ramp_error_deg",
    "closed_loop_poles",
    "max_pole_radius",
    "stability_limit_kc",
    "saturation_limit_kc",
]


def plant(km: float, tm_s: float) -> control.TransferFunction:
    """Return ``G(s) = Km / (s (Tm s + 1))`` (deg per %), handout eq. (3)."""
    check_positive("km", km)
    check_positive("tm_s", tm_s)
    return control.tf([km], [tm_s, 1.0, 0.0])


@functools.lru_cache(maxsize=4096)
def _zoh_coeffs(km: float, tm_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    gd = control.c2d(plant(km, tm_s), ts_s, method="zoh")
    num = np.asarray(gd.num[0][0], dtype=float)
    den = np.asarray(gd.den[0][0], dtype=float)
    num, den = num / den[0], den / den[0]
    num.flags.writeable = False
    den.flags.writeable = False
    return num, den


def plant_zoh(km: float, tm_s: float, ts_s: float) -> control.TransferFunction:
    """Return ``G`` discretised by zero-order hold at ``ts_s`` (exact for a held command)."""
    check_positive("ts_s", ts_s)
    num, den = _zoh_coeffs(float(km), float(tm_s), float(ts_s))
    return control.tf(num, den, ts_s)


@dataclass(frozen=True)
class FeedbackSpecs:
    """The handout's three specs and the sampled-data loop they are checked on.

    Attributes
    ----------
    speed_deg_s : float
        ``ThDotRef``, speed of the ramp and of the triangle reference, deg/s.
    sq_wave_freq_hz : float
        ``SqWaveFreq``, frequency of the triangle reference, Hz.
    ramp_error_frac : float
        Spec 2: steady ramp error < ``ramp_error_frac * speed * 1 s``.
    u_limit_pct : float
        Spec 3: ``|u|`` must stay within this, % of supply.
    ts_s : float
        Sampling period of the controller, s.
    delay_samples : int
        Computation delay of the controller in samples (0: ``u[k] = Kc e[k]``; 1:
        ``u[k] = Kc e[k-1]``).
    periods : int
        Periods of the triangle reference simulated from rest for spec 3.
    """

    speed_deg_s: float = 210.0
    sq_wave_freq_hz: float = 1.0 / 6.0
    ramp_error_frac: float = 0.05
    u_limit_pct: float = 100.0
    ts_s: float = 0.005
    delay_samples: int = 0
    periods: int = 2

    def __post_init__(self) -> None:
        for name in ("speed_deg_s", "sq_wave_freq_hz", "ramp_error_frac", "u_limit_pct", "ts_s"):
            check_positive(name, getattr(self, name))
        if not isinstance(self.delay_samples, int) or not 0 <= self.delay_samples <= 10:
            raise ParameterError("delay_samples", self.delay_samples, "must be an int in [0, 10]")
        if not isinstance(self.periods, int) or self.periods < 1:
            raise ParameterError("periods", self.periods, "must be an int >= 1")
        if self.ts_s * 4 > 1.0 / self.sq_wave_freq_hz:
            raise ParameterError("ts_s", self.ts_s, "must be well below the reference period")

    @property
    def ramp_error_limit_deg(self) -> float:
        """Spec 2's limit on the steady ramp error, deg (``frac * speed * 1 s``)."""
        return self.ramp_error_frac * self.speed_deg_s * 1.0

    @property
    def min_loop_gain_per_s(self) -> float:
        """Spec 2 as a velocity constant: ``Kc Km > 1 / (frac * 1 s)`` (20 /s by default)."""
        return 1.0 / (self.ramp_error_frac * 1.0)

    @classmethod
    def from_lab(cls, lab: LabParams, *, delay_samples: int = 0) -> FeedbackSpecs:
        """Take speed, frequency and sampling period from :class:`LabParams`."""
        return cls(
            speed_deg_s=lab.thdot_ref_deg_s, sq_wave_freq_hz=lab.sq_wave_freq_hz,
            ts_s=lab.ts_s, delay_samples=delay_samples,
        )

    def to_dict(self) -> dict[str, float | int]:
        """Return the specs as a JSON-ready dict."""
        return {
            "speed_deg_s": self.speed_deg_s, "sq_wave_freq_hz": self.sq_wave_freq_hz,
            "ramp_error_frac": self.ramp_error_frac,
            "ramp_error_limit_deg": self.ramp_error_limit_deg,
            "min_loop_gain_per_s": self.min_loop_gain_per_s, "u_limit_pct": self.u_limit_pct,
            "ts_s": self.ts_s, "delay_samples": self.delay_samples, "periods": self.periods,
        }


def triangle_reference(
    ts_s: float, speed_deg_s: float, freq_hz: float, periods: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Return samples ``(t_s, theta_ref_deg)`` of the handout's triangle reference.

    ``theta_ref`` is the integral of a square wave of speed ``+speed`` for the first half period
    and ``-speed`` for the second, starting at 0 at ``t = 0``: it rises to
    ``speed / (2 f)`` and falls back to 0 each period (exact at the samples ``k Ts``).
    """
    check_positive("ts_s", ts_s)
    check_positive("speed_deg_s", speed_deg_s)
    check_positive("freq_hz", freq_hz)
    period = 1.0 / freq_hz
    n = int(round(periods * period / ts_s)) + 1
    t = np.arange(n) * ts_s
    phase = np.mod(t, period)
    return t, speed_deg_s * (period / 2.0 - np.abs(phase - period / 2.0))


def _loop_polys(
    kc: float, km: float, tm_s: float, ts_s: float, delay: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (characteristic polynomial, r->u numerator, r->y numerator) in descending z.

    With ``Gd = N/D`` and ``u = Kc z^-d (r - y)``: ``U/R = Kc D / (z^d D + Kc N)`` and
    ``Y/R = Kc N / (z^d D + Kc N)``; equal-length arrays, so they are also ``z^-1`` coefficients.
    """
    num, den = _zoh_coeffs(float(km), float(tm_s), float(ts_s))
    n = len(den) + delay
    a = np.zeros(n)
    a[: len(den)] += den
    a[n - len(num):] += kc * num
    b_u = np.zeros(n)
    b_u[delay:] = kc * den
    b_y = np.zeros(n)
    b_y[n - len(num):] = kc * num
    return a, b_u, b_y


def closed_loop_poles(
    kc: float, km: float, tm_s: float, ts_s: float, delay_samples: int = 0
) -> np.ndarray:
    """Return the poles (z-plane) of the sampled-data proportional loop."""
    a, _, _ = _loop_polys(kc, km, tm_s, ts_s, delay_samples)
    return np.roots(a)


def max_pole_radius(
    kc: float, km: float, tm_s: float, ts_s: float, delay_samples: int = 0
) -> float:
    """Return the largest ``|z|`` of the sampled-data closed-loop poles (stable iff < 1)."""
    return float(np.max(np.abs(closed_loop_poles(kc, km, tm_s, ts_s, delay_samples))))


@dataclass(frozen=True)
class CommandResponse:
    """The sampled-data loop's response to the triangle reference (values at ``k Ts``).

    Attributes
    ----------
    t_s, ref_deg, u_pct, theta_deg : ndarray
        Sample times s, reference deg, command % (held over each sample), wheel angle deg.
    kc, km, tm_s : float
        Gain %/deg and plant.
    """

    t_s: np.ndarray
    ref_deg: np.ndarray
    u_pct: np.ndarray
    theta_deg: np.ndarray
    kc: float
    km: float
    tm_s: float

    @property
    def peak_u_pct(self) -> float:
        """``max |u|``, %."""
        return float(np.max(np.abs(self.u_pct)))


def _check_kc_plant(kc: float, km: float, tm_s: float) -> None:
    check_positive("kc", kc)
    check_positive("km", km)
    check_positive("tm_s", tm_s)


def command_response(kc: float, km: float, tm_s: float, specs: FeedbackSpecs) -> CommandResponse:
    """Simulate the linear sampled-data loop on the triangle reference from rest.

    Parameters
    ----------
    kc : float
        Proportional gain, %/deg.
    km, tm_s : float
        Plant gain deg/(s %) and time constant s.
    specs : FeedbackSpecs
        Reference, sampling period, delay and number of periods.

    Returns
    -------
    CommandResponse
    """
    _check_kc_plant(kc, km, tm_s)
    t, r = triangle_reference(specs.ts_s, specs.speed_deg_s, specs.sq_wave_freq_hz, specs.periods)
    a, b_u, b_y = _loop_polys(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    u = lfilter(b_u, a, r)
    y = lfilter(b_y, a, r)
    for arr in (t, r, u, y):
        arr.flags.writeable = False
    return CommandResponse(t, r, u, y, float(kc), float(km), float(tm_s))


def _peak(kc: float, km: float, tm_s: float, specs: FeedbackSpecs, r: np.ndarray) -> float:
    a, b_u, _ = _loop_polys(kc, km, tm_s, specs.ts_s, specs.delay_samples)
    with np.errstate(over="ignore", invalid="ignore"):
        u = lfilter(b_u, a, r)
    peak = float(np.max(np.abs(u)))
    return peak if math.isfinite(peak) else math.inf


@functools.lru_cache(maxsize=64)
def _reference(specs: FeedbackSpecs) -> np.ndarray:
    return triangle_reference(
        specs.ts_s, specs.speed_deg_s, specs.sq_wave_freq_hz, specs.periods
    )[1]


def peak_command_pct(kc: float, km: float, tm_s: float, specs: FeedbackSpecs) -> float:
    """Return ``max |u|`` (%) of the sampled-data loop on the triangle reference (spec 3)."""
    _check_kc_plant(kc, km, tm_s)
    return _peak(kc, km, tm_s, specs, _reference(specs))


def ramp_error_deg(kc: float, km: float, speed_deg_s: float) -> float:
    """Return the steady ramp error ``speed / (Kc Km)``, deg (type-1 loop, velocity constant).

    The same holds for the sampled-data loop: ZOH keeps the velocity constant ``Kc Km`` and a
    delay ``z^-d`` is 1 at ``z = 1``.
    """
    check_positive("kc", kc)
    check_positive("km", km)
    check_positive("speed_deg_s", speed_deg_s)
    return speed_deg_s / (kc * km)


def stability_limit_kc(km: float, tm_s: float, ts_s: float, delay_samples: int = 0) -> float:
    """Return the ``Kc`` at which the sampled-data loop reaches the unit circle (spec 1).

    Found by ``brentq`` on ``max|pole|(Kc) - 1``; equal to the gain margin of ``z^-d Gd(z)``.
    The loop is stable for ``0 < Kc <`` this value.
    """
    check_positive("km", km)
    check_positive("tm_s", tm_s)
    check_positive("ts_s", ts_s)
    lo = 1e-6 / (km * ts_s)  # pole at 1 moves to about 1 - Kc Km Ts: stable, barely
    hi = 1.0 / (km * ts_s)
    while max_pole_radius(hi, km, tm_s, ts_s, delay_samples) < 1.0:
        lo, hi = hi, hi * 2.0
        if hi > 1e12:  # pragma: no cover - a sampled type-1 loop always has a finite limit
            return math.inf
    return float(brentq(lambda k: max_pole_radius(k, km, tm_s, ts_s, delay_samples) - 1.0, lo, hi,
                        xtol=1e-13, rtol=1e-14, maxiter=200))


def saturation_limit_kc(
    km: float, tm_s: float, specs: FeedbackSpecs, *, kc_stability: float | None = None
) -> float:
    """Return the smallest ``Kc`` at which ``max |u|`` reaches ``u_limit_pct`` (spec 3).

    The peak grows with ``Kc`` (about ``Kc Tm speed`` at the reversals plus ``speed / Km``); the
    first crossing is bracketed on a logarithmic scan up to the stability limit and refined by
    ``brentq``. Returns ``inf`` if the peak stays below the limit up to instability.
    """
    check_positive("km", km)
    check_positive("tm_s", tm_s)
    kmax = kc_stability or stability_limit_kc(km, tm_s, specs.ts_s, specs.delay_samples)
    r = _reference(specs)
    lim = specs.u_limit_pct
    grid = np.geomspace(kmax * 1e-5, kmax * (1.0 - 1e-9), 60)
    prev = grid[0]
    if _peak(prev, km, tm_s, specs, r) >= lim:
        return float(prev)
    for k in grid[1:]:
        if _peak(k, km, tm_s, specs, r) >= lim:
            return float(brentq(lambda x: _peak(x, km, tm_s, specs, r) - lim, prev, k,
                                xtol=1e-12, rtol=1e-13, maxiter=200))
        prev = k
    return math.inf
