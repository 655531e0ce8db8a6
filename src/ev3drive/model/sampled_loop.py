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

Its algebra is :mod:`~ev3drive.model.polynomials`, its stability limit
:func:`~ev3drive.model.unit_circle.unit_circle_gains`, its margins' searches
:mod:`~ev3drive.model.margins`; the public import path of all of them is
:mod:`ev3drive.model.loop`.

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

from ev3drive.display import Item, Summary, ms, num
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model._filter import lfilter
from ev3drive.model._quantised import quantised_loop
from ev3drive.model._roots import brentq
from ev3drive.model.controllers import DiscreteController, proportional
from ev3drive.model.margins import Margins, bandwidth, continuous_margins, peak_on_circle
from ev3drive.model.motor import zoh_coefficients
from ev3drive.model.polynomials import (
    add,
    cancel_unit_roots,
    feedback_char,
    freeze,
    mul,
    pad,
    polyval_zi,
    shift,
)
from ev3drive.model.reference import triangle_reference
from ev3drive.model.unit_circle import unit_circle_gains

__all__ = [
    "STABILITY_TOL",
    "CommandResponse",
    "SampledLoop",
    "command_peak",
    "command_polynomials",
    "plant_polynomials",
]


#: A pole this close to the unit circle counts as on it (marginal, not stable).
STABILITY_TOL = 1e-9
_N_FREQ = 2000  # log-spaced points up to Nyquist for the frequency-domain searches


@functools.lru_cache(maxsize=4096)
def plant_polynomials(km: float, tm_s: float, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``Gd = B/A``, the ZOH motor in powers of ``z^-1`` (cached, read-only; ``B[0] = 0``).

    Trailing zeros of ``B`` trimmed. The values are not checked here: :class:`SampledLoop`
    and :func:`~ev3drive.model.proportional_loop.peak_command_pct` check them on entry.
    """
    b, a = zoh_coefficients(km, tm_s, ts_s)
    return freeze(np.trim_zeros(freeze(b), "b")), freeze(a)


def command_polynomials(nr: np.ndarray, n: np.ndarray, d: np.ndarray, b: np.ndarray,
                        a: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference to command ``u/r = z^-d N_r A / (D A + z^-d N B)`` of a feedback loop.

    ``N_r`` is what multiplies the reference (``N + N_ff``), ``N/D`` the feedback law and
    ``B/A`` the plant, all in powers of ``z^-1``; the denominator is the loop's characteristic
    polynomial. :attr:`SampledLoop.r_to_u` and the proportional loop's fast
    :func:`~ev3drive.model.proportional_loop.peak_command_pct` both build it here.
    """
    return shift(mul(nr, a), delay), feedback_char(n, d, b, a, delay)


def command_peak(num: np.ndarray, den: np.ndarray, ref_deg: np.ndarray) -> float:
    """``max |u|`` of ``u = num/den r`` from rest, %; ``inf`` if the response is not finite.

    An unstable loop's response overflows without a warning.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.max(np.abs(lfilter(num, den, ref_deg))))
    return peak if math.isfinite(peak) else math.inf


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
        """The handout's ``C_CL = Kc`` feedback loop (``kc`` checked by
        :func:`~ev3drive.model.controllers.proportional`)."""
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
        return plant_polynomials(self.km, self.tm_s, self.ts_s)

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
        return freeze(add(n, ff) if ff.size else n)

    @cached_property
    def characteristic(self) -> np.ndarray:
        """Denominator of the loop's transfer functions, powers of ``z^-1``.

        Feedback: ``D A + z^-d N B``; open loop: ``D A`` (before cancellation).
        """
        if self.feedback:
            return self.r_to_u[1]
        b, a = self.plant_z
        _, d = self.controller_z
        return freeze(mul(d, a))

    @cached_property
    def r_to_u(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference to applied command ``(num, den)``, powers of ``z^-1``."""
        b, a = self.plant_z
        n, d = self.controller_z
        if self.feedback:
            num, den = command_polynomials(self.reference_numerator, n, d, b, a,
                                           self.delay_samples)
            return freeze(num), freeze(den)
        return freeze(shift(n, self.delay_samples)), freeze(d)

    @cached_property
    def r_to_y(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference to angle ``(num, den)``, powers of ``z^-1`` (open loop: unit roots
        cancelled)."""
        b, _ = self.plant_z
        n = self.reference_numerator
        num = shift(mul(n, b), self.delay_samples)
        if self.feedback:
            return freeze(num), self.characteristic
        num, den = cancel_unit_roots(num, np.array(self.characteristic))
        return freeze(num), freeze(den)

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
        return CommandResponse(*(freeze(v) for v in (t, r, u, y)), self)

    def peak_command_pct(self, ref_deg: np.ndarray) -> float:
        """``max |u|`` (%) on ``ref_deg``; ``inf`` if the response is not finite."""
        # the command alone: the angle's filter (half of :meth:`respond`) is not needed here
        return command_peak(*self.r_to_u, np.asarray(ref_deg, dtype=float))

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
        err = pad(den, n) - pad(num, n)  # (1 - T) den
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
            return (zi ** self.delay_samples * polyval_zi(n, zi) * polyval_zi(b, zi)
                    / (polyval_zi(d, zi) * polyval_zi(a, zi)))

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
        peak_s = peak_on_circle(mul(d, a), feedback_char(n, d, b, a, self.delay_samples),
                                w, self.ts_s)
        bw = (bandwidth(w, lambda x: self.frequency_response(np.atleast_1d(x))["T"])
              if self.stable else math.nan)  # the bandwidth of an unstable loop means nothing
        return Margins(gm, 20 * math.log10(gm) if math.isfinite(gm) and gm > 0 else
                       (math.inf if gm == math.inf else -math.inf), pm, w_pc, w_gc, bw,
                       peak_s, self.ts_s)

    def continuous_margins(self) -> Margins:
        """Margins of the continuous ``Kc G(s)`` (closed forms; only for a constant gain:
        :func:`ev3drive.model.margins.continuous_margins`)."""
        kc = self.kc
        if kc is None or not self.feedback:
            raise ParameterError("controller", self.controller,
                                 "continuous margins are defined for a constant gain only")
        return continuous_margins(kc, self.km, self.tm_s)

    # --- python-control objects, for plots and cross-checks ----------------------------------

    def transfer_functions(self) -> dict[str, Any]:
        """``L``, ``S``, ``T`` (sampled; continuous ``Lc``, ``Sc``, ``Tc`` for a gain) as
        python-control transfer functions (imported here)."""
        import control

        def tf(num: np.ndarray, den: np.ndarray) -> Any:
            m = max(num.size, den.size)
            return control.tf(np.trim_zeros(pad(num, m), "f") if np.any(num) else [0.0],
                              pad(den, m), self.ts_s)

        b, a = self.plant_z
        n, d = self.controller_z
        ln, ld = shift(mul(n, b), self.delay_samples), mul(d, a)
        out = {"L": tf(ln, ld)}
        if self.feedback:
            out["T"] = tf(*self.r_to_y)
            out["S"] = tf(mul(d, a), self.characteristic)
        if self.kc is not None and self.feedback:
            lc = control.tf([self.kc * self.km], [self.tm_s, 1.0, 0.0])
            out |= {"Lc": lc, "Sc": control.feedback(1, lc), "Tc": control.feedback(lc, 1)}
        return out


@functools.lru_cache(maxsize=4096)
def _gain_limit_cached(controller: DiscreteController, km: float, tm_s: float, ts_s: float,
                       delay: int) -> float:
    base = SampledLoop(controller, km, tm_s, ts_s, delay)
    b, a = base.plant_z
    n, d = base.controller_z
    a_poly = mul(d, a)  # char(k) = D A + k z^-d N B
    b_poly = shift(mul(n, b), delay)

    def radius(k: float) -> float:
        den = np.trim_zeros(add(a_poly, k * b_poly), "b")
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
