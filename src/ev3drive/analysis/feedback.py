"""Analysis of the designs: margins, crossover, bandwidth, the sampled-data view, step families.

Everything is computed with python-control and returned as frozen dataclasses; the figures are
drawn by :mod:`ev3drive.plots.design`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq

from ev3drive.analysis.openloop import (
    OpenLoopStepFamily,
    RelativeSensitivityTFs,
    StepCase,
    ol_step_family,
    relative_sensitivity_tfs,
)
from ev3drive.design.proportional import (
    FeasibleInterval,
    KcCheck,
    OpenLoopDesign,
    box_points,
    check_kc,
    design_open_loop,
    feasible_kc_interval,
)
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.loop import (
    FeedbackSpecs,
    peak_command_pct,
    plant,
    plant_zoh,
    ramp_error_deg,
    stability_limit_kc,
)
from ev3drive.model.params import ModelRanges

__all__ = [
    "Margins",
    "FeedbackAnalysis",
    "TsStudyRow",
    "RootLocus",
    "FeedbackDesign",
    "loop_margins",
    "analyze_feedback",
    "ts_study",
    "root_locus",
    "design_feedback",
    "peak_vs_kc",
    # re-exported from ev3drive.openloop
    "StepCase",
    "OpenLoopStepFamily",
    "RelativeSensitivityTFs",
    "ol_step_family",
    "relative_sensitivity_tfs",
]


def _fin(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


@dataclass(frozen=True)
class Margins:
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


def _discrete_bandwidth(t: control.TransferFunction, dbdrop: float = -3.0) -> float:
    # control.bandwidth only handles continuous systems: search |T(e^{jwTs})| up to Nyquist.
    ts = float(t.dt)
    target = abs(complex(t.dcgain())) * 10 ** (dbdrop / 20.0)
    w = np.geomspace(1e-3, math.pi / ts * (1 - 1e-9), 4000)
    with np.errstate(divide="ignore", invalid="ignore"):  # a pole on the circle: unstable T
        mag = np.abs(t(np.exp(1j * w * ts)))
    below = np.nonzero(mag < target)[0]
    if below.size == 0:
        return math.inf
    i = int(below[0])
    if i == 0:
        return float(w[0])
    f = lambda x: abs(t(np.exp(1j * x * ts))) - target  # noqa: E731
    return float(brentq(f, w[i - 1], w[i], xtol=1e-12))


def loop_margins(loop: control.TransferFunction) -> Margins:
    """Return gain and phase margins, crossovers and closed-loop bandwidth of a SISO loop.

    Parameters
    ----------
    loop : control.TransferFunction
        ``L(s)`` or ``L(z)`` (discrete if ``loop.dt`` is a positive number).

    Returns
    -------
    Margins
        From :func:`control.stability_margins`; the bandwidth from :func:`control.bandwidth`
        (continuous) or a search up to the Nyquist frequency (discrete).
    """
    with warnings.catch_warnings():
        # The discrete loop triggers python-control's "falling back to frd" notice; the frd
        # method is accurate here (checked against the exact pole-based limit in the tests).
        # The integrator makes L infinite at z = 1, which python-control reports.
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        gm, pm, sm, wpc, wgc, _ = control.stability_margins(loop)
    t = control.feedback(loop, 1)
    discrete = control.isdtime(loop, strict=True)
    poles = t.poles()
    stable = bool(np.all(np.abs(poles) < 1)) if discrete else bool(np.all(poles.real < 0))
    if not stable:
        bw = math.nan  # the bandwidth of an unstable closed loop means nothing
    else:
        bw = _discrete_bandwidth(t) if discrete else float(control.bandwidth(t))
    gm = float(gm)
    return Margins(
        gm, 20 * math.log10(gm) if math.isfinite(gm) and gm > 0 else math.inf, float(pm),
        float(wpc), float(wgc), bw, 1.0 / float(sm) if sm > 0 else math.inf,
        float(loop.dt) if discrete else None,
    )


def _delay(ts_s: float, samples: int) -> control.TransferFunction:
    return control.tf([1.0], [1.0] + [0.0] * samples, ts_s)


@dataclass(frozen=True)
class FeedbackAnalysis:
    """The proportional loop for one ``(Kc, Km, Tm)``, continuous and sampled-data.

    Attributes
    ----------
    kc, km, tm_s, ts_s : float
    delay_samples : int
    loop, sensitivity, complementary : control.TransferFunction
        Continuous ``L = Kc G``, ``S = 1/(1+L)``, ``T = L/(1+L)``.
    loop_d, sensitivity_d, complementary_d : control.TransferFunction
        The same with ``G`` discretised by ZOH at ``ts_s`` and ``z^-d`` for the delay.
    margins, margins_d : Margins
    ramp_error_deg : float
        ``speed / (Kc Km)`` for ``speed_deg_s``.
    poles, poles_d : ndarray
        Closed-loop poles (s-plane, z-plane).
    natural_freq_rad_s, damping : float
        Of the continuous closed loop ``Tm s^2 + s + Kc Km``.
    stability_limit_kc : float
        The largest stable ``Kc`` of the sampled-data loop (``Kc * gain_margin_d``).
    """

    kc: float
    km: float
    tm_s: float
    ts_s: float
    delay_samples: int
    loop: control.TransferFunction
    sensitivity: control.TransferFunction
    complementary: control.TransferFunction
    loop_d: control.TransferFunction
    sensitivity_d: control.TransferFunction
    complementary_d: control.TransferFunction
    margins: Margins
    margins_d: Margins
    ramp_error_deg: float
    poles: np.ndarray
    poles_d: np.ndarray
    natural_freq_rad_s: float
    damping: float
    stability_limit_kc: float

    @property
    def stable(self) -> bool:
        """Continuous closed loop stable (always, for ``Kc > 0``)."""
        return bool(np.all(self.poles.real < 0))

    @property
    def stable_d(self) -> bool:
        """Sampled-data closed loop stable."""
        return bool(np.all(np.abs(self.poles_d) < 1))

    def to_dict(self) -> dict[str, object]:
        """Return the numbers as a JSON-ready dict."""
        return {
            "kc": self.kc, "km": self.km, "tm_s": self.tm_s, "ts_s": self.ts_s,
            "delay_samples": self.delay_samples, "margins": self.margins.to_dict(),
            "margins_sampled": self.margins_d.to_dict(), "ramp_error_deg": self.ramp_error_deg,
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

    Returns
    -------
    FeedbackAnalysis
    """
    check_positive("kc", kc)
    if not isinstance(delay_samples, int) or delay_samples < 0:
        raise ParameterError("delay_samples", delay_samples, "must be an int >= 0")
    g = plant(km, tm_s)
    loop = kc * g
    loop_d = kc * plant_zoh(km, tm_s, ts_s)
    if delay_samples:
        loop_d = loop_d * _delay(ts_s, delay_samples)
    sens, comp = control.feedback(1, loop), control.feedback(loop, 1)
    sens_d, comp_d = control.feedback(1, loop_d), control.feedback(loop_d, 1)
    wn = math.sqrt(kc * km / tm_s)
    return FeedbackAnalysis(
        float(kc), float(km), float(tm_s), float(ts_s), delay_samples, loop, sens, comp,
        loop_d, sens_d, comp_d, loop_margins(loop), loop_margins(loop_d),
        ramp_error_deg(kc, km, speed_deg_s), np.asarray(comp.poles()),
        np.asarray(comp_d.poles()), wn, 1.0 / (2.0 * tm_s * wn),
        stability_limit_kc(km, tm_s, ts_s, delay_samples),
    )


@dataclass(frozen=True)
class TsStudyRow:
    """The sampled-data loop at one sampling period and delay.

    Attributes
    ----------
    ts_s : float
    delay_samples : int
    margins : Margins
        Of ``Kc z^-d Gd(z)``.
    stability_limit_kc : float
        Largest stable gain, %/deg.
    peak_u_pct : float
        ``max |u|`` on the triangle reference at ``Kc`` (``inf`` if unstable).
    kc_max_box : float or None
        Upper end of the feasible interval over the box at this ``Ts`` and delay (if a box
        was given).
    kc_max_where : str or None
        Its binding spec and point.
    """

    ts_s: float
    delay_samples: int
    margins: Margins
    stability_limit_kc: float
    peak_u_pct: float
    kc_max_box: float | None = None
    kc_max_where: str | None = None

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        return {"ts_s": self.ts_s, "delay_samples": self.delay_samples,
                "margins": self.margins.to_dict(),
                "stability_limit_kc": _fin(self.stability_limit_kc),
                "peak_u_pct": _fin(self.peak_u_pct),
                "kc_max_box": None if self.kc_max_box is None else _fin(self.kc_max_box),
                "kc_max_where": self.kc_max_where}


def ts_study(
    kc: float, km: float, tm_s: float, ts_values: Sequence[float] = (0.005, 0.008, 0.010),
    delays: Sequence[int] = (0, 1), specs: FeedbackSpecs | None = None,
    ranges: ModelRanges | None = None,
) -> tuple[TsStudyRow, ...]:
    """Margins of the sampled-data loop at several sampling periods (EV3 loops miss 5 ms).

    Parameters
    ----------
    kc, km, tm_s : float
        Gain and plant.
    ts_values : sequence of float
        Sampling periods, s.
    delays : sequence of int
        Controller delays, samples.
    specs : FeedbackSpecs, optional
        Reference for the peak command; its ``ts_s`` and ``delay_samples`` are replaced.
    ranges : ModelRanges, optional
        If given, the feasible interval's upper end over this box is added to each row.
    """
    specs = specs or FeedbackSpecs()
    rows = []
    for ts in ts_values:
        for d in delays:
            sp = dataclasses.replace(specs, ts_s=float(ts), delay_samples=int(d))
            a = analyze_feedback(kc, km, tm_s, ts, d, sp.speed_deg_s)
            peak = peak_command_pct(kc, km, tm_s, sp) if a.stable_d else math.inf
            top = where = None
            if ranges is not None:
                up = feasible_kc_interval(ranges, sp).upper
                top, where = up.kc, f"{up.spec}, {up.where}"
            rows.append(TsStudyRow(float(ts), int(d), a.margins_d, a.stability_limit_kc, peak,
                                   top, where))
    return tuple(rows)


def peak_vs_kc(
    ranges: ModelRanges, specs: FeedbackSpecs, kcs: Sequence[float]
) -> dict[str, np.ndarray]:
    """Return ``max |u|`` (%) against ``Kc`` at each corner of the box (for the interval figure).

    Parameters
    ----------
    ranges : ModelRanges
    specs : FeedbackSpecs
    kcs : sequence of float
        Gains, %/deg; an unstable gain gives ``inf``.
    """
    out = {}
    for name, km, tm in box_points(ranges, 2):
        lim = stability_limit_kc(km, tm, specs.ts_s, specs.delay_samples)
        out[name] = np.array([peak_command_pct(k, km, tm, specs) if k < lim else math.inf
                              for k in kcs])
    return out


@dataclass(frozen=True)
class RootLocus:
    """Closed-loop poles of ``Kc G`` (s-plane) and ``Kc z^-d Gd`` (z-plane) against ``Kc``.

    Attributes
    ----------
    km, tm_s, ts_s : float
    gains : ndarray
    loci, loci_d : ndarray
        Poles per gain (rows), continuous and sampled-data.
    kc : float
        The chosen gain; ``poles``/``poles_d`` its poles.
    kc_min, kc_max : float or None
        The feasible interval (the spec-derived region), if given.
    wn_bounds_rad_s : tuple of float or None
        The natural-frequency annulus ``sqrt(Kc Km / Tm)`` the feasible gains map to.
    """

    km: float
    tm_s: float
    ts_s: float
    delay_samples: int
    gains: np.ndarray
    loci: np.ndarray
    loci_d: np.ndarray
    kc: float
    poles: np.ndarray
    poles_d: np.ndarray
    kc_min: float | None
    kc_max: float | None
    wn_bounds_rad_s: tuple[float, float] | None


def root_locus(
    km: float, tm_s: float, kc: float, ts_s: float = 0.005, delay_samples: int = 0,
    interval: FeasibleInterval | None = None, kc_top: float | None = None,
) -> RootLocus:
    """Compute the root loci with :func:`control.root_locus_map` and mark the chosen gain.

    The spec-derived region: for the second-order closed loop ``Tm s^2 + s + Kc Km`` the poles'
    natural frequency is ``sqrt(Kc Km / Tm)``, so the feasible ``[Kc_min, Kc_max]`` is an annulus
    of the s-plane (ramp spec inside radius, saturation/stability outside radius).
    """
    check_positive("kc", kc)
    top = kc_top or 1.2 * stability_limit_kc(km, tm_s, ts_s, delay_samples)
    gains = np.unique(np.concatenate([np.geomspace(top * 1e-4, top, 400), [kc]]))
    g = plant(km, tm_s)
    gd = plant_zoh(km, tm_s, ts_s)
    if delay_samples:
        gd = gd * _delay(ts_s, delay_samples)
    loci = control.root_locus_map(g, gains).loci
    loci_d = control.root_locus_map(gd, gains).loci
    lo = hi = None
    wn = None
    if interval is not None and interval.feasible:
        lo, hi = interval.kc_min, interval.kc_max
        wn = (math.sqrt(lo * km / tm_s), math.sqrt(hi * km / tm_s))
    return RootLocus(
        float(km), float(tm_s), float(ts_s), delay_samples, gains, np.asarray(loci),
        np.asarray(loci_d), float(kc), np.asarray(control.feedback(kc * g, 1).poles()),
        np.asarray(control.feedback(kc * gd, 1).poles()), lo, hi, wn,
    )


@dataclass(frozen=True)
class FeedbackDesign:
    """Everything ``ev3drive design`` reports.

    Attributes
    ----------
    interval : FeasibleInterval
        The certified gains and the recommendation.
    kc : float
        The gain under study (the user's ``--kc``).
    kc_check : KcCheck
        That gain checked over the box.
    nominal : FeedbackAnalysis
        That gain on the nominal plant ``(Km0, Tm0)``.
    recommended : FeedbackAnalysis or None
        The recommended gain on the nominal plant.
    recommended_check : KcCheck or None
        The recommended gain checked over the box.
    ts_rows : tuple of TsStudyRow
        The user's gain on the nominal plant at 5, 8, 10 ms, with and without delay, and the
        feasible interval's upper end over the box at each.
    open_loop : OpenLoopDesign
        The Tustin open-loop controller for the same nominal plant.
    """

    interval: FeasibleInterval
    kc: float
    kc_check: KcCheck
    nominal: FeedbackAnalysis
    recommended: FeedbackAnalysis | None
    recommended_check: KcCheck | None
    ts_rows: tuple[TsStudyRow, ...]
    open_loop: OpenLoopDesign

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        def chk(c: KcCheck | None) -> dict[str, object] | None:
            if c is None:
                return None
            return {"kc": c.kc, "ok": c.ok, "points_checked": len(c.points),
                    "worst_ramp_error_deg": c.worst_ramp.ramp_error_deg,
                    "worst_ramp_where": c.worst_ramp.where,
                    "worst_peak_u_pct": c.worst_saturation.peak_u_pct,
                    "worst_peak_where": c.worst_saturation.where,
                    "worst_pole_radius": c.worst_stability.max_pole_radius,
                    "worst_pole_where": c.worst_stability.where}

        return {
            "interval": self.interval.to_dict(), "kc": self.kc, "kc_check": chk(self.kc_check),
            "nominal": self.nominal.to_dict(),
            "recommended": None if self.recommended is None else self.recommended.to_dict(),
            "recommended_check": chk(self.recommended_check),
            "ts_study": [r.to_dict() for r in self.ts_rows],
            "open_loop_controller": self.open_loop.to_dict(),
            "p_controller_z": {"num_z": [self.kc], "den_z": [1.0]},
        }


def design_feedback(
    ranges: ModelRanges, specs: FeedbackSpecs | None = None, *, kc: float = 4.0,
    to_s: float = 0.02, ts_values: Sequence[float] = (0.005, 0.008, 0.010),
) -> FeedbackDesign:
    """Certify proportional feedback over ``ranges``: interval, recommendation, margins.

    Parameters
    ----------
    ranges : ModelRanges
        Nominal plant and box.
    specs : FeedbackSpecs, optional
        The handout's specs by default.
    kc : float
        A gain to study as well (the lab's default is 4 %/deg).
    to_s : float
        Roll-off of the open-loop controller reported alongside.
    ts_values : sequence of float
        Sampling periods of the Ts study.
    """
    specs = specs or FeedbackSpecs()
    check_positive("kc", kc)
    ol = design_open_loop(ranges.km0, ranges.tm0_s, to_s, specs.ts_s)
    interval = feasible_kc_interval(ranges, specs)
    km0, tm0 = ranges.km0, ranges.tm0_s
    d = specs.delay_samples
    nominal = analyze_feedback(kc, km0, tm0, specs.ts_s, d, specs.speed_deg_s)
    rec = rec_chk = None
    if interval.recommended_kc is not None:
        rec = analyze_feedback(interval.recommended_kc, km0, tm0, specs.ts_s, d,
                               specs.speed_deg_s)
        rec_chk = check_kc(interval.recommended_kc, ranges, specs)
    rows = ts_study(kc, km0, tm0, ts_values, delays=(0, 1), specs=specs, ranges=ranges)
    return FeedbackDesign(interval, float(kc), check_kc(kc, ranges, specs), nominal, rec, rec_chk,
                          rows, ol)
