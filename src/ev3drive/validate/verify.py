"""Validation of a controller on the detailed nonlinear robot, against the handout's three specs.

A controller is checked on two runs of the detailed robot (sampled at the lab's Ts, encoders in
integer degrees, int8 commands, battery sag, backlash, friction):

* **stable**: on the triangle reference (ThDotRef, SqWaveFreq) for two periods, the run does not
  diverge and the angle error stays below the reference's own amplitude (``ThDotRef / (2 f)``);
* **ramp error**: on a ramp of ThDotRef from rest, the mean angle error over the steady window
  (from 3 s to the end of a 6 s run) is below ``5 % x ThDotRef x 1 s``;
* **no saturation**: on the triangle reference, the controller output never exceeds 100 %; the
  first time and wheel it does are reported.

:func:`verify_robustness` repeats the checks over robot variations (battery level, mass, motor
spread) and a seeded random sample of N robots in two compiled batches.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.controllers import (
    DiscreteController,
    discrete_tf,
    open_loop_inverse,
    proportional,
)
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.model.signals import ramp, triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import SUMMARY
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate, simulate_batch

__all__ = [
    "ControllerKind",
    "SpecCheck",
    "Verification",
    "RobotVariant",
    "RobustnessResult",
    "make_controller",
    "verify",
    "verify_robustness",
    "sample_robots",
    "RAMP_DURATION_S",
    "RAMP_WINDOW_S",
]

ControllerKind = Literal["open-loop", "closed-loop"]
WHEELS = ("left", "right")
#: Ramp test: 6 s from rest, steady-state error averaged from 3 s on.
RAMP_DURATION_S = 6.0
RAMP_WINDOW_S = 3.0
#: Triangle test: two periods of the reference, statistics after the first second.
TRIANGLE_PERIODS = 2
TRIANGLE_WINDOW_S = 1.0


@dataclass(frozen=True)
class SpecCheck:
    """One spec checked on one wheel.

    Attributes
    ----------
    spec : {"stable", "ramp_error", "no_saturation"}
    wheel : {"left", "right"}
    measured, limit : float
        The measured value and the limit it must stay below, in ``unit``.
    unit : str
    passed : bool
    detail : str
        Context: where the worst value happened, the first saturation time, ...
    """

    spec: str
    wheel: str
    measured: float
    limit: float
    unit: str
    passed: bool
    detail: str = ""

    @property
    def margin(self) -> float:
        """``limit - measured``: positive when the spec passes (in ``unit``)."""
        return self.limit - self.measured

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict (infinite values as None)."""
        d = dataclasses.asdict(self)
        d["margin"] = self.margin
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


@dataclass(frozen=True, eq=False)
class Verification:
    """The three specs on the nominal detailed robot, per wheel, with the runs behind them."""

    controller: ControllerKind
    controller_left: DiscreteController
    controller_right: DiscreteController
    checks: tuple[SpecCheck, ...]
    triangle: SimResult
    ramp: SimResult

    @property
    def passed(self) -> bool:
        """True when every spec passes on both wheels."""
        return all(c.passed for c in self.checks)

    def failures(self) -> list[SpecCheck]:
        """The checks that failed."""
        return [c for c in self.checks if not c.passed]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (the runs are written separately as CSV)."""
        return {
            "controller": self.controller, "passed": self.passed,
            "controller_left": dataclasses.asdict(self.controller_left),
            "controller_right": dataclasses.asdict(self.controller_right),
            "checks": [c.to_dict() for c in self.checks],
        }


def make_controller(kind: ControllerKind, lab: LabParams, *, kc: float | None = None,
                    num: Sequence[float] | None = None, den: Sequence[float] | None = None
                    ) -> DiscreteController:
    """The controller to verify: Kc feedback, the lab's Tustin C_OL, or given coefficients.

    ``num``/``den`` (powers of z^-1) act on the reference for ``open-loop`` and on the error for
    ``closed-loop``; without them the lab's controllers are used (``kc`` or ``lab.kc``; C_OL from
    ``lab.km0``, ``lab.tm0_s``, ``lab.to_s``, ``lab.ts_s``).
    """
    if kind not in ("open-loop", "closed-loop"):
        raise ParameterError("controller", kind, "must be 'open-loop' or 'closed-loop'")
    if (num is None) != (den is None):
        raise ParameterError("num/den", (num, den), "give both numerator and denominator")
    if num is not None and den is not None:
        if kc is not None:
            raise ParameterError("kc", kc, "give either Kc or num/den, not both")
        return discrete_tf(list(num), list(den),
                           on="reference" if kind == "open-loop" else "error")
    if kind == "closed-loop":
        return proportional(lab.kc if kc is None else kc)
    if kc is not None:
        raise ParameterError("kc", kc, "Kc is for closed-loop; open-loop uses C_OL (Km0, Tm0, To)")
    return open_loop_inverse(lab.km0, lab.tm0_s, lab.to_s, lab.ts_s)


def _configs(kind: ControllerKind, controller: DiscreteController, robot: RobotParams,
             lab: LabParams, delay_samples: int, disturbance: bool) -> tuple[SimConfig, SimConfig]:
    mode = "open-loop" if kind == "open-loop" else "closed-loop"
    period = 1.0 / lab.sq_wave_freq_hz
    common = dict(mode=mode, robot=robot, lab=lab, delay_samples=delay_samples,
                  disturbance=disturbance, controller_left=controller,
                  controller_right=controller)
    n = round(TRIANGLE_PERIODS * period / lab.ts_s)
    tri = SimConfig(**common, duration_s=n * lab.ts_s,
                    reference=triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz),
                    error_window_start_s=TRIANGLE_WINDOW_S)
    rmp = SimConfig(**common, duration_s=RAMP_DURATION_S, reference=ramp(lab.thdot_ref_deg_s),
                    error_window_start_s=RAMP_WINDOW_S)
    return tri, rmp


def _limits(lab: LabParams, robot: RobotParams) -> dict[str, float]:
    return {
        "stable": lab.thdot_ref_deg_s / (2.0 * lab.sq_wave_freq_hz),
        "ramp_error": 0.05 * lab.thdot_ref_deg_s * 1.0,
        "no_saturation": robot.firmware.command_limit_pct,
    }


def _checks_from_summaries(tri: dict[str, float], rmp: dict[str, float],
                           limits: dict[str, float]) -> list[SpecCheck]:
    checks: list[SpecCheck] = []
    for w in WHEELS:
        diverged = bool(tri["diverged"]) or bool(rmp["diverged"])
        err = tri[f"max_abs_error_{w}_deg"]
        checks.append(SpecCheck(
            "stable", w, math.inf if diverged else err, limits["stable"], "deg",
            not diverged and err < limits["stable"],
            "diverged" if diverged else f"max |error| after {TRIANGLE_WINDOW_S:g} s on the "
            "triangle reference"))
        ramp_err = abs(rmp[f"mean_error_{w}_deg"]) if not diverged else math.inf
        checks.append(SpecCheck(
            "ramp_error", w, ramp_err, limits["ramp_error"], "deg",
            ramp_err < limits["ramp_error"],
            f"mean error from {RAMP_WINDOW_S:g} s to {RAMP_DURATION_S:g} s on the ramp "
            f"(max {rmp[f'max_abs_error_{w}_deg']:.1f} deg)"))
        peak = tri[f"max_abs_controller_{w}_pct"]
        t_sat = tri[f"first_saturation_{w}_s"]
        saturated = not math.isnan(t_sat)
        checks.append(SpecCheck(
            "no_saturation", w, peak, limits["no_saturation"], "%", not saturated,
            f"first saturation at {t_sat:.3f} s on the {w} wheel" if saturated
            else "peak |command| on the triangle reference"))
    return checks


def verify(kind: ControllerKind, *, robot: RobotParams | None = None,
           lab: LabParams | None = None, controller: DiscreteController | None = None,
           delay_samples: int = 0, disturbance: bool = False) -> Verification:
    """Check a controller on the nominal detailed robot.

    Parameters
    ----------
    kind : {"open-loop", "closed-loop"}
        Where the controller sits: on the reference, or on the angle error.
    robot, lab : optional
        The detailed robot and the lab parameters (defaults: the built-in robot and the script's
        values).
    controller : DiscreteController, optional
        Default: :func:`make_controller` of ``kind`` with ``lab``.
    delay_samples : int
        Computation delay, 0 or 1.
    disturbance : bool
        Run the checks with the wheel pushes on (SW5).

    Returns
    -------
    Verification
    """
    robot = robot or RobotParams()
    lab = lab or LabParams()
    controller = controller or make_controller(kind, lab)
    tri_cfg, ramp_cfg = _configs(kind, controller, robot, lab, delay_samples, disturbance)
    tri, rmp = simulate(tri_cfg), simulate(ramp_cfg)
    checks = _checks_from_summaries(tri.summary, rmp.summary, _limits(lab, robot))
    return Verification(kind, controller, controller, tuple(checks), tri, rmp)


# --- robustness ----------------------------------------------------------------------------

_MOTOR_SPREAD = ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2", "coulomb_n_m")


@dataclass(frozen=True)
class RobotVariant:
    """One robot of a robustness study: its label and the parameters that differ."""

    label: str
    values: dict[str, float]


def sample_robots(n: int, seed: int, robot: RobotParams | None = None, *,
                  spread: float = 0.05) -> list[RobotVariant]:
    """Structured variations plus ``n`` random robots drawn with ``seed``.

    Structured: battery at 7.0 and 8.2 V, mass 0.7 and 1.3 kg, identical motors, doubled
    left/right spread. Random: battery uniform in [7.0, 8.2] V, mass in [0.7, 1.3] kg, each motor's
    resistance, back-EMF constant and inertia within +/-``spread`` and Coulomb friction within
    +/-``4 spread`` of the built-in values (numpy PCG64 generator, so a seed reproduces them).
    """
    if n < 0:
        raise ParameterError("robots", n, "must be >= 0")
    check_positive("spread", spread, allow_zero=True)
    robot = robot or RobotParams()
    base = {f"robot.{s}.{f}": getattr(getattr(robot, s), f)
            for s in WHEELS for f in _MOTOR_SPREAD}
    same = {f"robot.right.{f}": getattr(robot.left, f) for f in _MOTOR_SPREAD}
    doubled = {}
    for f in _MOTOR_SPREAD:
        lo, ro = getattr(robot.left, f), getattr(robot.right, f)
        mid = 0.5 * (lo + ro)
        doubled[f"robot.left.{f}"] = mid + 2 * (lo - mid)
        doubled[f"robot.right.{f}"] = mid + 2 * (ro - mid)
    variants = [
        RobotVariant("nominal", {}),
        RobotVariant("battery 7.0 V", {"battery_v": 7.0}),
        RobotVariant("battery 8.2 V", {"battery_v": 8.2}),
        RobotVariant("mass 0.7 kg", {"mass_kg": 0.7}),
        RobotVariant("mass 1.3 kg", {"mass_kg": 1.3}),
        RobotVariant("identical motors", same),
        RobotVariant("doubled motor spread", doubled),
    ]
    rng = np.random.Generator(np.random.PCG64(seed))
    for i in range(n):
        v: dict[str, float] = {"battery_v": float(rng.uniform(7.0, 8.2)),
                               "mass_kg": float(rng.uniform(0.7, 1.3))}
        for key, val in base.items():
            s = 4 * spread if key.endswith("coulomb_n_m") else spread
            v[key] = float(val * rng.uniform(1 - s, 1 + s))
        variants.append(RobotVariant(f"random #{i} (seed {seed})", v))
    return variants


@dataclass(frozen=True, eq=False)
class RobustnessResult:
    """The three specs over many robots.

    Attributes
    ----------
    variants : list of RobotVariant
    checks : list of list of SpecCheck
        ``checks[i]`` for ``variants[i]``.
    """

    variants: list[RobotVariant]
    checks: list[list[SpecCheck]]

    @property
    def passed(self) -> bool:
        """True when every robot passes every spec."""
        return all(c.passed for cs in self.checks for c in cs)

    @property
    def n_failed(self) -> int:
        """Number of robots with at least one failed spec."""
        return sum(not all(c.passed for c in cs) for cs in self.checks)

    def worst(self) -> dict[str, tuple[SpecCheck, RobotVariant]]:
        """For each spec, the check with the smallest relative margin and its robot."""
        out: dict[str, tuple[SpecCheck, RobotVariant]] = {}
        for cs, v in zip(self.checks, self.variants, strict=True):
            for c in cs:
                rel = c.margin / c.limit if math.isfinite(c.margin) else -math.inf
                best = out.get(c.spec)
                if best is None or rel < best[0].margin / best[0].limit:
                    out[c.spec] = (c, v)
        return out

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: counts and the worst case per spec with its robot."""
        return {
            "robots": len(self.variants), "failed": self.n_failed, "passed": self.passed,
            "worst": {spec: {"check": c.to_dict(), "robot": v.label, "values": v.values}
                      for spec, (c, v) in self.worst().items()},
        }


def verify_robustness(kind: ControllerKind, *, n_robots: int = 100, seed: int = 0,
                      robot: RobotParams | None = None, lab: LabParams | None = None,
                      controller: DiscreteController | None = None, delay_samples: int = 0,
                      disturbance: bool = False, spread: float = 0.05) -> RobustnessResult:
    """Check a controller over :func:`sample_robots` in two compiled batches (no traces kept).

    Returns
    -------
    RobustnessResult
    """
    robot = robot or RobotParams()
    lab = lab or LabParams()
    controller = controller or make_controller(kind, lab)
    variants = sample_robots(n_robots, seed, robot, spread=spread)
    tri_cfg, ramp_cfg = _configs(kind, controller, robot, lab, delay_samples, disturbance)
    keys = sorted({k for v in variants for k in v.values})
    defaults = _defaults(robot)
    variations = {k: np.array([v.values.get(k, defaults[k]) for v in variants]) for k in keys}
    tri = simulate_batch(tri_cfg, variations, traces=False)
    rmp = simulate_batch(ramp_cfg, variations, traces=False)
    limits = _limits(lab, robot)
    checks = []
    for i in range(len(variants)):
        ts = dict(zip(SUMMARY, map(float, tri.summary[i]), strict=True))
        rs = dict(zip(SUMMARY, map(float, rmp.summary[i]), strict=True))
        checks.append(_checks_from_summaries(ts, rs, limits))
    return RobustnessResult(variants, checks)


def _defaults(robot: RobotParams) -> dict[str, float]:
    d = {"battery_v": robot.battery.open_circuit_v, "mass_kg": robot.body.mass_kg}
    for s in WHEELS:
        for f in _MOTOR_SPREAD:
            d[f"robot.{s}.{f}"] = getattr(getattr(robot, s), f)
    return d
