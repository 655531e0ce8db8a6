"""Parameters of the detailed EV3 robot and of the lab, as frozen dataclasses.

Every physical quantity carries its unit in its name and its source in the field's comment. The
default robot reproduces the behaviour the lab's parameter script expects of its protected model
(``Km0 = 6.95``, ``Tm0 = 0.095``); see ``shared/reference.md`` section 2 for the evidence.

The lab's own names (``Km``, ``Tm``, ``Kc``, ``To``, ``Ts``, ``Vm``, ``ThDotRef``, ``SqWaveFreq``,
``Km0``, ``Tm0``) map onto :class:`LabParams` fields through :data:`LAB_ALIASES`.

:data:`PLAUSIBLE_RANGES` says what values an EV3 robot plausibly has (with units and the likely
unit mix-ups); every parameter source is checked against it at the boundary
(:mod:`ev3drive.io.schema`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from typing import Any

from ev3drive.errors import ParameterError, check_finite, check_positive, check_range

__all__ = [
    "MotorParams",
    "BatteryParams",
    "FirmwareParams",
    "BodyParams",
    "SensorParams",
    "Push",
    "DisturbanceParams",
    "RobotParams",
    "LabParams",
    "FeedbackSpecs",
    "LAB_MODEL_BOX",
    "ModelRanges",
    "LAB_ALIASES",
    "PLAUSIBLE_RANGES",
    "PlausibleRange",
    "default_robot",
    "to_dict",
    "from_dict",
]


def _validate_positive(obj: Any, prefix: str, allow_zero: tuple[str, ...] = (),
                       signed: tuple[str, ...] = ()) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name in signed or isinstance(v, bool) or not isinstance(v, int | float):
            continue
        check_positive(f"{prefix}{f.name}", v, allow_zero=f.name in allow_zero)


@dataclass(frozen=True)
class MotorParams:
    """One EV3 Large Motor with its gear train, all quantities at the output shaft.

    Sources: pybricks-micropython and ev3dev motor data (no-load 1050 deg/s and 0.06 A at 9 V,
    0.173 N m at 105 rpm and 0.69 A), from which the constants below are derived; inductance from
    hobbyist measurements; backlash from teardown reports (``shared/reference.md`` section 2).
    """

    resistance_ohm: float = 5.5  # armature resistance
    inductance_h: float = 5e-3  # armature inductance, L/R about 1 ms
    ke_v_s_rad: float = 0.47  # back-EMF constant at the output shaft
    gear_efficiency: float = 0.60  # output torque = efficiency * ke * i (Kt != Ke on the brick)
    inertia_kg_m2: float = 2.5e-3  # rotor + gears reflected to the output shaft
    viscous_n_m_s_rad: float = 1e-4  # viscous friction in the motor and gears
    coulomb_n_m: float = 0.017  # Coulomb friction in the motor and gears
    friction_smoothing_rad_s: float = 0.05  # smoothing width of Coulomb friction
    backlash_deg: float = 3.0  # total free play between encoder and wheel hub
    gear_stiffness_n_m_rad: float = 20.0  # plastic gears, hub and tyre, in contact
    gear_damping_n_m_s_rad: float = 0.05  # damping of that compliance (about 0.3 of critical)
    # the physics of real motors (model/presets.py gives the sources); each off by default:
    static_friction_n_m: float = 0.0  # breakaway torque, >= coulomb; 0: no stick-slip
    stribeck_speed_rad_s: float = 0.5  # speed over which friction falls from static to Coulomb
    reverse_gain: float = 1.0  # drive in reverse relative to forward (1: symmetric)

    def __post_init__(self) -> None:
        _validate_positive(self, "motor.", allow_zero=("static_friction_n_m",))
        check_range("motor.gear_efficiency", self.gear_efficiency, 1e-3, 1.0)
        if 0.0 < self.static_friction_n_m < self.coulomb_n_m:
            raise ParameterError("motor.static_friction_n_m", self.static_friction_n_m,
                                 f"must be 0 (off) or at least coulomb_n_m = {self.coulomb_n_m}")


@dataclass(frozen=True)
class BatteryParams:
    """The EV3 battery: an open-circuit voltage behind an internal resistance (sag under load).

    Source: 6 AA cells or the Li-ion pack give about 7.0-8.3 V under load with about 0.25 ohm.
    ``open_circuit_v`` is the battery-level knob: Km rises with it; ``discharge_v_per_a_s``
    lowers it by the charge drawn during a run (0: off).
    """

    open_circuit_v: float = 7.4
    internal_resistance_ohm: float = 0.25
    # open-circuit voltage lost per ampere-second drawn (0: a battery that never discharges)
    discharge_v_per_a_s: float = 0.0

    def __post_init__(self) -> None:
        _validate_positive(self, "battery.", allow_zero=("internal_resistance_ohm",
                                                         "discharge_v_per_a_s"))


@dataclass(frozen=True)
class FirmwareParams:
    """The command path: int8 percent command, firmware PWM map, average-voltage PWM.

    Source: LEGO lms2012 firmware ``d_pwm.c``: duty = offset + slope * |u| for u != 0, and u = 0
    brakes (the bridge shorts the winding). At about 13 kHz with slow decay the average-voltage
    model is valid (ev3dev).
    """

    pwm_offset_pct: float = 5.0
    pwm_slope: float = 0.95
    command_limit_pct: float = 100.0
    integer_command: bool = True  # the command is an int8: rounded half away from zero

    def __post_init__(self) -> None:
        _validate_positive(self, "firmware.", allow_zero=("pwm_offset_pct",))
        if self.pwm_offset_pct + self.pwm_slope * self.command_limit_pct > 100.0 + 1e-9:
            raise ParameterError(
                "firmware.pwm_slope", self.pwm_slope, "offset + slope * limit must not exceed 100 %"
            )


@dataclass(frozen=True)
class BodyParams:
    """The two-wheeled body: no-slip differential drive with a front skid.

    ``mass_kg`` is a user knob; :meth:`RobotParams.with_mass` scales the yaw inertia and the rolling
    and skid load with it. Wheel size and track from pybricks DriveBase examples.
    """

    mass_kg: float = 0.9
    wheel_radius_m: float = 0.028
    half_track_m: float = 0.06
    yaw_inertia_kg_m2: float = 4e-3
    wheel_inertia_kg_m2: float = 2e-5  # wheel and tyre, each
    rolling_load_n_m: float = 0.02  # rolling and skid resistance at each wheel (Coulomb-like)
    # the body of a real robot (model/body.py has the equations); each off by default:
    com_offset_m: float = 0.0  # centre of mass from the axle's midpoint (lab's earlier: 0.1)
    com_angle_rad: float = 0.0  # its direction from the heading, to the left (earlier: 0.1)
    caster_distance_m: float = 0.15  # caster ahead of the axle (< 0: behind); assumed
    caster_friction_n: float = 0.0  # Coulomb force at the caster (0: a frictionless caster)
    tyre_friction_coeff: float = 0.0  # mu of the tyres: traction <= mu N (0: they never slip)

    def __post_init__(self) -> None:
        _validate_positive(self, "body.", allow_zero=(
            "rolling_load_n_m", "com_offset_m", "caster_friction_n", "tyre_friction_coeff"),
            signed=("com_angle_rad", "caster_distance_m"))
        check_finite("body.com_angle_rad", self.com_angle_rad)
        check_finite("body.caster_distance_m", self.caster_distance_m)
        if self.caster_distance_m == 0.0:
            raise ParameterError("body.caster_distance_m", 0.0, "must not be 0 (the caster "
                                 "would sit on the axle)")
        # the robot stands on its wheels and caster only if the centre of mass lies between
        # them: the caster's static load m g dx / lc and both wheels' loads must be >= 0
        dx = self.com_offset_m * math.cos(self.com_angle_rad)
        dy = self.com_offset_m * math.sin(self.com_angle_rad)
        share = dx / self.caster_distance_m
        if self.com_offset_m > 0.0 and not (0.0 <= share < 1.0
                                            and abs(dy) / self.half_track_m <= 1.0 - share):
            raise ParameterError(
                "body.com_offset_m", self.com_offset_m,
                f"puts the centre of mass outside the wheels and the caster (at "
                f"{self.caster_distance_m} m, angle {self.com_angle_rad} rad): the robot tips")


@dataclass(frozen=True)
class SensorParams:
    """Encoders: 360 counts per revolution, integer degrees, sampled every ``Ts``."""

    encoder_resolution_deg: float = 1.0
    quantise: bool = True

    def __post_init__(self) -> None:
        check_positive("sensors.encoder_resolution_deg", self.encoder_resolution_deg)


@dataclass(frozen=True)
class Push:
    """A constant load torque on the wheels over ``[start_s, start_s + duration_s)``.

    Positive torque acts along positive wheel rotation (forward); a hand holding the robot back
    is negative.
    """

    start_s: float
    duration_s: float
    left_n_m: float = 0.0
    right_n_m: float = 0.0

    def __post_init__(self) -> None:
        check_positive("push.start_s", self.start_s, allow_zero=True)
        check_positive("push.duration_s", self.duration_s)
        check_finite("push.left_n_m", self.left_n_m)
        check_finite("push.right_n_m", self.right_n_m)


def _default_pushes() -> tuple[Push, ...]:
    # On the default triangle reference: a hand holds back the left wheel while it drives forward
    # (2 s), pushes the right wheel backward while it reverses (5 s), then shoves both forward
    # (8 s). 0.06 N m is about the torque the motor spends on friction at 30 %, so open-loop
    # speed visibly drops or races while feedback corrects it.
    return (
        Push(2.0, 0.5, left_n_m=-0.06),
        Push(5.0, 0.5, right_n_m=-0.06),
        Push(8.0, 0.5, left_n_m=0.04, right_n_m=0.04),
    )


@dataclass(frozen=True)
class DisturbanceParams:
    """The handout's SW5: a load-torque profile on either or both wheels (a list of pushes)."""

    pushes: tuple[Push, ...] = field(default_factory=_default_pushes)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pushes", tuple(self.pushes))


@dataclass(frozen=True)
class RobotParams:
    """The whole detailed robot: two motors (left, right), battery, firmware, body, sensors.

    The default motors differ by 2-4 % (reference.md: right R 5.4, Ke 0.465, J 2.4e-3, Coulomb
    0.016; left R 5.6, Ke 0.476, J 2.5e-3, Coulomb 0.018), which makes Km differ by about 5 %.
    """

    left: MotorParams = field(default_factory=lambda: _DEFAULT_PARTS["left"])
    right: MotorParams = field(default_factory=lambda: _DEFAULT_PARTS["right"])
    battery: BatteryParams = field(default_factory=lambda: _DEFAULT_PARTS["battery"])
    firmware: FirmwareParams = field(default_factory=lambda: _DEFAULT_PARTS["firmware"])
    body: BodyParams = field(default_factory=lambda: _DEFAULT_PARTS["body"])
    sensors: SensorParams = field(default_factory=lambda: _DEFAULT_PARTS["sensors"])
    disturbance: DisturbanceParams = field(
        default_factory=lambda: _DEFAULT_PARTS["disturbance"])

    def with_battery(self, open_circuit_v: float) -> RobotParams:
        """Return a copy with another battery level (open-circuit voltage, V)."""
        return dataclasses.replace(
            self, battery=dataclasses.replace(self.battery, open_circuit_v=open_circuit_v)
        )

    def with_mass(self, mass_kg: float) -> RobotParams:
        """Return a copy with another robot mass; yaw inertia and rolling load scale with it."""
        check_positive("mass_kg", mass_kg)
        s = mass_kg / self.body.mass_kg
        body = dataclasses.replace(
            self.body,
            mass_kg=mass_kg,
            yaw_inertia_kg_m2=self.body.yaw_inertia_kg_m2 * s,
            rolling_load_n_m=self.body.rolling_load_n_m * s,
        )
        return dataclasses.replace(self, body=body)


# The parts are frozen, so one validated instance of each default serves every RobotParams()
# (building and validating them anew cost 27 us per robot, a twentieth of a simulation).
_DEFAULT_PARTS: dict[str, object] = {
    "left": MotorParams(resistance_ohm=5.6, ke_v_s_rad=0.476, inertia_kg_m2=2.5e-3,
                        coulomb_n_m=0.018),
    "right": MotorParams(resistance_ohm=5.4, ke_v_s_rad=0.465, inertia_kg_m2=2.4e-3,
                         coulomb_n_m=0.016),
    "battery": BatteryParams(), "firmware": FirmwareParams(), "body": BodyParams(),
    "sensors": SensorParams(), "disturbance": DisturbanceParams(),
}


def default_robot() -> RobotParams:
    """Return the built-in robot that reproduces the lab's protected model."""
    return RobotParams()


#: The lab's own names (Robot_model_param.m, the handout) and the LabParams field each maps to.
LAB_ALIASES: dict[str, str] = {
    "Ts": "ts_s",
    "SqWaveFreq": "sq_wave_freq_hz",
    "Vm": "vm_pct",
    "Km": "km",
    "Tm": "tm_s",
    "Km0": "km0",
    "Tm0": "tm0_s",
    "To": "to_s",
    "ThDotRef": "thdot_ref_deg_s",
    "Kc": "kc",
}


@dataclass(frozen=True)
class LabParams:
    """The lab's parameter script ``Robot_model_param.m``, with units in the names.

    Defaults are the script's, except ``tm_s``: the script's starting guess is 0.4 s, far from
    the robot; 0.1 s is the handout-consistent starting point for the green model block.
    """

    ts_s: float = 0.005  # Ts: sensor and control sampling period
    sq_wave_freq_hz: float = 1.0 / 6.0  # SqWaveFreq: test signal and reference repetition
    vm_pct: float = 30.0  # Vm: test voltage magnitude, percent of supply
    km: float = 7.0  # Km of the green model block, deg/(s %)
    tm_s: float = 0.1  # Tm of the green model block
    km0: float = 6.95  # Km0: nominal Km of the open-loop controller, deg/(s %)
    tm0_s: float = 0.095  # Tm0: nominal Tm of the open-loop controller
    to_s: float = 0.02  # To: roll-off time constant of the open-loop controller
    thdot_ref_deg_s: float = 210.0  # ThDotRef: speed of the triangle reference
    kc: float = 4.0  # Kc: proportional feedback gain, %/deg

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f.name, getattr(self, f.name))
        if self.vm_pct > 100:
            raise ParameterError("vm_pct", self.vm_pct, "must be <= 100 (percent of supply)")

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> LabParams:
        """Build from a mapping that may use the lab's names (``Km``) or the fields (``km``)."""
        known = {f.name for f in fields(cls)}
        kw: dict[str, float] = {}
        for k, v in values.items():
            name = LAB_ALIASES.get(k, k)
            if name not in known:
                raise ParameterError(k, v, f"unknown lab parameter (known: {sorted(LAB_ALIASES)})")
            kw[name] = v
        return cls(**kw)


@dataclass(frozen=True)
class ModelRanges:
    """Nominal values and ranges of G(s) = Km/(s(Tm s+1)) across operating conditions.

    Written by identification (``ranges.json``) and read by design.
    """

    km0: float
    tm0_s: float
    km_min: float
    km_max: float
    tm_min_s: float
    tm_max_s: float

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f.name, getattr(self, f.name))
        if not self.km_min <= self.km_max:
            raise ParameterError("km_range", (self.km_min, self.km_max), "min must be <= max")
        if not self.tm_min_s <= self.tm_max_s:
            raise ParameterError("tm_range", (self.tm_min_s, self.tm_max_s), "min must be <= max")

    def to_json(self) -> str:
        """Return the ranges as a JSON document."""
        return json.dumps(dataclasses.asdict(self), indent=2)

    @classmethod
    def from_json(cls, text: str) -> ModelRanges:
        """Parse :meth:`to_json` output (extra keys are ignored, e.g. provenance)."""
        d = json.loads(text)
        if "ranges" in d and isinstance(d["ranges"], dict):
            d = d["ranges"]
        names = {f.name for f in fields(cls)}
        missing = names - d.keys()
        if missing:
            raise ParameterError("ranges", sorted(missing), "missing keys in the ranges file")
        return cls(**{k: d[k] for k in names})


#: The lab's default model box (handout 3.2: "a suitable range of motor parameter values"):
#: Km 6.5-7.5 deg/(s %) and Tm 0.08-0.12 s around the script's nominal Km0 = 6.95, Tm0 = 0.095 s.
#: The one home of the box that ``design``, ``analyze`` and the studio fall back on.
LAB_MODEL_BOX = ModelRanges(km0=LabParams().km0, tm0_s=LabParams().tm0_s, km_min=6.5,
                            km_max=7.5, tm_min_s=0.08, tm_max_s=0.12)


#: The most samples of computation delay :class:`FeedbackSpecs` accepts.
MAX_DELAY_SAMPLES = 10


@dataclass(frozen=True)
class FeedbackSpecs:
    """The handout's three specs and the sampled-data loop they are checked on.

    Attributes
    ----------
    speed_deg_s : float
        ``ThDotRef``, speed of the ramp and of the triangle reference, deg/s.
    sq_wave_freq_hz : float
        ``SqWaveFreq``, frequency of the triangle reference, Hz.
    ramp_error_frac : float
        Spec 2: steady ramp error < ``ramp_error_frac * speed * 1 s``.
    u_limit_pct : float
        Spec 3: ``|u|`` must stay within this, % of supply.
    ts_s : float
        Sampling period of the controller, s.
    delay_samples : int
        Computation delay of the controller in samples (0: ``u[k] = Kc e[k]``; 1:
        ``u[k] = Kc e[k-1]``).
    periods : int
        Periods of the triangle reference simulated from rest for spec 3.
    """

    speed_deg_s: float = 210.0
    sq_wave_freq_hz: float = 1.0 / 6.0
    ramp_error_frac: float = 0.05
    u_limit_pct: float = 100.0
    ts_s: float = 0.005
    delay_samples: int = 0
    periods: int = 2

    def __post_init__(self) -> None:
        for name in ("speed_deg_s", "sq_wave_freq_hz", "ramp_error_frac", "u_limit_pct", "ts_s"):
            check_positive(name, getattr(self, name))
        if (not isinstance(self.delay_samples, int)
                or not 0 <= self.delay_samples <= MAX_DELAY_SAMPLES):
            raise ParameterError("delay_samples", self.delay_samples,
                                 f"must be an int in [0, {MAX_DELAY_SAMPLES}]")
        if not isinstance(self.periods, int) or self.periods < 1:
            raise ParameterError("periods", self.periods, "must be an int >= 1")
        if self.ts_s * 4 > 1.0 / self.sq_wave_freq_hz:
            raise ParameterError("ts_s", self.ts_s, "must be well below the reference period")

    @property
    def ramp_error_limit_deg(self) -> float:
        """Spec 2's limit on the steady ramp error, deg (``frac * speed * 1 s``)."""
        return self.ramp_error_frac * self.speed_deg_s * 1.0

    @property
    def min_loop_gain_per_s(self) -> float:
        """Spec 2 as a velocity constant: ``Kc Km > 1 / (frac * 1 s)`` (20 /s by default)."""
        return 1.0 / (self.ramp_error_frac * 1.0)

    @classmethod
    def from_lab(cls, lab: LabParams, *, delay_samples: int = 0) -> FeedbackSpecs:
        """Take speed, frequency and sampling period from :class:`LabParams`."""
        return cls(
            speed_deg_s=lab.thdot_ref_deg_s, sq_wave_freq_hz=lab.sq_wave_freq_hz,
            ts_s=lab.ts_s, delay_samples=delay_samples,
        )

    def to_dict(self) -> dict[str, float | int]:
        """Return the specs as a JSON-ready dict."""
        return {
            "speed_deg_s": self.speed_deg_s, "sq_wave_freq_hz": self.sq_wave_freq_hz,
            "ramp_error_frac": self.ramp_error_frac,
            "ramp_error_limit_deg": self.ramp_error_limit_deg,
            "min_loop_gain_per_s": self.min_loop_gain_per_s, "u_limit_pct": self.u_limit_pct,
            "ts_s": self.ts_s, "delay_samples": self.delay_samples, "periods": self.periods,
        }


def to_dict(obj: Any) -> dict[str, Any]:
    """Return a JSON-ready nested dict of a parameter dataclass (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(obj)))


def _build(cls: type, data: dict[str, Any], prefix: str) -> Any:
    kw: dict[str, Any] = {}
    by_name = {f.name: f for f in fields(cls)}
    for k, v in data.items():
        if k not in by_name:
            raise ParameterError(f"{prefix}{k}", v, f"unknown field of {cls.__name__}")
        ftype = by_name[k].type
        sub = _NESTED.get((cls.__name__, k))
        if sub is not None and isinstance(v, dict):
            kw[k] = _build(sub, v, f"{prefix}{k}.")
        elif (cls.__name__, k) == ("DisturbanceParams", "pushes"):
            kw[k] = tuple(_build(Push, p, f"{prefix}{k}.") for p in v)
        else:
            if ftype == "bool" and not isinstance(v, bool):
                raise ParameterError(f"{prefix}{k}", v, "must be true or false")
            if ftype == "float":
                if isinstance(v, str | bool):
                    raise ParameterError(f"{prefix}{k}", v, "must be a number")
                v = check_finite(f"{prefix}{k}", v)
            kw[k] = v
    return cls(**kw)


_NESTED: dict[tuple[str, str], type] = {
    ("RobotParams", "left"): MotorParams,
    ("RobotParams", "right"): MotorParams,
    ("RobotParams", "battery"): BatteryParams,
    ("RobotParams", "firmware"): FirmwareParams,
    ("RobotParams", "body"): BodyParams,
    ("RobotParams", "sensors"): SensorParams,
    ("RobotParams", "disturbance"): DisturbanceParams,
}


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a parameter dataclass from :func:`to_dict` output, validating every field."""
    try:
        return _build(cls, data, "")
    except TypeError as exc:  # a missing required field, e.g. a Push without start_s
        raise ParameterError(cls.__name__, data, str(exc)) from None


# --------------------------------------------------------------------------------------------
# Plausible ranges: the validation hook of every parameter source
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlausibleRange:
    """The plausible values of one parameter, its hard limits, and its likely unit mix-ups.

    The dataclasses above refuse what cannot be simulated (a negative resistance); this table
    says what an EV3 robot plausibly has, so that a parameter file or an option with a value
    outside it (a 7400 V battery, a 900 kg robot, Km in rad/(s %)) is refused at the boundary
    (:mod:`ev3drive.io.schema`) unless the caller allows implausible values.

    Attributes
    ----------
    lo, hi : float
        Plausible range, inclusive, in ``unit`` (``-inf``/``inf``: no plausibility check).
    unit : str
        Unit of the value, for messages.
    what : str
        What the quantity is, for messages.
    minimum : float
        Hard lower limit, never waived.
    minimum_open : bool
        Whether ``minimum`` itself is refused (``> 0`` rather than ``>= 0``).
    maximum : float
        Hard upper limit, never waived (``inf``: none).
    mixups : tuple of (float, str)
        A factor that would bring a value into range and the mix-up it reveals, e.g.
        ``(1e-3, "milliseconds rather than seconds")``.
    """

    lo: float
    hi: float
    unit: str
    what: str
    minimum: float = 0.0
    minimum_open: bool = True
    maximum: float = math.inf
    mixups: tuple[tuple[float, str], ...] = ()


_MS = ((1e-3, "milliseconds rather than seconds"),)
_MM = ((1e-3, "millimetres rather than metres"),)
_KM = ((180.0 / math.pi, "rad/(s %) rather than deg/(s %)"),
       (1e-2, "deg/s per unit command (u in -1..1) rather than per percent"))
_ANY = (-math.inf, math.inf)


def _pr(lo: float, hi: float, unit: str, what: str, **kw: Any) -> PlausibleRange:
    return PlausibleRange(lo, hi, unit, what, **kw)


#: Plausible ranges by setting: ``lab.FIELD``, ``sim.FIELD``, ``robot.motor.FIELD`` (either
#: motor), ``robot.PART.FIELD``, ``robot.push.FIELD`` (each push) and ``signal.FIELD`` (each
#: signal). Sources: ``shared/reference.md`` section 2 (the EV3 Large Motor, 6 AA or Li-ion
#: battery 7.0-8.3 V under load, a 0.9 kg robot on 56 mm wheels, 5 ms loops on the brick); the
#: studio's boxes read them. A setting without an entry has only its dataclass's checks.
PLAUSIBLE_RANGES: dict[str, PlausibleRange] = {
    "lab.ts_s": _pr(1e-3, 0.1, "s", "the sample period Ts", mixups=_MS),
    "lab.sq_wave_freq_hz": _pr(0.01, 10.0, "Hz", "the square-wave frequency SqWaveFreq"),
    "lab.vm_pct": _pr(1.0, 100.0, "%", "the test voltage Vm", maximum=100.0,
                      mixups=((100.0, "a fraction rather than percent of supply"),)),
    "lab.km": _pr(1.0, 100.0, "deg/(s %)", "the motor gain Km of G(s) = Km/(s(Tm s+1))",
                  mixups=_KM),
    "lab.tm_s": _pr(1e-3, 10.0, "s", "the time constant Tm of G(s)", mixups=_MS),
    "lab.km0": _pr(1.0, 100.0, "deg/(s %)", "the nominal gain Km0 of C_OL", mixups=_KM),
    "lab.tm0_s": _pr(1e-3, 10.0, "s", "the nominal time constant Tm0 of C_OL", mixups=_MS),
    "lab.to_s": _pr(1e-3, 10.0, "s", "the roll-off time constant To of C_OL", mixups=_MS),
    "lab.thdot_ref_deg_s": _pr(1.0, 5000.0, "deg/s", "the reference speed ThDotRef",
                               mixups=((180.0 / math.pi, "rad/s rather than deg/s"),)),
    "lab.kc": _pr(0.01, 1000.0, "%/deg", "the proportional gain Kc"),
    "sim.duration_s": _pr(0.005, 600.0, "s", "the run length", mixups=_MS),
    "sim.error_window_start_s": _pr(0.0, 600.0, "s", "the start of the error window",
                                    minimum_open=False),
    "sim.settle_window_start_s": _pr(*_ANY, "s", "the start of the settling window",
                                     minimum_open=False),
    "sim.substeps": _pr(1.0, 1000.0, "", "the RK4 steps per sample period", minimum=1.0,
                        minimum_open=False),
    "robot.battery.open_circuit_v": _pr(5.0, 10.0, "V", "the battery's open-circuit voltage",
                                        mixups=((1e-3, "millivolts rather than volts"),)),
    "robot.battery.internal_resistance_ohm": _pr(0.0, 5.0, "ohm", "the battery's internal "
                                                 "resistance", minimum_open=False),
    "robot.battery.discharge_v_per_a_s": _pr(0.0, 0.05, "V/(A s)", "the battery's discharge "
                                             "rate", minimum_open=False),
    "robot.body.mass_kg": _pr(0.2, 5.0, "kg", "the robot's mass",
                              mixups=((1e-3, "grams rather than kilograms"),)),
    "robot.body.wheel_radius_m": _pr(0.005, 0.15, "m", "the wheel radius", mixups=_MM),
    "robot.body.half_track_m": _pr(0.02, 0.5, "m", "half the track width", mixups=_MM),
    "robot.body.yaw_inertia_kg_m2": _pr(1e-5, 1.0, "kg m^2", "the yaw inertia"),
    "robot.body.wheel_inertia_kg_m2": _pr(1e-8, 1e-2, "kg m^2", "a wheel's inertia"),
    "robot.body.rolling_load_n_m": _pr(0.0, 1.0, "N m", "the rolling load", minimum_open=False),
    "robot.body.com_offset_m": _pr(0.0, 0.3, "m", "the centre of mass's offset from the axle",
                                   minimum_open=False, mixups=_MM),
    "robot.body.com_angle_rad": _pr(-math.pi, math.pi, "rad", "the centre of mass's direction",
                                    minimum=-math.inf),
    "robot.body.caster_distance_m": _pr(-0.5, 0.5, "m", "the caster's distance from the axle",
                                        minimum=-math.inf),
    "robot.body.caster_friction_n": _pr(0.0, 10.0, "N", "the caster's friction force",
                                        minimum_open=False),
    "robot.body.tyre_friction_coeff": _pr(0.0, 2.0, "", "the tyres' friction coefficient",
                                          minimum_open=False),
    "robot.motor.resistance_ohm": _pr(0.5, 50.0, "ohm", "the armature resistance"),
    "robot.motor.inductance_h": _pr(1e-5, 0.1, "H", "the armature inductance"),
    "robot.motor.ke_v_s_rad": _pr(0.05, 5.0, "V s/rad", "the back-EMF constant",
                                  mixups=((180.0 / math.pi, "V s/deg rather than V s/rad"),)),
    "robot.motor.gear_efficiency": _pr(0.05, 1.0, "", "the gear efficiency", maximum=1.0),
    "robot.motor.inertia_kg_m2": _pr(1e-5, 0.1, "kg m^2", "the motor inertia"),
    "robot.motor.viscous_n_m_s_rad": _pr(1e-7, 0.1, "N m s/rad", "the viscous friction"),
    "robot.motor.coulomb_n_m": _pr(1e-4, 0.5, "N m", "the Coulomb friction"),
    "robot.motor.friction_smoothing_rad_s": _pr(1e-4, 10.0, "rad/s", "the friction smoothing"),
    "robot.motor.backlash_deg": _pr(0.01, 30.0, "deg", "the backlash"),
    "robot.motor.static_friction_n_m": _pr(0.0, 0.5, "N m", "the static friction",
                                           minimum_open=False),
    "robot.motor.stribeck_speed_rad_s": _pr(1e-3, 50.0, "rad/s", "the Stribeck speed"),
    "robot.motor.reverse_gain": _pr(0.5, 1.5, "", "the reverse-drive gain"),
    # stiffness and damping: SimConfig's RK4 guard judges them with the step they need
    "robot.motor.gear_stiffness_n_m_rad": _pr(*_ANY, "N m/rad", "the gear stiffness"),
    "robot.motor.gear_damping_n_m_s_rad": _pr(*_ANY, "N m s/rad", "the gear damping"),
    "robot.firmware.pwm_offset_pct": _pr(0.0, 30.0, "%", "the PWM offset", minimum_open=False,
                                         maximum=100.0),
    "robot.firmware.pwm_slope": _pr(0.1, 1.0, "", "the PWM slope"),
    "robot.firmware.command_limit_pct": _pr(1.0, 100.0, "%", "the command limit",
                                            maximum=100.0),
    "robot.sensors.encoder_resolution_deg": _pr(0.01, 10.0, "deg", "the encoder resolution"),
    "robot.push.start_s": _pr(0.0, 600.0, "s", "a push's start", minimum_open=False),
    "robot.push.duration_s": _pr(1e-3, 600.0, "s", "a push's length"),
    # a push's torque is judged at run time: the divergence guard names its stall-torque multiple
    "signal.freq_hz": _pr(0.01, 10.0, "Hz", "a signal's frequency"),
    "signal.start_s": _pr(0.0, 600.0, "s", "a signal's start", minimum_open=False),
}
