"""Export's on-brick timing check: the program's controller under the brick's loop timing.

:func:`on_brick_check` runs :func:`ev3drive.validate.verify.verify` (the one judge) on the
exported controller under :data:`ev3drive.sim.timing.ON_BRICK_TIMING` (passes of 6 +/- 1 ms with
1 % of 150 ms gaps; a late pass skips to the next grid sample, as the programs do), the check
the workshop reports. When it fails and the controller is one ev3drive can rebuild at another
period or gain (P = Kc; the lab's C_OL from Km0, Tm0, To), it looks for the nearest that passes:
the shortest Ts of :data:`TS_CANDIDATES_S` at the same gain, and the gain of
:data:`GAIN_FACTORS` x Kc nearest the exported one at the same Ts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ev3drive.export.spec import ExportSpec
from ev3drive.model.controllers import open_loop_inverse, proportional
from ev3drive.model.params import RobotParams
from ev3drive.sim.timing import ON_BRICK_TIMING, Timing

__all__ = ["TimingCheck", "on_brick_check", "TS_CANDIDATES_S", "GAIN_FACTORS"]

#: Periods tried for a suggestion, s (whole ms, as the Pybricks target needs, dividing the
#: 6 s ramp run).
TS_CANDIDATES_S = (0.006, 0.008, 0.010, 0.015, 0.020)
#: Gains tried for a suggestion, as factors of the exported Kc, nearest first.
GAIN_FACTORS = (0.95, 1.05, 0.9, 1.1, 0.85, 1.15, 0.8, 1.2, 0.75, 1.3, 0.7, 1.4, 0.6, 1.5, 0.5)


@dataclass(frozen=True)
class TimingCheck:
    """The on-brick timing check of an exported controller.

    Attributes
    ----------
    passed : bool
    failed : tuple of str
        The specs that fail (with their wheel), e.g. ``"3 no saturation, left"``.
    timing : str
        The schedule, as ``--timing`` writes it.
    ts_s, kc : float or None
        The shortest passing Ts at the same gain, the passing Kc nearest the exported one at the
        same Ts (None: none found, or the controller cannot be rebuilt).
    """

    passed: bool
    failed: tuple[str, ...]
    timing: str
    ts_s: float | None = None
    kc: float | None = None

    def text(self) -> str:
        """The note export prints."""
        if self.passed:
            return f"on-brick timing ({self.timing}): passes"
        s = (f"on-brick timing check fails ({self.timing}: passes of 6 +/- 1 ms, 1 % of them "
             f"150 ms gaps): {', '.join(self.failed)}")
        tips = []
        if self.ts_s is not None:
            tips.append(f"--Ts {self.ts_s:g} passes at the same gain")
        if self.kc is not None:
            tips.append(f"--kc {self.kc:.3g} passes at this Ts")
        if tips:
            return s + "; " + " and ".join(tips)
        return s + "; no Ts or gain ev3drive can rebuild passes: redesign, or keep the loop " \
            "free of gaps (`verify --timing replay:probe.csv` with the brick's own times)"


def _passes(spec: ExportSpec, robot: RobotParams, timing: Timing, *, ts: float | None = None,
            kc: float | None = None) -> tuple[bool, tuple[str, ...]]:
    from ev3drive.errors import ParameterError
    from ev3drive.specs.judge import SPEC_TITLES
    from ev3drive.validate.verify import verify_controller

    ctrl = spec.controller
    name = spec.design.get("name", "")
    try:
        lab = spec.lab if ts is None else dataclasses.replace(spec.lab, ts_s=ts)
        if kc is not None:
            ctrl = proportional(kc)
        elif ts is not None and name.startswith("open-loop inverse"):
            ctrl = open_loop_inverse(lab.km0, lab.tm0_s, lab.to_s, lab.ts_s)
    except ParameterError:  # a candidate the lab refuses (Ts >= To for C_OL): not a suggestion
        return False, ()
    kind = "closed-loop" if ctrl.input == "error" else "open-loop"
    robot = dataclasses.replace(robot, firmware=dataclasses.replace(
        robot.firmware, command_limit_pct=spec.command_limit_pct))
    v = verify_controller(kind, robot=robot, lab=lab, controller=ctrl,
                          delay_samples=spec.delay_samples, timing=timing,
                          sync=(spec.sync_kp, spec.sync_ki))
    return v.passed, tuple(f"{SPEC_TITLES[c.spec]}, {c.wheel}" for c in v.failures())


def on_brick_check(spec: ExportSpec, robot: RobotParams | None = None, *, seed: int = 0
                   ) -> TimingCheck:
    """Check ``spec``'s controller under on-brick timing and suggest a Ts or gain that passes.

    Parameters
    ----------
    spec : ExportSpec
    robot : RobotParams, optional
        The detailed robot (default: the built-in one).
    seed : int
        Seed of the jittered schedule.
    """
    robot = robot or RobotParams()
    timing = Timing("jitter", seed=seed, **ON_BRICK_TIMING)
    ok, failed = _passes(spec, robot, timing)
    if ok:
        return TimingCheck(True, (), timing.describe())
    name = spec.design.get("name", "")
    is_p = "Kc" in spec.design and name.startswith("proportional")
    rebuild_ts = is_p or name.startswith("open-loop inverse")
    ts_ok = next((ts for ts in TS_CANDIDATES_S if ts > spec.lab.ts_s and rebuild_ts
                  and _passes(spec, robot, timing, ts=ts)[0]), None)
    kc_ok = None
    if is_p:
        kc0 = float(spec.design["Kc"])
        kc_ok = next((kc0 * f for f in GAIN_FACTORS
                      if _passes(spec, robot, timing, kc=kc0 * f)[0]), None)
    return TimingCheck(False, failed, timing.describe(), ts_ok, kc_ok)
