"""Grey-box calibration: the detailed robot's motor parameters fitted to a real log.

:func:`calibrate_log` lifts the robot of a preset (:func:`ev3drive.ident.bench.free_motor_robot`:
the public logs are of free motors), drives it with the log's own command sequence between the
log's own time stamps (:func:`ev3drive.sim.replay.replay_commands`), and fits by bounded least
squares (:func:`scipy.optimize.least_squares`) the angle of the simulated motor to the encoder:

==========================  =================  ==============================================
parameter                   fitted as          what in the data sets it
==========================  =================  ==============================================
``ke_v_s_rad``              log                the steady speed, ``~ V d / Ke``
``inertia_kg_m2``           log                the time constant ``J R / (eta Ke^2 + b R)``
``coulomb_n_m``             log                the speed lost at low commands (the dead zone)
``static_friction_n_m``     ratio to Coulomb   the delay before a start from rest
``pwm_offset_pct``          value, 0 to 30 %   the duty the driver adds (lms2012 +5 %; ev3dev
                                               passes the duty through); the slope follows,
                                               ``1 - offset / 100``, so 100 % stays 100 %
``reverse_gain``            value, 0.5 to 1.5  forward against reverse speed (only when the
                                               command takes both signs)
==========================  =================  ==============================================

**Held, and why** (the identifiability the data cannot give): the armature resistance ``R``
enters a free motor only through ``eta Ke / (R J)`` (acceleration per volt) and
``J R / (eta Ke^2)`` (time constant) once the inductance's 1 ms has passed, that is through the
product ``R J`` (with ``Ke``): ``R`` and ``J`` cannot be told apart, so ``R`` keeps the preset's
value and ``J`` absorbs the product. The viscous friction ``b`` adds to the back-EMF damping
``eta Ke^2 / R`` (about 0.024 N m s/rad against b = 1e-4): it moves the fit by less than the
encoder's 1 degree. The battery voltage is the preset's (7.4 V): the data fix ``V / Ke``, so a
different battery rescales ``Ke``. The gear efficiency sits in the same products as ``R``.

Intervals are 95 % Student t with Newey-West standard errors (the residual of an angle fit is
strongly autocorrelated; :func:`ev3drive.ident.fit._newey_west_cov`), propagated through the
log and ratio parametrisations and cut to each parameter's range. They are **conditional on
the held parameters** (:attr:`Calibration.conditional_on` names them with their values):
another preset's resistance or battery moves Ke by more than its interval. A parameter that
ends on a bound of its range has no interval (the curvature there says nothing about the
spread): it reports the bound (:meth:`CalibratedParameter.interval_text`).

Friction (Coulomb, static, and the driver's offset it trades with) is fitted only when the
logs hold data to fit it from, detected from the data: two command levels or more (the speed
lost at the lower one) or a reversal (the measured motor turning both ways within a part, at
more than 20 deg/s each way); otherwise it is held with a note saying so.

Several logs of one motor (:func:`calibrate_logs`) are fitted jointly: each is its own
experiment (its own start from rest, its own battery where given), and each log's residual is
divided by the spread of its measured angle, ``||y - mean(y)||``, so the fit minimises the sum
of the logs' ``(1 - fit / 100)^2`` and a long or wide log does not drown a short one.

**What the logs cannot identify is held**: the fitted set's collinearity index (Brun et al.,
:data:`GAMMA_MAX`: the sensitivities of the angle to each parameter, scaled to unit length) is
computed at the start and again at the fit's end; above :data:`GAMMA_MAX` the parameter whose
removal leaves the most identifiable set (never Ke or the inertia, :data:`PRIMARY`) is held at
the start's value and the rest refitted, one at a time (:class:`Unidentifiable` says which, with
the index and the parameters it trades with). A slow sine fitted with all six let the driver's
offset trade with friction, Ke and inertia along a direction it does not see, and predicted a
faster sine of the same motor badly; holding the Coulomb friction it cannot identify predicts it.

The **identifiability diagnostics** are the correlation of the
estimates (pairs above :data:`CORRELATED` are named: the data trade one for the other) and a
parameter on a bound of its range.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize

from ev3drive.display import Item, Summary, num
from ev3drive.errors import ParameterError
from ev3drive.ident.bench import free_motor_robot
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import _newey_west_cov, t_quantile_975
from ev3drive.ident.response import fit_percent
from ev3drive.model.params import RobotParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.replay import replay_commands

__all__ = ["CORRELATED", "GAMMA_MAX", "CalibratedParameter", "Calibration", "LogFit",
           "Unidentifiable", "calibrate_log", "calibrate_logs", "held_by_data",
           "replay_residual", "simulate_log"]

#: Estimates whose correlation exceeds this in magnitude are reported as not separated.
CORRELATED = 0.95
#: The largest collinearity index of the fitted parameters (Brun, Reichert and Kuensch,
#: "Practical identifiability analysis of large environmental simulation models", Water
#: Resources Research 37(4), 2001, who take 10 to 15): above it a change of one parameter's
#: effect on the angle can be undone to within 1 / GAMMA_MAX (under 7 %) by the others, and
#: the data do not fix the set.
GAMMA_MAX = 15.0
#: Always fitted (unless the data's content holds them): the speed scale and the time
#: constant every log of a moving motor fixes; a set above GAMMA_MAX holds one of the others
#: (friction, the driver's offset, the reverse gain: corrections to them).
PRIMARY = ("ke_v_s_rad", "inertia_kg_m2")
#: Longest RK4 sub-step of the replay, s: a free motor's wheel on its gear contact is the
#: stiffest mode (:mod:`ev3drive.ident.bench` runs it at Ts / 8 for the same reason).
H_MAX_S = 0.625e-3
#: The fitted parameters: name, where it lives, parametrisation, bounds (in the parametrised
#: space; ``None``: free).
_PARAMS: tuple[tuple[str, str, str, tuple[float, float]], ...] = (
    ("ke_v_s_rad", "motor", "log", (math.log(0.05), math.log(5.0))),
    ("inertia_kg_m2", "motor", "log", (math.log(1e-5), math.log(0.1))),
    ("coulomb_n_m", "motor", "log", (math.log(1e-4), math.log(0.5))),
    ("static_friction_n_m", "motor", "ratio", (1.0, 5.0)),
    ("pwm_offset_pct", "firmware", "value", (0.0, 30.0)),
    ("reverse_gain", "motor", "value", (0.5, 1.5)),
)
#: What the calibration holds, with the reason (the module docstring's).
HELD: dict[str, str] = {
    "resistance_ohm": "enters a free motor only as R J (with Ke): not separable from the "
                      "inertia, which absorbs the product",
    "viscous_n_m_s_rad": "adds to the back-EMF damping eta Ke^2 / R, about 240 times larger: "
                         "below the encoder's resolution",
    "gear_efficiency": "in the same products as R",
    "open_circuit_v": "the data fix V / Ke: another battery rescales Ke",
}


@dataclass(frozen=True)
class CalibratedParameter:
    """One fitted parameter: start (the preset's), estimate and 95 % interval.

    ``ci95`` is conditional on the held parameters (:attr:`Calibration.conditional_on`); a
    parameter on a bound of its range has ``bound`` (the bound's value) and no interval
    (:meth:`interval_text`): the curvature there says nothing about the spread.
    """

    name: str
    start: float
    value: float
    ci95: tuple[float, float]
    at_bound: bool
    bound: float | None = None

    def interval_text(self) -> str:
        """``[lo, hi]``, or ``at bound <value>`` for a parameter on its bound."""
        if self.at_bound:
            return f"at bound {self.bound:.4g}" if self.bound is not None else "at bound"
        return f"[{self.ci95[0]:.4g}, {self.ci95[1]:.4g}]"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``ci95`` None at a bound)."""
        return {"name": self.name, "start": self.start, "value": self.value,
                "ci95": None if self.at_bound else list(self.ci95),
                "at_bound": self.at_bound, "bound": self.bound}


@dataclass(frozen=True)
class Unidentifiable:
    """A parameter held because the logs cannot identify it beside the others.

    Attributes
    ----------
    name : str
    gamma : float
        The collinearity index of the fitted set it was taken from (above
        :data:`GAMMA_MAX`): its effect on the angle is matched to ``1 / gamma`` by the others.
    partners : tuple of str
        The parameters it trades with (the direction the data do not see).
    """

    name: str
    gamma: float
    partners: tuple[str, ...]

    def reason(self) -> str:
        """Why it is held, with the numbers."""
        with_ = " and ".join(self.partners) or "the others"
        verb = "undoes" if len(self.partners) == 1 else "undo"
        return (f"not identifiable from these logs: {with_} {verb} its effect on the angle to "
                f"within {100.0 / self.gamma:.2g} % (collinearity index {self.gamma:.3g} > "
                f"{GAMMA_MAX:g}); held at the start's value")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"name": self.name, "collinearity_index": self.gamma,
                "partners": list(self.partners)}


@dataclass(frozen=True)
class LogFit:
    """One log of a (joint) calibration: its weight and its fit figures, preset and fitted.

    Attributes
    ----------
    source : str
    n_samples : int
        Samples fitted (a stretch left out is not).
    weight : float
        Its residual's factor: ``1 / ||y - mean(y)||`` of its measured angle (1 alone).
    battery_v : float or None
        Its battery voltage, V, where given.
    fit_before_pct, fit_after_pct, rms_before_deg, rms_after_deg : float
        Angle fit figure and RMS error, preset and calibrated.
    cost_share : float
        Its share of the fit's final sum of squares (weighted), 0 to 1.
    information_share : float
        Its share of what fixes the fitted parameters: its samples' part of the diagonal of
        ``J^T J``, averaged over the parameters, 0 to 1 (the logs' shares add to 1).
    """

    source: str
    n_samples: int
    weight: float
    battery_v: float | None
    fit_before_pct: float
    fit_after_pct: float
    rms_before_deg: float
    rms_after_deg: float
    cost_share: float = math.nan
    information_share: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``nan`` as None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


@dataclass(frozen=True, eq=False, repr=False)
class Calibration(Summary):
    """The calibrated robot and what the log says about it.

    Attributes
    ----------
    robot : RobotParams
        The preset's robot with the fitted motor (both motors: the log has one) and firmware.
    parameters : tuple of CalibratedParameter
    fit_before_pct, fit_after_pct : float
        MATLAB ``compare``'s fit figure of the simulated angle, preset and calibrated.
    rms_before_deg, rms_after_deg : float
        RMS angle error, deg.
    correlated : tuple of (str, str, float)
        Pairs of estimates the data do not separate (``|corr| > CORRELATED``).
    held : dict of str to str
        Parameters kept at the preset's value, with the reason.
    source : str
        The logs' names, comma separated.
    preset : str
    logs : tuple of LogFit
        Each log's weight and fit figures.
    conditional_on : tuple of (str, float)
        The held parameters and the values they were held at: the intervals are conditional
        on them (another preset's resistance gives another Ke interval).
    unidentifiable : tuple of Unidentifiable
        Parameters held because the logs cannot identify them beside the others (also in
        ``held``, with the reason, and in ``conditional_on``).
    collinearity_index : float
        Of the fitted set (at most :data:`GAMMA_MAX` unless nothing was held for it).
    held_for_data : tuple of str
        The parameters held because the logs hold no data to fit them from
        (:func:`held_by_data`): a log that has such data is a prediction beyond the fit.
    command_max_pct : float
        The largest command magnitude of the logs, %.
    """

    robot: RobotParams
    parameters: tuple[CalibratedParameter, ...]
    fit_before_pct: float
    fit_after_pct: float
    rms_before_deg: float
    rms_after_deg: float
    correlated: tuple[tuple[str, str, float], ...]
    held: dict[str, str]
    source: str
    preset: str
    logs: tuple[LogFit, ...] = ()
    conditional_on: tuple[tuple[str, float], ...] = ()
    unidentifiable: tuple[Unidentifiable, ...] = ()
    collinearity_index: float = math.nan
    held_for_data: tuple[str, ...] = ()
    command_max_pct: float = math.nan

    def _battery_from_logs(self) -> bool:
        """Whether the logs gave the battery (one for all): the file then carries it; else
        the robot it is used over keeps its own."""
        return bool(self.logs) and all(lg.battery_v is not None for lg in self.logs)

    def conditional_text(self) -> str:
        """``conditional on: name = value, ...`` (the held parameters)."""
        return "conditional on: " + ", ".join(f"{n} = {v:.4g}" for n, v in self.conditional_on)

    def _summary_items(self) -> list[Item]:
        return [Item("fit before", f"{num(self.fit_before_pct)} %"),
                Item("fit after", f"{num(self.fit_after_pct)} %")]

    def _detail_items(self) -> list[Item]:
        return [Item(p.name, f"{num(p.value, 4)} " + (
            p.interval_text() if p.at_bound else f"[{num(p.ci95[0], 3)}, {num(p.ci95[1], 3)}]"))
            for p in self.parameters] + [Item("intervals", self.conditional_text())]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report (no arrays)."""
        return {"source": self.source, "preset": self.preset,
                "parameters": [p.to_dict() for p in self.parameters],
                "fit_before_pct": self.fit_before_pct, "fit_after_pct": self.fit_after_pct,
                "rms_before_deg": self.rms_before_deg, "rms_after_deg": self.rms_after_deg,
                "correlated": [{"a": a, "b": b, "correlation": c}
                               for a, b, c in self.correlated],
                "held": dict(self.held),
                "conditional_on": {n: v for n, v in self.conditional_on},
                "unidentifiable": [u.to_dict() for u in self.unidentifiable],
                "collinearity_index": (self.collinearity_index if math.isfinite(
                    self.collinearity_index) else None),
                "collinearity_limit": GAMMA_MAX,
                "fitted_content": {"held_for_want_of_data": list(self.held_for_data),
                                   "command_max_pct": (self.command_max_pct if math.isfinite(
                                       self.command_max_pct) else None)},
                "weighting": "each log's angle residual divided by ||y - mean(y)|| of its "
                             "measured angle (the fit figure's denominator)",
                "logs": [lg.to_dict() for lg in self.logs]}

    def param_file(self) -> str:
        """The calibrated robot as a TOML parameter file every command reads (``--params``)."""
        lines = ["# ev3drive calibrate: the motor parameters fitted to " + self.source,
                 f"# fit {self.fit_before_pct:.1f} % with preset {self.preset!r}, "
                 f"{self.fit_after_pct:.1f} % calibrated", "", "[robot]",
                 f'preset = "{self.preset}"', ""]
        from ev3drive.model.presets import preset

        base = preset(self.preset)
        # every motor and firmware field that differs from the preset's (both motors are the
        # calibrated one)
        for section, new, old in (("left", self.robot.left, base.left),
                                  ("right", self.robot.right, base.right),
                                  ("firmware", self.robot.firmware, base.firmware),
                                  ) + ((("battery", self.robot.battery, base.battery),)
                                       if self._battery_from_logs() else ()):
            changed = [(f.name, getattr(new, f.name)) for f in dataclasses.fields(new)
                       if getattr(new, f.name) != getattr(old, f.name)]
            if changed:
                lines.append(f"[robot.{section}]")
                lines += [f"{k} = {v!r}" for k, v in changed]
                lines.append("")
        return "\n".join(lines)


def simulate_log(robot: RobotParams, data: IdentData, wheel: int = 0) -> np.ndarray:
    """The simulated angle (deg) of the lifted ``robot``'s left motor under ``data``'s command.

    Encoders unquantised (the fit compares with the integer encoder directly).
    """
    free = free_motor_robot(robot)
    # the RK4 sub-step: H_MAX_S, or shorter where the candidate motor's gear contact (or its
    # L/R) is stiffer: a limit the fit runs into is the fit's to meet, never the user's
    from ev3drive.sim.stability import gear_modes

    ts = SimConfig().lab.ts_s
    tau_e = min(m.inductance_h / m.resistance_ohm for m in (free.left, free.right))
    h = min([H_MAX_S, 2.0 * tau_e] + [m.h_limit_s for m in gear_modes(free)])
    substeps = max(8, math.ceil(ts / h * (1 + 1e-9)))
    p = pack_params(SimConfig(robot=free, substeps=substeps))
    out = np.empty(data.n_samples)
    u_all = data.command_pct[:, wheel]
    # each part of the log is its own experiment from rest (a restart, a rest between tests)
    for a, b in data.parts:
        t = np.ascontiguousarray(data.time_s[a:b] - data.time_s[a])
        u = np.ascontiguousarray(np.column_stack([u_all[a:b]] * 2))
        out[a:b] = replay_commands(p, t, u, ts / substeps)[:, 0]
    return out


def replay_residual(sim: np.ndarray, data: IdentData, wheel: int = 0) -> np.ndarray:
    """Replayed minus measured angle, shape (K,), ``nan`` where a stretch is left out
    (:attr:`IdentData.kept`).

    ``sim`` is :func:`simulate_log`'s angle (each part from 0 at its first sample); each part's
    measured angle counts from its own first sample, and after a stretch left out (a stuck
    encoder missed counts) from a fresh offset, the mean that aligns the block with ``sim``.
    """
    y = np.asarray(data.angle_deg[:, wheel], dtype=float)
    kept = np.asarray(data.kept[:, wheel])
    out = np.full(y.size, math.nan)
    for a, b in data.parts:
        new = np.concatenate([[True], ~kept[a:b - 1] & kept[a + 1:b]])
        block = np.cumsum(new) - 1
        for blk in range(int(block.max()) + 1):
            idx = a + np.flatnonzero((block == blk) & kept[a:b])
            if idx.size == 0:
                continue
            off = y[a] if blk == 0 and kept[a] else float(np.mean(y[idx] - sim[idx]))
            out[idx] = sim[idx] - (y[idx] - off)
    return out


def _with(robot: RobotParams, values: dict[str, float]) -> RobotParams:
    motor = {k: v for k, v in values.items() if k != "pwm_offset_pct"}
    left = dataclasses.replace(robot.left, **motor)
    fw = robot.firmware
    if "pwm_offset_pct" in values:
        # lms2012's map keeps 100 % at 100 % (5 + 0.95 |u|): the slope follows the offset
        off = values["pwm_offset_pct"]
        fw = dataclasses.replace(fw, pwm_offset_pct=off, pwm_slope=(100.0 - off) / 100.0)
    # the log has one motor: both get it (the right's own resistance would change the R J
    # product the fit put into the inertia)
    return dataclasses.replace(robot, left=left, right=left, firmware=fw)


def _reverses(data: IdentData, wheel: int) -> bool:
    """Whether the measured motor turns both ways within one part (a sine, a reversal): the
    speed, over +/- 25 ms, beyond 20 deg/s in both directions (encoder noise stays below)."""
    y = np.asarray(data.angle_deg[:, wheel], dtype=float)
    kept = np.asarray(data.kept[:, wheel])
    half = max(1, round(0.025 / data.ts_s))
    for a, b in data.parts:
        if b - a <= 2 * half:
            continue
        t = data.time_s[a:b]
        v = (y[a + 2 * half:b] - y[a:b - 2 * half]) / (t[2 * half:] - t[:-2 * half])
        ok = kept[a + 2 * half:b] & kept[a:b - 2 * half]
        if np.any(v[ok] > 20.0) and np.any(v[ok] < -20.0):
            return True
    return False


def held_by_data(datas: Sequence[IdentData], wheel: int) -> dict[str, str]:
    """What the logs cannot fit, with the reason: friction needs low-speed data (two command
    levels or more: the speed lost at the lower one) or a reversal (the motor passing through
    zero speed); the reverse gain needs both signs of the command.

    Parameters
    ----------
    datas : sequence of IdentData
        The logs.
    wheel : int
        Their column.

    Returns
    -------
    dict of str to str
        Parameter name to the reason it is held (empty when the logs can fit them all).
    """
    us = [np.asarray(d.command_pct[:, wheel], dtype=float) for d in datas]
    both = any(bool(np.any(u > 0) and np.any(u < 0)) for u in us)
    allu = np.concatenate(us)
    levels = np.unique(np.round(np.abs(allu[allu != 0]), 6))
    reversal = any(_reverses(d, wheel) for d in datas)
    held: dict[str, str] = {}
    if not both:
        held["reverse_gain"] = "the command keeps one sign: nothing to compare reverse with"
    if levels.size < 2 and not reversal:
        # a step from rest at one level is a rise to one speed with one time constant: two
        # numbers, so two parameters (Ke from the speed, J from the time constant)
        lv = f"{levels[0]:g} %" if levels.size else "no command"
        why = (f"one command level ({lv}) and no reversal: no low-speed data to fit it from")
        held["coulomb_n_m"] = why + " (its one steady speed cannot separate it from Ke)"
        held["pwm_offset_pct"] = why + " (its speed cannot separate the offset from the " \
                                       "Coulomb friction)"
        held["static_friction_n_m"] = why + " (a step starts the motor whatever the static " \
                                            "friction below it)"
    return held


def calibrate_log(data: IdentData, robot: RobotParams, *, wheel: int = 0,
                  preset: str = "lab") -> Calibration:
    """Fit the detailed motor of ``robot`` to wheel ``wheel`` of one real log.

    :func:`calibrate_logs` with one log (unweighted).

    Parameters
    ----------
    data : IdentData
        The log (:func:`ev3drive.ident.logs.read_log`).
    robot : RobotParams
        The starting robot (a preset's); its battery, firmware slope, resistance and gears are
        held (module docstring).
    wheel : int
        Column of ``data`` to fit.
    preset : str
        The preset's name, for the parameter file.

    Returns
    -------
    Calibration
    """
    return calibrate_logs([data], robot, wheel=wheel, preset=preset)


def calibrate_logs(datas: Sequence[IdentData], robot: RobotParams, *, wheel: int = 0,
                   battery_v: Sequence[float | None] | None = None, preset: str = "lab",
                   max_nfev: int = 400, identifiable_only: bool = True,
                   weigh: bool = True) -> Calibration:
    """Fit ONE detailed motor of ``robot`` to wheel ``wheel`` of several logs of that motor.

    Each log is its own experiment: replayed from rest from its own first sample (each of its
    parts too), on its own battery (``battery_v``, where given). The residual of log ``i`` is
    divided by ``||y_i - mean(y_i)||``, the measured angle's spread that MATLAB's fit figure
    divides by, so the fit minimises ``sum_i (1 - fit_i / 100)^2``: every log weighs the
    same whatever its length and its angle's range (a long or fast log does not drown a short
    one). One log is fitted unweighted (the same minimum).

    Parameters
    ----------
    datas : sequence of IdentData
        The logs (:func:`ev3drive.ident.logs.read_log`), of one motor.
    robot : RobotParams
        The starting robot (a preset's); its battery (unless ``battery_v``), firmware slope,
        resistance and gears are held (module docstring).
    wheel : int
        Column of every log to fit.
    battery_v : sequence of float or None, optional
        Each log's open-circuit battery voltage, V (None: the robot's).
    preset : str
        The preset's name, for the parameter file.
    max_nfev : int
        Most evaluations of each least-squares fit.
    identifiable_only : bool
        Hold, one at a time, the parameters the logs cannot identify beside the others (the
        fitted set's collinearity index above :data:`GAMMA_MAX`; :attr:`Calibration.
        unidentifiable`), refitting the rest; False fits every parameter the logs' content
        allows, however traded.
    weigh : bool
        Divide each log's residual by its angle's spread (above); False sums them unweighted,
        as the parts of one log are (the parts of a log left out one at a time are fitted as
        the whole log is).

    Returns
    -------
    Calibration
        ``fit_before_pct``/``fit_after_pct`` are the mean of the logs' fit figures
        (:attr:`Calibration.logs` has each).

    Raises
    ------
    ParameterError
        No log, a wheel index a log does not have, or ``battery_v`` not one per log.
    """
    datas = list(datas)
    if not datas:
        raise ParameterError("--log", "", "give at least one log")
    for d in datas:
        if not 0 <= wheel < d.angle_deg.shape[1]:
            raise ParameterError("wheel", wheel, f"{d.source or 'the log'} has "
                                 f"{d.angle_deg.shape[1]} column(s)")
    volts = list(battery_v) if battery_v is not None else [None] * len(datas)
    if len(volts) != len(datas):
        raise ParameterError("--battery-v", volts, f"give one value per --log ({len(datas)})")
    robots_v = [robot if v is None else robot.with_battery(float(v)) for v in volts]
    held = dict(HELD)
    by_data = held_by_data(datas, wheel)
    held.update(by_data)
    spec = {n: (where, how, b) for n, where, how, b in _PARAMS}
    start_robot = robot
    if "static_friction_n_m" not in held and start_robot.left.static_friction_n_m == 0.0:
        # a start for the ratio: static friction just above Coulomb (the fit may raise it)
        start_robot = _with(robot, {"static_friction_n_m": 1.05 * robot.left.coulomb_n_m})
    # every parameter the data could fit, in the parametrised space; ``free`` the ones fitted
    # (the others are held at the start's value: by the data's content, or unidentifiable)
    cand = [n for n, *_ in _PARAMS if n not in held]

    def current(r: RobotParams, n: str) -> float:
        return float(r.firmware.pwm_offset_pct if n == "pwm_offset_pct" else
                     getattr(r.left, n))

    def encode(r: RobotParams) -> np.ndarray:
        x = []
        for n in cand:
            how = spec[n][1]
            v = current(r, n)
            x.append(math.log(v) if how == "log" else
                     v / r.left.coulomb_n_m if how == "ratio" else v)
        return np.array(x)

    def decode(x: np.ndarray) -> dict[str, float]:
        vals: dict[str, float] = {}
        for n, xi in zip(cand, x, strict=True):
            how = spec[n][1]
            vals[n] = math.exp(xi) if how == "log" else float(xi)
        if "static_friction_n_m" in vals:
            vals["static_friction_n_m"] *= vals.get("coulomb_n_m", robot.left.coulomb_n_m)
        return vals

    # each part's angle from its own first sample (its own encoder offset); a stretch left
    # out (a stuck encoder) is no data here either
    kepts = [np.asarray(d.kept[:, wheel]) for d in datas]

    def raw(rob: list[RobotParams]) -> list[np.ndarray]:
        return [replay_residual(simulate_log(r, d, wheel), d, wheel)[k]
                for r, d, k in zip(rob, datas, kepts, strict=True)]

    before = raw(robots_v)
    sims0 = [simulate_log(r, d, wheel)[k] for r, d, k in zip(robots_v, datas, kepts,
                                                              strict=True)]
    ys = [s - e for s, e in zip(sims0, before, strict=True)]  # measured, aligned as replayed
    spread = [float(np.linalg.norm(y - y.mean())) for y in ys]
    for d, sp in zip(datas, spread, strict=True):
        if sp == 0.0:
            raise ParameterError("--log", d.source, "its angle never changes: nothing to fit")
    weights = ([1.0 / sp for sp in spread] if weigh and len(datas) > 1 else
               [1.0] * len(datas))
    lo_all = np.array([spec[n][2][0] for n in cand])
    hi_all = np.array([spec[n][2][1] for n in cand])
    x_start = np.clip(encode(start_robot), lo_all + 1e-9, hi_all - 1e-9)

    def fit(free: list[int], x_from: np.ndarray) -> optimize.OptimizeResult:
        def residual(xf: np.ndarray) -> np.ndarray:
            x = x_from.copy()
            x[free] = xf
            vals = decode(x)
            return np.concatenate([w * e for w, e in zip(
                weights, raw([_with(r, vals) for r in robots_v]), strict=True)])

        return optimize.least_squares(residual, x_from[free], bounds=(lo_all[free],
                                      hi_all[free]), x_scale="jac", diff_step=1e-4,
                                      max_nfev=max_nfev)

    def jac_at_start(cols: Sequence[int]) -> np.ndarray:
        # forward differences at the start, the steps least_squares takes (diff_step)
        def res(x: np.ndarray) -> np.ndarray:
            vals = decode(x)
            return np.concatenate([w * e for w, e in zip(
                weights, raw([_with(rv, vals) for rv in robots_v]), strict=True)])

        f0 = res(x_start)
        out = np.empty((f0.size, len(cols)))
        for k, c in enumerate(cols):
            x = x_start.copy()
            h = 1e-4 * max(1.0, abs(x[c]))
            x[c] = x[c] + h if x[c] + h <= hi_all[c] else x[c] - h
            out[:, k] = (res(x) - f0) / (x[c] - x_start[c])
        return out

    free = list(range(len(cand)))
    unidentifiable: list[Unidentifiable] = []

    def hold_unidentifiable(jac: np.ndarray) -> bool:
        """Hold the least identifiable parameter of ``free`` if the set's collinearity index
        is above GAMMA_MAX; whether one was held."""
        if len(free) < 2:
            return False
        gamma, drop, partners = _least_identifiable(
            jac, [cand[f] not in PRIMARY for f in free])
        if gamma <= GAMMA_MAX or drop < 0:
            return False
        unidentifiable.append(Unidentifiable(cand[free[drop]], gamma,
                                             tuple(cand[free[j]] for j in partners)))
        del free[drop]
        return True

    if identifiable_only:
        # the parameters the logs cannot tell apart are held at the start's value, one at a
        # time, until the rest are identifiable (collinearity index at most GAMMA_MAX):
        # judged first at the start (a fit along a direction the data do not see wanders),
        # then again at the fit's end, where the sensitivities may differ
        jac0 = jac_at_start(free)  # one column per candidate
        while hold_unidentifiable(jac0[:, free]):
            pass
    sol = fit(free, x_start)
    while identifiable_only and hold_unidentifiable(sol.jac):
        sol = fit(free, x_start)
    for u in unidentifiable:
        held[u.name] = u.reason()
    x_best = x_start.copy()
    x_best[free] = sol.x
    names = [cand[f] for f in free]
    lo, hi = lo_all[free], hi_all[free]
    r = sol.fun
    n_obs, n_par = r.size, len(names)
    cov = _newey_west_cov(sol.jac, r, n_obs - n_par)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    tq = t_quantile_975(n_obs - n_par)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    est = decode(x_best)
    for u in unidentifiable:  # held: exactly the start's value (not through its log)
        if spec[u.name][1] != "ratio":
            est[u.name] = current(start_robot, u.name)
    after = raw([_with(rv, est) for rv in robots_v])
    gamma_final = _least_identifiable(sol.jac)[0] if n_par > 1 else 1.0
    params = []
    for i, n in enumerate(names):
        how = spec[n][1]
        # the interval within the parameter's range (a static friction below the Coulomb
        # friction, a negative offset are not motors)
        a = max(sol.x[i] - tq * sd[i], lo[i])
        b = min(sol.x[i] + tq * sd[i], hi[i])
        if how == "log":  # an interval that overflows is unbounded: the data do not say
            ci = (math.exp(a), math.exp(b) if b < 700.0 else math.inf)
        elif how == "ratio":  # the interval of the ratio, times the Coulomb estimate
            ci = (a * est["coulomb_n_m"], b * est["coulomb_n_m"])
        else:
            ci = (a, b)
        at_lo = sol.x[i] - lo[i] < 1e-3 * (hi[i] - lo[i])
        at_hi = hi[i] - sol.x[i] < 1e-3 * (hi[i] - lo[i])
        bound = None
        if at_lo or at_hi:  # the bound's value in the parameter's own units
            edge = lo[i] if at_lo else hi[i]
            bound = (math.exp(edge) if how == "log" else
                     edge * est["coulomb_n_m"] if how == "ratio" else float(edge))
        params.append(CalibratedParameter(n, current(robot, n), est[n],
                                          (float(ci[0]), float(ci[1])), bound is not None,
                                          bound))
    pairs = tuple((names[i], names[j], float(corr[i, j]))
                  for i in range(n_par) for j in range(i + 1, n_par)
                  if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORRELATED)
    # each log's share of the fit's cost and of what fixes the parameters (its rows' share
    # of the diagonal of J^T J, averaged over the fitted parameters): which log dominates
    edges = np.cumsum([0] + [int(k.sum()) for k in kepts])
    jtj = np.sum(sol.jac ** 2, axis=0)
    cost = float(r @ r)
    info = [float(np.mean(np.sum(sol.jac[a:b] ** 2, axis=0) / np.where(jtj > 0, jtj, 1.0)))
            for a, b in zip(edges[:-1], edges[1:], strict=True)]
    costs = [float(r[a:b] @ r[a:b]) / cost if cost > 0 else math.nan
             for a, b in zip(edges[:-1], edges[1:], strict=True)]
    logs = tuple(LogFit(d.source, int(k.sum()), w, v,
                        fit_percent(y, y + e0), fit_percent(y, y + e1),
                        float(np.sqrt(np.mean(e0 ** 2))), float(np.sqrt(np.mean(e1 ** 2))),
                        c, inf)
                 for d, k, w, v, y, e0, e1, c, inf in zip(datas, kepts, weights, volts, ys,
                                                          before, after, costs, info,
                                                          strict=True))
    cal_robot = _with(robot, est)
    if volts and all(v is not None for v in volts) and len(set(volts)) == 1:
        cal_robot = cal_robot.with_battery(float(volts[0]))  # the logs' one battery
    conditional = tuple((n, _held_value(cal_robot, n)) for n in held)
    return Calibration(
        robot=cal_robot, parameters=tuple(params),
        fit_before_pct=float(np.mean([lg.fit_before_pct for lg in logs])),
        fit_after_pct=float(np.mean([lg.fit_after_pct for lg in logs])),
        rms_before_deg=float(np.sqrt(np.mean(np.concatenate(before) ** 2))),
        rms_after_deg=float(np.sqrt(np.mean(np.concatenate(after) ** 2))), correlated=pairs,
        held=held, source=", ".join(d.source for d in datas), preset=preset, logs=logs,
        conditional_on=conditional, unidentifiable=tuple(unidentifiable),
        collinearity_index=float(gamma_final), held_for_data=tuple(by_data),
        command_max_pct=max(float(np.max(np.abs(d.command_pct[:, wheel]))) for d in datas))


def _least_identifiable(jac: np.ndarray, droppable: Sequence[bool] | None = None
                        ) -> tuple[float, int, tuple[int, ...]]:
    """The collinearity index of the columns of ``jac``, the column (of the ``droppable``
    ones; -1 if none) whose removal lowers it most, and the columns it trades with.

    The index (Brun et al., :data:`GAMMA_MAX`) is ``1 / sqrt(min eig(S^T S))`` of the
    sensitivities ``S`` each scaled to unit length: scale-free, 1 for orthogonal effects,
    infinite for a parameter the others replace exactly (or one without any effect).
    """
    n = jac.shape[1]
    can = [True] * n if droppable is None else list(droppable)
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0.0):  # a parameter with no effect at all
        dead = [j for j in range(n) if norms[j] == 0.0 and can[j]]
        return math.inf, (dead[0] if dead else -1), ()

    def gamma(cols: list[int]) -> float:
        s = jac[:, cols] / norms[cols]
        lam = float(np.linalg.eigvalsh(s.T @ s)[0])
        return math.inf if lam <= 0.0 else 1.0 / math.sqrt(lam)

    g_all = gamma(list(range(n)))
    s = jac / norms
    _, v = np.linalg.eigh(s.T @ s)
    null = np.abs(v[:, 0])
    # the one whose removal leaves the most identifiable set (ties: the larger share of the
    # direction the data do not see)
    options = [j for j in range(n) if can[j]]
    if not options:
        return g_all, -1, ()
    drop = min(options, key=lambda j: (gamma([c for c in range(n) if c != j]), -null[j]))
    partners = tuple(int(k) for k in np.argsort(-null) if k != drop and null[k] > 0.2)
    return g_all, drop, partners


def _held_value(robot: RobotParams, name: str) -> float:
    """The value a held parameter keeps (the calibrated robot's)."""
    if name == "open_circuit_v":
        return float(robot.battery.open_circuit_v)
    if name in ("pwm_offset_pct", "pwm_slope"):
        return float(getattr(robot.firmware, name))
    return float(getattr(robot.left, name))
