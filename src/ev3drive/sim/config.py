"""What one run of the detailed robot is: :class:`SimConfig`, the switch map, the packed vector.

:class:`SimConfig` says what to run (robot, lab parameters, mode, disturbance, duration, integrator
sub-steps, computation delay, and optionally explicit signals and controllers);
:func:`pack_params` turns it into the flat vector the compiled engine reads, and
:func:`_apply_variation` fills a batch's rows. Running it is :mod:`ev3drive.sim.run`.

Modes (the handout's switch settings):

=============  ==========================  ===============================================
mode           SW1 SW2 SW3 SW4             motor command
=============  ==========================  ===============================================
identify       down up down up             the square-wave test voltage (Vm, SqWaveFreq)
open-loop      down up up down             C_OL(z) (Tustin, Km0, Tm0, To, Ts) on the reference
closed-loop    up down up down             Kc (reference - measured angle)
=============  ==========================  ===============================================

SW5 = up adds the disturbance (``disturbance=True``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.controllers import (
    DiscreteController,
    direct_voltage,
    open_loop_inverse,
    proportional,
    tustin_open_loop_coeffs,
)
from ev3drive.model.layout import (
    BD_IZ,
    BD_ROLL,
    C_AW,
    C_DEN,
    C_FF,
    C_NFF,
    C_NUM,
    CTRL_L,
    CTRL_R,
    P_SIZE,
    PARAM_NAMES,
    SIG_REF_L,
    SIG_REF_R,
    SIG_SIZE,
    SIG_TEST_L,
    SIG_TEST_R,
)
from ev3drive.model.params import (
    LAB_ALIASES,
    LabParams,
    MotorParams,
    RobotParams,
    from_dict,
    to_dict,
)
from ev3drive.model.presets import preset
from ev3drive.model.signals import Signal, square_wave, triangle_wave, zero
from ev3drive.sim.timing import Timing

if TYPE_CHECKING:
    from ev3drive.io.schema import Origins

__all__ = [
    "Mode",
    "MODES",
    "MAX_SAMPLES",
    "SimConfig",
    "mode_from_switches",
    "pack_params",
    "BATCH_ALIASES",
    "GearMode",
    "RK4_SAFETY",
    "gear_modes",
    "rk4_step_limit",
    "lab_with",
]

Mode = Literal["identify", "open-loop", "closed-loop"]
#: Most samples one run may hold: its traces take 16 channels x 8 bytes a sample (128 MB here),
#: so ``duration_s = 1e12`` is refused before anything is allocated.
MAX_SAMPLES = 1_000_000
#: Default RK4 step: 4 sub-steps at the lab's Ts = 5 ms.
DEFAULT_STEP_S = 1.25e-3
MODES: tuple[str, ...] = ("identify", "open-loop", "closed-loop")

#: Fraction of RK4's exact linear stability limit a step may use. The gear contact is linear
#: beyond the play, so past the limit the run truly diverges; the 20 % margin covers what the
#: linearisation leaves out (the rounded corners of the dead zone, the friction and back-EMF
#: coupling, the other wheel's gear engaging at the same time).
RK4_SAFETY = 0.8


def _rk4_gain(z: np.ndarray) -> np.ndarray:
    return np.abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))


@functools.lru_cache(maxsize=512)
def rk4_step_limit(lam: complex) -> float:
    """Largest step ``h`` (s) for which classical RK4 is stable on ``dx/dt = lam x``.

    Exact for the linear test equation: the first ``|lam h|`` along the ray of ``lam`` where
    the amplification ``|1 + z + z^2/2 + z^3/6 + z^4/24|`` exceeds 1 (2.785 on the negative
    real axis, 2 sqrt 2 = 2.83 on the imaginary axis). ``inf`` for ``lam = 0``.
    """
    mag = abs(lam)
    if mag == 0.0:
        return math.inf
    u = lam / mag
    r = np.linspace(0.0, 4.0, 401)[1:]
    bad = np.nonzero(_rk4_gain(r * u) > 1.0 + 1e-12)[0]
    if bad.size == 0:  # only in the right half plane, never for a passive contact
        return 0.0
    lo, hi = (r[bad[0] - 1] if bad[0] > 0 else 0.0), r[bad[0]]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _rk4_gain(np.array(mid * u)) > 1.0 + 1e-12:
            hi = mid
        else:
            lo = mid
    return lo / mag


class GearMode(NamedTuple):
    """The stiff mode of one motor's gear contact (backlash engaged), linearised."""

    side: str  #: "left" or "right"
    j_motor_kg_m2: float  #: the motor's inertia at the output shaft
    j_wheel_kg_m2: float  #: wheel-side inertia: the smallest eigenvalue of the wheel mass matrix
    freq_hz: float  #: undamped natural frequency sqrt(k / J_red) / 2 pi
    zeta: float  #: damping ratio c / (2 sqrt(k J_red))
    eigenvalue: complex  #: the fastest root of J_red s^2 + c s + k
    h_limit_s: float  #: RK4_SAFETY times RK4's exact stability limit for that root
    blame: str  #: the parameter that makes the mode fast (stiffness, or damping if overdamped)


def gear_modes(robot: RobotParams) -> tuple[GearMode, GearMode]:
    """The (left, right) gear-contact modes and the largest RK4 step each allows.

    When the play is taken up, the contact (stiffness k, damping c) couples the motor inertia
    J_m to the wheel side. The wheel side's smallest inertia is the smallest eigenvalue
    ``a - |c_M|`` of the wheel mass matrix ``[[a, c_M], [c_M, a]]`` (the in- or anti-phase motion
    of both wheels); with the reduced inertia ``J_red = J_m J_w / (J_m + J_w)`` the contact obeys
    ``J_red x'' + c x' + k x = 0``.
    """
    b = robot.body
    r = b.wheel_radius_m
    trans = b.mass_kg * r * r / 4.0
    rot = b.yaw_inertia_kg_m2 * r * r / (4.0 * b.half_track_m ** 2)
    j_w = trans + rot + b.wheel_inertia_kg_m2 - abs(trans - rot)
    return tuple(_gear_mode(side, getattr(robot, side), j_w)  # type: ignore[return-value]
                 for side in ("left", "right"))


@functools.lru_cache(maxsize=256)  # SimConfig checks it on every construction
def _gear_mode(side: str, m: MotorParams, j_w: float) -> GearMode:
    j_m = m.inertia_kg_m2
    j_red = j_m * j_w / (j_m + j_w)
    k, c = m.gear_stiffness_n_m_rad, m.gear_damping_n_m_s_rad
    disc = complex(c * c - 4.0 * k * j_red) ** 0.5
    roots = ((-c + disc) / (2.0 * j_red), (-c - disc) / (2.0 * j_red))
    lam = max(roots, key=abs)
    zeta = c / (2.0 * math.sqrt(k * j_red)) if k > 0 else math.inf
    blame = "gear_damping_n_m_s_rad" if zeta > 1.0 else "gear_stiffness_n_m_rad"
    return GearMode(side, j_m, j_w, math.sqrt(k / j_red) / (2.0 * math.pi), zeta, lam,
                    float(RK4_SAFETY * rk4_step_limit(lam)), f"robot.{side}.{blame}")


_SWITCH_MODES = {
    ("down", "up", "down", "up"): "identify",
    ("down", "up", "up", "down"): "open-loop",
    ("up", "down", "up", "down"): "closed-loop",
}


def mode_from_switches(sw1: str, sw2: str, sw3: str, sw4: str, sw5: str = "down"
                       ) -> tuple[str, bool]:
    """Map the handout's magenta switches to ``(mode, disturbance)``.

    Raises
    ------
    ParameterError
        For a position other than ``up``/``down`` or a combination the lab does not use, naming
        the switches.
    """
    pos = [str(x).lower() for x in (sw1, sw2, sw3, sw4, sw5)]
    for i, v in enumerate(pos, 1):
        if v not in ("up", "down"):
            raise ParameterError(f"SW{i}", v, "must be 'up' or 'down'")
    mode = _SWITCH_MODES.get(tuple(pos[:4]))
    if mode is None:
        given = " ".join(f"SW{i}={v}" for i, v in enumerate(pos[:4], 1))
        known = "; ".join(
            f"{m}: " + " ".join(f"SW{i}={v}" for i, v in enumerate(k, 1))
            for k, m in _SWITCH_MODES.items()
        )
        raise ParameterError("switches", given, f"inconsistent combination (lab uses {known})")
    return mode, pos[4] == "up"


@dataclass(frozen=True)
class SimConfig:
    """Everything one run of the detailed robot needs.

    Parameters
    ----------
    mode : {"identify", "open-loop", "closed-loop"}
        Which scenario (see the module docstring). It chooses the default signals and controllers.
    robot : RobotParams
        The detailed robot.
    lab : LabParams
        The lab's parameters: Ts, Vm, SqWaveFreq, ThDotRef, Km and Tm of the green model block,
        Km0, Tm0, To of the open-loop controller, Kc of the feedback.
    disturbance : bool
        The handout's SW5: apply ``robot.disturbance`` (a load-torque profile on the wheels).
    duration_s : float
        Length of the run; must be a whole number of sample periods.
    substeps : int, optional
        RK4 steps per sample period. By default ``ceil(Ts / 1.25 ms)`` (4 at the lab's 5 ms),
        which keeps the angles within 0.003 degree of a tight solve_ivp. A count whose step
        exceeds twice the fastest electrical time constant L/R is refused: RK4 would be
        unstable there.
    delay_samples : int
        0, or 1 for one sample of computation delay between reading the encoders and applying
        the command.
    reference, test_signal : Signal or (Signal, Signal), optional
        Angle reference (deg) and test voltage (%), for both wheels or per wheel (left, right).
        By default: the triangle wave (ThDotRef, SqWaveFreq) in the control modes, zero in
        ``identify``; the square wave (Vm, SqWaveFreq).
    controller_left, controller_right : DiscreteController, optional
        By default from ``mode``: the test voltage, the Tustin C_OL, or proportional Kc.
    error_window_start_s : float
        Error statistics of the run summary start here (after the start-up transient).
    settle_window_start_s : float
        The summary's settling statistics (``settle_error_min/max_*_deg``,
        ``settle_reversals_*``) cover the samples with ``t >=`` this; ``inf`` (the default)
        disables them. Written as null in the sidecar when infinite.
    sync_kp, sync_ki : float
        The wheel synchronisation layer (:mod:`ev3drive.design.sync`): ``v = kp e_d + ki
        sum(e_d Ts)`` on ``e_d = e_L - e_R`` (deg) is added to the left command and taken from
        the right, %/deg and %/(deg s); 0 and 0 (the default) is off. Feedback modes only.
    timing : Timing, optional
        When the controller runs (:mod:`ev3drive.sim.timing`): ``None`` or fixed is ``k Ts``
        (the results of every run before timing models existed, bit for bit); jitter with gaps,
        or a real log's sample times. Not part of the parameter file: it is an option of the
        run (``verify --timing``), recorded in :meth:`to_dict` when not fixed.
    """

    mode: Mode = "identify"
    robot: RobotParams = field(default_factory=RobotParams)
    lab: LabParams = field(default_factory=LabParams)
    disturbance: bool = False
    duration_s: float = 10.0
    substeps: int | None = None
    delay_samples: int = 0
    reference: Signal | tuple[Signal, Signal] | None = None
    test_signal: Signal | tuple[Signal, Signal] | None = None
    controller_left: DiscreteController | None = None
    controller_right: DiscreteController | None = None
    error_window_start_s: float = 1.0
    settle_window_start_s: float = math.inf
    sync_kp: float = 0.0
    sync_ki: float = 0.0
    timing: Timing | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ParameterError("mode", self.mode, f"must be one of {list(MODES)}")
        for name in ("sync_kp", "sync_ki"):
            check_positive(name, getattr(self, name), allow_zero=True)
        if (self.sync_kp or self.sync_ki) and any(c.input != "error"
                                                  for c in self.controllers()):
            raise ParameterError("sync_kp", self.sync_kp, "the synchronisation layer acts on "
                                 "the wheels' errors: both controllers need input='error'")
        check_positive("duration_s", self.duration_s)
        check_positive("error_window_start_s", self.error_window_start_s, allow_zero=True)
        sw = self.settle_window_start_s
        if isinstance(sw, str | bool) or not isinstance(sw, int | float | np.number) \
                or math.isnan(sw) or sw < 0:
            raise ParameterError("settle_window_start_s", sw, "must be a number >= 0 "
                                 "(inf: no settling window)")
        if self.substeps is not None and (
                not isinstance(self.substeps, int | np.integer) or self.substeps < 1):
            raise ParameterError("substeps", self.substeps, "must be an integer >= 1")
        h = self.lab.ts_s / self.n_substeps
        tau_e = min(m.inductance_h / m.resistance_ohm for m in (self.robot.left, self.robot.right))
        if h > 2.0 * tau_e:
            raise ParameterError(
                "substeps", self.substeps, f"gives an RK4 step of {h * 1e3:.3g} ms, above the "
                f"stability limit 2 L/R = {2e3 * tau_e:.3g} ms; use at least "
                f"{math.ceil(self.lab.ts_s / (2.0 * tau_e))}")
        for mode in gear_modes(self.robot):
            if h > mode.h_limit_s:
                motor = getattr(self.robot, mode.side)
                name = mode.blame
                value = getattr(motor, name.rsplit(".", 1)[1])
                need = math.ceil(self.lab.ts_s / mode.h_limit_s - 1e-9)
                fix = "smaller damping" if name.endswith("damping_n_m_s_rad") \
                    else "smaller stiffness"
                raise ParameterError(
                    name, value,
                    f"with the {mode.side} motor inertia {mode.j_motor_kg_m2:.3g} kg m^2 and "
                    f"the wheel-side inertia {mode.j_wheel_kg_m2:.3g} kg m^2 the gear contact "
                    f"has its natural frequency at {mode.freq_hz:.3g} Hz (damping ratio "
                    f"{mode.zeta:.2g}); the RK4 step {h * 1e3:.3g} ms exceeds the stability limit "
                    f"{mode.h_limit_s * 1e3:.3g} ms ({RK4_SAFETY:g} of RK4's bound "
                    f"|lambda h| <= {abs(mode.eigenvalue) * mode.h_limit_s / RK4_SAFETY:.3g}); "
                    f"use substeps >= {need} or a {fix}")
        if self.delay_samples not in (0, 1):
            raise ParameterError("delay_samples", self.delay_samples, "must be 0 or 1")
        ts = self.lab.ts_s
        n = self.duration_s / ts
        if n > MAX_SAMPLES:  # refused before the engine allocates n samples of every channel
            raise ParameterError(
                "duration_s", self.duration_s, f"is {n:.3g} samples at Ts = {ts:g} s; a run "
                f"holds at most {MAX_SAMPLES:,} ({MAX_SAMPLES * ts:g} s at this Ts)")
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            raise ParameterError(
                "duration_s", self.duration_s, f"must be a whole number (>= 1) of Ts = {ts} s"
            )
        for sig in (*self.references(), *self.test_signals()):
            if sig.kind in ("square", "triangle") and ts >= 0.5 / sig.freq_hz:
                raise ParameterError(
                    "ts_s", ts, f"must be below half the signal period {0.5 / sig.freq_hz:g} s"
                )
        if self.mode == "open-loop" and self.controller_left is None and ts >= self.lab.to_s:
            raise ParameterError("ts_s", ts, f"must be smaller than To = {self.lab.to_s} s")

    @property
    def n_substeps(self) -> int:
        """RK4 steps per sample period, the default resolved."""
        if self.substeps is not None:
            return int(self.substeps)
        return max(1, math.ceil(self.lab.ts_s / DEFAULT_STEP_S - 1e-9))

    @property
    def n_steps(self) -> int:
        """Number of sample periods in the run (intervals of the schedule when not fixed)."""
        if self.timing is None or self.timing.is_fixed:
            return round(self.duration_s / self.lab.ts_s)
        return int(self.sample_times().size - 1)

    def sample_times(self) -> np.ndarray:
        """The controller's sample instants, s: ``k Ts`` unless :attr:`timing` says otherwise."""
        return (self.timing or Timing()).sample_times(self.lab.ts_s, self.duration_s)

    def schedule(self) -> np.ndarray:
        """What the engine takes: empty for fixed timing (``t_k = k Ts`` computed in the loop,
        as always), else :meth:`sample_times`."""
        if self.timing is None or self.timing.is_fixed:
            return np.empty(0)
        return self.sample_times()

    def references(self) -> tuple[Signal, Signal]:
        """The (left, right) angle references, defaults resolved."""
        if self.reference is None:
            if self.mode == "identify":
                return zero(), zero()
            sig = triangle_wave(self.lab.thdot_ref_deg_s, self.lab.sq_wave_freq_hz)
            return sig, sig
        return _pair(self.reference)

    def test_signals(self) -> tuple[Signal, Signal]:
        """The (left, right) test voltages, defaults resolved."""
        if self.test_signal is None:
            sig = square_wave(self.lab.vm_pct, self.lab.sq_wave_freq_hz)
            return sig, sig
        return _pair(self.test_signal)

    def controllers(self) -> tuple[DiscreteController, DiscreteController]:
        """The (left, right) controllers, defaults resolved from ``mode``."""
        default = self._default_controller()
        return (self.controller_left or default, self.controller_right or default)

    def _default_controller(self) -> DiscreteController:
        lab = self.lab
        if self.mode == "identify":
            return direct_voltage()
        if self.mode == "open-loop":
            return open_loop_inverse(lab.km0, lab.tm0_s, lab.to_s, lab.ts_s)
        return proportional(lab.kc)

    def replace(self, **changes: Any) -> SimConfig:
        """Return a copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- keyword shortcuts for notebooks: the lab's names, no nested dataclasses to build ---

    @classmethod
    def lab_run(cls, mode: Mode = "identify", *, disturbance: bool = False,
                duration_s: float = 10.0, delay_samples: int = 0,
                robot: RobotParams | None = None, battery_v: float | None = None,
                mass_kg: float | None = None, **lab: float) -> SimConfig:
        """A run set up as in the lab: the mode and the script's parameters as keywords.

        ``SimConfig.lab_run("closed-loop", Kc=3.5, disturbance=True)`` is
        ``SimConfig(mode="closed-loop", lab=LabParams(kc=3.5), disturbance=True)``.

        Parameters
        ----------
        mode : {"identify", "open-loop", "closed-loop"}
            The handout's switch setting (:func:`mode_from_switches` maps the switches).
        disturbance : bool
            SW5 up: the wheel pushes.
        duration_s : float
            Length of the run, a whole number of ``Ts``.
        delay_samples : int
            0, or 1 sample of computation delay.
        robot : RobotParams, optional
            The detailed robot (default the built-in one).
        battery_v, mass_kg : float, optional
            Battery open-circuit voltage (V) and robot mass (kg) of that robot, as the CLI's
            ``--battery-v`` and ``--mass-kg``.
        **lab : float
            :class:`~ev3drive.model.params.LabParams` values by the lab's names (``Ts``,
            ``SqWaveFreq``, ``Vm``, ``Km``, ``Tm``, ``Km0``, ``Tm0``, ``To``, ``ThDotRef``,
            ``Kc``: :data:`~ev3drive.model.params.LAB_ALIASES`) or the field names (``ts_s``,
            ``kc``, ...); the rest keep the script's defaults. The ``lab`` values of
            :func:`ev3drive.io.paramfile.load_param_file` pass straight in.

        Raises
        ------
        ParameterError
            For an unknown keyword (naming the known ones), a value that is not a number, one
            parameter given by both names, or a value :class:`LabParams` refuses.
        """
        base = robot if robot is not None else RobotParams()
        if battery_v is not None:
            base = base.with_battery(check_positive("battery_v", battery_v))
        if mass_kg is not None:
            base = base.with_mass(mass_kg)
        return cls(mode=mode, robot=base, lab=lab_with(LabParams(), lab),
                   disturbance=disturbance, duration_s=duration_s, delay_samples=delay_samples)

    def with_lab(self, **lab: float) -> SimConfig:
        """A copy with some lab parameters changed, by the lab's or the field names.

        ``config.with_lab(Kc=5)``; see :meth:`lab_run` for the names.
        """
        return self.replace(lab=lab_with(self.lab, lab))

    def to_dict(self) -> dict[str, Any]:
        """Return the full configuration as a JSON-ready nested dict (see :meth:`from_dict`)."""
        refs, tests, ctrls = self.references(), self.test_signals(), self.controllers()
        return {
            "sim": {
                "mode": self.mode, "disturbance": self.disturbance,
                "duration_s": self.duration_s, "substeps": self.n_substeps,
                "delay_samples": self.delay_samples,
                "error_window_start_s": self.error_window_start_s,
                "settle_window_start_s": _json_time(self.settle_window_start_s),
                # written only when on, so a sidecar without the layer reads as before
                **({"sync_kp": self.sync_kp, "sync_ki": self.sync_ki}
                   if self.sync_kp or self.sync_ki else {}),
                # only when not fixed, so that today's sidecars stay as they were
                **({} if self.timing is None or self.timing.is_fixed
                   else {"timing": self.timing.to_params()}),
            },
            "lab": to_dict(self.lab),
            "robot": to_dict(self.robot),
            "signals": {
                "reference_left": _signal_to_dict(refs[0]),
                "reference_right": _signal_to_dict(refs[1]),
                "test_left": _signal_to_dict(tests[0]), "test_right": _signal_to_dict(tests[1]),
            },
            "controllers": {"left": _controller_to_dict(ctrls[0]),
                            "right": _controller_to_dict(ctrls[1])},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, allow_implausible: bool = False,
                  origins: Origins | None = None) -> SimConfig:
        """Build from a nested mapping; missing entries take their defaults.

        Sections: ``sim`` (mode, disturbance, duration_s, substeps, delay_samples,
        error_window_start_s, settle_window_start_s: null or missing is inf), ``lab`` (lab names
        such as ``Km`` or field names such as ``km``),
        ``robot`` (nested ``left``, ``right``, ``battery``, ``firmware``, ``body``, ``sensors``,
        ``disturbance``), ``signals`` (``reference_left`` ... ``test_right``) and ``controllers``
        (``left``, ``right`` with ``num``, ``den``, ``input``); a sidecar's ``versions`` and
        ``provenance`` are accepted and not used.

        Parameters
        ----------
        data : mapping
            The sections, e.g. :meth:`to_dict` output or a parsed parameter file.
        allow_implausible : bool
            Accept values outside their plausible physical ranges
            (:data:`ev3drive.model.params.PLAUSIBLE_RANGES`); the hard limits still hold.
        origins : Origins, optional
            What the user wrote for each setting (file, line, key or option), so that every
            error names it.

        Raises
        ------
        ParameterError
            A :class:`~ev3drive.io.schema.SchemaError` for a wrong type, shape or unknown entry
            (:func:`ev3drive.io.schema.validate_sections`), an
            :class:`~ev3drive.io.schema.ImplausibleValueError`, or the parameters' own checks,
            each naming the setting as the user wrote it.
        """
        # the schema (pydantic) is loaded here, not with the module: a run's results unpickle,
        # and a figure process draws them, without it (apps/figure_worker.py)
        from ev3drive.io.schema import Origins, validate_sections

        clean = validate_sections(data, origins=origins, allow_implausible=allow_implausible)
        names = origins or Origins({f"lab.{LAB_ALIASES.get(k, k)}": f"lab.{k}"
                                    for k in (data.get("lab") or {})})
        try:
            return cls._from_clean(clean)
        except ParameterError as exc:
            raise names.rename(exc) from None

    @classmethod
    def _from_clean(cls, data: dict[str, Any]) -> SimConfig:
        kw: dict[str, Any] = dict(data.get("sim", {}))
        if "timing" in kw:
            kw["timing"] = Timing.from_params(kw["timing"])
        if "settle_window_start_s" in kw:
            kw["settle_window_start_s"] = _time_from_json("sim.settle_window_start_s",
                                                          kw["settle_window_start_s"])
        kw["lab"] = LabParams.from_mapping(data.get("lab", {}))
        kw["robot"] = _merge_robot(data.get("robot", {}))
        sigs = data.get("signals", {})
        for key, pair in (("reference", ("reference_left", "reference_right")),
                          ("test_signal", ("test_left", "test_right"))):
            if any(p in sigs for p in pair):
                if not all(p in sigs for p in pair):
                    raise ParameterError("signals", sorted(sigs), f"give both {pair}")
                kw[key] = tuple(_signal_from_dict(sigs[p], f"signals.{p}") for p in pair)
        ctrls = data.get("controllers", {})
        for side in ("left", "right"):
            if side in ctrls:
                c = ctrls[side]
                kw[f"controller_{side}"] = DiscreteController(
                    tuple(c["num"]), tuple(c["den"]), c.get("input", "reference"),
                    tuple(c.get("ff_num", ())), c.get("aw_beta", 0.0))
        unknown = set(sigs) - {"reference_left", "reference_right", "test_left", "test_right"}
        unknown |= {f"controllers.{k}" for k in set(ctrls) - {"left", "right"}}
        if unknown:
            raise ParameterError("signals/controllers", sorted(unknown), "unknown entries")
        return cls(**kw)


_LAB_FIELDS = tuple(f.name for f in dataclasses.fields(LabParams))


def lab_with(base: LabParams, values: dict[str, Any]) -> LabParams:
    """``base`` with ``values`` applied, keyed by the lab's names (``Kc``) or the fields (``kc``).

    Raises
    ------
    ParameterError
        For an unknown name (listing the known ones), a value that is not a real number (a
        bool or a string is refused, not converted), or one parameter given by both names.
    """
    changes: dict[str, float] = {}
    given: dict[str, str] = {}
    for name, value in values.items():
        field_name = LAB_ALIASES.get(name, name)
        if field_name not in _LAB_FIELDS:
            raise ParameterError(name, value, "unknown lab parameter (the lab's names: "
                                 f"{', '.join(LAB_ALIASES)}; or the fields: "
                                 f"{', '.join(_LAB_FIELDS)})")
        if field_name in given:
            raise ParameterError(name, value, f"given twice (also as {given[field_name]})")
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer
                                                     | np.floating):
            raise ParameterError(name, value, "must be a number")
        given[field_name] = name
        changes[field_name] = float(value)
    try:
        return dataclasses.replace(base, **changes)
    except ParameterError as exc:  # name the keyword as the user wrote it (Kc, not kc)
        name = given.get(exc.name, exc.name)
        raise ParameterError(name, values.get(name, exc.value), exc.reason) from None


def _pair(x: Signal | tuple[Signal, Signal]) -> tuple[Signal, Signal]:
    if isinstance(x, Signal):
        return x, x
    a, b = x
    return a, b


def _json_time(t: float) -> float | None:
    """A time for strict JSON: ``inf`` ("never") as None."""
    return None if math.isinf(t) else t


def _time_from_json(name: str, v: Any) -> float:
    """Inverse of :func:`_json_time`: None (or a missing entry) is ``inf``; TOML's ``inf`` too."""
    if v is None:
        return math.inf
    if isinstance(v, str | bool):
        raise ParameterError(name, v, "must be a number (or null for never)")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ParameterError(name, v, "must be a number (or null for never)") from None


def _signal_to_dict(sig: Signal) -> dict[str, Any]:
    d = to_dict(sig)
    d["hold_s"] = _json_time(sig.hold_s)
    return d


def _signal_from_dict(data: Any, where: str) -> Signal:
    if not isinstance(data, dict):
        return from_dict(Signal, data)
    data = dict(data)
    hold = _time_from_json(f"{where}.hold_s", data.pop("hold_s", None))
    return dataclasses.replace(from_dict(Signal, data), hold_s=hold)


def _merge_robot(data: dict[str, Any]) -> RobotParams:
    # ``preset`` names the robot the other entries modify (model/presets.py); default lab
    data = dict(data)
    base = to_dict(preset(data.pop("preset", "lab")))
    for k, v in data.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}
        else:
            base[k] = v
    return from_dict(RobotParams, base)


def _controller_to_dict(c: DiscreteController) -> dict[str, Any]:
    """A controller for the sidecar; feedforward and anti-windup only when present."""
    d: dict[str, Any] = {"num": list(c.num), "den": list(c.den), "input": c.input}
    if c.ff_num:
        d["ff_num"] = list(c.ff_num)
    if c.aw_beta:
        d["aw_beta"] = c.aw_beta
    return d


def _pushes_array(config: SimConfig) -> np.ndarray:
    pushes = config.robot.disturbance.pushes
    if not pushes:
        return np.zeros((0, 4))
    return np.array([[p.start_s, p.duration_s, p.left_n_m, p.right_n_m] for p in pushes],
                    dtype=float)


def pack_params(config: SimConfig) -> np.ndarray:
    """Return the flat parameter vector the compiled engine reads (see ``layout.PARAM_NAMES``)."""
    p = np.zeros(P_SIZE)
    idx = _INDEX
    robot = config.robot
    for side in ("left", "right"):
        motor = getattr(robot, side)
        for f in _MOTOR_FIELDS:
            p[idx[f"robot.{side}.{f}"]] = getattr(motor, f)
    for group, names in _GROUP_FIELDS.items():
        obj = getattr(robot, group)
        for f in names:
            p[idx[f"robot.{group}.{f}"]] = float(getattr(obj, f))
    lab = config.lab
    p[idx["lab.ts_s"]] = lab.ts_s
    p[idx["lab.km"]] = lab.km
    p[idx["lab.tm_s"]] = lab.tm_s
    p[idx["disturbance"]] = 1.0 if config.disturbance else 0.0
    p[idx["disturbance_scale"]] = 1.0
    p[idx["delay_samples"]] = config.delay_samples
    p[idx["substeps"]] = config.n_substeps
    p[idx["error_window_start_s"]] = config.error_window_start_s
    p[idx["settle_window_start_s"]] = config.settle_window_start_s
    p[idx["sync.kp"]] = config.sync_kp
    p[idx["sync.ki"]] = config.sync_ki
    refs, tests = config.references(), config.test_signals()
    for base, sig in zip((SIG_REF_L, SIG_REF_R, SIG_TEST_L, SIG_TEST_R), (*refs, *tests),
                         strict=True):
        p[base:base + SIG_SIZE] = (sig.code, sig.amplitude, sig.freq_hz, sig.start_s,
                                   sig.hold_s)
    for base, c in zip((CTRL_L, CTRL_R), config.controllers(), strict=True):
        p[base] = c.input_code
        p[base + 1] = len(c.num)
        p[base + 2] = len(c.den)
        p[base + C_NUM:base + C_NUM + len(c.num)] = c.num
        p[base + C_DEN:base + C_DEN + len(c.den)] = c.den
        p[base + C_AW] = c.aw_beta
        p[base + C_NFF] = len(c.ff_num)
        p[base + C_FF:base + C_FF + len(c.ff_num)] = c.ff_num
    return p


_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}
_MOTOR_FIELDS = tuple(f.name for f in dataclasses.fields(MotorParams))
_GROUP_FIELDS = {
    g: tuple(n.split(".")[2] for n in PARAM_NAMES if n.startswith(f"robot.{g}."))
    for g in ("battery", "firmware", "body", "sensors")
}




# --- batch --------------------------------------------------------------------------------

#: Short names accepted by :func:`simulate_batch` besides the dotted ``PARAM_NAMES``.
BATCH_ALIASES: dict[str, str] = {
    **{k: f"lab.{v}" for k, v in LAB_ALIASES.items()},
    "battery_v": "robot.battery.open_circuit_v",
    "mass_kg": "mass_kg",
}
_ALLOW_ZERO = {"robot.battery.internal_resistance_ohm", "robot.firmware.pwm_offset_pct",
               "robot.body.rolling_load_n_m", "disturbance_scale", "error_window_start_s",
               "settle_window_start_s",
               "robot.sensors.quantise", "robot.firmware.integer_command",
               # the real-motor effects, 0 where they are off (an ablation switches them off)
               "robot.left.static_friction_n_m", "robot.right.static_friction_n_m",
               "robot.battery.discharge_v_per_a_s", "robot.body.com_offset_m",
               "robot.body.caster_friction_n", "robot.body.tyre_friction_coeff",
               # the synchronisation layer's gains, 0 where it is off (SimConfig's sync_kp/ki)
               "sync.kp", "sync.ki"}


def _lab_defaults_used(config: SimConfig) -> dict[str, bool]:
    return {
        "test": config.test_signal is None,
        "ref": config.reference is None and config.mode != "identify",
        "ol": config.mode == "open-loop" and config.controller_left is None,
        "cl": config.mode == "closed-loop" and config.controller_left is None,
    }


def _apply_variation(P: np.ndarray, name: str, values: np.ndarray, config: SimConfig) -> None:
    key = BATCH_ALIASES.get(name, name)
    if not np.all(np.isfinite(values)):
        raise ParameterError(name, values[~np.isfinite(values)][0], "must be finite")
    if key not in _ALLOW_ZERO and not key.startswith(("controller_", "reference_", "test_")) \
            and key != "disturbance" and np.any(values <= 0):
        raise ParameterError(name, values[values <= 0][0], "must be > 0")
    if key in _ALLOW_ZERO and np.any(values < 0):  # as RobotParams and SimConfig refuse them
        raise ParameterError(name, values[values < 0][0], "must be >= 0")
    used = _lab_defaults_used(config)
    lab = config.lab
    if key in ("lab.ts_s", "substeps", "delay_samples"):
        raise ParameterError(name, values[0], "cannot vary within a batch (it changes the "
                             "time grid or the loop structure); run one batch per value")
    if key == "mass_kg":
        s = values / config.robot.body.mass_kg
        P[:, _INDEX["robot.body.mass_kg"]] = values
        P[:, BD_IZ] = config.robot.body.yaw_inertia_kg_m2 * s
        P[:, BD_ROLL] = config.robot.body.rolling_load_n_m * s
        return
    if key in _INDEX:
        P[:, _INDEX[key]] = values
        return
    if key == "lab.vm_pct" and used["test"]:
        if np.any(values > 100):
            raise ParameterError(name, values[values > 100][0], "must be <= 100 %")
        P[:, SIG_TEST_L + 1] = values
        P[:, SIG_TEST_R + 1] = values
        return
    if key == "lab.sq_wave_freq_hz" and (used["test"] or used["ref"]):
        if np.any(lab.ts_s >= 0.5 / values):
            raise ParameterError(name, values.max(), f"half its period must exceed Ts={lab.ts_s}")
        for base, on in ((SIG_TEST_L, used["test"]), (SIG_TEST_R, used["test"]),
                         (SIG_REF_L, used["ref"]), (SIG_REF_R, used["ref"])):
            if on:
                P[:, base + 2] = values
        return
    if key == "lab.thdot_ref_deg_s" and used["ref"]:
        P[:, SIG_REF_L + 1] = values
        P[:, SIG_REF_R + 1] = values
        return
    if key == "lab.kc" and used["cl"]:
        P[:, CTRL_L + C_NUM] = values
        P[:, CTRL_R + C_NUM] = values
        return
    if key in ("lab.km0", "lab.tm0_s", "lab.to_s") and used["ol"]:
        cols = {"lab.km0": lab.km0, "lab.tm0_s": lab.tm0_s, "lab.to_s": lab.to_s}
        cols[key] = values
        if np.any(np.asarray(cols["lab.to_s"]) <= lab.ts_s):
            raise ParameterError(name, values.min(), f"To must exceed Ts = {lab.ts_s}")
        num, den = tustin_open_loop_coeffs(cols["lab.km0"], cols["lab.tm0_s"], cols["lab.to_s"],
                                           lab.ts_s)
        for base in (CTRL_L, CTRL_R):
            P[:, base + C_NUM:base + C_NUM + 3] = num
            P[:, base + C_DEN:base + C_DEN + 3] = den
        return
    known = sorted(set(BATCH_ALIASES) | set(PARAM_NAMES))
    raise ParameterError(
        name, values[0], "is not a batch parameter of this configuration (for lab.* values the "
        f"mode must use that value's default signal/controller); known names: {known[:12]}...")



