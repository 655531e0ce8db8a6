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
log and ratio parametrisations. The **identifiability diagnostics** are the correlation of the
estimates (pairs above :data:`CORRELATED` are named: the data trade one for the other) and a
parameter on a bound of its range.
"""

from __future__ import annotations

import dataclasses
import math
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

__all__ = ["CORRELATED", "CalibratedParameter", "Calibration", "calibrate_log", "replay_residual",
           "simulate_log"]

#: Estimates whose correlation exceeds this in magnitude are reported as not separated.
CORRELATED = 0.95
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
    """One fitted parameter: start (the preset's), estimate and 95 % interval."""

    name: str
    start: float
    value: float
    ci95: tuple[float, float]
    at_bound: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"name": self.name, "start": self.start, "value": self.value,
                "ci95": list(self.ci95), "at_bound": self.at_bound}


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

    def _summary_items(self) -> list[Item]:
        return [Item("fit before", f"{num(self.fit_before_pct)} %"),
                Item("fit after", f"{num(self.fit_after_pct)} %")]

    def _detail_items(self) -> list[Item]:
        return [Item(p.name, f"{num(p.value, 4)} [{num(p.ci95[0], 3)}, {num(p.ci95[1], 3)}]")
                for p in self.parameters]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready report (no arrays)."""
        return {"source": self.source, "preset": self.preset,
                "parameters": [p.to_dict() for p in self.parameters],
                "fit_before_pct": self.fit_before_pct, "fit_after_pct": self.fit_after_pct,
                "rms_before_deg": self.rms_before_deg, "rms_after_deg": self.rms_after_deg,
                "correlated": [{"a": a, "b": b, "correlation": c}
                               for a, b, c in self.correlated],
                "held": dict(self.held)}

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
                                  ("firmware", self.robot.firmware, base.firmware)):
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


def calibrate_log(data: IdentData, robot: RobotParams, *, wheel: int = 0,
                  preset: str = "lab") -> Calibration:
    """Fit the detailed motor of ``robot`` to wheel ``wheel`` of a real log.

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

    Raises
    ------
    ParameterError
        A wheel index the log does not have.
    """
    if not 0 <= wheel < data.angle_deg.shape[1]:
        raise ParameterError("wheel", wheel, f"the log has {data.angle_deg.shape[1]} column(s)")
    # each part's angle from its own first sample (its own encoder offset); a stretch left
    # out (a stuck encoder) is no data here either
    kept = np.asarray(data.kept[:, wheel])
    u = data.command_pct[:, wheel]
    both = bool(np.any(u > 0) and np.any(u < 0))
    # one command level per direction cannot separate the friction from the driver's offset
    # (the speed is one number per level) nor show the breakaway (a step starts the motor
    # whatever the static friction below it): those are held then
    levels = np.unique(np.round(np.abs(u[u != 0]), 6))
    graded = levels.size >= 2
    held = dict(HELD)
    if not both:
        held["reverse_gain"] = "the command keeps one sign: nothing to compare reverse with"
    if not graded:
        # a step from rest at one level is a rise to one speed with one time constant: two
        # numbers, so two parameters (Ke from the speed, J from the time constant)
        held["coulomb_n_m"] = (f"one command level ({levels[0]:g} %): its one steady speed "
                               "cannot separate the friction from Ke")
        held["pwm_offset_pct"] = (f"one command level ({levels[0]:g} %): its speed cannot "
                                  "separate the offset from the Coulomb friction")
        held["static_friction_n_m"] = ("one command level: a step starts the motor whatever "
                                       "the static friction below it")
    names = [n for n, *_ in _PARAMS if n not in held]
    spec = {n: (where, how, b) for n, where, how, b in _PARAMS}
    start_robot = robot
    if "static_friction_n_m" in names and start_robot.left.static_friction_n_m == 0.0:
        # a start for the ratio: static friction just above Coulomb (the fit may raise it)
        start_robot = _with(robot, {"static_friction_n_m": 1.05 * robot.left.coulomb_n_m})

    def current(r: RobotParams, n: str) -> float:
        return float(r.firmware.pwm_offset_pct if n == "pwm_offset_pct" else
                     getattr(r.left, n))

    def encode(r: RobotParams) -> np.ndarray:
        x = []
        for n in names:
            how = spec[n][1]
            v = current(r, n)
            x.append(math.log(v) if how == "log" else
                     v / r.left.coulomb_n_m if how == "ratio" else v)
        return np.array(x)

    def decode(x: np.ndarray) -> dict[str, float]:
        vals: dict[str, float] = {}
        for n, xi in zip(names, x, strict=True):
            how = spec[n][1]
            vals[n] = math.exp(xi) if how == "log" else float(xi)
        if "static_friction_n_m" in vals:
            vals["static_friction_n_m"] *= vals["coulomb_n_m"]
        return vals

    def residual(x: np.ndarray) -> np.ndarray:
        return replay_residual(simulate_log(_with(robot, decode(x)), data, wheel), data,
                               wheel)[kept]

    lo = np.array([spec[n][2][0] for n in names])
    hi = np.array([spec[n][2][1] for n in names])
    x0 = np.clip(encode(start_robot), lo + 1e-9, hi - 1e-9)
    sim_full = simulate_log(robot, data, wheel)
    sim0 = sim_full[kept]
    before = replay_residual(sim_full, data, wheel)[kept]
    y_before = sim0 - before  # the measured angle, aligned as the replay has it
    sol = optimize.least_squares(residual, x0, bounds=(lo, hi), x_scale="jac",
                                 diff_step=1e-4, max_nfev=400)
    r = sol.fun
    n_obs, n_par = r.size, len(names)
    cov = _newey_west_cov(sol.jac, r, n_obs - n_par)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    tq = t_quantile_975(n_obs - n_par)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    est = decode(sol.x)
    y_after = simulate_log(_with(robot, est), data, wheel)[kept] - r
    params = []
    for i, n in enumerate(names):
        how = spec[n][1]
        a, b = sol.x[i] - tq * sd[i], sol.x[i] + tq * sd[i]
        if how == "log":  # an interval that overflows is unbounded: the data do not say
            ci = (math.exp(a), math.exp(b) if b < 700.0 else math.inf)
        elif how == "ratio":  # the interval of the ratio, times the Coulomb estimate
            ci = (a * est["coulomb_n_m"], b * est["coulomb_n_m"])
        else:
            ci = (a, b)
        at_bound = bool(min(sol.x[i] - lo[i], hi[i] - sol.x[i]) < 1e-3 * (hi[i] - lo[i]))
        params.append(CalibratedParameter(n, current(robot, n), est[n],
                                          (float(ci[0]), float(ci[1])), at_bound))
    pairs = tuple((names[i], names[j], float(corr[i, j]))
                  for i in range(n_par) for j in range(i + 1, n_par)
                  if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORRELATED)
    return Calibration(
        robot=_with(robot, est), parameters=tuple(params),
        fit_before_pct=fit_percent(y_before, sim0), fit_after_pct=fit_percent(y_after,
                                                                              r + y_after),
        rms_before_deg=float(np.sqrt(np.mean(before ** 2))),
        rms_after_deg=float(np.sqrt(np.mean(r ** 2))), correlated=pairs, held=held,
        source=data.source, preset=preset)
