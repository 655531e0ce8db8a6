"""Cross-validation of a calibration: how the calibrated simulator predicts logs it never saw.

:func:`calibrate_and_cross_validate` fits one motor to all the logs given
(:func:`ev3drive.ident.calibrate.calibrate_logs`), replays every log on the result (the
in-sample figures), and, given several, refits leaving each log out in turn and replays the
left-out one (leave-one-out): the angle and speed fit figures of
:func:`ev3drive.ident.fidelity.replay_fidelity` for a log the fit did not see are what the
calibration predicts, the in-sample ones only what it explains.

**One log of several tests** (its parts, :attr:`ev3drive.ident.data.IdentData.parts`: a
restart of its time, a rest between tests) is cross-validated part by part: each part is left
out in turn, the others fitted as the whole log is (unweighted, each from rest), and the part
replayed (leave-one-part-out).

**Joint against single** (three units or more, logs or parts): every unit is also fitted
alone and replayed on the others. A joint fit of the others that predicts a unit worse than
the best of them alone gets a note saying which unit dominates the joint fit (its share of
what fixes the parameters, :attr:`ev3drive.ident.calibrate.LogFit.information_share`) and how
the units are weighted: the joint fit is a compromise between units that disagree.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.display import Item, Summary, num
from ev3drive.errors import ParameterError
from ev3drive.ident.calibrate import Calibration, calibrate_logs, held_by_data
from ev3drive.ident.data import IdentData
from ev3drive.ident.fidelity import replay_fidelity
from ev3drive.model.params import RobotParams

__all__ = ["CrossValidation", "JointAgainstSingle", "LogPrediction",
           "calibrate_and_cross_validate", "extrapolation", "extrapolation_beyond",
           "predict_log"]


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
    extrapolation : str
        What the log exercises that the fit could not see (the parameters it held for want of
        such data, a command beyond the fitted logs' largest), or "": a prediction there
        rests on the preset's values.
    """

    source: str
    fitted_on: tuple[str, ...]
    angle_fit_pct: float
    speed_fit_pct: float
    angle_rms_deg: float
    segment_note: str = ""
    extrapolation: str = ""

    @property
    def held_out(self) -> bool:
        """Whether the log was left out of the fit (a prediction)."""
        return self.source not in self.fitted_on

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"source": self.source, "fitted_on": list(self.fitted_on),
                "held_out": self.held_out, "angle_fit_pct": self.angle_fit_pct,
                "speed_fit_pct": self.speed_fit_pct, "angle_rms_deg": self.angle_rms_deg,
                "extrapolation": self.extrapolation}


@dataclass(frozen=True)
class JointAgainstSingle:
    """A unit (log or part) predicted by the joint fit of the others and by each alone.

    Attributes
    ----------
    source : str
        The predicted unit.
    joint_pct : float
        Its angle fit figure predicted by the joint fit of the others (leave-one-out).
    best_single_pct : float
        The best of its predictions by one other unit alone.
    best_single : str
        That unit.
    dominant : str
        The unit with the largest information share in the joint fit of the others
        (:attr:`ev3drive.ident.calibrate.LogFit.information_share`).
    dominant_share : float
        That share, 0 to 1.
    best_single_share : float
        The best single unit's information share in that joint fit, 0 to 1.
    """

    source: str
    joint_pct: float
    best_single_pct: float
    best_single: str
    dominant: str
    dominant_share: float
    best_single_share: float = math.nan

    @property
    def joint_at_least_as_good(self) -> bool:
        """Whether the joint fit predicts it at least as well as the best single unit."""
        return self.joint_pct >= self.best_single_pct

    def note(self) -> str:
        """Why the joint fit does worse ("" when it does not)."""
        if self.joint_at_least_as_good:
            return ""
        return (f"{_short(self.source)}: the joint fit of the others predicts it at "
                f"{self.joint_pct:.2f} %, {_short(self.best_single)} alone at "
                f"{self.best_single_pct:.2f} %: the others disagree on the parameters and "
                f"the joint fit is their compromise ({_short(self.best_single)} carries "
                f"{100 * self.best_single_share:.0f} % of what fixes them, "
                f"{_short(self.dominant)} the most, {100 * self.dominant_share:.0f} %; each "
                "weighted by its angle's spread)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in self.__dict__.items()}
        return {**out, "joint_at_least_as_good": self.joint_at_least_as_good,
                "note": self.note()}


def _short(source: str) -> str:
    """A log's file name (a part keeps its ``part J (A-B s)``)."""
    head, sep, tail = source.partition(" part ")
    return head.replace("\\", "/").rsplit("/", 1)[-1] + sep + tail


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
    method : {"leave-one-out", "leave-one-part-out", "none"}
        The units left out: the logs, or the parts of one log.
    single : tuple of LogPrediction
        Three units or more: each unit replayed on the robot fitted to one other alone.
    joint_against_single : tuple of JointAgainstSingle
        Per unit, the joint fit of the others against the best single other.
    """

    calibration: Calibration
    in_sample: tuple[LogPrediction, ...]
    left_out: tuple[LogPrediction, ...]
    note: str
    method: str = "none"
    single: tuple[LogPrediction, ...] = ()
    joint_against_single: tuple[JointAgainstSingle, ...] = ()

    def notes(self) -> tuple[str, ...]:
        """Why a joint fit predicts a unit worse than one unit alone (one line each)."""
        return tuple(n for n in (c.note() for c in self.joint_against_single) if n)

    def _summary_items(self) -> list[Item]:
        items = [Item("fit after", f"{num(self.calibration.fit_after_pct)} %")]
        if self.left_out:
            worst = min(p.angle_fit_pct for p in self.left_out)
            items.append(Item("worst left-out angle fit", f"{num(worst)} %"))
        return items

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the calibration's report with ``cross_validation``."""
        return {**self.calibration.to_dict(), "cross_validation": {
            "method": self.method,
            "note": self.note,
            "in_sample": [p.to_dict() for p in self.in_sample],
            "left_out": [p.to_dict() for p in self.left_out],
            "single": [p.to_dict() for p in self.single],
            "joint_against_single": [c.to_dict() for c in self.joint_against_single]}}


def predict_log(data: IdentData, robot: RobotParams, fitted_on: Sequence[str], *,
                wheel: int = 0, battery_v: float | None = None,
                fitted: Sequence[IdentData] = ()) -> LogPrediction:
    """Replay ``data`` on ``robot`` (on the log's battery, where given) and keep the figures.

    ``fitted``, the logs the robot was calibrated on, gives the prediction's
    :attr:`LogPrediction.extrapolation`.
    """
    rob = robot if battery_v is None else robot.with_battery(float(battery_v))
    fid = replay_fidelity(data, rob, wheel=wheel)
    return LogPrediction(data.source, tuple(fitted_on), fid.angle_fit_pct, fid.speed_fit_pct,
                         fid.angle_rms_deg, fid.segment_note,
                         extrapolation(data, fitted, wheel) if fitted else "")


def extrapolation(data: IdentData, fitted: Sequence[IdentData], wheel: int = 0) -> str:
    """What ``data`` exercises that a calibration on ``fitted`` could not fit: the parameters
    the fitted logs' content held (:func:`ev3drive.ident.calibrate.held_by_data`) that this
    log's would fit, and a command beyond the fitted logs' largest ("" when neither, or when
    ``data`` is one of them)."""
    if data.source in {d.source for d in fitted}:
        return ""
    return extrapolation_beyond(data, held_by_data(fitted, wheel), max(
        float(np.max(np.abs(d.command_pct[:, wheel]))) for d in fitted), wheel)


def extrapolation_beyond(data: IdentData, held: Iterable[str], command_max_pct: float,
                         wheel: int = 0) -> str:
    """:func:`extrapolation` from what a calibration recorded of its logs
    (:attr:`ev3drive.ident.calibrate.Calibration.held_for_data` and ``command_max_pct``)."""
    mine = held_by_data([data], wheel)
    unseen = [n for n in held if n not in mine]
    top = float(np.max(np.abs(data.command_pct[:, wheel])))
    out = []
    if unseen:
        out.append(f"the fit held {', '.join(unseen)} at the preset's values (its logs could "
                   "not fit them), and this log exercises them")
    if math.isfinite(command_max_pct) and top > command_max_pct + 0.5:
        out.append(f"this log's command reaches {top:g} %, beyond the {command_max_pct:g} % "
                   "of the logs fitted")
    return "; ".join(out)


def calibrate_and_cross_validate(
        datas: Sequence[IdentData], robot: RobotParams, *, wheel: int = 0,
        battery_v: Sequence[float | None] | None = None, preset: str = "lab",
        max_nfev: int = 400, cross_validate: bool = True) -> CrossValidation:
    """Calibrate on every log, replay each, and leave each out in turn (several logs), or each
    part of the one log given (a log of several tests).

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
        Leave-one-out (one more fit per unit; with three units or more, one more again for
        the single fits); False skips it, with a note.

    Returns
    -------
    CrossValidation
    """
    datas = list(datas)
    volts = list(battery_v) if battery_v is not None else [None] * len(datas)
    cal = calibrate_logs(datas, robot, wheel=wheel, battery_v=volts, preset=preset,
                         max_nfev=max_nfev)
    # the calibrated robot carries the logs' battery only when they share one: each unit is
    # replayed on its own (the start robot's where none was given)
    base = cal.robot.with_battery(robot.battery.open_circuit_v)
    units, uvolts, method, note = datas, volts, "leave-one-out", ""
    if len(datas) == 1 and len(datas[0].parts) > 1:
        try:
            units = [datas[0].part_data(j) for j in range(len(datas[0].parts))]
            uvolts = volts * len(units)
            method = "leave-one-part-out"
        except ParameterError as exc:
            units, note = datas, (f"one log of {len(datas[0].parts)} parts, but a part alone "
                                  f"is not a log ({exc.reason}): nothing left to predict")
    names = tuple(d.source for d in units)
    inside = tuple(predict_log(d, base, names, wheel=wheel, battery_v=v)
                   for d, v in zip(units, uvolts, strict=True))
    weigh = method == "leave-one-out"  # the parts of one log weigh as in the whole log's fit
    if len(units) < 2:
        note = note or ("one log: nothing left to predict; replay another log of "
                        "the motor with fidelity --params calibrated.toml --log FILE, or give "
                        "several --log")
        return CrossValidation(cal, inside, (), note, "none")
    if not cross_validate:
        return CrossValidation(cal, inside, (), "leave-one-out skipped (--no-cross-validate)",
                               "none")

    def fitted(idx: list[int]) -> Calibration:
        return calibrate_logs([units[j] for j in idx], robot, wheel=wheel,
                              battery_v=[uvolts[j] for j in idx], preset=preset,
                              max_nfev=max_nfev, weigh=weigh)

    def replay(i: int, c: Calibration) -> LogPrediction:
        on = tuple(lg.source for lg in c.logs)
        return predict_log(units[i], c.robot.with_battery(robot.battery.open_circuit_v),
                           on, wheel=wheel, battery_v=uvolts[i],
                           fitted=[u for u in units if u.source in on])

    n = len(units)
    subs = [fitted([j for j in range(n) if j != i]) for i in range(n)]
    outs = tuple(replay(i, sub) for i, sub in enumerate(subs))
    single: list[LogPrediction] = []
    against: list[JointAgainstSingle] = []
    if n >= 3:
        alone = [fitted([j]) for j in range(n)]
        single = [replay(i, alone[j]) for j in range(n) for i in range(n) if i != j]
        for i, sub in enumerate(subs):
            best = max((p for p in single if p.source == names[i]),
                       key=lambda p: p.angle_fit_pct)
            dom = max(sub.logs, key=lambda lg: lg.information_share)
            mine = next(lg for lg in sub.logs if lg.source == best.fitted_on[0])
            against.append(JointAgainstSingle(names[i], outs[i].angle_fit_pct,
                                              best.angle_fit_pct, best.fitted_on[0],
                                              dom.source, dom.information_share,
                                              mine.information_share))
    return CrossValidation(cal, inside, outs, note, method, tuple(single), tuple(against))
