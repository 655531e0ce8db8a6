"""The proportional loop's frequency curves as a Bode, Nyquist and sensitivity page draws them.

:func:`loop_frequency_curves` evaluates :meth:`ev3drive.model.loop.SampledLoop.frequency_response`
of ``Kc G`` (continuous) and ``Kc Gd`` (sampled) on a grid up to the Nyquist frequency and
returns magnitudes in dB and unwrapped phases in degrees, with both loops' margins;
:func:`relative_sensitivity_db` the handout's relative sensitivities in dB;
:func:`ramp_error_bound` the ramp-error spec as the low-frequency bound it puts on ``|L|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ev3drive.model.loop import Margins, SampledLoop

__all__ = ["LoopFrequencyCurves", "loop_frequency_curves", "relative_sensitivity_db",
           "RampErrorBound", "ramp_error_bound"]


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):  # |x| = 0 is -inf dB (a gap on the page)
        return 20 * np.log10(np.abs(x))


@dataclass(frozen=True)
class LoopFrequencyCurves:
    """The P loop's frequency curves (and the open-loop series' when given).

    Attributes
    ----------
    w_rad_s : ndarray
        Frequencies, rad/s, geometric up to 0.999 of ``nyquist_rad_s``.
    nyquist_rad_s : float
        ``pi / Ts``.
    ld : ndarray
        The sampled loop ``L(e^{jwTs})`` (complex; the Nyquist curve).
    lc_mag_db, lc_phase_deg, ld_mag_db, ld_phase_deg : ndarray
        Bode of the continuous ``Lc = Kc G(jw)`` and of the sampled ``L`` (its phase unwrapped
        and started below 0 deg).
    s_mag_db, t_mag_db, sc_mag_db, tc_mag_db : ndarray
        ``S = 1/(1+L)`` and ``T = L/(1+L)``, sampled and continuous, dB.
    tol_mag_db, tol_phase_deg : ndarray or None
        The open-loop series ``C_OL Gd`` when given.
    margins, continuous_margins : Margins
        Of the sampled and of the continuous loop.
    kc_stability_limit : float
        ``Kc`` times the sampled loop's gain margin.
    stable : bool
        The sampled loop at ``Kc`` is stable.
    """

    w_rad_s: np.ndarray
    nyquist_rad_s: float
    ld: np.ndarray
    lc_mag_db: np.ndarray
    lc_phase_deg: np.ndarray
    ld_mag_db: np.ndarray
    ld_phase_deg: np.ndarray
    s_mag_db: np.ndarray
    t_mag_db: np.ndarray
    sc_mag_db: np.ndarray
    tc_mag_db: np.ndarray
    tol_mag_db: np.ndarray | None
    tol_phase_deg: np.ndarray | None
    margins: Margins
    continuous_margins: Margins
    kc_stability_limit: float
    stable: bool


def loop_frequency_curves(kc: float, km: float, tm_s: float, ts_s: float, n: int = 300,
                          series: SampledLoop | None = None) -> LoopFrequencyCurves:
    """The frequency curves of the proportional loop ``Kc`` on ``G = Km/(s(Tm s+1))`` at ``Ts``.

    The grid runs geometrically from ``min(0.1, 0.1 w_c, 0.1/Tm)`` (``w_c`` the continuous
    gain crossover) to 0.999 of the Nyquist frequency, ``n`` points.

    Parameters
    ----------
    kc, km, tm_s, ts_s : float
        The gain, the plant and the sampling period.
    n : int
        Number of frequencies.
    series : SampledLoop, optional
        An open-loop series (``C_OL`` and the plant) whose ``L`` is added as ``tol_*``.

    Returns
    -------
    LoopFrequencyCurves
    """
    p_loop = SampledLoop.proportional(kc, km, tm_s, ts_s)
    m, mc = p_loop.margins(), p_loop.continuous_margins()
    w_nyq = math.pi / ts_s
    w = np.geomspace(min(0.1, 0.1 * mc.gain_crossover_rad_s, 0.1 / tm_s), 0.999 * w_nyq, n)
    resp = p_loop.frequency_response(w)
    lc, ld = resp["Lc"], resp["L"]
    ph_d = np.degrees(np.unwrap(np.angle(ld)))
    if ph_d[0] > 0:
        ph_d -= 360.0
    tol_mag = tol_phase = None
    if series is not None:
        tol = series.loop_at(w)
        tol_mag = 20 * np.log10(np.abs(tol))
        tol_phase = np.degrees(np.unwrap(np.angle(tol)))
    return LoopFrequencyCurves(
        w, w_nyq, ld, 20 * np.log10(np.abs(lc)), np.degrees(np.unwrap(np.angle(lc))),
        20 * np.log10(np.abs(ld)), ph_d, _db(resp["S"]), _db(resp["T"]), _db(resp["Sc"]),
        _db(resp["Tc"]), tol_mag, tol_phase, m, mc, kc * p_loop.gain_limit, p_loop.stable)


def relative_sensitivity_db(km: float, tm_s: float, to_s: float, kc: float,
                            w_rad_s: np.ndarray) -> dict[str, np.ndarray]:
    """``|(p/T) dT/dp|`` in dB for ``p`` = Km, Tm of the open-loop series and the closed loop.

    :func:`ev3drive.analysis.openloop.relative_sensitivity_response` at the model point
    (continuous time), scaled by the parameter: keys ``ol_km``, ``ol_tm``, ``cl_km``, ``cl_tm``.
    """
    from ev3drive.analysis.openloop import relative_sensitivity_response

    rs = relative_sensitivity_response(km, tm_s, to_s, kc, w_rad_s)
    return {k: _db(scale * rs[k]) for k, scale in
            (("ol_km", km), ("ol_tm", tm_s), ("cl_km", km), ("cl_tm", tm_s))}


@dataclass(frozen=True)
class RampErrorBound:
    """The ramp-error spec as a bound on ``|L|`` at low frequency.

    A type-1 loop follows a ramp of speed ``v`` with the steady error ``v / Kv``, where
    ``Kv = lim_{w->0} w |L(jw)|`` is its velocity constant (``Kc Km`` for the P loop; the
    sampled loop has the same limit, ZOH keeping the plant's DC behaviour). The spec
    ``error < limit`` is ``Kv > v / limit``, i.e. the low-frequency asymptote ``Kv / w`` of
    ``|L|`` must lie above the line ``(v / limit) / w``: a -20 dB/decade bound, drawn up to
    where it crosses 0 dB (``w = v / limit``), above which it says nothing.

    Attributes
    ----------
    w_rad_s : ndarray
        The frequencies of the bound (those of the given grid below ``kv_min``).
    bound_db : ndarray
        ``20 log10(kv_min / w)``.
    kv_min : float
        The smallest velocity constant the spec allows, 1/s (``v / limit``).
    kv : float
        The loop's velocity constant, 1/s.
    met : bool
        ``kv > kv_min`` (the steady-state ramp error is below the limit).
    """

    w_rad_s: np.ndarray
    bound_db: np.ndarray
    kv_min: float
    kv: float
    met: bool


def ramp_error_bound(kv: float, speed_deg_s: float, limit_deg: float,
                     w_rad_s: np.ndarray) -> RampErrorBound:
    """The bound the ramp-error spec puts on ``|L|`` (see :class:`RampErrorBound`).

    Parameters
    ----------
    kv : float
        The loop's velocity constant, 1/s (``Kc Km`` for the P loop).
    speed_deg_s, limit_deg : float
        The ramp's speed and the error limit (:class:`ev3drive.model.params.FeedbackSpecs`).
    w_rad_s : ndarray
        The frequency grid of the Bode plot the bound goes on.
    """
    kv_min = speed_deg_s / limit_deg
    w = np.asarray(w_rad_s, dtype=float)
    w = w[w < kv_min]
    return RampErrorBound(w, 20 * np.log10(kv_min / w), kv_min, float(kv), bool(kv > kv_min))
