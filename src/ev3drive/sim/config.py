"""What one run of the detailed robot is: :class:`SimConfig` and the handout's switch map.

:class:`SimConfig` says what to run (robot, lab parameters, mode, disturbance, duration, integrator
sub-steps, computation delay, and optionally explicit signals and controllers), checked when it is
built; :meth:`SimConfig.to_dict` and :meth:`SimConfig.from_dict` are its nested sections (the
sidecar's and the parameter file's schema). The engine's flat vector is :mod:`ev3drive.sim.packing`,
a batch's varied rows :mod:`ev3drive.sim.variations`, the longest stable RK4 step
:mod:`ev3drive.sim.stability`. Running it is :mod:`ev3drive.sim.run`.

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
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ev3drive._deprecated import aliases
from ev3drive.encoding import finite_or_none
from ev3drive.errors import ParameterError, check_positive
from ev3drive.model.controllers import (
    DiscreteController,
    direct_voltage,
    open_loop_inverse,
    proportional,
)
from ev3drive.model.params import LAB_ALIASES, LabParams, RobotParams, from_dict, to_dict
from ev3drive.model.presets import preset
from ev3drive.model.signals import Signal, square_wave, triangle_wave, zero
from ev3drive.sim import stability as _stability
from ev3drive.sim.timing import Timing

if TYPE_CHECKING:
    from ev3drive.io.schema import Origins

__all__ = ["Mode", "MODES", "MAX_SAMPLES", "SimConfig", "mode_from_switches", "lab_with"]

#: Names that lived here before the engine's packing, the batch variations and the RK4 step limit
#: had modules of their own.
__getattr__ = aliases(__name__, {
    "pack_params": "sim.packing:pack_params",
    "BATCH_ALIASES": "sim.variations:BATCH_ALIASES",
    "GearMode": "sim.stability:GearMode",
    "RK4_SAFETY": "sim.stability:RK4_SAFETY",
    "gear_modes": "sim.stability:gear_modes",
    "rk4_step_limit": "sim.stability:rk4_step_limit",
})

Mode = Literal["identify", "open-loop", "closed-loop"]
#: Most samples one run may hold: its traces take 16 channels x 8 bytes a sample (128 MB here),
#: so ``duration_s = 1e12`` is refused before anything is allocated.
MAX_SAMPLES = 1_000_000
#: Default RK4 step: 4 sub-steps at the lab's Ts = 5 ms.
DEFAULT_STEP_S = 1.25e-3
MODES: tuple[str, ...] = ("identify", "open-loop", "closed-loop")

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
        safety = _stability.RK4_SAFETY
        for mode in _stability.gear_modes(self.robot):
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
                    f"{mode.h_limit_s * 1e3:.3g} ms ({safety:g} of RK4's bound "
                    f"|lambda h| <= {abs(mode.eigenvalue) * mode.h_limit_s / safety:.3g}); "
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
        from ev3drive.sim.bounds import check_run_steps

        # one run's work, bounded even with allow_implausible (sub-steps have no plausible
        # range then): refused with its estimate before anything is allocated
        check_run_steps(round(n), self.n_substeps)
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
        return _to_sections(self)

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
            return _from_sections(cls, clean)
        except ParameterError as exc:
            raise names.rename(exc) from None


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


_SIGNAL_KEYS = ("reference_left", "reference_right", "test_left", "test_right")


def _to_sections(config: SimConfig) -> dict[str, Any]:
    # the sections of from_dict, every default resolved; a time that means never is null
    refs, tests, ctrls = config.references(), config.test_signals(), config.controllers()
    return {
        "sim": {
            "mode": config.mode, "disturbance": config.disturbance,
            "duration_s": config.duration_s, "substeps": config.n_substeps,
            "delay_samples": config.delay_samples,
            "error_window_start_s": config.error_window_start_s,
            "settle_window_start_s": finite_or_none(config.settle_window_start_s),
            # written only when on, so a sidecar without the layer reads as before
            **({"sync_kp": config.sync_kp, "sync_ki": config.sync_ki}
               if config.sync_kp or config.sync_ki else {}),
            # only when not fixed, so that today's sidecars stay as they were
            **({} if config.timing is None or config.timing.is_fixed
               else {"timing": config.timing.to_params()}),
        },
        "lab": to_dict(config.lab),
        "robot": to_dict(config.robot),
        "signals": dict(zip(_SIGNAL_KEYS, map(_signal_to_dict, (*refs, *tests)), strict=True)),
        "controllers": {"left": _controller_to_dict(ctrls[0]),
                        "right": _controller_to_dict(ctrls[1])},
    }


def _from_sections(cls: type[SimConfig], data: dict[str, Any]) -> SimConfig:
    # sections validate_sections checked: what their types do not say is checked here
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
    unknown = set(sigs) - set(_SIGNAL_KEYS)
    unknown |= {f"controllers.{k}" for k in set(ctrls) - {"left", "right"}}
    if unknown:
        raise ParameterError("signals/controllers", sorted(unknown), "unknown entries")
    return cls(**kw)


def _time_from_json(name: str, v: Any) -> float:
    """A time read back: None (or a missing entry) is ``inf``, "never"; TOML's ``inf`` too."""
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
    d["hold_s"] = finite_or_none(sig.hold_s)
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
