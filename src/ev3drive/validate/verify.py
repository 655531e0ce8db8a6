"""Validation of a controller on the detailed nonlinear robot, against the handout's three specs.

A controller is checked on two runs of the detailed robot (sampled at the lab's Ts, encoders in
integer degrees, int8 commands, battery sag, backlash, friction), and the verdicts come from the
one judge, :func:`ev3drive.specs.judge.judge_robot`:

* the triangle reference (ThDotRef, SqWaveFreq) for two periods, then a hold of
  :data:`~ev3drive.specs.judge.HOLD_S` s: spec 1 (the motion converges: the error's
  peak-to-peak over the last :data:`~ev3drive.specs.judge.SETTLE_S` s stays within
  :data:`~ev3drive.specs.judge.SETTLE_BAND_DEG`; a limit cycle or divergence fails, named) and
  spec 3 (the controller output never passes 100 %; the first time and wheel are reported);
* a ramp of ThDotRef from rest for 6 s: spec 2 (mean error from 3 s below 5 % x ThDotRef x 1 s).

Specs 2 and 3 on a run that does not converge are "not meaningful" and do not pass.
:func:`verify_robustness` repeats the checks over robot variations (battery level, mass, motor
spread) and a seeded random sample of N robots in two compiled batches. This checks particular
robots; :mod:`ev3drive.design.proportional` certifies the worst case over a model box
(:data:`~ev3drive.specs.judge.SCOPE_NOTE`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from ev3drive._deprecated import aliases
from ev3drive.display import Item, PlotMixin, Summary, num, pair
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.controllers import (
    DiscreteController,
    discrete_tf,
    open_loop_inverse,
    proportional,
)
from ev3drive.model.params import FeedbackSpecs, LabParams, RobotParams
from ev3drive.model.signals import Signal, ramp, triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import SUMMARY
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate_batch
from ev3drive.sim.timing import Timing
from ev3drive.specs.judge import (
    HOLD_S,
    RAMP_DURATION_S,
    RAMP_WINDOW_S,
    SCOPE_NOTE,
    SETTLE_S,
    SPEC_TITLES,
    TRIANGLE_PERIODS,
    SpecCheck,
    judge_robot,
    worst_by_spec,
)


class RobotPopulation(Protocol):
    """What :func:`sample_robots` needs of a
    :class:`ev3drive.validate.population.RobotPopulation` (that module imports this one's
    robot ranges, so it is not imported here)."""

    def sample(self, n: int, seed: np.random.SeedSequence,
               robot: RobotParams | None = None) -> dict[str, np.ndarray]:
        """Draw ``n`` robots as batch variations."""
        ...

__all__ = [
    "ControllerKind",
    "SpecCheck",
    "Verification",
    "RobotVariant",
    "RobustnessResult",
    "make_controller",
    "verify_controller",
    "verify_robustness",
    "sample_robots",
    "triangle_run",
]

ControllerKind = Literal["open-loop", "closed-loop"]
WHEELS = ("left", "right")
#: Error statistics of the triangle run start after its first second (the start-up transient).
TRIANGLE_WINDOW_S = 1.0


def _controller_name(kind: str, c: DiscreteController) -> str:
    if len(c.num) == 1 and len(c.den) == 1:
        return f"Kc {c.num[0] / c.den[0]:.4g}" + ("" if c.input == "error" else " on the reference")
    order = max(len(c.num), len(c.den)) - 1
    return f"{'C_OL' if kind == 'open-loop' else 'C'}(z) of order {order}"


_STATUS = {"pass": "pass", "fail": "FAIL", "not meaningful": "not meaningful"}
#: What each spec's measured value is, in the reprs (spec 3 measures the controller output,
#: before the clamp, not the applied command).
_MEASURED = {"stable": "stable", "ramp_error": "ramp error",
             "no_saturation": "peak controller output"}


def _spec_items(checks: Sequence[SpecCheck]) -> list[Item]:
    """One item per spec with the wheels' values (left/right), the limit and the verdicts."""
    items = []
    for spec in ("stable", "ramp_error", "no_saturation"):
        cs = [c for c in checks if c.spec == spec]
        if not cs:
            continue
        if all(c.status == "not meaningful" for c in cs):  # its numbers are no evidence
            items.append(Item(_MEASURED[spec], "not meaningful"))
            continue
        status = "/".join(dict.fromkeys(_STATUS[c.status] for c in cs))
        items.append(Item(_MEASURED[spec], f"{pair([c.measured for c in cs])} {cs[0].unit} "
                                           f"(limit {num(cs[0].limit)}) {status}"))
    return items


@dataclass(frozen=True, eq=False, repr=False)
class Verification(Summary, PlotMixin):
    """The three specs on the nominal detailed robot, per wheel, with the runs behind them.

    ``repr`` gives the verdict and each spec's left/right values; ``.plot()`` the triangle and
    ramp runs' errors and commands against the limits.
    """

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

    def _summary_items(self) -> list[Item]:
        same = self.controller_left == self.controller_right
        name = (_controller_name(self.controller, self.controller_left) if same
                else "a controller per wheel")
        return [Item("controller", f"{name} on the detailed robot", False),
                Item("verdict", "PASS" if self.passed else "FAIL", False),
                *_spec_items(self.checks)]

    def _detail_items(self) -> list[Item]:
        return [Item(f"{SPEC_TITLES[c.spec]}, {c.wheel}", f"{c.status}: {c.detail}")
                for c in self.checks]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (the runs are written separately as CSV)."""
        return {
            "controller": self.controller, "passed": self.passed,
            "controller_left": dataclasses.asdict(self.controller_left),
            "controller_right": dataclasses.asdict(self.controller_right),
            "checks": [c.to_dict() for c in self.checks],
            "scope": "the detailed robot given (one robot, nominal)",
            "scope_note": SCOPE_NOTE,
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


def triangle_run(lab: LabParams) -> tuple[Signal, float]:
    """The reference and length, s, of the triangle run specs 1 and 3 are judged on.

    The lab's triangle (ThDotRef, SqWaveFreq) for
    :data:`~ev3drive.specs.judge.TRIANGLE_PERIODS` periods, then held still for
    :data:`~ev3drive.specs.judge.HOLD_S` s, both rounded to whole samples of ``lab.ts_s``
    (``export --reference triangle-hold`` runs it on the brick).
    """
    n_tri = round(TRIANGLE_PERIODS * (1.0 / lab.sq_wave_freq_hz) / lab.ts_s)
    n_hold = round(HOLD_S / lab.ts_s)
    return (triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz, hold_s=n_tri * lab.ts_s),
            (n_tri + n_hold) * lab.ts_s)


def _configs(kind: ControllerKind, controller: DiscreteController, robot: RobotParams,
             lab: LabParams, delay_samples: int, disturbance: bool,
             timing: Timing | None = None, sync: tuple[float, float] = (0.0, 0.0)
             ) -> tuple[SimConfig, SimConfig]:
    mode = "open-loop" if kind == "open-loop" else "closed-loop"
    common = dict(mode=mode, robot=robot, lab=lab, delay_samples=delay_samples,
                  disturbance=disturbance, controller_left=controller,
                  controller_right=controller, timing=timing, sync_kp=float(sync[0]),
                  sync_ki=float(sync[1]))
    reference, end = triangle_run(lab)
    tri = SimConfig(**common, duration_s=end, reference=reference,
                    error_window_start_s=TRIANGLE_WINDOW_S,
                    settle_window_start_s=end - SETTLE_S)
    rmp = SimConfig(**common, duration_s=RAMP_DURATION_S, reference=ramp(lab.thdot_ref_deg_s),
                    error_window_start_s=RAMP_WINDOW_S)
    return tri, rmp


def _judge(tri: dict[str, float], rmp: dict[str, float], lab: LabParams,
           robot: RobotParams) -> list[SpecCheck]:
    return judge_robot(tri, rmp, specs=FeedbackSpecs.from_lab(lab),
                       u_limit_pct=robot.firmware.command_limit_pct)


def verify_controller(kind: ControllerKind, *, robot: RobotParams | None = None,
                      lab: LabParams | None = None,
                      controller: DiscreteController | None = None, delay_samples: int = 0,
                      disturbance: bool = False, timing: Timing | None = None,
                      sync: tuple[float, float] = (0.0, 0.0)) -> Verification:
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
    timing : Timing, optional
        When the controller runs (:mod:`ev3drive.sim.timing`); default fixed Ts.
    sync : (float, float)
        The wheel synchronisation layer's ``(kp, ki)`` (:mod:`ev3drive.design.sync`); (0, 0):
        off. Closed loop only.

    Returns
    -------
    Verification
    """
    robot = robot or RobotParams()
    lab = lab or LabParams()
    controller = controller or make_controller(kind, lab)
    tri_cfg, ramp_cfg = _configs(kind, controller, robot, lab, delay_samples, disturbance,
                                 timing, sync)
    # a batch of one marks a diverged run instead of raising: divergence is a failed verdict
    tri, rmp = simulate_batch(tri_cfg).run(0), simulate_batch(ramp_cfg).run(0)
    checks = _judge(tri.summary, rmp.summary, lab, robot)
    return Verification(kind, controller, controller, tuple(checks), tri, rmp)


# --- robustness ----------------------------------------------------------------------------

_MOTOR_SPREAD = ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2", "coulomb_n_m")


@dataclass(frozen=True, repr=False)
class RobotVariant(Summary):
    """One robot of a robustness study: its label and the parameters that differ."""

    label: str
    values: dict[str, float]

    def _summary_items(self) -> list[Item]:
        return [Item("label", self.label, False),
                Item("values changed", str(len(self.values)))]

    def _detail_items(self) -> list[Item]:
        return [Item(k, num(v, 4)) for k, v in self.values.items()]


#: The robot population of :func:`sample_robots`: battery open-circuit voltage, V, and mass, kg.
ROBOT_BATTERY_V: tuple[float, float] = (7.0, 8.2)
ROBOT_MASS_KG: tuple[float, float] = (0.7, 1.3)


def sample_robots(n: int, seed: int, robot: RobotParams | None = None, *,
                  spread: float = 0.05, population: RobotPopulation | None = None
                  ) -> list[RobotVariant]:
    """Structured variations plus ``n`` random robots drawn with ``seed``.

    Structured: battery at 7.0 and 8.2 V, mass 0.7 and 1.3 kg, identical motors, doubled
    left/right spread. Random: battery uniform in [7.0, 8.2] V, mass in [0.7, 1.3] kg, each motor's
    resistance, back-EMF constant and inertia within +/-``spread`` and Coulomb friction within
    +/-``4 spread`` of the built-in values (numpy PCG64 generator, so a seed reproduces them).
    With a ``population`` (:mod:`ev3drive.validate.population`, e.g. the ``bench`` preset's),
    the random robots are drawn from it instead (seeded by ``SeedSequence(seed)``).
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
    (b_lo, b_hi), (m_lo, m_hi) = ROBOT_BATTERY_V, ROBOT_MASS_KG
    variants = [
        RobotVariant("nominal", {}),
        RobotVariant(f"battery {b_lo:.1f} V", {"battery_v": b_lo}),
        RobotVariant(f"battery {b_hi:.1f} V", {"battery_v": b_hi}),
        RobotVariant(f"mass {m_lo:.1f} kg", {"mass_kg": m_lo}),
        RobotVariant(f"mass {m_hi:.1f} kg", {"mass_kg": m_hi}),
        RobotVariant("identical motors", same),
        RobotVariant("doubled motor spread", doubled),
    ]
    if population is not None:
        if n:
            draws = population.sample(n, np.random.SeedSequence(seed), robot)
            for i in range(n):
                variants.append(RobotVariant(f"random #{i} (seed {seed})",
                                             {k: float(v[i]) for k, v in draws.items()}))
        return variants
    rng = np.random.Generator(np.random.PCG64(seed))
    for i in range(n):
        v: dict[str, float] = {"battery_v": float(rng.uniform(b_lo, b_hi)),
                               "mass_kg": float(rng.uniform(m_lo, m_hi))}
        for key, val in base.items():
            s = 4 * spread if key.endswith("coulomb_n_m") else spread
            v[key] = float(val * rng.uniform(1 - s, 1 + s))
        variants.append(RobotVariant(f"random #{i} (seed {seed})", v))
    return variants


@dataclass(frozen=True, eq=False, repr=False)
class RobustnessResult(Summary, PlotMixin):
    """The three specs over many robots.

    ``repr`` gives the count of failed robots and the tightest robot per spec; ``.plot()`` the
    distribution of each spec's value over the robots.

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
        """For each spec, the check with the smallest relative margin (failures first) and its
        robot."""
        out: dict[str, tuple[SpecCheck, RobotVariant]] = {}
        for cs, v in zip(self.checks, self.variants, strict=True):
            for spec, c in worst_by_spec(cs).items():
                best = out.get(spec)
                if best is None or (c.passed, c.relative_margin) < (best[0].passed,
                                                                    best[0].relative_margin):
                    out[spec] = (c, v)
        return out

    def _summary_items(self) -> list[Item]:
        items = [Item("robots", f"{len(self.variants)} robots", False),
                 Item("failed", str(self.n_failed))]
        for spec, (c, v) in self.worst().items():
            if spec == "stable" and c.passed:
                continue  # reversals at rest say little; shown in the table
            verdict = "" if c.passed else f" {_STATUS[c.status]}"
            items.append(Item(f"tightest {_MEASURED[spec]}",
                              f"{num(c.measured)} {c.unit}{verdict} ({v.label})"))
        return items

    def _detail_items(self) -> list[Item]:
        return [Item(f"worst {SPEC_TITLES[spec]}",
                     f"{c.status}: {num(c.measured)} {c.unit} (limit {num(c.limit)}) on the "
                     f"{c.wheel} wheel of {v.label}") for spec, (c, v) in self.worst().items()]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: counts and the worst case per spec with its robot."""
        return {
            "robots": len(self.variants), "failed": self.n_failed, "passed": self.passed,
            "scope": f"{len(self.variants)} detailed robots (structured and seeded random)",
            "worst": {spec: {"check": c.to_dict(), "robot": v.label, "values": v.values}
                      for spec, (c, v) in self.worst().items()},
        }


def verify_robustness(kind: ControllerKind, *, n_robots: int = 100, seed: int = 0,
                      robot: RobotParams | None = None, lab: LabParams | None = None,
                      controller: DiscreteController | None = None, delay_samples: int = 0,
                      disturbance: bool = False, spread: float = 0.05,
                      timing: Timing | None = None,
                      population: RobotPopulation | None = None,
                      sync: tuple[float, float] = (0.0, 0.0)) -> RobustnessResult:
    """Check a controller over :func:`sample_robots` in two compiled batches (no traces kept).

    ``population``: draw the random robots from it (:func:`sample_robots`).

    ``timing`` (:mod:`ev3drive.sim.timing`) is the controller's schedule of every robot's runs;
    ``sync`` the synchronisation layer's ``(kp, ki)`` on every robot (as in
    :func:`verify_controller`).

    Returns
    -------
    RobustnessResult
    """
    robot = robot or RobotParams()
    lab = lab or LabParams()
    controller = controller or make_controller(kind, lab)
    variants = sample_robots(n_robots, seed, robot, spread=spread, population=population)
    tri_cfg, ramp_cfg = _configs(kind, controller, robot, lab, delay_samples, disturbance,
                                 timing, sync)
    keys = sorted({k for v in variants for k in v.values})
    defaults = _defaults(robot)
    for k in keys:  # a population may vary any motor field (a speed factor's)
        if k not in defaults:
            _, side, f = k.split(".")
            defaults[k] = float(getattr(getattr(robot, side), f))
    variations = {k: np.array([v.values.get(k, defaults[k]) for v in variants]) for k in keys}
    tri = simulate_batch(tri_cfg, variations, traces=False)
    rmp = simulate_batch(ramp_cfg, variations, traces=False)
    checks = []
    for i in range(len(variants)):
        ts = dict(zip(SUMMARY, map(float, tri.summary[i]), strict=True))
        rs = dict(zip(SUMMARY, map(float, rmp.summary[i]), strict=True))
        checks.append(_judge(ts, rs, lab, robot))
    return RobustnessResult(variants, checks)


def _defaults(robot: RobotParams) -> dict[str, float]:
    d = {"battery_v": robot.battery.open_circuit_v, "mass_kg": robot.body.mass_kg}
    for s in WHEELS:
        for f in _MOTOR_SPREAD:
            d[f"robot.{s}.{f}"] = getattr(getattr(robot, s), f)
    return d


# the function was called like its module (verify.verify)
__getattr__ = aliases(__name__, {"verify": "validate.verify:verify_controller"})
