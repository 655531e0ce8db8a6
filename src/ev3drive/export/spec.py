"""What an exported brick program runs: :class:`ExportSpec` and :func:`build_spec`.

An :class:`ExportSpec` holds one discrete controller (the same on both wheels), the lab's
signals (square-wave test voltage for the identification test; triangle or ramp reference for
the control loop), the sample period, the ports and a provenance record (which ev3drive version,
which design, which parameters, which c2d method) that every generated file repeats in its
header comment.

Exact coefficients: generated code never spells a coefficient as a rounded decimal. Python
targets write ``_f(mantissa, exponent)`` (``math.ldexp`` of two integers, exact on any IEEE
double) and C writes C99 hexadecimal literals; the decimal value is kept in a comment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import (
    DiscreteController,
    discrete_tf,
    open_loop_inverse,
    proportional,
)
from ev3drive.model.params import LabParams
from ev3drive.model.signals import Signal, ramp, square_wave, triangle_wave

__all__ = ["TARGETS", "PORTS", "POLARITIES", "MOTORS", "ExportSpec", "build_spec",
           "family_controller", "py_float", "c_float"]

Target = Literal["pybricks", "ev3dev", "c"]
TARGETS: tuple[str, ...] = ("pybricks", "ev3dev", "c")
PORTS: tuple[str, ...] = ("A", "B", "C", "D")
POLARITIES: tuple[str, ...] = ("normal", "inversed")
MOTORS: tuple[str, ...] = ("large", "medium", "auto")
#: Phase shift of the square wave, as in :mod:`ev3drive.model.signals` (kept in sync by a test).
PHASE_EPS = 1e-9


@dataclass(frozen=True)
class ExportSpec:
    """Everything a generated program needs.

    Parameters
    ----------
    controller : DiscreteController
        The controller of both wheels (input ``reference`` or ``error``).
    lab : LabParams
        Ts, Vm, SqWaveFreq, ThDotRef and the design parameters (for provenance).
    reference : Signal
        The control loop's angle reference (triangle or ramp), deg.
    test_signal : Signal
        The identification test voltage (square wave), %.
    design : dict
        Provenance of the coefficients: ``name``, ``method`` and the parameters used.
    left_port, right_port : str
        Output ports of the left and right motor ("A" to "D").
    duration_s, ident_duration_s : float
        Length of the control run and of the identification test, s.
    delay_samples : int
        0: the command computed at ``t_k`` is applied at ``t_k``; 1: it is applied at
        ``t_{k+1}`` (the simulator's ``delay_samples``).
    command_limit_pct : float
        Saturation of the int8 command, % (the firmware's +/-100).
    version : str
        ev3drive version that generated the code.
    sync_kp, sync_ki : float
        The synchronisation layer (the simulator's ``sync_kp``/``sync_ki``): ``v = kp e_d + ki
        sum(e_d dt)`` on ``e_d = e_L - e_R`` added to the left command and taken from the right;
        0 and 0 is off.
    left_polarity, right_polarity : {"normal", "inversed"}
        Each motor's direction (ev3dev's ``polarity``; Pybricks' ``positive_direction``).
    motor : {"large", "medium", "auto"}
        The motor type the programs open (``auto``: any tacho motor on the port).
    wheel_diameter_mm : float
        For the header's "how far the robot drives" (max |reference| times pi d / 360).
    start_delay_s : float
        Countdown before the motors move, s (0: none).
    start_button : bool
        Wait for a press of a brick button before the countdown.
    min_battery_v : float
        Refuse to start below this battery voltage, V (0: no check).
    abort_error_deg, abort_command_pct, abort_after_s : float
        Abort when ``|error|`` stays above ``abort_error_deg`` or ``|command|`` at or above
        ``abort_command_pct`` (default: the command limit) for ``abort_after_s`` s; 0 disables
        a bound.
    """

    controller: DiscreteController
    lab: LabParams
    reference: Signal
    test_signal: Signal
    design: dict[str, Any] = field(default_factory=dict)
    left_port: str = "B"
    right_port: str = "C"
    duration_s: float = 10.0
    ident_duration_s: float = 10.0
    delay_samples: int = 0
    command_limit_pct: float = 100.0
    version: str = ""
    sync_kp: float = 0.0
    sync_ki: float = 0.0
    left_polarity: str = "normal"
    right_polarity: str = "normal"
    motor: str = "large"
    wheel_diameter_mm: float = 56.0
    start_delay_s: float = 3.0
    start_button: bool = False
    min_battery_v: float = 6.5
    abort_error_deg: float = 90.0
    abort_command_pct: float | None = None
    abort_after_s: float = 0.5

    def __post_init__(self) -> None:
        for name, pol in (("--left-polarity", self.left_polarity),
                          ("--right-polarity", self.right_polarity)):
            if pol not in POLARITIES:
                raise ParameterError(name, pol, f"must be one of {list(POLARITIES)}")
        if self.motor not in MOTORS:
            raise ParameterError("--motor", self.motor, f"must be one of {list(MOTORS)}")
        for name, v in (("--sync-kp", self.sync_kp), ("--sync-ki", self.sync_ki),
                        ("--start-delay", self.start_delay_s),
                        ("--min-battery", self.min_battery_v),
                        ("--abort-error", self.abort_error_deg),
                        ("--abort-after", self.abort_after_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(name, v, "must be finite and >= 0")
        if not (math.isfinite(self.wheel_diameter_mm) and self.wheel_diameter_mm > 0):
            raise ParameterError("--wheel-diameter", self.wheel_diameter_mm,
                                 "must be finite and > 0")
        lim = self.command_limit_pct
        if not (math.isfinite(lim) and 0 < lim <= 100):
            raise ParameterError("robot.firmware.command_limit_pct", lim, "must be in (0, 100] "
                                 "for a program (the firmware's duty is -100..100)")
        if self.abort_command_pct is not None and not (
                math.isfinite(self.abort_command_pct) and 0 <= self.abort_command_pct <= 100):
            raise ParameterError("--abort-command", self.abort_command_pct,
                                 "must be in [0, 100]")
        if (self.sync_kp or self.sync_ki) and self.controller.input != "error":
            raise ParameterError("--sync", self.sync_kp, "the synchronisation layer acts on "
                                 "the wheels' errors: it needs the closed-loop controller")
        for name, port in (("--left-port", self.left_port), ("--right-port", self.right_port)):
            if port not in PORTS:
                raise ParameterError(name, port, f"must be one of {list(PORTS)}")
        if self.left_port == self.right_port:
            raise ParameterError("--right-port", self.right_port, "must differ from --left-port")
        if self.controller.input not in ("reference", "error"):
            raise ParameterError("controller.input", self.controller.input,
                                 "must be 'reference' or 'error' for a control loop")
        if self.delay_samples not in (0, 1):
            raise ParameterError("--delay", self.delay_samples, "must be 0 or 1")
        ts = self.lab.ts_s
        for name, d in (("--duration", self.duration_s),
                        ("ident_duration_s", self.ident_duration_s)):
            n = d / ts
            if not math.isfinite(n) or n < 1 or abs(n - round(n)) > 1e-6 * max(1.0, n):
                raise ParameterError(name, d, f"must be a whole number (>= 1) of Ts = {ts} s")

    @property
    def n_steps(self) -> int:
        """Sample periods of the control run (``n_steps + 1`` samples, as the simulator)."""
        return round(self.duration_s / self.lab.ts_s)

    @property
    def abort_command(self) -> float:
        """The command bound of the abort, % (the command limit unless given)."""
        return self.command_limit_pct if self.abort_command_pct is None \
            else self.abort_command_pct

    def max_reference_deg(self) -> float:
        """The largest ``|reference|`` over the control run, deg."""
        import numpy as np

        return float(np.max(np.abs(self.reference(np.arange(self.n_steps + 1) * self.lab.ts_s))))

    def max_travel_m(self) -> float:
        """How far a wheel's rim travels at the largest reference, m (``max |ref| pi d / 360``)."""
        return self.max_reference_deg() * math.pi * self.wheel_diameter_mm * 1e-3 / 360.0

    @property
    def ident_n_steps(self) -> int:
        """Sample periods of the identification test."""
        return round(self.ident_duration_s / self.lab.ts_s)

    def provenance(self) -> dict[str, Any]:
        """JSON-ready provenance: version, design, coefficients, signals, ports."""
        c = self.controller
        return {
            "ev3drive_version": self.version,
            "design": dict(self.design),
            "controller": {"num": list(c.num), "den": list(c.den), "input": c.input,
                           "num_hex": [v.hex() for v in c.num],
                           "den_hex": [v.hex() for v in c.den],
                           "ff_num": list(c.ff_num), "ff_num_hex": [v.hex() for v in c.ff_num],
                           "aw_beta": c.aw_beta},
            "ts_s": self.lab.ts_s,
            "reference": {"kind": self.reference.kind, "amplitude": self.reference.amplitude,
                          "freq_hz": self.reference.freq_hz,
                          "start_s": self.reference.start_s,
                          "hold_s": (self.reference.hold_s
                                     if math.isfinite(self.reference.hold_s) else None)},
            "test_signal": {"kind": self.test_signal.kind,
                            "amplitude": self.test_signal.amplitude,
                            "freq_hz": self.test_signal.freq_hz},
            "ports": {"left": self.left_port, "right": self.right_port},
            "duration_s": self.duration_s,
            "ident_duration_s": self.ident_duration_s,
            "delay_samples": self.delay_samples,
            "command_limit_pct": self.command_limit_pct,
            "rounding": "round half away from zero, exact: f = |u| % 1; "
                        "copysign(|u| - f + (f >= 0.5), u)",
            "sync": {"kp": self.sync_kp, "ki": self.sync_ki},
            "motors": {"type": self.motor, "left_polarity": self.left_polarity,
                       "right_polarity": self.right_polarity,
                       "wheel_diameter_mm": self.wheel_diameter_mm},
            "max_reference_deg": self.max_reference_deg(),
            "max_travel_m": self.max_travel_m(),
            "start": {"delay_s": self.start_delay_s, "button": self.start_button},
            "safety": {"min_battery_v": self.min_battery_v,
                       "abort_error_deg": self.abort_error_deg,
                       "abort_command_pct": self.abort_command,
                       "abort_after_s": self.abort_after_s},
            "overrun": "skip: after a late sample the program runs the next sample of the "
                       "Ts grid not yet begun (sample index k counts the grid)",
        }


def _coeffs(option: str, values: list[float] | None) -> tuple[float, ...] | None:
    if values is None:
        return None
    if not values:
        raise ParameterError(option, values, "needs at least one coefficient")
    return tuple(float(v) for v in values)


#: What the programs' headers call each family of :mod:`ev3drive.design.families`.
_FAMILY_NAMES = {
    "p": "proportional feedback P = Kc on the angle error",
    "lead": "lead compensator on the angle error",
    "lag": "lag compensator on the angle error",
    "pi": "PI on the angle error",
    "pid": "PID with a filtered derivative on the angle error",
    "2dof": "two degrees of freedom: the open-loop inverse C_OL as reference feedforward "
            "plus feedback on the angle error",
}


def _float_tuple(doc: Mapping[str, Any], key: str, where: str) -> tuple[float, ...]:
    v = doc.get(key, [])
    if not isinstance(v, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ParameterError(where, key, "must be a list of numbers")
    return tuple(float(x) for x in v)


def family_controller(design: Any, where: str = "--design"
                      ) -> tuple[DiscreteController, dict[str, Any], float]:
    """The discrete controller, provenance and Ts of a family design.

    Parameters
    ----------
    design : FamilyDesign or mapping
        A :class:`~ev3drive.design.families.FamilyDesign`, its ``to_dict()``, or a
        ``design.json`` written by ``ev3drive design --controller FAMILY`` (its ``design``
        entry is read).
    where : str
        The option or file named in errors.

    Returns
    -------
    controller, provenance, ts_s
        The coefficients exactly as the design computed them (``num_z``, ``den_z``,
        ``ff_num_z``, ``aw_beta``), the header's design record and the design's Ts.

    Raises
    ------
    ParameterError
        If ``design`` is not a family design or its coefficients are invalid.
    """
    doc = design.to_dict() if hasattr(design, "to_dict") else design
    if isinstance(doc, Mapping) and isinstance(doc.get("design"), Mapping):
        doc = doc["design"]  # a whole design.json
    if not isinstance(doc, Mapping) or "family" not in doc or "num_z" not in doc:
        raise ParameterError(where, type(doc).__name__ if not isinstance(doc, Mapping)
                             else "design.json", "is not a family design: write one with "
                             "`ev3drive design --controller FAMILY`")
    family = str(doc["family"])
    num, den = _float_tuple(doc, "num_z", where), _float_tuple(doc, "den_z", where)
    ff = _float_tuple(doc, "ff_num_z", where)
    beta = doc.get("aw_beta", 0.0) or 0.0
    ts = doc.get("ts_s")
    if not isinstance(ts, (int, float)) or not math.isfinite(ts) or ts <= 0:
        raise ParameterError(where, "ts_s", f"must be a positive number, got {ts!r}")
    if not isinstance(beta, (int, float)):
        raise ParameterError(where, "aw_beta", f"must be a number, got {beta!r}")
    try:
        ctrl = DiscreteController(num, den, "error", ff_num=ff, aw_beta=float(beta))
    except ParameterError as exc:
        raise ParameterError(where, family, str(exc)) from None
    name = _FAMILY_NAMES.get(family, f"{family} controller on the angle error")
    if beta:
        name += f", back-calculation anti-windup (aw_beta = {float(beta):g})"
    method = str(doc.get("method", ""))
    if doc.get("prewarp_rad_s"):
        method += f" prewarped at {doc['prewarp_rad_s']!r} rad/s"
    if ff:
        method += "; feedforward C_OL by Tustin (the lab's script)"
    params = doc.get("parameters", {})
    prov = {"name": name, "method": method + " (ev3drive.design.families)",
            "family": family, **(dict(params) if isinstance(params, Mapping) else {}),
            "difference_equation": str(doc.get("difference_equation", "")), "Ts": float(ts)}
    return ctrl, prov, float(ts)


def build_spec(*, controller: str = "closed-loop", kc: float | None = None,
               num: list[float] | None = None, den: list[float] | None = None,
               lab: LabParams | None = None, reference: str | Signal = "triangle",
               ramp_slope_deg_s: float | None = None, family: Any = None,
               **kw: Any) -> ExportSpec:
    """Build the :class:`ExportSpec` of one of ev3drive's controllers.

    Parameters
    ----------
    controller : {"closed-loop", "open-loop"}
        ``closed-loop``: ``Kc`` (or ``num``/``den``) on the angle error; ``open-loop``: the
        Tustin C_OL from Km0, Tm0, To, Ts (or ``num``/``den``) on the reference.
    kc : float, optional
        Proportional gain, %/deg (default ``lab.kc``).
    num, den : list of float, optional
        A discrete transfer function in powers of z^-1 instead of the lab's controller.
    lab : LabParams, optional
        The lab's parameters (Ts, Vm, SqWaveFreq, ThDotRef, Km0, Tm0, To, Kc).
    reference : {"triangle", "triangle-hold", "ramp"} or Signal
        The control loop's reference: the lab's triangle (ThDotRef, SqWaveFreq), the triangle
        run of ``verify`` (two periods, then held still: a log of it judges spec 1 as well;
        :func:`ev3drive.validate.verify.triangle_run`, its length too), a ramp, or
        any :class:`~ev3drive.model.signals.Signal` (a parameter file's reference).
    ramp_slope_deg_s : float, optional
        Slope of the ramp (default ThDotRef).
    family : FamilyDesign or mapping, optional
        A controller-family design (see :func:`family_controller`): lead, lag, PI or PID with
        its anti-windup, 2DOF with its feedforward. Excludes ``kc``/``num``/``den`` and
        ``controller="open-loop"``; ``lab.ts_s`` must equal the design's Ts.
    **kw
        Further :class:`ExportSpec` fields (ports, durations, delay_samples).

    Raises
    ------
    ParameterError
        Naming the command-line option at fault (``--num``, ``--kc``, ``--Ts``, ...).
    """
    from ev3drive.io.output import versions

    lab = lab or LabParams()
    if controller not in ("closed-loop", "open-loop"):
        raise ParameterError("--controller", controller, "must be 'closed-loop' or 'open-loop'")
    nums, dens = _coeffs("--num", num), _coeffs("--den", den)
    if nums is not None and dens is None:
        raise ParameterError("--num", " ".join(map(repr, nums)), "needs --den as well")
    if dens is not None and nums is None:
        raise ParameterError("--den", " ".join(map(repr, dens)), "needs --num as well")
    on = "reference" if controller == "open-loop" else "error"
    if family is not None:
        for opt, v in (("--kc", kc), ("--num", nums), ("--den", dens)):
            if v is not None:
                raise ParameterError(opt, v, "give either --design or the controller's "
                                     "coefficients, not both")
        if controller != "closed-loop":
            raise ParameterError("--controller", controller, "a family design is feedback "
                                 "on the angle error: use closed-loop with --design")
        ctrl, design, ts = family_controller(family)
        if not math.isclose(ts, lab.ts_s, rel_tol=1e-12):
            raise ParameterError("--Ts", lab.ts_s, f"the design was discretised at Ts = {ts!r}"
                                 " s: export it at that period or design again")
    elif nums is not None and dens is not None:
        if kc is not None:
            raise ParameterError("--kc", kc, "give either --kc or --num/--den, not both")
        ctrl = discrete_tf(nums, dens, on=on)  # type: ignore[arg-type]
        design = {"name": f"discrete transfer function on the {on}, given as num/den",
                  "method": "none (coefficients used as given, powers of z^-1)",
                  "num": list(nums), "den": list(dens), "Ts": lab.ts_s}
    elif controller == "closed-loop":
        gain = lab.kc if kc is None else kc
        try:
            ctrl = proportional(gain)
        except ParameterError as exc:
            raise ParameterError("--kc", gain, "must be finite and > 0") from exc
        design = {"name": "proportional feedback P = Kc on the angle error",
                  "method": "none (static gain)", "Kc": gain, "Ts": lab.ts_s}
    else:
        if kc is not None:
            raise ParameterError("--kc", kc, "Kc is for closed-loop; open-loop uses C_OL")
        if lab.ts_s >= lab.to_s:
            raise ParameterError("--Ts", lab.ts_s, f"must be smaller than --To = {lab.to_s}")
        ctrl = open_loop_inverse(lab.km0, lab.tm0_s, lab.to_s, lab.ts_s)
        design = {"name": "open-loop inverse C_OL(s) = s (Tm0 s + 1) / (Km0 (To s + 1)^2) "
                          "on the reference",
                  "method": "Tustin (bilinear) c2d in closed form, den normalised to den[0] = 1 "
                            "(ev3drive.model.controllers.tustin_open_loop_coeffs)",
                  "Km0": lab.km0, "Tm0": lab.tm0_s, "To": lab.to_s, "Ts": lab.ts_s}
    if isinstance(reference, Signal):
        ref = reference
    elif reference == "triangle":
        ref = triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz)
    elif reference == "ramp":
        ref = ramp(lab.thdot_ref_deg_s if ramp_slope_deg_s is None else ramp_slope_deg_s)
    elif reference == "triangle-hold":
        from ev3drive.validate.verify import triangle_run

        ref, _ = triangle_run(lab)
    else:
        raise ParameterError("--reference", reference, "must be 'triangle', 'triangle-hold' "
                             "or 'ramp'")
    test = square_wave(lab.vm_pct, lab.sq_wave_freq_hz)
    return ExportSpec(controller=ctrl, lab=lab, reference=ref, test_signal=test, design=design,
                      version=versions()["ev3drive"], **kw)


def py_float(x: float) -> str:
    """An exact Python/MicroPython expression of ``x``: ``_f(mantissa, exponent)``."""
    x = float(x)
    if not math.isfinite(x):
        raise ParameterError("coefficient", x, "must be finite")
    if x == 0.0:
        return "0.0"
    m, e = math.frexp(x)
    mant, exp = int(m * (1 << 53)), e - 53
    while mant % 2 == 0:
        mant //= 2
        exp += 1
    if exp == 0:
        return f"{mant}.0"
    return f"_f({mant}, {exp})"


def c_float(x: float) -> str:
    """An exact C99 literal of ``x`` (hexadecimal floating constant)."""
    x = float(x)
    if not math.isfinite(x):
        raise ParameterError("coefficient", x, "must be finite")
    return "0.0" if x == 0.0 else x.hex()
