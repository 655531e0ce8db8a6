"""Cross-validation of a calibration: how the calibrated simulator predicts logs it never saw.

:func:`calibrate_and_cross_validate` fits one motor to all the logs given
(:func:`ev3drive.ident.calibrate.calibrate_logs`), replays every log on the result (the
in-sample figures), and, given several, refits leaving each log out in turn and replays the
left-out one (leave-one-out): the angle and speed fit figures of
:func:`ev3drive.ident.fidelity.replay_fidelity` for a log the fit did not see are what the
calibration predicts, the in-sample ones only what it explains.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ev3drive.display import Item, Summary, num
from ev3drive.ident.calibrate import Calibration, calibrate_logs
from ev3drive.ident.data import IdentData
from ev3drive.ident.fidelity import replay_fidelity
from ev3drive.model.params import RobotParams

__all__ = ["CrossValidation", "LogPrediction", "calibrate_and_cross_validate", "predict_log"]


@dataclass(frozen=True)
class LogPrediction:
    """One log replayed on a calibrated robot.

    Attributes
    ----------
    source : str
        The replayed log.
    fitted_on : tuple of str
        The logs the robot was calibrated on (the log itself among them: in-sample).
    angle_fit_pct, speed_fit_pct : float
        MATLAB ``compare``'s fit figure of the angle and of the speed, %.
    angle_rms_deg : float
    segment_note : str
        Why the log's replay has no segments, or "".
    """

    source: str
    fitted_on: tuple[str, ...]
    angle_fit_pct: float
    speed_fit_pct: float
    angle_rms_deg: float
    segment_note: str = ""

    @property
    def held_out(self) -> bool:
        """Whether the log was left out of the fit (a prediction)."""
        return self.source not in self.fitted_on

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"source": self.source, "fitted_on": list(self.fitted_on),
                "held_out": self.held_out, "angle_fit_pct": self.angle_fit_pct,
                "speed_fit_pct": self.speed_fit_pct, "angle_rms_deg": self.angle_rms_deg}


@dataclass(frozen=True, eq=False, repr=False)
class CrossValidation(Summary):
    """A joint calibration with its in-sample and leave-one-out replays.

    Attributes
    ----------
    calibration : Calibration
        The fit on every log.
    in_sample : tuple of LogPrediction
        Each log replayed on ``calibration``'s robot.
    left_out : tuple of LogPrediction
        Each log replayed on the robot fitted to the others (empty with one log).
    note : str
        Why there is no leave-one-out, or "".
    """

    calibration: Calibration
    in_sample: tuple[LogPrediction, ...]
    left_out: tuple[LogPrediction, ...]
    note: str

    def _summary_items(self) -> list[Item]:
        items = [Item("fit after", f"{num(self.calibration.fit_after_pct)} %")]
        if self.left_out:
            worst = min(p.angle_fit_pct for p in self.left_out)
            items.append(Item("worst left-out angle fit", f"{num(worst)} %"))
        return items

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the calibration's report with ``cross_validation``."""
        return {**self.calibration.to_dict(), "cross_validation": {
            "method": "leave-one-out" if self.left_out else "none",
            "note": self.note,
            "in_sample": [p.to_dict() for p in self.in_sample],
            "left_out": [p.to_dict() for p in self.left_out]}}


def predict_log(data: IdentData, robot: RobotParams, fitted_on: Sequence[str], *,
                wheel: int = 0, battery_v: float | None = None) -> LogPrediction:
    """Replay ``data`` on ``robot`` (on the log's battery, where given) and keep the figures."""
    rob = robot if battery_v is None else robot.with_battery(float(battery_v))
    fid = replay_fidelity(data, rob, wheel=wheel)
    return LogPrediction(data.source, tuple(fitted_on), fid.angle_fit_pct, fid.speed_fit_pct,
                         fid.angle_rms_deg, fid.segment_note)


def calibrate_and_cross_validate(
        datas: Sequence[IdentData], robot: RobotParams, *, wheel: int = 0,
        battery_v: Sequence[float | None] | None = None, preset: str = "lab",
        max_nfev: int = 400, cross_validate: bool = True) -> CrossValidation:
    """Calibrate on every log, replay each, and (several logs) leave each out in turn.

    Parameters
    ----------
    datas : sequence of IdentData
        Logs of one motor.
    robot : RobotParams
        The starting robot.
    wheel : int
        Column of every log.
    battery_v : sequence of float or None, optional
        Each log's battery voltage, V.
    preset : str
        The preset's name, for the parameter file.
    max_nfev : int
        Most evaluations of each least-squares fit.
    cross_validate : bool
        Leave-one-out with several logs (one more fit per log); False skips it, with a note.

    Returns
    -------
    CrossValidation
    """
    datas = list(datas)
    volts = list(battery_v) if battery_v is not None else [None] * len(datas)
    cal = calibrate_logs(datas, robot, wheel=wheel, battery_v=volts, preset=preset,
                         max_nfev=max_nfev)
    names = tuple(d.source for d in datas)
    # the calibrated robot carries the logs' battery only when they share one: each log is
    # replayed on its own (the start robot's where none was given)
    base = cal.robot.with_battery(robot.battery.open_circuit_v)
    inside = tuple(predict_log(d, base, names, wheel=wheel, battery_v=v)
                   for d, v in zip(datas, volts, strict=True))
    outs: list[LogPrediction] = []
    note = ""
    if len(datas) < 2:
        note = ("one log: nothing left to predict; replay another log of the motor with "
                "fidelity --params calibrated.toml --log FILE, or give several --log")
    elif not cross_validate:
        note = "leave-one-out skipped (--no-cross-validate)"
    else:
        for i, d in enumerate(datas):
            rest = [x for j, x in enumerate(datas) if j != i]
            rv = [v for j, v in enumerate(volts) if j != i]
            sub = calibrate_logs(rest, robot, wheel=wheel, battery_v=rv, preset=preset,
                                 max_nfev=max_nfev)
            outs.append(predict_log(d, sub.robot.with_battery(robot.battery.open_circuit_v),
                                    tuple(x.source for x in rest), wheel=wheel,
                                    battery_v=volts[i]))
    return CrossValidation(cal, inside, tuple(outs), note)
