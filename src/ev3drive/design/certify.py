"""Certify any discrete controller over a (Km, Tm) box: specs 1-3 and the metrics users want.

The certification that gives the proportional loop its feasible Kc interval
(:mod:`ev3drive.design.proportional`) generalises to any
:class:`~ev3drive.model.controllers.DiscreteController` (with or without a reference
feedforward): at every point of an ``n x n`` grid of the box, corners included, the linear
sampled-data loop (:class:`~ev3drive.model.loop.SampledLoop`) is judged by
:func:`~ev3drive.specs.judge.judge_linear`, and each spec's *normalised headroom* is taken as in
:func:`~ev3drive.design.proportional.spec_headroom`:

* stability ``1 - 1/g`` with ``g`` the loop's gain limit (the factor on the feedback numerator
  that brings a pole to the unit circle; for ``C = Kc`` this is ``1 - Kc/Kc_stab``);
* ramp error ``1 - e_ss / limit``; saturation ``1 - max|u| / 100 %``.

The worst case is not always at a corner: after the grid, a bounded Nelder-Mead search from the
grid's worst point looks for a lower smallest-headroom inside the box (the *refined* point).

The extra metrics, at every point (all on the linear loop, exact at the samples):

* triangle tracking error ``r - y`` over the spec-3 reference, peak and RMS, deg;
* push recovery: the SW5 pushes are load torques; the linear model sees a torque ``tau`` as a
  command offset ``tau / tau_per_pct`` with ``tau_per_pct = eta Ke Voc slope / (100 R)`` of the
  detailed robot's motors (about 0.0036 N m per % on the built-in robot: the largest push,
  0.06 N m, is about 16.6 %). Held for the push's duration with the reference at rest; peak
  deviation (deg) and settling time (from the push's start until the deviation stays within 1
  deg, one encoder count);
* straight-run path error: both wheels follow a ramp at ``speed`` for :data:`STRAIGHT_RUN_S`
  with the right motor's Km ``mismatch`` (5 %) above the left's; the largest lateral deviation
  of the robot's path (mm) from the two wheel angles (the body's kinematics), and the final
  heading (deg). The synchronisation layer (:mod:`ev3drive.design.sync`) changes it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from ev3drive._deprecated import aliases
from ev3drive.design.families import FamilyDesign
from ev3drive.design.proportional import box_points
from ev3drive.display import Item, Summary, headroom_text, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model._filter import lfilter
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.loop import SampledLoop, triangle_reference
from ev3drive.model.params import FeedbackSpecs, ModelRanges, RobotParams
from ev3drive.specs.judge import SpecCheck, judge_linear

__all__ = [
    "HEADROOM_SPECS",
    "METRICS",
    "METRIC_GROUPS",
    "STRAIGHT_RUN_S",
    "SETTLE_BAND_DEG",
    "PointCertificate",
    "Certificate",
    "certify_box",
    "certify_point",
    "torque_per_pct",
    "push_response",
    "two_wheel_response",
    "path_from_angles",
]

HEADROOM_SPECS = ("stability", "ramp", "saturation")
#: Worst-case metrics over the box (smaller is better), with units.
METRICS: dict[str, str] = {
    "tracking_peak_deg": "deg", "tracking_rms_deg": "deg", "push_peak_deg": "deg",
    "push_settle_s": "s", "path_error_mm": "mm",
}
#: Length of the straight run, s (from rest, a ramp at the spec speed).
STRAIGHT_RUN_S = 3.0
#: A push has settled when the deviation stays within this, deg (one encoder count).
SETTLE_BAND_DEG = 1.0
_PUSH_WINDOW_S = 3.0  # simulated from the push's start


def torque_per_pct(robot: RobotParams | None = None) -> float:
    """Output-shaft torque per % of command at stall, N m (mean of the two motors).

    ``eta Ke i`` with ``i = Voc slope u / (100 R)``: what a held command pushes against; the
    firmware's offset and the battery sag are left out (the linear model has neither).
    """
    robot = robot or RobotParams()
    voc, slope = robot.battery.open_circuit_v, robot.firmware.pwm_slope
    vals = [m.gear_efficiency * m.ke_v_s_rad * voc * slope / (100.0 * m.resistance_ohm)
            for m in (robot.left, robot.right)]
    return float(np.mean(vals))


def _largest_push(robot: RobotParams) -> tuple[float, float]:
    """``(torque N m, duration s)`` of the SW5 push with the largest torque on one wheel."""
    pushes = robot.disturbance.pushes
    if not pushes:
        return 0.0, 0.0
    p = max(pushes, key=lambda p: max(abs(p.left_n_m), abs(p.right_n_m)))
    return max(abs(p.left_n_m), abs(p.right_n_m)), p.duration_s


def push_response(loop: SampledLoop, d_pct: float, duration_s: float,
                  window_s: float = _PUSH_WINDOW_S) -> tuple[np.ndarray, float, float]:
    """The angle's deviation after a command offset ``d_pct`` held for ``duration_s``.

    ``y/d = B D / char`` (the disturbance enters at the plant input, after the controller's
    delay; reference at rest). Returns ``(y, peak |y|, settling time)``; the settling time is
    ``inf`` if the deviation has not settled within ``window_s``.
    """
    if not loop.feedback:
        raise ParameterError("controller.input", loop.controller.input,
                             "push recovery needs a feedback loop")
    b, a = loop.plant_z
    _, d = loop.controller_z
    nk = int(round(window_s / loop.ts_s)) + 1
    dist = np.zeros(nk)
    dist[: int(round(duration_s / loop.ts_s))] = d_pct
    with np.errstate(over="ignore", invalid="ignore"):
        y = lfilter(np.convolve(b, d), loop.characteristic, dist)
    if not np.all(np.isfinite(y)):
        return y, math.inf, math.inf
    out = np.flatnonzero(np.abs(y) > SETTLE_BAND_DEG)
    if out.size == 0:
        settle = 0.0
    elif out[-1] == nk - 1:
        settle = math.inf
    else:
        settle = (out[-1] + 1) * loop.ts_s
    return y, float(np.max(np.abs(y))), settle


def two_wheel_response(controller: DiscreteController, plants: Sequence[tuple[float, float]],
                       ref_deg: np.ndarray, ts_s: float, delay_samples: int = 0, *,
                       sync_kp: float = 0.0, sync_ki: float = 0.0,
                       disturbance_pct: tuple[np.ndarray, np.ndarray] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Both wheels' linear loops, optionally coupled by the synchronisation layer.

    Left and right run ``controller`` on ``(Km, Tm)`` of ``plants[0]``, ``plants[1]`` (ZOH
    exact), with ``v = kp e_d + ki Ts sum(e_d)``, ``e_d = e_L - e_R``, added to the left
    command and taken from the right, as :mod:`ev3drive.sim.engine` does; no quantisers, no
    clamp. ``disturbance_pct`` adds a command offset per wheel at the plant input. Returns
    ``(u, theta)`` of shape ``(2, n)`` (commands as computed, before the delay).
    """
    r = np.asarray(ref_deg, dtype=float)
    nk = r.size
    loops = [SampledLoop(controller, km, tm, ts_s, delay_samples) for km, tm in plants]
    n, d = loops[0].controller_z
    ff = np.asarray(controller.ff_num, dtype=float)
    y = np.zeros((2, nk))
    u = np.zeros((2, nk))
    uc = np.zeros((2, nk))
    e = np.zeros((2, nk))
    v = np.zeros((2, nk))
    dist = np.zeros((2, nk)) if disturbance_pct is None else np.asarray(disturbance_pct)
    s_sum = 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(nk):
            for w in range(2):
                b, a = loops[w].plant_z
                acc = sum(b[i] * (v[w, k - i] + dist[w, k - i])
                          for i in range(1, min(b.size, k + 1)))
                acc -= sum(a[i] * y[w, k - i] for i in range(1, min(a.size, k + 1)))
                y[w, k] = acc / a[0]
                e[w, k] = r[k] - y[w, k]
            e_d = e[0, k] - e[1, k]
            s_sum += e_d * ts_s
            vs = sync_kp * e_d + sync_ki * s_sum
            for w in range(2):
                acc = sum(n[i] * e[w, k - i] for i in range(min(n.size, k + 1)))
                acc += sum(ff[i] * r[k - i] for i in range(min(ff.size, k + 1)))
                acc -= sum(d[i] * uc[w, k - i] for i in range(1, min(d.size, k + 1)))
                uc[w, k] = acc / d[0]
                u[w, k] = uc[w, k] + (vs if w == 0 else -vs)
                if k + delay_samples < nk:
                    v[w, k + delay_samples] = u[w, k]
    return u, y


def path_from_angles(theta_deg: np.ndarray, robot: RobotParams | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x_m, y_m, heading_deg)`` of the body from the wheel angles ``(2, n)`` (deg).

    No slip: heading ``r (thR - thL) / (2 b)``; each sample's travel ``r (dthL + dthR) / 2``
    along the mean heading of the sample.
    """
    body = (robot or RobotParams()).body
    r, b = body.wheel_radius_m, body.half_track_m
    th = np.radians(np.asarray(theta_deg, dtype=float))
    psi = r * (th[1] - th[0]) / (2.0 * b)
    ds = r * np.diff(th[0] + th[1]) / 2.0
    mid = (psi[1:] + psi[:-1]) / 2.0
    x = np.concatenate([[0.0], np.cumsum(ds * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(ds * np.sin(mid))])
    return x, y, np.degrees(psi)


def _straight_run(controller: DiscreteController, km: float, tm: float, specs: FeedbackSpecs,
                  mismatch: float, robot: RobotParams, sync: tuple[float, float]
                  ) -> tuple[float, float]:
    nk = int(round(STRAIGHT_RUN_S / specs.ts_s)) + 1
    ref = specs.speed_deg_s * np.arange(nk) * specs.ts_s
    plants = ((km, tm), (km * (1.0 + mismatch), tm))
    if sync == (0.0, 0.0):  # independent wheels: the exact linear responses
        th = np.array([SampledLoop(controller, k, t, specs.ts_s, specs.delay_samples)
                       .respond(ref)[1] for k, t in plants])
    else:
        th = two_wheel_response(controller, plants, ref, specs.ts_s, specs.delay_samples,
                                sync_kp=sync[0], sync_ki=sync[1])[1]
    if not np.all(np.isfinite(th)):
        return math.inf, math.inf
    _, y, psi = path_from_angles(th, robot)
    return 1e3 * float(np.max(np.abs(y))), float(psi[-1])


@dataclass(frozen=True, repr=False)
class PointCertificate(Summary):
    """The specs, their headroom and the metrics at one plant of the box.

    Attributes
    ----------
    where : str
        ``corner (Km_min, Tm_max)``, ``point (Km=..., Tm=...)`` or ``refined (...)``.
    km, tm_s : float
    checks : tuple of SpecCheck
        ``judge_linear``'s three verdicts.
    headroom : dict
        ``stability``, ``ramp``, ``saturation``: normalised headroom (negative: fails).
    metrics : dict
        :data:`METRICS` plus ``phase_margin_deg``, ``gain_margin_db`` and
        ``final_heading_deg``.
    """

    where: str
    km: float
    tm_s: float
    checks: tuple[SpecCheck, ...]
    headroom: dict[str, float]
    metrics: dict[str, float]

    @property
    def passed(self) -> bool:
        """All three specs met here."""
        return all(c.passed for c in self.checks)

    @property
    def unstable(self) -> bool:
        """Whether the loop is unstable here (every headroom is then ``-inf``)."""
        return not self.checks[0].passed

    @property
    def smallest(self) -> tuple[str, float]:
        """``(spec, headroom)`` of the spec closest to failing here (stability if unstable)."""
        if self.unstable:
            return "stability", self.headroom["stability"]
        return min(self.headroom.items(), key=lambda kv: kv[1])

    def _summary_items(self) -> list[Item]:
        s, h = self.smallest
        return [Item("at", f"Km {self.km:.4g}, Tm {self.tm_s:.4g} s"),
                Item("verdict", "pass" if self.passed else "fail", False),
                Item("smallest headroom", f"{headroom_text(h, self.unstable)} ({s})")]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {"where": self.where, "km": self.km, "tm_s": self.tm_s, "passed": self.passed,
                "checks": [c.to_dict() for c in self.checks],
                "headroom": {k: _fin(v) for k, v in self.headroom.items()},
                "metrics": {k: _fin(v) for k, v in self.metrics.items()}}


#: The groups of metrics :func:`certify_point` can be limited to (``only``).
METRIC_GROUPS: dict[str, tuple[str, ...]] = {
    "tracking": ("tracking_peak_deg", "tracking_rms_deg"),
    "push": ("push_peak_deg", "push_settle_s"),
    "path": ("path_error_mm", "final_heading_deg"),
    "margins": ("phase_margin_deg", "gain_margin_db"),
}


def certify_point(controller: DiscreteController, km: float, tm_s: float,
                  specs: FeedbackSpecs, *, where: str = "", robot: RobotParams | None = None,
                  mismatch: float = 0.05, sync: tuple[float, float] = (0.0, 0.0),
                  metrics: bool = True, only: Collection[str] | None = None
                  ) -> PointCertificate:
    """Judge ``controller`` at one plant and measure the metrics (see the module docstring).

    ``only`` limits the metrics to some of :data:`METRIC_GROUPS` (``{"tracking"}``: the
    optimiser's search needs no margins, push or path); ``None`` measures them all.
    """
    groups = set(METRIC_GROUPS) if only is None else set(only)
    unknown = groups - set(METRIC_GROUPS)
    if unknown:
        raise ParameterError("only", sorted(unknown), f"must be among {list(METRIC_GROUPS)}")
    robot = robot or RobotParams()
    loop = SampledLoop(controller, float(km), float(tm_s), specs.ts_s, specs.delay_samples)
    checks = judge_linear(loop, specs)
    st, ramp, sat = checks
    g = loop.gain_limit
    head = {
        "stability": (1.0 - 1.0 / g if g > 0 else -math.inf) if st.passed else -math.inf,
        "ramp": ramp.relative_margin if ramp.status != "not meaningful" else -math.inf,
        "saturation": sat.relative_margin if sat.status != "not meaningful" else -math.inf,
    }
    met: dict[str, float] = {}
    if metrics:
        if st.passed:
            if "tracking" in groups:
                t, r = triangle_reference(specs.ts_s, specs.speed_deg_s,
                                          specs.sq_wave_freq_hz, specs.periods)
                _, y = loop.respond(r)
                err = r - y
                met["tracking_peak_deg"] = float(np.max(np.abs(err)))
                met["tracking_rms_deg"] = float(np.sqrt(np.mean(err**2)))
            if "push" in groups:
                tau, dur = _largest_push(robot)
                _, peak, settle = push_response(loop, tau / torque_per_pct(robot), dur)
                met["push_peak_deg"], met["push_settle_s"] = peak, settle
            if "path" in groups:
                met["path_error_mm"], met["final_heading_deg"] = _straight_run(
                    controller, km, tm_s, specs, mismatch, robot, sync)
            if "margins" in groups:
                m = loop.margins()
                met["phase_margin_deg"], met["gain_margin_db"] = (m.phase_margin_deg,
                                                                  m.gain_margin_db)
        else:
            bad = {k: math.inf for k in (*METRICS, "final_heading_deg")} | {
                "phase_margin_deg": -math.inf, "gain_margin_db": -math.inf}
            met = {k: v for k, v in bad.items()
                   if any(k in METRIC_GROUPS[g] for g in groups)}
    return PointCertificate(where or f"point (Km={km:.4g}, Tm={tm_s:.4g} s)", float(km),
                            float(tm_s), checks, head, met)


@dataclass(frozen=True, repr=False)
class Certificate(Summary):
    """A controller certified over a box: verdicts, headroom and metrics, worst cases named.

    Attributes
    ----------
    controller : DiscreteController
    design : FamilyDesign or None
        The family design it came from, if any.
    ranges : ModelRanges
    specs : FeedbackSpecs
    points : tuple of PointCertificate
        The grid (corners first), then the refined point if the search found a lower one.
    mismatch : float
        Relative Km difference of the straight run.
    """

    controller: DiscreteController
    design: FamilyDesign | None
    ranges: ModelRanges
    specs: FeedbackSpecs
    points: tuple[PointCertificate, ...]
    mismatch: float = 0.05
    sync: tuple[float, float] = field(default=(0.0, 0.0))

    @property
    def passed(self) -> bool:
        """All specs met at every point (grid and refined)."""
        return all(p.passed for p in self.points)

    @property
    def worst(self) -> PointCertificate:
        """The point with the smallest headroom on any spec."""
        return min(self.points, key=lambda p: p.smallest[1])

    @property
    def min_headroom(self) -> float:
        """The smallest normalised headroom over the box and the three specs."""
        return self.worst.smallest[1]

    @property
    def binding(self) -> str:
        """The spec with the smallest headroom (``stability``, ``ramp`` or ``saturation``)."""
        return self.worst.smallest[0]

    def headroom(self, spec: str) -> tuple[float, str]:
        """``(smallest headroom, where)`` of one spec over the box."""
        p = min(self.points, key=lambda p: p.headroom[spec])
        return p.headroom[spec], p.where

    @property
    def unstable(self) -> bool:
        """Whether the loop is unstable at some point of the box."""
        return any(p.unstable for p in self.points)

    def headroom_text(self, spec: str) -> str:
        """One spec's smallest headroom as printed: ``x % at where`` or ``unstable at where``."""
        p = min(self.points, key=lambda p: p.headroom[spec])
        return f"{headroom_text(p.headroom[spec], p.unstable)} at {p.where}"

    def worst_metric(self, name: str) -> tuple[float, str]:
        """``(largest value, where)`` of a metric over the box (``phase_margin_deg`` and
        ``gain_margin_db``: the smallest)."""
        pts = [p for p in self.points if name in p.metrics]
        if not pts:
            return math.nan, ""
        pick = min if name in ("phase_margin_deg", "gain_margin_db") else max
        p = pick(pts, key=lambda p: p.metrics[name])
        return p.metrics[name], p.where

    def _summary_items(self) -> list[Item]:
        label = self.design.family if self.design is not None else "C(z)"
        if self.design is not None and hasattr(self.design, "kind"):
            label = self.design.kind
        tr, _ = self.worst_metric("tracking_rms_deg")
        pm, _ = self.worst_metric("phase_margin_deg")
        return [Item("controller", label, False),
                Item("verdict", "passes the box" if self.passed else "fails the box", False),
                Item("smallest headroom", f"{headroom_text(self.min_headroom, self.worst.unstable)}"
                                          f" ({self.binding}) at {self.worst.where}"),
                Item("worst PM", f"{num(pm)} deg"),
                Item("worst tracking RMS", f"{num(tr)} deg"),
                Item("at", f"Ts {ms(self.specs.ts_s)}, delay {self.specs.delay_samples}")]

    def _detail_items(self) -> list[Item]:
        out = [Item(f"{s} headroom", self.headroom_text(s)) for s in HEADROOM_SPECS]
        out += [Item(m, f"{num(self.worst_metric(m)[0])} {u} at {self.worst_metric(m)[1]}")
                for m, u in METRICS.items()]
        return out + [Item("points", str(len(self.points)))]

    def summary(self) -> dict[str, Any]:
        """The worst-case numbers only (the comparison's row)."""
        out: dict[str, Any] = {"passed": self.passed, "unstable": self.unstable,
                               "min_headroom": _fin(self.min_headroom),
                               "binding": self.binding, "worst_where": self.worst.where}
        for s in HEADROOM_SPECS:
            v, w = self.headroom(s)
            out[f"headroom_{s}"] = _fin(v)
            out[f"headroom_{s}_where"] = w
        for m in (*METRICS, "phase_margin_deg", "gain_margin_db"):
            v, w = self.worst_metric(m)
            out[m] = _fin(v)
            out[f"{m}_where"] = w
        return out

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (worst cases, then every point)."""
        c = self.controller
        return {
            "design": None if self.design is None else self.design.to_dict(),
            "controller": {"num_z": list(c.num), "den_z": list(c.den), "input": c.input,
                           "ff_num_z": list(c.ff_num), "aw_beta": c.aw_beta},
            "ranges": {k: getattr(self.ranges, k) for k in
                       ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
            "specs": self.specs.to_dict(), "mismatch": self.mismatch,
            "sync": {"kp": self.sync[0], "ki": self.sync[1]},
            "worst": self.summary(), "points": [p.to_dict() for p in self.points],
            "scope": "worst case over the (Km, Tm) box on the linear sampled-data model",
        }


def _smallest_at(controller: DiscreteController, km: float, tm: float,
                 specs: FeedbackSpecs) -> float:
    p = certify_point(controller, km, tm, specs, metrics=False)
    v = p.smallest[1]
    return v if math.isfinite(v) else -1e6


def certify_box(controller: DiscreteController | FamilyDesign, ranges: ModelRanges,
                specs: FeedbackSpecs | None = None, *, n: int = 5, refine: bool = True,
                robot: RobotParams | None = None, mismatch: float = 0.05,
                sync: tuple[float, float] = (0.0, 0.0), metrics: bool = True,
                only: Collection[str] | None = None) -> Certificate:
    """Certify a discrete controller (or a family design) over the box.

    Parameters
    ----------
    controller : DiscreteController or FamilyDesign
        A feedback law (``input="error"``, with or without feedforward) or a design, whose
        ``controller()`` is certified at ``specs.ts_s`` (its own ``ts_s`` must match).
    ranges : ModelRanges
        The box.
    specs : FeedbackSpecs, optional
        Specs, sampling period and delay (the handout's by default).
    n : int
        Grid points per axis (corners included).
    refine : bool
        Search inside the box from the grid's worst point for a lower smallest headroom.
    robot : RobotParams, optional
        Source of the push torque conversion, the push profile and the body (built-in robot).
    mismatch : float
        The straight run's relative Km difference between the wheels (0.05: 5 %).
    sync : (float, float)
        Synchronisation gains ``(kp, ki)`` for the straight run (0, 0: none).
    metrics : bool
        Measure the extra metrics (False: specs and headroom only, faster).
    only : collection of str, optional
        With ``metrics``: only these groups of :data:`METRIC_GROUPS` (``None``: all).

    Returns
    -------
    Certificate
    """
    specs = specs or FeedbackSpecs()
    design = controller if isinstance(controller, FamilyDesign) else None
    if design is not None:
        if not math.isclose(design.ts_s, specs.ts_s):
            raise ParameterError("ts_s", design.ts_s, f"the design's Ts differs from the "
                                 f"specs' {specs.ts_s} s")
        ctrl = design.controller()
    else:
        ctrl = controller
    if not isinstance(ctrl, DiscreteController) or ctrl.input != "error":
        raise ParameterError("controller", getattr(ctrl, "input", ctrl),
                             "certify needs a feedback controller (input='error')")
    check_positive("mismatch", mismatch, allow_zero=True)
    robot = robot or RobotParams()
    pts = [certify_point(ctrl, km, tm, specs, where=name, robot=robot, mismatch=mismatch,
                         sync=sync, metrics=metrics, only=only)
           for name, km, tm in box_points(ranges, n)]
    if refine and (ranges.km_max > ranges.km_min or ranges.tm_max_s > ranges.tm_min_s):
        start = min(pts, key=lambda p: p.smallest[1])
        lo = np.array([ranges.km_min, ranges.tm_min_s])
        span_ = np.array([ranges.km_max - ranges.km_min, ranges.tm_max_s - ranges.tm_min_s])
        span_[span_ == 0] = 1.0

        def f(x: np.ndarray) -> float:
            km, tm = lo + np.clip(x, 0.0, 1.0) * span_
            return _smallest_at(ctrl, float(km), float(tm), specs)

        x0 = (np.array([start.km, start.tm_s]) - lo) / span_
        res = minimize(f, x0, method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-7, "maxfev": 80,
                                "initial_simplex": [x0, np.clip(x0 + [0.1, 0], 0, 1) if
                                                    x0[0] < 0.9 else x0 - [0.1, 0],
                                                    np.clip(x0 + [0, 0.1], 0, 1) if
                                                    x0[1] < 0.9 else x0 - [0, 0.1]]})
        if res.fun < start.smallest[1] - 1e-9:
            km, tm = lo + np.clip(res.x, 0.0, 1.0) * span_
            pts.append(certify_point(ctrl, float(km), float(tm), specs,
                                     where=f"refined (Km={km:.4g}, Tm={tm:.4g} s)",
                                     robot=robot, mismatch=mismatch, sync=sync,
                                     metrics=metrics, only=only))
    return Certificate(ctrl, design, ranges, specs, tuple(pts), float(mismatch),
                       (float(sync[0]), float(sync[1])))


# the old name said neither over what nor against what (validate has a certificate too)
__getattr__ = aliases(__name__, {"certify": "design.certify:certify_box"})
