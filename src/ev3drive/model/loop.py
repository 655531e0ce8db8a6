"""The linear sampled-data loop of handout section 3, in one object: :class:`SampledLoop`.

A discrete controller ``C(z) = N/D`` (powers of ``z^-1``, :class:`DiscreteController`) runs every
``Ts`` on the error (feedback, handout 3.2) or on the reference (open loop, handout 3.1), its
output is held (ZOH) and optionally delayed by ``d`` samples, and drives
``G(s) = Km / (s (Tm s + 1))``. Because the command is piecewise constant, the exact ZOH
discretisation ``Gd = B/A`` (:func:`ev3drive.model.motor.zoh_coefficients`) makes the loop exact at
the sampling instants::

    feedback:   u = z^-d C (r - y),  y = Gd u   ->  char = D A + z^-d N B
                u/r = z^-d N A / char,  y/r = z^-d N B / char,  e/r = D A / char
    open loop:  u = z^-d C r,        y = Gd u   ->  y/r = z^-d N B / (D A)

Everything the design, the analysis, the studio, the report and the comparisons need from the
linear loop is a method here: poles and the stability limit (the unit-circle crossings, exact),
responses to any sampled reference (``lfilter``), the steady ramp error (final-value theorem,
exact), the peak command, the frequency responses of L, S and T (sampled, and continuous for a
constant gain), margins, crossover and bandwidth. Closed forms in numpy; python-control is the
test oracle (``tests/test_loop.py``) and is imported only to build the transfer-function objects
the plots draw.

Stability means internal stability for a feedback loop (every root of ``char`` inside the unit
circle, no cancellation: C_OL's zero at ``z = 1`` used as feedback leaves the integrator's pole
on the circle) and bounded reference-to-angle response for the open-loop series (C_OL's zero at
``z = 1`` cancels the integrator of G, which is what the handout's open-loop scheme relies on).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model._filter import lfilter
from ev3drive.model._quantised import quantised_loop
from ev3drive.model._roots import brentq
from ev3drive.model.controllers import DiscreteController, proportional
from ev3drive.model.motor import zoh_coefficients
from ev3drive.model.params import FeedbackSpecs

__all__ = [
    "Margins",
    "SampledLoop",
    "FeedbackAnalysis",
    "CommandResponse",
    "analyze_feedback",
    "triangle_reference",
    "command_response",
    "peak_command_pct",
    "ramp_error_deg",
    "closed_loop_poles",
    "max_pole_radius",
    "stability_limit_kc",
    "unit_circle_gains",
]


#: A pole this close to the unit circle counts as on it (marginal, not stable).
STABILITY_TOL = 1e-9
_N_FREQ = 2000  # log-spaced points up to Nyquist for the frequency-domain searches


def _pad(p: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[: p.size] = p
    return out


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # a one-term factor (a gain, D = 1) is a scale: the one product per coefficient that
    # np.convolve forms, without its call (the design multiplies thousands of these)
    if a.size == 1:
        return a[0] * b
    if b.size == 1:
        return b[0] * a
    return np.convolve(a, b)


def _add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.size, b.size)
    return _pad(a, n) + _pad(b, n)


def _shift(p: np.ndarray, d: int) -> np.ndarray:
    return np.concatenate([np.zeros(d), p]) if d else p


def _feedback_char(n: np.ndarray, d: np.ndarray, b: np.ndarray, a: np.ndarray, delay: int
                   ) -> np.ndarray:
    """``D A + z^-d N B``: the feedback loop's characteristic polynomial (powers of z^-1)."""
    return _add(_mul(d, a), _shift(_mul(n, b), delay))


def _cancel_unit_roots(num: np.ndarray, den: np.ndarray, tol: float = 1e-9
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


def _freeze(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _peak_on_circle(p: np.ndarray, q: np.ndarray, w: np.ndarray, ts_s: float) -> float:
    """``max |P/Q|(e^{j w Ts})`` over the grid ``w`` (rad/s; ``P``, ``Q`` in powers of z^-1):
    the grid's best point, refined to where the slope of ``log |P/Q|`` in ``w`` changes sign
    between its neighbours.

    With ``x = z^-1 = e^{-j w Ts}``, ``d log|F| / dw = Ts Im(x F'(x) / F(x))`` and
    ``x F'/F = (sum i p_i x^i) / P - (sum i q_i x^i) / Q``: a closed form, whose root
    :func:`~ev3drive.model._roots.brentq` finds. The grid's value stands where the slope does
    not change sign in the bracket (the peak at an end of the grid) or is not finite.
    """
    zi = np.exp(-1j * w * ts_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        vals = np.abs(_polyval_zi(p, zi) / _polyval_zi(q, zi))
    i = int(np.argmax(vals))
    if not math.isfinite(float(vals[i])):  # a pole on the grid
        return float(vals[i])
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    ip, iq = np.arange(p.size) * p, np.arange(q.size) * q

    def slope(x: float) -> float:
        z = np.exp(-1j * np.array([x]) * ts_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            g = _polyval_zi(ip, z) / _polyval_zi(p, z) - _polyval_zi(iq, z) / _polyval_zi(q, z)
        return float(g[0].imag)

    s_lo, s_hi = slope(lo), slope(hi)
    if not (hi > lo and math.isfinite(s_lo) and math.isfinite(s_hi) and s_lo > 0.0 > s_hi):
        return float(vals[i])
    x = brentq(slope, lo, hi, xtol=1e-12 * hi, rtol=1e-13)
    z = np.exp(-1j * np.array([x]) * ts_s)
    peak = float(np.abs(_polyval_zi(p, z) / _polyval_zi(q, z))[0])
    return max(float(vals[i]), peak)


def _polyval_zi(p: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """Evaluate ``sum p_i z^-i`` at ``zi = z^-1`` (Horner in z^-1)."""
    out = np.zeros_like(zi, dtype=complex)
    for c in p[::-1]:
        out = out * zi + c
    return out


@dataclass(frozen=True, repr=False)
class Margins(Summary):
    """Stability margins of a loop ``L`` and the bandwidth of ``T = L / (1 + L)``.

    Attributes
    ----------
    gain_margin : float
        Ratio (``inf`` if the phase never reaches -180 deg, as for the continuous P loop).
    gain_margin_db : float
    phase_margin_deg : float
    phase_crossover_rad_s : float
        Where the phase is -180 deg (``nan`` if nowhere).
    gain_crossover_rad_s : float
        Where ``|L| = 1``.
    bandwidth_rad_s : float
        First frequency where ``|T|`` drops 3 dB below ``|T(0)|`` (``nan`` if ``T`` is
        unstable).
    peak_sensitivity : float
        ``max |S|`` (``1 / stability margin``, the distance of ``L`` from -1).
    ts_s : float or None
        Sampling period for a discrete loop, ``None`` for a continuous one.
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_rad_s: float
    gain_crossover_rad_s: float
    bandwidth_rad_s: float
    peak_sensitivity: float
    ts_s: float | None

    def _summary_items(self) -> list[Item]:
        return [Item("GM", f"{num(self.gain_margin_db)} dB"),
                Item("PM", f"{num(self.phase_margin_deg)} deg"),
                Item("crossover", f"{num(self.gain_crossover_rad_s)} rad/s"),
                Item("bandwidth", f"{num(self.bandwidth_rad_s)} rad/s"),
                Item("max |S|", num(self.peak_sensitivity)),
                Item("loop", "continuous" if self.ts_s is None
                     else f"sampled at Ts {ms(self.ts_s)}", False)]

    def _detail_items(self) -> list[Item]:
        return [Item("phase crossover", f"{num(self.phase_crossover_rad_s)} rad/s"),
                Item("gain margin (ratio)", num(self.gain_margin))]

    def to_dict(self) -> dict[str, float | None]:
        """Return a JSON-ready dict (``inf``/``nan`` as ``None``)."""
        return {
            "gain_margin": _fin(self.gain_margin), "gain_margin_db": _fin(self.gain_margin_db),
            "phase_margin_deg": _fin(self.phase_margin_deg),
            "phase_crossover_rad_s": _fin(self.phase_crossover_rad_s),
            "gain_crossover_rad_s": _fin(self.gain_crossover_rad_s),
            "bandwidth_rad_s": _fin(self.bandwidth_rad_s),
            "peak_sensitivity": _fin(self.peak_sensitivity), "ts_s": self.ts_s,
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


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """A discrete controller on the ZOH-sampled motor model: the linear loop of handout 3.

    Parameters
    ----------
    controller : DiscreteController
        ``C(z)`` in powers of ``z^-1``; ``input="error"`` closes the loop, ``"reference"`` is
        the open-loop series.
    km : float
        Plant gain, deg/(s %).
    tm_s : float
        Plant time constant, s.
    ts_s : float
        Sampling period, s.
    delay_samples : int
        Computation delay between sampling and applying the command, samples (>= 0).
    """

    controller: DiscreteController
    km: float
    tm_s: float
    ts_s: float
    delay_samples: int = 0

    def __post_init__(self) -> None:
        check_positive("km", self.km)
        check_positive("tm_s", self.tm_s)
        check_positive("ts_s", self.ts_s)
        if self.controller.input not in ("error", "reference"):
            raise ParameterError("controller.input", self.controller.input,
                                 "the linear loop needs 'error' (feedback) or 'reference'")
        if (isinstance(self.delay_samples, bool) or not isinstance(self.delay_samples, int)
                or self.delay_samples < 0):
            raise ParameterError("delay_samples", self.delay_samples, "must be an int >= 0")

    # --- construction -----------------------------------------------------------------------

    @classmethod
    def proportional(cls, kc: float, km: float, tm_s: float, ts_s: float,
                     delay_samples: int = 0) -> SampledLoop:
        """The handout's ``C_CL = Kc`` feedback loop."""
        check_positive("kc", kc)
        return cls(proportional(kc), float(km), float(tm_s), float(ts_s), delay_samples)

    def with_gain(self, k: float) -> SampledLoop:
        """The same loop with the controller scaled by ``k`` (``k C(z)``)."""
        c = self.controller
        # only the feedback numerator: the poles (and so the gain margin) do not see ff_num
        return SampledLoop(dataclasses.replace(c, num=tuple(k * v for v in c.num)),
                           self.km, self.tm_s, self.ts_s, self.delay_samples)

    @property
    def feedback(self) -> bool:
        """True for a feedback loop (controller on the error)."""
        return self.controller.input == "error"

    @property
    def kc(self) -> float | None:
        """The gain, if the controller is a constant gain (``num = (Kc,), den = (1,)``)."""
        c = self.controller
        if len(c.num) == 1 and len(c.den) == 1 and not c.ff_num:
            return c.num[0] / c.den[0]
        return None

    # --- polynomials (powers of z^-1) -------------------------------------------------------

    @cached_property
    def plant_z(self) -> tuple[np.ndarray, np.ndarray]:
        """``Gd = B/A`` by ZOH, powers of ``z^-1`` (``B[0] = 0``: one sample of lag)."""
        b, a = _zoh_cached(self.km, self.tm_s, self.ts_s)
        return np.trim_zeros(b, "b"), a

    @cached_property
    def controller_z(self) -> tuple[np.ndarray, np.ndarray]:
        """``C = N/D``, powers of ``z^-1``."""
        c = self.controller
        return np.asarray(c.num, dtype=float), np.asarray(c.den, dtype=float)

    @cached_property
    def reference_numerator(self) -> np.ndarray:
        """``N + N_ff``: what multiplies the reference (``N`` alone without feedforward).

        With a feedforward numerator ``D u = N_ff r + N (r - y)``, so the reference enters
        through ``N + N_ff`` and the measurement through ``N``: the poles are those of the
        feedback law, the zeros of ``u/r`` and ``y/r`` move.
        """
        n, _ = self.controller_z
        ff = np.asarray(self.controller.ff_num, dtype=float)
        return _freeze(_add(n, ff) if ff.size else n)

    @cached_property
    def characteristic(self) -> np.ndarray:
        """Denominator of the loop's transfer functions, powers of ``z^-1``.

        Feedback: ``D A + z^-d N B``; open loop: ``D A`` (before cancellation).
        """
        b, a = self.plant_z
        n, d = self.controller_z
        if self.feedback:
            return _freeze(_feedback_char(n, d, b, a, self.delay_samples))
        return _freeze(_mul(d, a))

    @cached_property
    def r_to_u(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference to applied command ``(num, den)``, powers of ``z^-1``."""
        b, a = self.plant_z
        n, d = self.controller_z
        if self.feedback:
            nr = self.reference_numerator
            return _freeze(_shift(_mul(nr, a), self.delay_samples)), self.characteristic
        return _freeze(_shift(n, self.delay_samples)), _freeze(d)

    @cached_property
    def r_to_y(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference to angle ``(num, den)``, powers of ``z^-1`` (open loop: unit roots
        cancelled)."""
        b, _ = self.plant_z
        n = self.reference_numerator
        num = _shift(_mul(n, b), self.delay_samples)
        if self.feedback:
            return _freeze(num), self.characteristic
        num, den = _cancel_unit_roots(num, np.array(self.characteristic))
        return _freeze(num), _freeze(den)

    # --- stability --------------------------------------------------------------------------

    @cached_property
    def poles(self) -> np.ndarray:
        """Poles (z-plane) that decide stability (see the module docstring)."""
        den = self.characteristic if self.feedback else self.r_to_y[1]
        den = np.trim_zeros(np.asarray(den), "b")
        if den.size <= 1:
            return np.zeros(0, dtype=complex)
        return np.roots(den).astype(complex)

    @property
    def max_pole_radius(self) -> float:
        """Largest ``|z|`` of :attr:`poles` (0 for a loop without poles)."""
        return float(np.max(np.abs(self.poles))) if self.poles.size else 0.0

    @property
    def stable(self) -> bool:
        """Every pole strictly inside the unit circle (within :data:`STABILITY_TOL`)."""
        return self.max_pole_radius < 1.0 - STABILITY_TOL

    @cached_property
    def gain_limit(self) -> float:
        """The factor ``k`` at which the feedback loop with ``k C`` reaches the unit circle.

        Equal to the gain margin of the sampled loop; ``Kc * gain_limit`` is the stability
        limit of a proportional loop. ``inf`` for the open-loop series (no feedback), 0 if the
        loop is not stable for any small gain (a controller that cancels the integrator).
        The smallest gain at which a root of ``D A + k z^-d N B`` reaches the unit circle
        (:func:`unit_circle_gains`), confirmed by the poles just below and above it; ``brentq``
        on ``max|pole|(k) - 1`` after a doubling bracket if that check fails (a root that
        touches the circle and turns back).
        """
        if not self.feedback:
            return math.inf
        return _gain_limit_cached(self.controller, self.km, self.tm_s, self.ts_s,
                                  self.delay_samples)

    @cached_property
    def critical_pole(self) -> complex | None:
        """The pole on the unit circle at :attr:`gain_limit` (``None`` if there is none)."""
        k = self.gain_limit
        if not (math.isfinite(k) and k > 0):
            return None
        p = self.with_gain(k).poles
        return complex(p[np.argmax(np.abs(p))])

    # --- time responses ---------------------------------------------------------------------

    def respond(self, ref_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(u_pct, theta_deg)`` for reference samples ``ref_deg`` from rest.

        An unstable loop's response overflows to ``inf``/``nan`` without a warning.
        """
        r = np.asarray(ref_deg, dtype=float)
        with np.errstate(over="ignore", invalid="ignore"):
            return lfilter(*self.r_to_u, r), lfilter(*self.r_to_y, r)

    def respond_quantised(self, ref_deg: np.ndarray, resolution_deg: float = 1.0,
                          integer_command: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(u_pct, theta_deg)`` with the EV3's quantisers in the loop, from rest.

        The feedback uses the encoder reading ``round(theta / res) res`` (the brick reports
        whole degrees) and the applied command is rounded half away from zero to a whole
        percent (the firmware's int8 duty), as in :mod:`ev3drive.sim.engine`; ``u_pct`` is the
        controller output before that rounding, at the sample it is computed (:meth:`respond`
        gives the applied command, ``delay_samples`` later). Not linear any more, so it is a
        sample-by-sample difference-equation loop rather than ``lfilter`` (compiled,
        :mod:`ev3drive.model._quantised`); ``nan``/``inf`` if it diverges.
        """
        check_positive("resolution_deg", resolution_deg)
        b, a = self.plant_z
        n, d = self.controller_z
        with np.errstate(over="ignore", invalid="ignore"):
            return quantised_loop(np.asarray(b, dtype=float), np.asarray(a, dtype=float),
                                  np.asarray(n, dtype=float), np.asarray(d, dtype=float),
                                  np.asarray(self.controller.ff_num, dtype=float),
                                  int(self.delay_samples),
                                  np.ascontiguousarray(ref_deg, dtype=float),
                                  float(resolution_deg), bool(self.feedback),
                                  bool(integer_command))

    def triangle_response(self, speed_deg_s: float, freq_hz: float, periods: int = 2
                          ) -> CommandResponse:
        """The response to the handout's triangle reference, from rest."""
        t, r = triangle_reference(self.ts_s, speed_deg_s, freq_hz, periods)
        u, y = self.respond(r)
        return CommandResponse(*(_freeze(v) for v in (t, r, u, y)), self)

    def peak_command_pct(self, ref_deg: np.ndarray) -> float:
        """``max |u|`` (%) on ``ref_deg``; ``inf`` if the response is not finite."""
        # the command alone: the angle's filter (half of :meth:`respond`) is not needed here
        with np.errstate(over="ignore", invalid="ignore"):
            u = lfilter(*self.r_to_u, np.asarray(ref_deg, dtype=float))
            peak = float(np.max(np.abs(u)))
        return peak if math.isfinite(peak) else math.inf

    def ramp_error_deg(self, speed_deg_s: float) -> float:
        """Steady-state error ``lim (r - y)`` for a ramp of ``speed_deg_s``, deg (exact, FVT).

        With ``R(z) = speed Ts z^-1 / (1 - z^-1)^2``, ``e_ss = speed Ts lim (1 - T)/(1 - z^-1)``
        at ``z = 1``; finite only if ``T(1) = 1``. ``inf`` if the error grows without bound or
        the loop is unstable. For ``C = Kc`` it is ``speed / (Kc Km)`` (ZOH keeps the velocity
        constant and a delay is 1 at ``z = 1``).
        """
        if not self.stable:
            return math.inf
        num, den = self.r_to_y
        n = max(num.size, den.size)
        err = _pad(den, n) - _pad(num, n)  # (1 - T) den
        d1 = float(den.sum())
        if abs(err.sum()) > 1e-9 * np.abs(den).sum():
            return math.inf  # T(1) != 1: the error of a ramp grows without bound
        q = np.polydiv(err, np.array([1.0, -1.0]))[0]
        return abs(speed_deg_s * self.ts_s * float(q.sum()) / d1)

    @property
    def dc_gain(self) -> float:
        """``T(1)``, reference to angle at DC (1 for a stable type-1 feedback loop)."""
        num, den = self.r_to_y
        d1 = float(den.sum())
        return float(num.sum()) / d1 if d1 != 0 else math.inf

    # --- frequency responses ----------------------------------------------------------------

    def loop_at(self, w_rad_s: np.ndarray | float) -> np.ndarray:
        """``L(e^{j w Ts}) = z^-d C Gd`` at frequencies ``w`` (rad/s)."""
        zi = np.exp(-1j * np.asarray(w_rad_s, dtype=float) * self.ts_s)
        b, a = self.plant_z
        n, d = self.controller_z
        with np.errstate(divide="ignore", invalid="ignore"):
            return (zi ** self.delay_samples * _polyval_zi(n, zi) * _polyval_zi(b, zi)
                    / (_polyval_zi(d, zi) * _polyval_zi(a, zi)))

    def frequency_response(self, w_rad_s: np.ndarray) -> dict[str, np.ndarray]:
        """Complex ``L``, ``S = 1/(1+L)``, ``T = L/(1+L)`` (sampled) at ``w`` (rad/s).

        For the open-loop series ``T = L`` and ``S = 1 - T``. For a constant gain the
        continuous ``Lc = Kc G(jw)``, ``Sc``, ``Tc`` are added.
        """
        w = np.asarray(w_rad_s, dtype=float)
        loop = self.loop_at(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = loop / (1.0 + loop) if self.feedback else loop
        out = {"L": loop, "S": 1.0 - t, "T": t}
        if self.kc is not None and self.feedback:
            s = 1j * w
            with np.errstate(divide="ignore", invalid="ignore"):
                lc = self.kc * self.km / (s * (self.tm_s * s + 1.0))
            out |= {"Lc": lc, "Sc": 1.0 / (1.0 + lc), "Tc": lc / (1.0 + lc)}
        return out

    def frequency_grid(self, n: int = _N_FREQ) -> np.ndarray:
        """Log-spaced frequencies from well below the loop's dynamics up to Nyquist, rad/s."""
        w_nyq = math.pi / self.ts_s
        lo = min(1e-2, 0.01 / self.tm_s, 1e-3 * w_nyq)
        return np.geomspace(lo, w_nyq * (1 - 1e-9), n)

    def margins(self) -> Margins:
        """Margins of the sampled loop; pole-based gain margin (exact), searched crossovers.

        The gain margin is :attr:`gain_limit` and the phase crossover is the frequency of
        :attr:`critical_pole`; the gain crossover is the first ``|L| = 1`` below Nyquist
        (``brentq`` on a 2000-point log grid); the bandwidth the first frequency where ``|T|``
        falls 3 dB below ``|T(1)|``. Agrees with ``control.stability_margins`` and a fine
        frequency search (``tests/test_loop.py``).
        """
        if not self.feedback:
            raise ParameterError("controller.input", "reference",
                                 "an open-loop series has no feedback margins")
        w = self.frequency_grid()
        gm = self.gain_limit
        cp = self.critical_pole
        w_pc = abs(math.atan2(cp.imag, cp.real)) / self.ts_s if cp is not None else math.nan
        mag = np.abs(self.loop_at(w))
        pm = w_gc = math.nan
        cross = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
        if cross.size:
            i = int(cross[0])
            w_gc = float(brentq(lambda x: abs(complex(self.loop_at(x))) - 1.0, w[i], w[i + 1],
                               xtol=1e-12, rtol=1e-13))
            ph = math.degrees(np.angle(complex(self.loop_at(w_gc))))
            pm = 180.0 + ph if ph <= 0 else ph - 180.0
        b, a = self.plant_z
        n, d = self.controller_z
        # |S| = |D A / (D A + z^-d N B)|: the peak from the slope's closed form
        peak_s = _peak_on_circle(_mul(d, a), _feedback_char(n, d, b, a, self.delay_samples),
                                 w, self.ts_s)
        bw = (self._bandwidth(w, lambda x: self.frequency_response(np.atleast_1d(x))["T"])
              if self.stable else math.nan)  # the bandwidth of an unstable loop means nothing
        return Margins(gm, 20 * math.log10(gm) if math.isfinite(gm) and gm > 0 else
                       (math.inf if gm == math.inf else -math.inf), pm, w_pc, w_gc, bw,
                       peak_s, self.ts_s)

    def continuous_margins(self) -> Margins:
        """Margins of the continuous ``Kc G(s)`` (closed forms; only for a constant gain)."""
        kc = self.kc
        if kc is None or not self.feedback:
            raise ParameterError("controller", self.controller,
                                 "continuous margins are defined for a constant gain only")
        tm, kv = self.tm_s, kc * self.km
        # |L(jw)| = 1: w^2 (1 + w^2 Tm^2) = Kv^2
        wgc = math.sqrt((-1.0 + math.sqrt(1.0 + 4.0 * tm * tm * kv * kv)) / (2.0 * tm * tm))
        pm = 90.0 - math.degrees(math.atan(wgc * tm))
        # |T(jw)|^2 = g (3 dB below 1, as control.bandwidth) with T = Kv / (Tm s^2 + s + Kv):
        # Tm^2 x^2 + (1 - 2 Tm Kv) x + Kv^2 (1 - 1/g) = 0 in x = w^2
        g = 10 ** (-3.0 / 10.0)
        bq = 1.0 - 2.0 * tm * kv
        x = (-bq + math.sqrt(bq * bq - 4.0 * tm * tm * kv * kv * (1.0 - 1.0 / g))) / (
            2.0 * tm * tm)
        # max |S(jw)|, S = s (Tm s + 1) / (Tm s^2 + s + Kv): |S|^2 = R(x) in x = w^2 with
        # R = (Tm^2 x^2 + x) / (Tm^2 x^2 + (1 - 2 Tm Kv) x + Kv^2); R' = 0 where
        # 2 Tm^3 x^2 - 2 Tm^2 Kv x - Kv = 0 (the cubic terms cancel); R rises from 0 to that
        # one positive root and falls to 1 after it
        xs = (tm * tm * kv + math.sqrt(tm ** 4 * kv * kv + 2.0 * tm ** 3 * kv)) / (2.0 * tm ** 3)
        peak_s = math.sqrt((tm * tm * xs * xs + xs)
                           / (tm * tm * xs * xs + (1.0 - 2.0 * tm * kv) * xs + kv * kv))
        return Margins(math.inf, math.inf, pm, math.nan, wgc, math.sqrt(x), peak_s, None)

    @staticmethod
    def _bandwidth(w: np.ndarray, t_of: Any) -> float:
        mag = np.abs(t_of(w))
        if not np.all(np.isfinite(mag)):
            return math.nan
        target = mag[0] * 10 ** (-3.0 / 20.0)
        below = np.flatnonzero(mag < target)
        if below.size == 0:
            return math.inf
        i = int(below[0])
        if i == 0:
            return float(w[0])
        return float(brentq(lambda x: abs(complex(t_of(x)[0])) - target, w[i - 1], w[i],
                           xtol=1e-12))

    # --- python-control objects, for plots and cross-checks ----------------------------------

    def transfer_functions(self) -> dict[str, Any]:
        """``L``, ``S``, ``T`` (sampled; continuous ``Lc``, ``Sc``, ``Tc`` for a gain) as
        python-control transfer functions (imported here)."""
        import control

        def tf(num: np.ndarray, den: np.ndarray) -> Any:
            m = max(num.size, den.size)
            return control.tf(np.trim_zeros(_pad(num, m), "f") if np.any(num) else [0.0],
                              _pad(den, m), self.ts_s)

        b, a = self.plant_z
        n, d = self.controller_z
        ln, ld = _shift(_mul(n, b), self.delay_samples), _mul(d, a)
        out = {"L": tf(ln, ld)}
        if self.feedback:
            out["T"] = tf(*self.r_to_y)
            out["S"] = tf(_mul(d, a), self.characteristic)
        if self.kc is not None and self.feedback:
            lc = control.tf([self.kc * self.km], [self.tm_s, 1.0, 0.0])
            out |= {"Lc": lc, "Sc": control.feedback(1, lc), "Tc": control.feedback(lc, 1)}
        return out


@functools.lru_cache(maxsize=4096)
def _zoh_cached(km: float, tm_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    b, a = zoh_coefficients(km, tm_s, ts_s)
    return _freeze(b), _freeze(a)


@functools.lru_cache(maxsize=32)
def _chebyshev_u_matrix(n: int) -> np.ndarray:
    """Row ``m`` holds the power-basis coefficients (descending, ``n`` of them) of ``U_m(x)``,
    the Chebyshev polynomials of the second kind (``sin((m + 1) t) = sin(t) U_m(cos t)``)."""
    rows = np.zeros((n, n))  # ascending while built
    for m in range(n):
        if m == 0:
            rows[0, 0] = 1.0
        else:  # U_m = 2 x U_(m-1) - U_(m-2)
            rows[m, 1:] = 2.0 * rows[m - 1, :-1]
            if m > 1:
                rows[m] -= rows[m - 2]
    return _freeze(rows[:, ::-1])


def unit_circle_gains(a_poly: np.ndarray, b_poly: np.ndarray) -> np.ndarray:
    """Every gain ``k > 0`` at which ``A + k B`` has a root on the unit circle, ascending.

    ``A`` and ``B`` are polynomials in ``z^-1`` (ascending powers). On ``|z| = 1``,
    ``A + k B = 0`` needs ``A(z) conj(B(z))`` real, i.e. ``sum_m (c_m - c_-m) sin(m t) = 0``
    with ``c_m`` the coefficients of ``A(z) B(1/z)`` and ``z^-1 = e^(jt)``: ``t = 0``, ``t = pi``
    or a root in ``[-1, 1]`` of the Chebyshev-U series in ``x = cos t``
    (:func:`_chebyshev_u_matrix`), found as polynomial roots and polished by secant steps on
    ``A`` and ``B``. Then ``k = -A/B`` there. Exact up to the roots' rounding, with no search
    over ``k``.
    """
    a = np.trim_zeros(np.asarray(a_poly, dtype=float), "b")
    b = np.trim_zeros(np.asarray(b_poly, dtype=float), "b")
    if a.size == 0 or b.size == 0:
        return np.empty(0)
    top = max(a.size, b.size) - 1
    # c_m for m = -top..top: A(z) B(1/z) = sum a_i b_j z^-(i - j)
    c = np.zeros(2 * top + 1)
    full = np.convolve(a, b[::-1])  # index i - j + (b.size - 1)
    c[top - (b.size - 1): top - (b.size - 1) + full.size] = full
    e = c[top + 1:] - c[top - 1::-1][:top]
    f = np.trim_zeros(e @ _chebyshev_u_matrix(e.size), "f")
    ts = [0.0, math.pi]
    if f.size > 1:
        for r in np.roots(f):
            if abs(r.imag) <= 1e-7 and -1.0 - 1e-9 <= r.real <= 1.0 + 1e-9:
                ts.append(_polish_phase(a, b, math.acos(min(max(r.real, -1.0), 1.0))))
    zi = np.exp(1j * np.array(ts))
    with np.errstate(divide="ignore", invalid="ignore"):
        k = -_polyval_zi(a, zi) / _polyval_zi(b, zi)
    ok = np.isfinite(k) & (k.real > 0.0) & (np.abs(k.imag) <= 1e-6 * np.abs(k))
    return np.unique(k.real[ok])


def _polish_phase(a: np.ndarray, b: np.ndarray, t: float) -> float:
    """Refine a root ``t`` of ``Im(A conj(B))`` at ``z^-1 = e^(jt)`` by secant steps on the
    polynomials themselves (the power-basis series in ``cos t`` loses digits at high order)."""
    ar, br = a[::-1].tolist(), b[::-1].tolist()  # Horner on Python complex: small, fast

    def horner(p: list[float], zi: complex) -> complex:
        out = 0j
        for c in p:
            out = out * zi + c
        return out

    def g(x: float) -> float:
        zi = complex(math.cos(x), math.sin(x))
        av, bv = horner(ar, zi), horner(br, zi)
        m = abs(av) * abs(bv)
        return (av * bv.conjugate()).imag / m if m > 0.0 else 0.0

    x0, x1 = t, t + 1e-7 * max(abs(t), 1e-3)
    g0, g1 = g(x0), g(x1)
    for _ in range(6):
        if g1 == g0:
            break
        x0, x1, g0 = x1, x1 - g1 * (x1 - x0) / (g1 - g0), g1
        g1 = g(x1)
        if g1 == 0.0 or abs(x1 - x0) <= 1e-15 * max(abs(x1), 1.0):
            break
    # keep the polished root only if it is a better one (a secant step can wander off)
    return x1 if math.isfinite(x1) and abs(g(x1)) <= abs(g(t)) else t


@functools.lru_cache(maxsize=4096)
def _gain_limit_cached(controller: DiscreteController, km: float, tm_s: float, ts_s: float,
                       delay: int) -> float:
    base = SampledLoop(controller, km, tm_s, ts_s, delay)
    b, a = base.plant_z
    n, d = base.controller_z
    a_poly = _mul(d, a)  # char(k) = D A + k z^-d N B
    b_poly = _shift(_mul(n, b), delay)

    def radius(k: float) -> float:
        den = np.trim_zeros(_add(a_poly, k * b_poly), "b")
        return float(np.max(np.abs(np.roots(den)))) if den.size > 1 else 0.0

    # a small gain moves the integrator's pole to about 1 - k Kv Ts: find one that is stable
    lo = next((k for k in (1e-6, 1e-4, 1e-2) if radius(k) < 1.0 - STABILITY_TOL), None)
    if lo is None:
        return 0.0  # no small gain stabilises it (e.g. the controller cancels the integrator)
    # the first unit-circle crossing above the stable small gain, if the poles really leave
    # the circle there (not a root touching it and turning back)
    for k in unit_circle_gains(a_poly, b_poly):
        if k <= lo:
            continue
        if radius(k * (1.0 - 1e-8)) < 1.0 < radius(k * (1.0 + 1e-8)):
            return float(k)
        break
    hi = 1.0  # the search of the radius itself: a tangency or a root polished badly
    while radius(hi) < 1.0:
        lo, hi = hi, hi * 2.0
        if hi > 1e15:  # pragma: no cover - a sampled loop around an integrator always has one
            return math.inf
    return float(brentq(lambda k: radius(k) - 1.0, lo, hi, xtol=1e-14, rtol=1e-14,
                       maxiter=300))


@dataclass(frozen=True, eq=False, repr=False)
class CommandResponse(Summary):
    """The sampled-data loop's response to the triangle reference (values at ``k Ts``).

    Attributes
    ----------
    t_s, ref_deg, u_pct, theta_deg : ndarray
        Sample times s, reference deg, applied command % (held over each sample), angle deg.
    loop : SampledLoop
        The loop that produced it.
    """

    t_s: np.ndarray
    ref_deg: np.ndarray
    u_pct: np.ndarray
    theta_deg: np.ndarray
    loop: SampledLoop

    @property
    def kc(self) -> float | None:
        """The loop's gain (``None`` for a dynamic controller)."""
        return self.loop.kc

    @property
    def km(self) -> float:
        """Plant gain, deg/(s %)."""
        return self.loop.km

    @property
    def tm_s(self) -> float:
        """Plant time constant, s."""
        return self.loop.tm_s

    @property
    def peak_u_pct(self) -> float:
        """``max |u|``, %."""
        return float(np.max(np.abs(self.u_pct)))

    def _summary_items(self) -> list[Item]:
        k = self.kc
        return [Item("controller", f"Kc {k:.4g}" if k is not None else "C(z)", False),
                Item("on", f"Km {self.km:.4g}, Tm {self.tm_s:.4g} s"),
                Item("peak |u|", f"{num(self.peak_u_pct, 4)} %"),
                Item("over", f"{num(self.t_s[-1])} s at Ts {ms(self.loop.ts_s)}")]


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


# --- the proportional loop's numbers as functions (design and the tests call these) ----------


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


@functools.lru_cache(maxsize=64)
def _reference(specs: FeedbackSpecs) -> np.ndarray:
    r = triangle_reference(specs.ts_s, specs.speed_deg_s, specs.sq_wave_freq_hz,
                           specs.periods)[1]
    return _freeze(r)


def peak_command_pct(kc: float, km: float, tm_s: float, specs: FeedbackSpecs) -> float:
    """Return ``max |u|`` (%) of the sampled-data P loop on the triangle reference (spec 3).

    What ``SampledLoop.proportional(...).peak_command_pct`` returns, bit for bit (the same
    polynomials, :func:`_feedback_char`, and filter), without building the loop object: the
    design calls this thousands of times (``tests/test_loop.py`` checks the equality).
    """
    check_positive("kc", kc)
    b, a = _p_plant(float(km), float(tm_s), float(specs.ts_s))
    d = specs.delay_samples
    n = np.array([kc], dtype=float)
    num = _shift(_mul(n, a), d)
    den = _feedback_char(n, _ONE, b, a, d)
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.max(np.abs(lfilter(num, den, _reference(specs)))))
    return peak if math.isfinite(peak) else math.inf


_ONE = _freeze([1.0])


@functools.lru_cache(maxsize=4096)
def _p_plant(km: float, tm_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    # SampledLoop.plant_z, checked as SampledLoop checks it
    check_positive("km", km)
    check_positive("tm_s", tm_s)
    check_positive("ts_s", ts_s)
    b, a = _zoh_cached(km, tm_s, ts_s)
    return _freeze(np.trim_zeros(b, "b")), a


def reference_samples(specs: FeedbackSpecs) -> np.ndarray:
    """The triangle reference of ``specs`` (cached, read-only)."""
    return _reference(specs)


def ramp_error_deg(kc: float, km: float, speed_deg_s: float) -> float:
    """Return the steady ramp error ``speed / (Kc Km)``, deg, of a stable P loop.

    The same holds for the sampled-data loop: ZOH keeps the velocity constant ``Kc Km`` and a
    delay ``z^-d`` is 1 at ``z = 1`` (:meth:`SampledLoop.ramp_error_deg` computes it from the
    final-value theorem for any controller; the tests check that they agree).
    """
    check_positive("kc", kc)
    check_positive("km", km)
    check_positive("speed_deg_s", speed_deg_s)
    return speed_deg_s / (kc * km)
