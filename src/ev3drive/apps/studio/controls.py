"""The studio's controls: their table, validation, and the design as a parameter file.

Every value the page sends passes through :func:`parse_controls`, which refuses anything that
is not a finite number inside the control's range (or a lab-style fraction such as ``1/6``), an
unknown name, a bad mode, a non-boolean switch, or a combination the simulator cannot run
(``Ts >= To`` in open loop, ``Ts`` too coarse for the reference period, an inverted model box).
Each refusal is a :class:`~ev3drive.errors.ParameterError` naming the control by its lab label
(``Kc``, ``Ts``, ...) and the value, which the server turns into a 400 answer the page shows.

:func:`save_toml` writes the design as a TOML file that ``ev3drive simulate --params FILE``
reads; :func:`load_design` reads such a file back (or any ``.toml``/``.json`` parameter file the
CLI accepts) and reports what the studio has no control for. :func:`export_controllers` gives
the discrete controllers' coefficients.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, fields
from pathlib import PurePath
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.io.paramfile import parse_param_text, safe_eval
from ev3drive.model.controllers import open_loop_inverse
from ev3drive.model.params import (
    LAB_ALIASES,
    LAB_MODEL_BOX,
    PLAUSIBLE_RANGES,
    FeedbackSpecs,
    LabParams,
    ModelRanges,
    RobotParams,
    default_robot,
    to_dict,
)
from ev3drive.sim.config import SimConfig
from ev3drive.sim.timing import Timing

__all__ = [
    "ControlSpec",
    "CONTROL_SPECS",
    "OWNERS",
    "NARROWER",
    "MODES",
    "Controls",
    "parse_controls",
    "controls_schema",
    "run_length_s",
    "save_toml",
    "load_design",
    "export_controllers",
    "export_programs",
    "TIMING_FIELDS",
    "parse_timing_controls",
    "parse_family",
    "finite_number",
    "MAX_MAGNITUDE",
]

#: The studio runs the two control scenarios; identification has its own view.
MODES = ("closed-loop", "open-loop")
#: The lab runs every scenario for 10 s ("Run the simulation for 10s").
LAB_RUN_S = 10.0
_MAX_TEXT = 200  # longer strings are not numbers anyone types


@dataclass(frozen=True)
class ControlSpec:
    """One numeric control of the page.

    Attributes
    ----------
    name : str
        Field name with its unit (``kc``, ``ts_s``).
    label : str
        The lab's name shown on the page (``Kc``).
    unit : str
        Unit shown next to the label.
    lo, hi : float
        Accepted range, inclusive: the setting's plausible range
        (:data:`~ev3drive.model.params.PLAUSIBLE_RANGES`), narrowed only as :data:`NARROWER`
        says.
    default : float
    slider_lo, slider_hi : float
        Range of the slider (the text box accepts the whole ``[lo, hi]``).
    log : bool
        Slider moves on a logarithmic scale (gains and time constants).
    group : str
        Panel of the sidebar.
    help : str
        Tooltip.
    """

    name: str
    label: str
    unit: str
    lo: float
    hi: float
    default: float
    slider_lo: float
    slider_hi: float
    log: bool
    group: str
    help: str


#: The setting of a parameter file each control sets: its accepted range is that setting's
#: plausible range, the one ``ev3drive simulate --params`` and the schema judge a file by, so the
#: page accepts what the command line accepts. ``step_deg`` is the page's own (no file has it).
OWNERS: dict[str, str] = {
    "km": "lab.km", "tm_s": "lab.tm_s", "km0": "lab.km0", "tm0_s": "lab.tm0_s",
    "to_s": "lab.to_s", "kc": "lab.kc", "ts_s": "lab.ts_s",
    "thdot_ref_deg_s": "lab.thdot_ref_deg_s", "sq_wave_freq_hz": "lab.sq_wave_freq_hz",
    "battery_v": "robot.battery.open_circuit_v", "mass_kg": "robot.body.mass_kg",
    "vm_pct": "lab.vm_pct",
    # the model box bounds Km and Tm
    "km_min": "lab.km", "km_max": "lab.km", "tm_min_s": "lab.tm_s", "tm_max_s": "lab.tm_s",
}
#: The one place the page accepts less than the owner: control -> (lo, hi, why). Each bound
#: lies inside the owner's range (checked where the table is built).
NARROWER: dict[str, tuple[float, float, str]] = {
    "sq_wave_freq_hz": (0.05, PLAUSIBLE_RANGES["lab.sq_wave_freq_hz"].hi,
                        "every update simulates two reference periods: 0.05 Hz is a 40 s run, "
                        "the longest an answer to a moved control affords"),
}
#: The step reference's height: a setting of the page only.
_STEP_RANGE = (0.1, 3600.0)


def _range(name: str) -> tuple[float, float]:
    if name not in OWNERS:
        return _STEP_RANGE
    owner = PLAUSIBLE_RANGES[OWNERS[name]]
    lo, hi = owner.lo, owner.hi
    if name in NARROWER:
        n_lo, n_hi, _ = NARROWER[name]
        if not lo <= n_lo <= n_hi <= hi:
            raise AssertionError(f"{name}: [{n_lo}, {n_hi}] is not inside {OWNERS[name]}'s "
                                 f"[{lo}, {hi}]")
        lo, hi = n_lo, n_hi
    return lo, hi


def _c(name: str, label: str, unit: str, default: float, slider: tuple[float, float],
       log: bool, group: str, help: str) -> ControlSpec:
    lo, hi = _range(name)
    # a slider spans the useful part of the range; the text box takes all of it
    return ControlSpec(name, label, unit, lo, hi, default, max(lo, slider[0]),
                       min(hi, slider[1]), log, group, help)


_LAB = LabParams()
_BODY = default_robot().body
#: Numeric controls in page order, their ranges from :data:`OWNERS` (the sliders' spans are the
#: page's choice: where a slider is useful).
CONTROL_SPECS: tuple[ControlSpec, ...] = (
    _c("km", "Km", "deg/(s %)", _LAB.km, (1.0, 20.0), True, "Model G(s)",
       "Gain of G(s) = Km/(s(Tm s+1)), the green model block"),
    _c("tm_s", "Tm", "s", _LAB.tm_s, (0.01, 1.0), True, "Model G(s)",
       "Time constant of G(s)"),
    _c("km0", "Km0", "deg/(s %)", _LAB.km0, (1.0, 20.0), True,
       "Open-loop controller", "Nominal Km of C_OL(s) = s(Tm0 s+1)/(Km0 (To s+1)^2)"),
    _c("tm0_s", "Tm0", "s", _LAB.tm0_s, (0.01, 1.0), True, "Open-loop controller",
       "Nominal Tm of C_OL"),
    _c("to_s", "To", "s", _LAB.to_s, (0.002, 0.5), True, "Open-loop controller",
       "Roll-off time constant of C_OL (must exceed Ts)"),
    _c("kc", "Kc", "%/deg", _LAB.kc, (0.2, 100.0), True, "Feedback",
       "Proportional gain of C_CL = Kc"),
    _c("ts_s", "Ts", "s", _LAB.ts_s, (1e-3, 0.05), True, "Sampling and reference",
       "Sampling period of the sensors and the controller"),
    _c("thdot_ref_deg_s", "ThDotRef", "deg/s", _LAB.thdot_ref_deg_s,
       (10.0, 1000.0), True, "Sampling and reference",
       "Speed of the triangle (and ramp) angle reference"),
    _c("sq_wave_freq_hz", "SqWaveFreq", "Hz", _LAB.sq_wave_freq_hz, (0.05, 2.0), True,
       "Sampling and reference", "Frequency of the triangle reference and of the square-wave "
       "test (fractions such as 1/6 accepted)"),
    _c("step_deg", "Step", "deg", 20.0, (1.0, 360.0), True,
       "Sampling and reference", "Height of the step reference of the step-response view"),
    _c("battery_v", "Battery", "V", default_robot().battery.open_circuit_v,
       (6.0, 9.0), False, "Detailed robot", "Battery open-circuit voltage (battery level)"),
    _c("mass_kg", "Mass", "kg", _BODY.mass_kg, (0.3, 3.0), False, "Detailed robot",
       "Robot mass; yaw inertia and rolling load scale with it"),
    _c("vm_pct", "Vm", "%", _LAB.vm_pct, (5.0, 100.0), False, "Identification",
       "Magnitude of the square-wave test voltage"),
    _c("km_min", "Km min", "deg/(s %)", LAB_MODEL_BOX.km_min, (1.0, 20.0), True,
       "Model box (feasible Kc)", "Smallest Km the design must cover"),
    _c("km_max", "Km max", "deg/(s %)", LAB_MODEL_BOX.km_max, (1.0, 20.0), True,
       "Model box (feasible Kc)", "Largest Km the design must cover"),
    _c("tm_min_s", "Tm min", "s", LAB_MODEL_BOX.tm_min_s, (0.01, 1.0), True,
       "Model box (feasible Kc)", "Smallest Tm the design must cover"),
    _c("tm_max_s", "Tm max", "s", LAB_MODEL_BOX.tm_max_s, (0.01, 1.0), True,
       "Model box (feasible Kc)", "Largest Tm the design must cover"),
)
_SPECS = {s.name: s for s in CONTROL_SPECS}


@dataclass(frozen=True)
class Controls:
    """Every setting of the page, validated (see :func:`parse_controls`)."""

    mode: str = "closed-loop"
    disturbance: bool = False
    km: float = _SPECS["km"].default
    tm_s: float = _SPECS["tm_s"].default
    km0: float = _SPECS["km0"].default
    tm0_s: float = _SPECS["tm0_s"].default
    to_s: float = _SPECS["to_s"].default
    kc: float = _SPECS["kc"].default
    ts_s: float = _SPECS["ts_s"].default
    thdot_ref_deg_s: float = _SPECS["thdot_ref_deg_s"].default
    sq_wave_freq_hz: float = _SPECS["sq_wave_freq_hz"].default
    step_deg: float = _SPECS["step_deg"].default
    battery_v: float = _SPECS["battery_v"].default
    mass_kg: float = _SPECS["mass_kg"].default
    vm_pct: float = _SPECS["vm_pct"].default
    km_min: float = _SPECS["km_min"].default
    km_max: float = _SPECS["km_max"].default
    tm_min_s: float = _SPECS["tm_min_s"].default
    tm_max_s: float = _SPECS["tm_max_s"].default

    def lab(self) -> LabParams:
        """The lab's parameters (Robot_model_param.m) of this design."""
        return LabParams(
            ts_s=self.ts_s, sq_wave_freq_hz=self.sq_wave_freq_hz, vm_pct=self.vm_pct,
            km=self.km, tm_s=self.tm_s, km0=self.km0, tm0_s=self.tm0_s, to_s=self.to_s,
            thdot_ref_deg_s=self.thdot_ref_deg_s, kc=self.kc)

    def robot(self) -> RobotParams:
        """The detailed robot at this battery level and mass."""
        return default_robot().with_battery(self.battery_v).with_mass(self.mass_kg)

    def specs(self) -> FeedbackSpecs:
        """The handout's three specs on the sampled-data loop (ThDotRef, SqWaveFreq, Ts)."""
        return FeedbackSpecs.from_lab(self.lab())

    def ranges(self) -> ModelRanges:
        """The model box; the nominal point is its centre (the bounds do not depend on it)."""
        return ModelRanges(0.5 * (self.km_min + self.km_max), 0.5 * (self.tm_min_s + self.tm_max_s),
                           self.km_min, self.km_max, self.tm_min_s, self.tm_max_s)

    def sim_config(self, **changes: Any) -> SimConfig:
        """The detailed robot's run of this design (the lab's 10 s, or two reference periods)."""
        kw: dict[str, Any] = {"mode": self.mode, "robot": self.robot(), "lab": self.lab(),
                              "disturbance": self.disturbance,
                              "duration_s": run_length_s(self, LAB_RUN_S)}
        kw.update(changes)
        return SimConfig(**kw)

    def to_dict(self) -> dict[str, Any]:
        """Return the controls as a JSON-ready dict."""
        return dataclasses.asdict(self)


def run_length_s(c: Controls, at_least_s: float) -> float:
    """Return a run length of at least ``at_least_s`` and two reference periods, in whole Ts."""
    want = max(at_least_s, 2.0 / c.sq_wave_freq_hz)
    return round(want / c.ts_s) * c.ts_s


#: Largest magnitude any number of a request may have: far beyond every control's range, far
#: below float's overflow, so a 400-digit integer is refused as a number, not a crash.
MAX_MAGNITUDE = 1e15


def finite_number(where: str, value: Any, *, expressions: bool = False) -> float:
    """One number of a request as a finite float, or a refusal naming ``where``.

    Parameters
    ----------
    where : str
        The name the message gives (the control's label, ``timing.sd_ms``...).
    value : Any
        A JSON number, or a string holding one (with ``expressions``, also the lab's
        fractions such as ``1/6`` and simple arithmetic, :func:`ev3drive.io.paramfile.safe_eval`).
    expressions : bool

    Raises
    ------
    ParameterError
        For a boolean, null, array or object, text that is not a number, a non-finite value
        or one of magnitude above :data:`MAX_MAGNITUDE` (a 400-digit integer included).
    """
    if isinstance(value, bool) or value is None or not isinstance(value, int | float | str):
        raise ParameterError(where, _shown(value), "must be a number")
    if isinstance(value, str):
        text = value.strip()
        if not text:
            raise ParameterError(where, value, "is empty: type a number")
        if len(text) > _MAX_TEXT:
            raise ParameterError(where, text[:20] + "...", "is not a number")
        try:
            # the lab's fractions (1/6) and simple arithmetic, or a plain number
            v = safe_eval(text) if expressions else float(text)
        except ValueError:
            raise ParameterError(where, value, "is not a number") from None
        except (ArithmeticError, RecursionError):  # "9^999": the evaluator's float overflows
            raise ParameterError(where, value, "is too large to be a number") from None
    elif isinstance(value, int) and abs(value) > MAX_MAGNITUDE:
        raise ParameterError(where, _shown(value), "is too large to be a number")
    else:
        v = float(value)
    if not math.isfinite(v):
        raise ParameterError(where, value, "must be finite")
    if abs(v) > MAX_MAGNITUDE:
        raise ParameterError(where, _shown(value), "is too large to be a number")
    return v


def _shown(value: Any) -> Any:
    """A value as a message quotes it: a huge integer or a long text cut to its start."""
    text = str(value)
    return value if len(text) <= 40 else text[:20] + "..."


def _number(spec: ControlSpec, value: Any) -> float:
    v = finite_number(spec.label, value, expressions=True)
    if not spec.lo <= v <= spec.hi:
        raise ParameterError(spec.label, value,
                             f"must be in [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
    return v


def parse_controls(data: Any) -> Controls:
    """Validate the page's controls; missing ones take their defaults.

    Parameters
    ----------
    data : dict
        Control names (:class:`Controls` fields) to values: numbers, numeric strings (fractions
        such as ``"1/6"`` allowed), ``mode`` one of :data:`MODES`, ``disturbance`` a boolean.

    Returns
    -------
    Controls

    Raises
    ------
    ParameterError
        Naming the control (its lab label) and the refused value.
    """
    if not isinstance(data, dict):
        raise ParameterError("controls", type(data).__name__, "must be a JSON object")
    known = {f.name for f in fields(Controls)}
    kw: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ParameterError(str(key)[:40], value, f"unknown control (known: {sorted(known)})")
        if key == "mode":
            if value not in MODES:
                raise ParameterError("mode", value, f"must be one of {list(MODES)}")
            kw[key] = value
        elif key == "disturbance":
            if not isinstance(value, bool):
                raise ParameterError("disturbance (SW5)", value, "must be true or false")
            kw[key] = value
        else:
            kw[key] = _number(_SPECS[key], value)
    c = Controls(**kw)
    _check_combination(c)
    return c


def _check_combination(c: Controls) -> None:
    period = 1.0 / c.sq_wave_freq_hz
    if c.ts_s * 4 > period:
        # FeedbackSpecs and the square-wave test need several samples per half period.
        raise ParameterError("Ts", c.ts_s, f"must be at most a quarter of the reference period "
                             f"1/SqWaveFreq = {period:.4g} s")
    if c.mode == "open-loop" and c.ts_s >= c.to_s:
        raise ParameterError("Ts", c.ts_s, f"must be smaller than To = {c.to_s:g} s in open loop "
                             "(sample faster than the roll-off C_OL imposes)")
    if c.km_min > c.km_max:
        raise ParameterError("Km min", c.km_min, f"must be <= Km max = {c.km_max:g}")
    if c.tm_min_s > c.tm_max_s:
        raise ParameterError("Tm min", c.tm_min_s, f"must be <= Tm max = {c.tm_max_s:g}")


def ts_slider_values() -> list[float]:
    """The sampling periods the Ts slider steps through: whole tenths of a millisecond in the
    slider's range that divide the detailed robot's fixed 6 s ramp test
    (:data:`ev3drive.specs.judge.RAMP_DURATION_S`), which refuses any other Ts (a run is a
    whole number of samples). The text box still takes any Ts and explains a refusal."""
    from ev3drive.specs.judge import RAMP_DURATION_S

    spec = _SPECS["ts_s"]
    out = []
    for tenth in range(round(spec.slider_lo * 1e4), round(spec.slider_hi * 1e4) + 1):
        n = RAMP_DURATION_S * 1e4 / tenth
        if abs(n - round(n)) <= 1e-9 * n:
            out.append(tenth / 1e4)
    return out


def controls_schema() -> dict[str, Any]:
    """Return the controls' table and defaults for the page (it builds its sidebar from it).

    A control with ``snap`` (Ts: :func:`ts_slider_values`) has a slider that steps through
    those values only."""
    controls = [dataclasses.asdict(s) for s in CONTROL_SPECS]
    for c in controls:
        if c["name"] == "ts_s":
            c["snap"] = ts_slider_values()
    return {"controls": controls, "modes": list(MODES), "defaults": Controls().to_dict()}


# --- the design as a parameter file ----------------------------------------------------------

_STUDIO_KEYS = ("step_deg", "km_min", "km_max", "tm_min_s", "tm_max_s")
_STUDIO_LINE = re.compile(r"^#\s*studio\.(\w+)\s*=\s*(\S+)\s*$")
_LAB_NAMES = {v: k for k, v in LAB_ALIASES.items()}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    return repr(float(v))  # repr round-trips every float exactly


def save_toml(c: Controls) -> str:
    """Return the design as TOML that ``ev3drive simulate --params FILE`` reads.

    Sections ``sim``, ``lab`` (the lab's names), ``robot.battery`` and ``robot.body`` (the mass
    with the yaw inertia and rolling load it implies, so the CLI rebuilds the same robot). The
    studio-only settings (step height, model box) are ``# studio.NAME = VALUE`` comments, which
    TOML and the CLI ignore and :func:`load_design` reads back.
    """
    cfg = c.sim_config()
    body = cfg.robot.body
    lines = [
        "# ev3drive design saved by `ev3drive studio`",
        "# run it with: ev3drive simulate --params THIS_FILE",
        *(f"# studio.{k} = {_toml_value(getattr(c, k))}" for k in _STUDIO_KEYS),
        "",
        "[sim]",
        f"mode = {_toml_value(c.mode)}",
        f"disturbance = {_toml_value(c.disturbance)}",
        f"duration_s = {_toml_value(cfg.duration_s)}",
        "",
        "[lab]",
    ]
    lab = cfg.lab
    for f in fields(LabParams):
        lines.append(f"{_LAB_NAMES[f.name]} = {_toml_value(getattr(lab, f.name))}")
    lines += ["", "[robot.battery]",
              f"open_circuit_v = {_toml_value(cfg.robot.battery.open_circuit_v)}",
              "", "[robot.body]",
              f"mass_kg = {_toml_value(body.mass_kg)}",
              f"yaw_inertia_kg_m2 = {_toml_value(body.yaw_inertia_kg_m2)}",
              f"rolling_load_n_m = {_toml_value(body.rolling_load_n_m)}", ""]
    return "\n".join(lines)


def _diff(base: Any, new: Any, prefix: str, out: list[str]) -> None:
    if isinstance(base, dict) and isinstance(new, dict):
        for k in new:
            _diff(base.get(k), new[k], f"{prefix}{k}.", out)
    elif base != new:
        out.append(prefix.rstrip("."))


def load_design(text: str, name: str = "design.toml") -> tuple[Controls, list[str]]:
    """Read a design back: a file written by :func:`save_toml` or any TOML/JSON parameter file.

    The file is validated by :meth:`ev3drive.sim.SimConfig.from_dict`, exactly as the CLI reads
    it; then its values go through :func:`parse_controls`.

    Returns
    -------
    controls : Controls
    notes : list of str
        Settings of the file the studio has no control for (they are not used).

    Raises
    ------
    Ev3DriveError
        For malformed TOML/JSON, an unknown section or field, or an out-of-range value.
    """
    if not isinstance(text, str):
        raise ParameterError("file", type(text).__name__, "must be the file's text")
    # the CLI's one reader of parameter text (depth checked before parsing, every value
    # typed by the schema); a name without a known suffix is read as TOML, what Save writes
    suffix = PurePath(name).suffix.lower()
    parse_name = name if suffix in (".toml", ".json", ".m") else f"{name}.toml"
    try:
        data, _, _ = parse_param_text(text, parse_name, allow_implausible=True)
    except (ArithmeticError, RecursionError):  # "Kc = 9^999;" overflows the evaluator
        raise ParameterError("file", name, "a value is too large to be a number") from None
    try:
        return _design_of(data, text)
    except (TypeError, KeyError, AttributeError, IndexError, ArithmeticError,
            RecursionError) as exc:
        # A file is data from anywhere: a section that is a number ("[robot] battery = 1"),
        # an array of tables ("[[lab]]") or a controller without num/den is a bad file, not a
        # bug of the studio, so it is refused like any other bad input.
        raise Ev3DriveError(f"file {name!r}: not a parameter file ({type(exc).__name__}: "
                            f"{str(exc)[:120]})") from None


def _design_of(data: dict[str, Any], text: str) -> tuple[Controls, list[str]]:
    # the page's own control ranges judge plausibility (below, with the page's messages);
    # the schema still checks types, shapes and hard limits
    cfg = SimConfig.from_dict(data, allow_implausible=True)
    notes: list[str] = []
    if cfg.mode not in MODES:
        notes.append(f"sim.mode = {cfg.mode!r}: the studio runs {list(MODES)}; using closed-loop")
    for key in sorted(set(data.get("sim", {})) - {"mode", "disturbance", "duration_s"}):
        notes.append(f"sim.{key}: no studio control; the studio uses the default")
    for key in ("signals", "controllers"):
        if key in data:
            notes.append(f"[{key}]: the studio uses the lab's default signals and controllers; "
                         "ignored")
    lab = cfg.lab
    values: dict[str, Any] = {f.name: getattr(lab, f.name) for f in fields(LabParams)}
    values.update(mode=cfg.mode if cfg.mode in MODES else "closed-loop",
                  disturbance=cfg.disturbance, battery_v=cfg.robot.battery.open_circuit_v,
                  mass_kg=cfg.robot.body.mass_kg)
    for line in text.splitlines():
        m = _STUDIO_LINE.match(line.strip())
        if m and m.group(1) in _STUDIO_KEYS:
            values[m.group(1)] = m.group(2)
    c = parse_controls(values)
    # Anything of the robot the studio would not rebuild from battery and mass is reported.
    unused: list[str] = []
    _diff(to_dict(c.robot()), to_dict(cfg.robot), "robot.", unused)
    notes += [f"{k}: no studio control (the studio derives the robot from battery and mass); "
              "ignored" for k in unused]
    return c, notes


def export_controllers(c: Controls) -> dict[str, Any]:
    """Return the discrete controllers of the design: coefficients in powers of ``z^-1``.

    ``open_loop``: the Tustin ``C_OL(z)`` (``COLnum``, ``COLden`` of the lab's script, from
    :func:`ev3drive.controllers.open_loop_inverse`); ``feedback``: ``C_CL = Kc``. Both with
    their difference equation and MATLAB lines.
    """
    if c.ts_s >= c.to_s:
        raise ParameterError("Ts", c.ts_s, f"must be smaller than To = {c.to_s:g} s to build "
                             "the open-loop controller")
    ol = open_loop_inverse(c.km0, c.tm0_s, c.to_s, c.ts_s)
    b, a = ol.num, ol.den

    def fmt(v: tuple[float, ...]) -> str:
        return " ".join(f"{x:.17g}" for x in v)

    diff_eq = (f"u[k] = {b[0]:.10g} r[k] + {b[1]:.10g} r[k-1] + {b[2]:.10g} r[k-2] "
               f"- ({a[1]:.10g}) u[k-1] - ({a[2]:.10g}) u[k-2]")
    matlab = "\n".join([
        f"Ts = {c.ts_s!r}; Km0 = {c.km0!r}; Tm0 = {c.tm0_s!r}; To = {c.to_s!r}; Kc = {c.kc!r};",
        f"COLnum = [{fmt(b)}];", f"COLden = [{fmt(a)}];",
    ])
    return {
        "ts_s": c.ts_s,
        "open_loop": {"num_z": list(b), "den_z": list(a), "input": ol.input,
                      "km0": c.km0, "tm0_s": c.tm0_s, "to_s": c.to_s,
                      "difference_equation": diff_eq},
        "feedback": {"num_z": [c.kc], "den_z": [1.0], "input": "error",
                     "difference_equation": f"u[k] = {c.kc:.10g} (r[k] - theta[k])"},
        "matlab": matlab,
        "note": "coefficients of z^0, z^-1, ... (MATLAB tfdata order), den[0] = 1; u in %, "
                "r and theta in deg",
    }


def export_programs(c: Controls, target: str) -> dict[str, Any]:
    """Return the programs ``ev3drive export --target TARGET`` writes for this design.

    The controller of the design's mode (``Kc`` on the error, or the Tustin ``C_OL`` on the
    reference) with the lab's triangle reference, built by :func:`ev3drive.export.build_spec`
    and rendered by :func:`ev3drive.export.programs`: the same files, byte for byte, as the CLI.

    Returns
    -------
    dict
        ``target``, ``files`` (``{name: text}``, the manifest ``export.json`` included).

    Raises
    ------
    ParameterError
        For an unknown ``target`` (or a design the exporter refuses, such as ``Ts >= To``).
    """
    from ev3drive.export.programs import programs
    from ev3drive.export.spec import TARGETS, build_spec

    if not isinstance(target, str) or target not in TARGETS:
        raise ParameterError("target", str(target)[:40], f"must be one of {list(TARGETS)}")
    duration = round(LAB_RUN_S / c.ts_s) * c.ts_s  # the CLI's default --duration, in whole Ts
    if c.mode == "closed-loop":
        spec = build_spec(controller="closed-loop", kc=c.kc, lab=c.lab(), duration_s=duration,
                          ident_duration_s=duration)
    else:
        spec = build_spec(controller="open-loop", lab=c.lab(), duration_s=duration,
                          ident_duration_s=duration)
    return {"target": target, "files": programs(spec, target)}


# --- the on-brick timing check ---------------------------------------------------------------

#: The timing control's fields (``verify --timing jitter:MEAN,SD,GAP_PROB,GAP_MS --seed S
#: --delay D``): name -> (label shown, unit). ``replay`` needs a log file and is not offered.
TIMING_FIELDS: dict[str, tuple[str, str]] = {
    "mean_ms": ("mean", "ms"), "sd_ms": ("SD", "ms"), "gap_prob": ("gap prob", ""),
    "gap_ms": ("gap", "ms"), "seed": ("seed", ""), "delay": ("delay", "samples"),
}
_TIMING_KINDS = ("fixed", "jitter")


def _timing_number(name: str, value: Any) -> float:
    return finite_number(f"timing.{name}", value)


def parse_timing_controls(data: Any) -> tuple[Timing, int]:
    """Validate the timing control: the controller's schedule and its computation delay.

    Parameters
    ----------
    data : dict
        ``kind`` (``"fixed"`` or ``"jitter"``), ``delay`` (0 or 1 sample) and, for ``jitter``,
        ``mean_ms``, ``sd_ms``, ``gap_prob``, ``gap_ms`` and ``seed`` (numbers or numeric
        strings), as ``ev3drive verify --timing jitter:MEAN,SD,GAP_PROB,GAP_MS --seed SEED
        --delay DELAY`` takes them.

    Returns
    -------
    timing : Timing
    delay : int

    Raises
    ------
    ParameterError
        Named ``timing.FIELD`` (``timing.gap_prob``...): an unknown or missing field, a value
        that is not a number, or one :class:`~ev3drive.sim.timing.Timing` refuses.
    """
    if not isinstance(data, dict):
        raise ParameterError("timing", type(data).__name__, "must be a JSON object")
    kind = data.get("kind", "fixed")
    if kind not in _TIMING_KINDS:
        raise ParameterError("timing.kind", kind, f"must be one of {list(_TIMING_KINDS)}")
    uses = {"delay"} | ({"mean_ms", "sd_ms", "gap_prob", "gap_ms", "seed"}
                        if kind == "jitter" else set())
    for key in data:
        if key != "kind" and key not in uses:
            raise ParameterError(f"timing.{str(key)[:40]}", data[key],
                                 f"is not a setting of {kind} timing (it takes "
                                 f"{', '.join(sorted(uses))})")
    delay = _timing_number("delay", data.get("delay", 0))
    if delay not in (0.0, 1.0):
        raise ParameterError("timing.delay", data.get("delay"), "must be 0 or 1 sample")
    if kind == "fixed":
        return Timing(), int(delay)
    table: dict[str, Any] = {"kind": "jitter"}
    for key in ("mean_ms", "sd_ms", "gap_prob", "gap_ms", "seed"):
        if key not in data:
            raise ParameterError(f"timing.{key}", None, "is missing (jitter needs mean_ms, "
                                 "sd_ms, gap_prob, gap_ms and seed)")
        table[key] = _timing_number(key, data[key])
    seed = table["seed"]
    if seed != int(seed) or seed < 0 or seed >= 2**63:
        raise ParameterError("timing.seed", data["seed"], "must be a whole number >= 0")
    table["seed"] = int(seed)
    # Timing's own checks (mean >= 0.5 ms, gap_prob in [0, 1)...), named timing.FIELD
    return Timing.from_params(table, where="timing"), int(delay)


# --- controller families  -----------------------------------------------------


def parse_family(data: Any, c: Controls) -> Any:
    """Validate the family control: a controller of :data:`ev3drive.design.families.FAMILIES`.

    Parameters
    ----------
    data : dict
        ``name`` (``p``, ``lead``, ``lag``, ``pi``, ``pid``, ``2dof``), ``method`` (``tustin``,
        ``zoh``, ``matched``; default ``tustin``) and ``params`` (``{name: number}``, numbers or
        numeric strings). Parameters not given take the family's design rule over the
        studio's model box at its Ts (:func:`ev3drive.design.families.family_from_box`).
    c : Controls
        The design's controls (the box, the specs and Ts).

    Returns
    -------
    FamilyDesign

    Raises
    ------
    ParameterError
        Named ``family.NAME`` (``family.zero_rad_s``...): an unknown family, method or
        parameter, a value that is not a number, or one the family refuses.
    """
    from ev3drive.design.families import FAMILIES, METHODS, family_from_box

    if not isinstance(data, dict) or set(data) - {"name", "method", "params"}:
        raise ParameterError("family", str(data)[:40],
                             'send {"name": FAMILY, "method": METHOD, "params": {...}}')
    name, method = data.get("name"), data.get("method", "tustin")
    if name not in FAMILIES:
        raise ParameterError("family.name", name, f"must be one of {list(FAMILIES)}")
    if method not in METHODS:
        raise ParameterError("family.method", method, f"must be one of {list(METHODS)}")
    params = data.get("params", {})
    if not isinstance(params, dict):
        raise ParameterError("family.params", str(params)[:40], "must be {name: number}")
    base = family_from_box(name, c.ranges(), c.specs(), method=method)
    known = base.parameters()
    values: dict[str, float] = {}
    for key, value in params.items():
        if key not in known:
            raise ParameterError(f"family.{str(key)[:40]}", value, f"is not a parameter of "
                                 f"{name} (it takes {', '.join(known)})")
        values[key] = _family_number(key, value)
    try:
        return base.with_params(**values) if values else base
    except ParameterError as exc:
        # the family names its field (kc, zero_rad_s); in 2DOF the feedback's are fb.NAME
        field = exc.name if exc.name in known else f"fb.{exc.name}"
        raise ParameterError(f"family.{field if field in known else exc.name}", exc.value,
                             exc.reason) from None


def _family_number(name: str, value: Any) -> float:
    return finite_number(f"family.{name}", value)
