"""The one answer to "which model and box, which controller, which run conditions".

Every command asks :func:`resolve`, and so can a notebook::

    from ev3drive.lab import resolve
    r = resolve(lab="mylab")             # what the lab holds
    r = resolve(kc=3.8, lab="mylab")     # the lab, with the gain given as an option
    print("\\n".join(r.lines()))

Each value comes from the highest of four levels that gives it:

1. an **option** (``--kc``, ``--num/--den``, ``--km0``, ``--km-range``, ``--ts``, ...);
2. a **file given on the command line** (``--params``: ``[lab]``, ``[controllers]``, a ``.m``
   script or a run's sidecar; ``--ranges``: a ranges, sweep or identify file; ``--design``: a
   design.json);
3. the **lab** (``lab.toml``: the identified model, the chosen designs, the conditions, the
   robot's parameter file);
4. the **built-in default** (the lab script's values, the handout's box).

The model (the G(s) box), the feedback controller, the open-loop controller C_OL and the run
conditions are resolved separately and each is returned with its source
(:class:`Sourced`). Two sources at the same level that disagree (``--kc`` and ``--num``; a
``[controllers]`` section and ``[lab] Kc`` of one file; ``--params`` and ``--design`` that
both give a controller), or an option the chosen controller does not take (``--kc`` with a
``[controllers]`` section that is not a gain, or with a family design; ``--kc`` for C_OL) are
refused with an :class:`~ev3drive.errors.Ev3DriveError` naming both.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeVar

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.controller import Controller
from ev3drive.lab.files import (
    ControllerFile,
    NotAControllerFile,
    read_controller_file,
    read_design_file,
    read_ranges_file,
)
from ev3drive.lab.runconfig import OPTION_NAMES, build_config, merge
from ev3drive.lab.state import LabState, find_lab, load_lab, model_digest
from ev3drive.model.params import LAB_MODEL_BOX, LabParams, ModelRanges

if TYPE_CHECKING:
    from ev3drive.io.paramfile import ParamFile
    from ev3drive.model.controllers import DiscreteController
    from ev3drive.sim.config import SimConfig

__all__ = ["Controller", "ControllerFile", "NotAControllerFile", "Resolution", "Sourced",
           "OPTION_NAMES", "build_config", "merge", "read_controller_file", "read_ranges_file",
           "read_design_file", "resolve", "LEVELS"]


T = TypeVar("T")
Level = Literal["option", "file", "lab", "default"]
#: The levels, highest first.
LEVELS: tuple[str, ...] = ("option", "file", "lab", "default")
_BUILT_IN = "built-in default"
#: The run conditions (fields of :class:`LabParams`) resolved level by level.
CONDITIONS: tuple[str, ...] = ("ts_s", "thdot_ref_deg_s", "sq_wave_freq_hz", "vm_pct")
#: The lab's spelling of each condition (the Simulink model's names).
CONDITION_NAMES: dict[str, str] = {"ts_s": "Ts", "thdot_ref_deg_s": "ThDotRef",
                                   "sq_wave_freq_hz": "SqWaveFreq", "vm_pct": "Vm"}


@dataclass(frozen=True)
class Sourced(Generic[T]):
    """A resolved value and where it came from.

    Attributes
    ----------
    value : object
        The value (None: nothing chosen at any level; the command says what it uses).
    level : {"option", "file", "lab", "default"}
        Which level gave it.
    source : str
        Where, as the user knows it: ``--kc``, ``ctrl.toml:3: controllers``,
        ``lab.toml, set by design --save``, ``built-in default``.
    note : str
        Anything the user should know about it (a stale choice), or "".
    """

    value: T
    level: str
    source: str
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The level, the source and the note (the value is the caller's to encode)."""
        return {"level": self.level, "source": self.source,
                **({"note": self.note} if self.note else {})}


@dataclass(frozen=True)
class Resolution:
    """What :func:`resolve` found: each value with its source.

    Attributes
    ----------
    kind : {"closed-loop", "open-loop"}
        The controller the command runs (``controller``).
    model : Sourced of ModelRanges
        The G(s) box and its nominal Km0, Tm0.
    feedback : Sourced of Controller or None
        The feedback controller (value None when nothing was chosen and the caller asked for
        no default: ``design`` then studies its recommendation).
    open_loop : Sourced of Controller
        C_OL (each of Km0, Tm0, To from the highest level that gives it).
    conditions : Sourced of dict
        Ts, ThDotRef, SqWaveFreq, Vm (field names of :class:`LabParams`).
    robot : Sourced of str
        The robot: ``built-in`` or the parameter file it comes from.
    lab : LabState or None
        The lab the command works in.
    config : SimConfig or None
        The run's configuration with every resolved value in place (when asked for).
    notes : tuple of str
        What the parameter file's reader skipped.
    """

    kind: str
    model: Sourced[ModelRanges]
    feedback: Sourced[Controller | None]
    open_loop: Sourced[Controller]
    conditions: Sourced[dict[str, float]]
    robot: Sourced[str]
    lab: LabState | None = None
    config: SimConfig | None = None
    notes: tuple[str, ...] = ()

    @property
    def controller(self) -> Sourced[Controller | None]:
        """The controller of :attr:`kind`."""
        return self.feedback if self.kind == "closed-loop" else self.open_loop  # type: ignore

    @property
    def lab_params(self) -> LabParams:
        """The lab's parameters with the resolved conditions, C_OL and gain in place."""
        if self.config is not None:
            return self.config.lab
        ol, fb = self.open_loop.value, self.feedback.value
        kw: dict[str, float] = dict(self.conditions.value)
        if ol.form == "col":
            kw |= {"km0": ol.km0, "tm0_s": ol.tm0_s, "to_s": ol.to_s}  # type: ignore
        if fb is not None and fb.form == "p":
            kw["kc"] = fb.kc  # type: ignore[assignment]
        return dataclasses.replace(LabParams(), **kw)

    def discrete(self) -> DiscreteController:
        """The discrete controller of :attr:`kind` at the resolved Ts."""
        c = self.controller.value
        if c is None:
            raise Ev3DriveError("no controller chosen: give --kc (or choose one in the lab: "
                                "`ev3drive lab set kc VALUE`)")
        return c.discrete(self.lab_params.ts_s)

    def lines(self, *, model: bool = True, controllers: str = "kind",
              conditions: bool = True, robot: bool = False) -> list[str]:
        """One line per resolved value, as commands print them before their results.

        Parameters
        ----------
        model, conditions, robot : bool
            Include that line.
        controllers : {"kind", "both", "none"}
            The controller of :attr:`kind`, both (feedback and C_OL), or none.
        """
        out = []
        if robot:
            out.append(_line("robot", self.robot.value, self.robot))
        if model:
            m = self.model.value
            what = (f"Km0 = {m.km0:.4g}, Tm0 = {m.tm0_s:.4g} s, box Km {m.km_min:.4g}-"
                    f"{m.km_max:.4g}, Tm {m.tm_min_s:.4g}-{m.tm_max_s:.4g} s")
            label = {"lab": "identified", "default": "built-in"}.get(self.model.level, "given")
            out.append(_line("model", f"{label}, {what}", self.model))
        shown = {"kind": [self.controller], "both": [self.feedback, self.open_loop],
                 "none": []}[controllers]
        for s in shown:
            name = "controller" if s is self.feedback or controllers == "kind" else "C_OL"
            if s is self.open_loop and controllers == "both":
                name = "open loop"
            text = s.value.describe() if s.value is not None else "none chosen"
            out.append(_line(name, text, s))
        if conditions:
            c = self.conditions
            vals = c.value
            what = (f"Ts = {1e3 * vals['ts_s']:g} ms, ThDotRef = {vals['thdot_ref_deg_s']:g} "
                    f"deg/s, SqWaveFreq = {vals['sq_wave_freq_hz']:.4g} Hz")
            out.append(_line("conditions", what, c))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The ``sources`` object of a command's JSON: each value with its level and source."""
        fb = self.feedback
        return {
            "kind": self.kind,
            "model": {**dataclasses.asdict(self.model.value), **self.model.to_dict(),
                      "digest": model_digest(self.model.value)},
            "controller": {**(self.controller.value.to_dict()
                              if self.controller.value is not None else {"form": None}),
                           **self.controller.to_dict()},
            "feedback": {**(fb.value.to_dict() if fb.value is not None else {"form": None}),
                         **fb.to_dict()},
            "open_loop": {**self.open_loop.value.to_dict(), **self.open_loop.to_dict()},
            "conditions": {**self.conditions.value, **self.conditions.to_dict()},
            "robot": {"robot": self.robot.value, **self.robot.to_dict()},
            "lab": None if self.lab is None else str(self.lab.root),
            "lines": self.lines(controllers="both", robot=True),
        }


def _line(name: str, what: str, s: Sourced[Any]) -> str:
    tail = f"; {s.note}" if s.note else ""
    return f"{name}: {what} ({s.source}{tail})"


# --------------------------------------------------------------------------------------------
# The resolution
# --------------------------------------------------------------------------------------------

def _lab_source(lab: LabState, table: str) -> tuple[str, str]:
    t = lab.table(table)
    by = t.get("set_by")
    src = f"{lab.shown('lab.toml')}" + (f", set by {by}" if by else "") + \
        (f", {t['date']}" if t.get("date") else "")
    note = "stale: the model was identified again after this choice" if lab.stale(table) \
        else ""
    return src, note


def _file_controllers(pf: ParamFile) -> tuple[Controller | None, str | None]:
    """The controller a parameter file's ``[controllers]`` section gives, and where."""
    ctrls = pf.data.get("controllers") or {}
    if not ctrls:
        return None, None
    first = "left" if "left" in ctrls else "right"
    where = pf.origins.name(f"controllers.{first}", f"{pf.path.name}: controllers.{first}")
    sides = [ctrls.get(s) for s in ("left", "right") if s in ctrls]
    if len(sides) == 2 and (list(sides[0]["num"]), list(sides[0]["den"]),
                            sides[0].get("input", "reference")) != (
                                list(sides[1]["num"]), list(sides[1]["den"]),
                                sides[1].get("input", "reference")):
        raise ParameterError(where, "left != right", "the two wheels' controllers differ; "
                             "this command runs one controller on both wheels")
    c = sides[0]
    inp = c.get("input", "reference")
    if inp not in ("error", "reference"):
        return None, None  # the identification test's direct voltage: not a controller
    num, den = tuple(float(v) for v in c["num"]), tuple(float(v) for v in c["den"])
    kind = "closed-loop" if inp == "error" else "open-loop"
    ff = tuple(float(v) for v in c.get("ff_num") or ())
    if kind == "closed-loop" and len(num) == 1 and len(den) == 1 and not ff:
        return Controller(kind, "p", kc=num[0] / den[0]), where
    return Controller(kind, "tf", num=num, den=den, ff_num=ff,
                      aw_beta=float(c.get("aw_beta") or 0.0)), where


def _lab_robot(state: LabState | None, pf: ParamFile | None, allow_implausible: bool
               ) -> tuple[dict[str, Any], Sourced[str]]:
    """The robot below the options: the file's, else the lab's (its parameter file, with the
    calibrated motor of ``calibrate`` on top), else the built-in one; and the sections the
    run's configuration starts from."""
    from ev3drive.io.paramfile import load_param_file

    if pf is not None and pf.data.get("robot"):
        return {}, Sourced(f"from {pf.path.name}", "file", f"--params {pf.path.name}")
    robot_t = state.table("robot") if state is not None else {}
    cal = state.table("calibration") if state is not None else {}
    base: dict[str, Any] = {}
    if robot_t.get("source") == "file" and state is not None:
        rp = load_param_file(state.path(robot_t["params"]), allow_implausible=allow_implausible)
        base = {"robot": dict(rp.data.get("robot") or {})}
        robot = Sourced(f"from {robot_t['params']}", "lab", state.shown(robot_t["params"]))
    else:
        preset = robot_t.get("preset")
        if preset:
            base = {"robot": {"preset": preset}}
        robot = Sourced("built-in" + (f" ({preset})" if preset else ""),
                        "lab" if preset else "default",
                        state.shown("lab.toml") if preset and state else _BUILT_IN)
    if cal and state is not None:
        cp = load_param_file(state.path(cal["file"]), allow_implausible=allow_implausible)
        # the calibrated motor and firmware over the student's robot (its battery, mass)
        base = merge(base, {"robot": dict(cp.data.get("robot") or {})})
        logs = ", ".join(Path(str(g)).name for g in cal.get("logs") or ()) or "a log"
        over = ("" if robot.level == "default"
                else f" over {robot.value.removeprefix('from ')}")
        src, note = _lab_source(state, "calibration")
        robot = Sourced(f"calibrated on {logs}{over}", "lab",
                        f"{state.shown(cal['file'])}; {src}", note)
    return base, robot


#: The options that modify the robot below them, with the text of their value.
_ROBOT_OPTIONS: tuple[tuple[str, str, str], ...] = (
    ("preset", "--preset", "preset {}"), ("battery_v", "--battery-v", "battery {:g} V"),
    ("mass_kg", "--mass-kg", "mass {:g} kg"))


def _robot_options(robot: Sourced[str], config: Mapping[str, Any]) -> Sourced[str]:
    """The robot with the options that modify it (``--preset``, ``--battery-v``,
    ``--mass-kg``) named in its line."""
    given = [(opt, text.format(config[k])) for k, opt, text in _ROBOT_OPTIONS
             if config.get(k) is not None]
    if not given:
        return robot
    what = ", ".join(t for _, t in given)
    opts = ", ".join(o for o, _ in given)
    return Sourced(f"{robot.value}; {what}", "option", f"{opts}; below: {robot.source}",
                   robot.note)


def _a(kind: str) -> str:
    """``a closed-loop``, ``an open-loop``."""
    return ("an " if kind[:1] in "aeiou" else "a ") + kind


def _run_mode(pf: ParamFile | None, config: Mapping[str, Any] | None
              ) -> tuple[str, str] | None:
    """The scenario a run's configuration will have and who set it (``--mode``, the switches,
    the file's ``sim.mode``), or None: not a run (``verify``, ``export`` run the controller,
    not the file's scenario), or nothing set it."""
    from ev3drive.sim.config import mode_from_switches

    if config is None or ("mode" not in config and "switches" not in config):
        return None
    sw = tuple(config.get("switches") or ())
    if config.get("mode") is not None:
        return str(config["mode"]), "--mode"
    if len(sw) >= 4 and all(v is not None for v in sw[:4]):
        try:
            return mode_from_switches(*sw[:4])[0], "--sw1..--sw4"
        except Ev3DriveError:
            return None  # refused with its own message when the run is built
    if pf is not None and (pf.data.get("sim") or {}).get("mode") is not None:
        return str(pf.data["sim"]["mode"]), pf.origins.name("sim.mode", "sim.mode")
    return None


def _check_run_mode(ctrl: Controller, where: str, run: tuple[str, str] | None) -> None:
    """A run whose mode needs the other kind of controller than the file's ``[controllers]``
    section gives is refused naming both: the section would be dropped and the lab's (or the
    built-in) controller run in its place."""
    if run is None:
        return
    mode, src = run
    if mode in ("closed-loop", "open-loop") and mode != ctrl.kind:
        raise ParameterError(src, mode, f"conflicts with --params {where}, {_a(ctrl.kind)} "
                             "controller (on the " + ("error" if ctrl.kind == "closed-loop"
                                                      else "reference")
                             + f"): run --mode {ctrl.kind}, or give {_a(mode)} controller")


#: Values given as options that only some runs use: resolve's argument (a key of
#: ``conditions`` for a condition), the option as the user types it, what the value is, the
#: runs that use it (the scenario of a run, the kind of a judged controller), and whether only
#: the built-in inverse C_OL(Km0, Tm0, To) reads it. A value given where the resolved run does
#: not use it is refused by :func:`_refuse_unused`, never dropped unsaid.
USED_ONLY_BY: tuple[tuple[str, str, str, frozenset[str], bool], ...] = (
    ("vm_pct", "--vm", "the identification test's voltage", frozenset({"identify"}), False),
    ("thdot_ref_deg_s", "--thdot-ref", "the speed of the triangle reference",
     frozenset({"open-loop", "closed-loop"}), False),
    ("kc", "--kc", "the feedback gain Kc", frozenset({"closed-loop"}), False),
    ("num", "--num/--den", "a controller's coefficients",
     frozenset({"open-loop", "closed-loop"}), False),
    ("km0", "--km0", "Km0 of the open-loop inverse C_OL", frozenset({"open-loop"}), True),
    ("tm0_s", "--tm0", "Tm0 of the open-loop inverse C_OL", frozenset({"open-loop"}), True),
    ("to_s", "--to", "To of the open-loop inverse C_OL", frozenset({"open-loop"}), True),
)
#: What each scenario runs instead, for the refusal's hint.
_RUNS_INSTEAD: dict[str, str] = {
    "identify": "the test voltage, with no controller and no reference",
    "open-loop": "C_OL on the reference, with no feedback",
    "closed-loop": "the feedback on the angle error, with no C_OL and no test voltage",
}


def _refuse_unused(given: Mapping[str, Any], mode: str, by: str, open_loop: Controller,
                   checked: str) -> None:
    """Refuse a value of :data:`USED_ONLY_BY` that the user gave and the resolved run does not
    use.

    Parameters
    ----------
    given : mapping
        Resolve's arguments and conditions as given (None: not given).
    mode : str
        What runs: the run's scenario, or the judged controller's kind.
    by : str
        Who chose it, as the user knows it (``--mode closed-loop``).
    open_loop : Controller
        The resolved C_OL (its form says whether Km0, Tm0, To are read).
    checked : {"run", "controller"}
        A run (simulate: its scenario) or a judged controller (verify, export: the other
        values are the exported programs' or the command's own).
    """
    for arg, option, what, used_by, col_only in USED_ONLY_BY:
        if given.get(arg) is None:
            continue
        if checked == "controller" and arg == "vm_pct":
            continue  # the exported identification program runs it
        if mode in used_by and not (col_only and open_loop.form != "col"):
            continue
        if mode in used_by:
            reason = (f"the open-loop controller is {open_loop.describe()}, not the built-in "
                      "inverse, so it is not used")
        elif checked == "run":
            reason = f"{by} does not use it (it runs {_RUNS_INSTEAD[mode]})"
        else:
            reason = f"{by} does not use it (it is " + (
                "feedback on the angle error)" if mode == "closed-loop"
                else "C_OL on the reference, with no feedback)")
        flag = "--mode" if checked == "run" else "--controller"
        want = " or ".join(f"{flag} {m}" for m in sorted(used_by))
        hint = "leave it out" + ("" if col_only and mode in used_by else f", or give {want}")
        raise Ev3DriveError(f"{option} is {what}: {reason}; {hint}")


def _explicit(pf: ParamFile | None, key: str) -> Any:
    """The file's ``[lab]`` value of field ``key`` (None when the file does not write it)."""
    if pf is None:
        return None
    return (pf.data.get("lab") or {}).get(key)


def resolve(kind: str | None = None, *, kc: float | None = None,
            num: Sequence[float] | None = None, den: Sequence[float] | None = None,
            km0: float | None = None, tm0_s: float | None = None, to_s: float | None = None,
            km_range: tuple[float, float] | None = None,
            tm_range: tuple[float, float] | None = None,
            conditions: Mapping[str, float | None] | None = None,
            params: str | os.PathLike[str] | ParamFile | None = None,
            ranges: str | os.PathLike[str] | None = None,
            design: str | os.PathLike[str] | None = None,
            controller_file: str | os.PathLike[str] | ControllerFile | None = None,
            lab: str | os.PathLike[str] | LabState | None = None,
            use_cwd_lab: bool = False, default_feedback: bool = True,
            config: Mapping[str, Any] | None = None,
            allow_implausible: bool = False, uses: str | None = None) -> Resolution:
    """Resolve which model and box, which controller and which run conditions.

    Parameters
    ----------
    kind : {"closed-loop", "open-loop"}, optional
        The controller asked for (``--controller``); by default the one a ``[controllers]``
        section gives, else closed-loop.
    kc, num, den, km0, tm0_s, to_s : optional
        Options: the gain, a transfer function (powers of z^-1), C_OL's parameters (``km0``
        and ``tm0_s`` are also the box's nominal values).
    km_range, tm_range : (float, float), optional
        Options: the box.
    conditions : mapping, optional
        Options: ``ts_s``, ``thdot_ref_deg_s``, ``sq_wave_freq_hz``, ``vm_pct`` (and the
        green block's ``km``, ``tm_s``), None for not given.
    params, ranges, design : path, optional
        Files given on the command line: a parameter file, a ranges/sweep/identify file, a
        design.json.
    controller_file : path or ControllerFile, optional
        Any JSON file that carries a controller (:func:`read_controller_file`: a design.json,
        coefficients, the studio's export, an export.json, a workshop's results.json), at the
        file level like ``design`` but of either kind; its Ts is the run's unless ``ts_s`` is
        given as an option (coefficients hold only at the period of the design).
    lab : path or LabState, optional
        The lab (``--lab``); with ``use_cwd_lab`` the current folder's when it holds one.
    default_feedback : bool
        Without any choice, the feedback is the lab script's ``Kc = 4`` (True) or None
        (``design`` studies its recommendation instead).
    config : mapping, optional
        Build the run's :class:`SimConfig` too: the other arguments of :func:`build_config`
        (``mode``, ``switches``, ``sim``, ``battery_v``, ``mass_kg``, ``preset``).
    allow_implausible : bool
        Accept physical values outside their plausible ranges.
    uses : {"run", "controller"}, optional
        What the command does with the resolved values, for refusing a value given where it
        is not used (:data:`USED_ONLY_BY`): ``"run"``, the run's scenario (by default when
        ``config`` carries ``mode`` or ``switches``: ``simulate``); ``"controller"``, the
        controller of :attr:`Resolution.kind` alone (``verify``, ``export``); None, every
        value (``design`` reads ``--km0``, ``--tm0`` as the box's nominal model too).

    Returns
    -------
    Resolution

    Raises
    ------
    Ev3DriveError
        Two sources at the same level that disagree, an option the chosen controller does not
        take, or any refused value, naming both sources or the one at fault.
    """
    from ev3drive.io.paramfile import ParamFile, load_param_file

    kind_given = kind
    state = lab if isinstance(lab, LabState) else (
        load_lab(lab) if lab is not None else (find_lab(None) if use_cwd_lab else None))
    pf = None
    if params is not None:
        pf = params if isinstance(params, ParamFile) else load_param_file(
            params, allow_implausible=allow_implausible)
    pname = pf.path.name if pf is not None else ""
    sidecar = pf is not None and ("versions" in pf.data or "provenance" in pf.data)
    if num is not None and den is None:
        raise ParameterError("--num", " ".join(map(str, num)), "needs --den as well")
    if den is not None and num is None:
        raise ParameterError("--den", " ".join(map(str, den)), "needs --num as well")
    if kc is not None and num is not None:
        raise ParameterError("--kc", kc, "give either --kc or --num/--den, not both")

    # ---- the model ------------------------------------------------------------------------
    if ranges is not None and (km_range is not None or tm_range is not None):
        raise ParameterError("--ranges", str(ranges),
                             "give either --ranges or --km-range/--tm-range, not both")
    if km_range is not None or tm_range is not None:
        kr = km_range or (LAB_MODEL_BOX.km_min, LAB_MODEL_BOX.km_max)
        tr = tm_range or (LAB_MODEL_BOX.tm_min_s, LAB_MODEL_BOX.tm_max_s)
        for name, (lo, hi) in (("--km-range", kr), ("--tm-range", tr)):
            if not (lo <= hi):  # also catches NaN
                raise ParameterError(name, (lo, hi), "empty or inverted: MIN must be <= MAX")
            if not (math.isfinite(lo) and lo > 0):
                raise ParameterError(f"{name} MIN", lo, "must be finite and > 0")
        box = ModelRanges(LAB_MODEL_BOX.km0, LAB_MODEL_BOX.tm0_s, kr[0], kr[1], tr[0], tr[1])
        opts = [o for o, v in (("--km-range", km_range), ("--tm-range", tm_range)) if v]
        model = Sourced(box, "option", " and ".join(opts) + (
            "; the other axis built-in" if len(opts) == 1 else ""))
    elif ranges is not None:
        box, prov = read_ranges_file(ranges)
        model = Sourced(box, "file", f"--ranges {prov}")
    elif state is not None and state.model is not None:
        m = state.table("model")
        where = state.shown(m["file"]) if m.get("file") else state.shown("lab.toml")
        extra = ", ".join(str(m[k]) for k in ("runs", "date") if m.get(k))
        model = Sourced(state.model, "lab", where + (f", {extra}" if extra else ""),
                        "stale: identified on the robot before calibrate; identify again"
                        if state.model_on_other_robot() else "")
    else:
        model = Sourced(LAB_MODEL_BOX, "default", _BUILT_IN + ": the handout's box")
    nominal = {k: v for k, v in (("km0", km0), ("tm0_s", tm0_s)) if v is not None}
    if nominal:
        model = Sourced(dataclasses.replace(model.value, **nominal), model.level,
                        model.source + "; nominal from " + " and ".join(
                            {"km0": "--km0", "tm0_s": "--tm0"}[k] for k in nominal))

    # ---- the feedback controller ------------------------------------------------------------
    file_ctrl, file_where = _file_controllers(pf) if pf is not None else (None, None)
    file_kc = None if (sidecar and file_ctrl is not None) else _explicit(pf, "kc")
    run = _run_mode(pf, config)
    if file_ctrl is not None:
        _check_run_mode(file_ctrl, file_where or "", run)
    if kind is None and run is not None and run[0] in ("closed-loop", "open-loop"):
        kind = run[0]  # a run's controller is the one its scenario runs
    cf: ControllerFile | None = None
    cf_src = ""
    if controller_file is not None:
        if design is not None or pf is not None:
            other = "--design" if design is not None else "--params"
            raise ParameterError("controller file", str(controller_file), f"conflicts with "
                                 f"{other}: both give the controller")
        cf = controller_file if isinstance(controller_file, ControllerFile) else \
            read_controller_file(controller_file, prefer=kind or "closed-loop")
        cf_src = (f"{Path(controller_file).name} ({cf.what})"
                  if not isinstance(controller_file, ControllerFile) else cf.what)
        if kind is None:
            kind = cf.controller.kind
        elif cf.controller.kind != kind:
            raise ParameterError("--controller", kind, f"conflicts with {cf_src}: its "
                                 f"controller is {cf.controller.kind}")
    if kind is None:
        kind = file_ctrl.kind if file_ctrl is not None else "closed-loop"
    if kind not in ("closed-loop", "open-loop"):
        raise ParameterError("--controller", kind, "must be closed-loop or open-loop")
    design_ctrl = read_design_file(design) if design is not None else None
    design_src = f"--design {design}"
    if cf is not None and cf.controller.kind == "closed-loop":
        design_ctrl, design_src = cf.controller, cf_src
    if design_ctrl is not None and kind != "closed-loop":
        raise ParameterError("--controller", kind, f"conflicts with --design {design}: a "
                             "design is feedback on the angle error; use closed-loop with "
                             "--design")
    if file_ctrl is not None and file_ctrl.kind != kind:
        # a controller on the other input is not this command's choice; it is never dropped
        # unsaid
        raise ParameterError("--controller", kind, f"conflicts with {file_where} of "
                             f"{pname}, {_a(file_ctrl.kind)} controller (on the "
                             + ("error" if file_ctrl.kind == "closed-loop" else "reference")
                             + ")")
    if file_ctrl is not None and file_kc is not None and kind == "closed-loop" and (
            file_ctrl.form != "p" or not math.isclose(file_ctrl.kc, file_kc)):
        raise ParameterError(pf.origins.name("lab.kc", "Kc"), file_kc,
                             f"conflicts with {file_where} ({file_ctrl.describe()}) in the "
                             "same file: give one controller")
    if design_ctrl is not None and pf is not None and (file_ctrl is not None
                                                        or file_kc is not None):
        other = file_where if file_ctrl is not None else pf.origins.name("lab.kc", "Kc")
        raise ParameterError("--design", str(design), f"conflicts with {other} of --params "
                             f"{pname}: both give the controller")
    file_fb: Controller | None = None
    file_fb_src = ""
    if design_ctrl is not None:
        file_fb, file_fb_src = design_ctrl, design_src
    elif file_ctrl is not None and kind == "closed-loop":
        file_fb, file_fb_src = file_ctrl, f"--params {file_where}"
    elif file_kc is not None:
        file_fb = Controller("closed-loop", "p", kc=float(file_kc))
        file_fb_src = f"--params {pf.origins.name('lab.kc', 'Kc')}"  # type: ignore[union-attr]
    feedback: Sourced[Controller | None]
    if kc is not None or (num is not None and kind == "closed-loop"):
        if file_fb is not None and file_fb.form != "p":
            opt = "--kc" if kc is not None else "--num/--den"
            raise ParameterError(opt, kc if kc is not None else " ".join(map(str, num or ())),
                                 f"conflicts with {file_fb_src} ({file_fb.describe()}): that "
                                 "controller is not a gain; give one of them")
        if kc is not None and not (math.isfinite(kc) and kc > 0):
            raise ParameterError(OPTION_NAMES["lab.kc"], kc, "must be > 0 %/deg")
        c = Controller("closed-loop", "p", kc=float(kc)) if kc is not None else Controller(
            "closed-loop", "tf", num=tuple(num or ()), den=tuple(den or ()))
        note = (f"replaces the gain of {file_fb_src}" if file_fb is not None else "")
        feedback = Sourced(c, "option", "--kc" if kc is not None else "--num/--den", note)
    elif file_fb is not None:
        feedback = Sourced(file_fb, "file", file_fb_src)
    elif state is not None and (state.table("family") or state.table("controller")):
        if state.table("family"):
            fam = state.table("family")
            c = read_design_file(state.path(fam["file"]), f"{state.shown('lab.toml')} "
                                 "family.file")
            src, note = _lab_source(state, "family")
        else:
            c = Controller("closed-loop", "p", kc=float(state.table("controller")["kc"]))
            src, note = _lab_source(state, "controller")
        feedback = Sourced(c, "lab", src, note)
    elif default_feedback:
        feedback = Sourced(Controller("closed-loop", "p", kc=LabParams().kc), "default",
                           _BUILT_IN + ": the lab script's Kc")
    else:
        feedback = Sourced(None, "default", "none given: the design's recommendation")

    # ---- C_OL: each parameter from the highest level that gives it ------------------------
    if kind == "open-loop" and kc is not None:
        raise ParameterError("--kc", kc, "Kc is for closed-loop; open-loop uses C_OL "
                             "(--km0, --tm0, --to)")
    if kind == "open-loop" and num is not None:
        open_loop = Sourced(Controller("open-loop", "tf", num=tuple(num),
                                       den=tuple(den or ())), "option", "--num/--den")
    elif kind == "open-loop" and file_ctrl is not None:
        open_loop = Sourced(file_ctrl, "file", f"--params {file_where}")
    elif kind == "open-loop" and cf is not None:
        open_loop = Sourced(cf.controller, "file", cf_src)
    else:
        vals: dict[str, float] = {}
        srcs: dict[str, tuple[str, str]] = {}
        lab_ol = state.table("open_loop") if state is not None else {}
        lab_src = _lab_source(state, "open_loop") if lab_ol and state is not None else ("", "")
        for k, opt in (("km0", km0), ("tm0_s", tm0_s), ("to_s", to_s)):
            file_v = _explicit(pf, k)
            if opt is not None:
                vals[k], srcs[k] = float(opt), ("option", {"km0": "--km0", "tm0_s": "--tm0",
                                                           "to_s": "--to"}[k])
            elif file_v is not None:
                vals[k], srcs[k] = float(file_v), ("file", f"--params "
                                                   f"{pf.origins.name(f'lab.{k}', k)}")  # type: ignore[union-attr]
            elif k in lab_ol:
                vals[k], srcs[k] = float(lab_ol[k]), ("lab", lab_src[0])
            elif k == "to_s":
                vals[k], srcs[k] = LabParams().to_s, ("default", _BUILT_IN)
            else:
                vals[k] = getattr(model.value, k)
                srcs[k] = (model.level, "the model's nominal" if model.level != "default"
                           else _BUILT_IN)
        levels = [srcs[k][0] for k in vals]
        top = min(levels, key=LEVELS.index)
        texts = list(dict.fromkeys(s for _, s in srcs.values()))
        short = {"km0": "Km0", "tm0_s": "Tm0", "to_s": "To"}
        src = texts[0] if len(texts) == 1 else "; ".join(
            " and ".join(short[k] for k in vals if srcs[k][1] == t) + f" {t}" for t in texts)
        note = lab_src[1] if any(s[0] == "lab" for s in srcs.values()) else ""
        open_loop = Sourced(Controller("open-loop", "col", **vals), top, src, note)

    # ---- conditions ------------------------------------------------------------------------
    given = {k: v for k, v in (conditions or {}).items() if v is not None}
    lab_cond = state.table("conditions") if state is not None else {}
    cond: dict[str, float] = {}
    levels_used: set[str] = set()
    for k in CONDITIONS:
        if k in given:
            cond[k] = float(given[k])
            levels_used.add("option")
        elif _explicit(pf, k) is not None:
            cond[k] = float(_explicit(pf, k))
            levels_used.add("file")
        elif k in lab_cond:
            cond[k] = float(lab_cond[k])
            levels_used.add("lab")
        else:
            cond[k] = float(getattr(LabParams(), k))
            levels_used.add("default")
    fb_v = feedback.value
    if fb_v is not None and fb_v.form == "family" and "ts_s" not in given and kind == \
            "closed-loop":
        ts_d = (fb_v.family or {}).get("ts_s")
        if isinstance(ts_d, int | float) and not isinstance(ts_d, bool):
            cond["ts_s"] = float(ts_d)  # its coefficients hold only at the period of the design
    if cf is not None and cf.ts_s is not None and "ts_s" not in given and (
            cf.controller.form == "tf" or cf.controller.form == "family"):
        cond["ts_s"] = cf.ts_s
        levels_used.add("file")
    ctop = min(levels_used, key=LEVELS.index)
    parts = []
    if "option" in levels_used:
        parts.append(", ".join(CONDITION_NAMES[k] for k in CONDITIONS if k in given) + " as given")
    if "file" in levels_used:
        parts.append(f"--params {pname}" if pf is not None else f"Ts of {cf_src}")
    if "lab" in levels_used:
        parts.append(f"{state.shown('lab.toml')} [conditions]")  # type: ignore[union-attr]
    if "default" in levels_used:
        parts.append("lab defaults" if state is not None else _BUILT_IN)
    conds = Sourced(cond, ctop, "; ".join(parts))

    # ---- the robot ---------------------------------------------------------------------------
    base, robot = _lab_robot(state, pf, allow_implausible)
    robot = _robot_options(robot, config or {})

    res = Resolution(kind, model, feedback, open_loop, conds, robot, state)
    asked = {"kc": kc, "num": num, "km0": km0, "tm0_s": tm0_s, "to_s": to_s, **given}
    if uses is None and config is not None and ("mode" in config or "switches" in config):
        uses = "run"
    if uses == "controller":
        by = (f"--controller {kind}" if kind_given is not None
              else f"the {kind} controller ({res.controller.source})")
        _refuse_unused(asked, kind, by, open_loop.value, uses)
    if config is None:
        return res
    # ---- the run's configuration: the resolved values in the lab section, the chosen
    # controller in place of the file's when it is not one the lab's parameters express
    cfg_opts = dict(config)
    labv: dict[str, float | None] = dict(cfg_opts.pop("lab", {}) or {})
    labv.update({k: v for k, v in cond.items() if k in given or k in lab_cond})
    ol = open_loop.value
    if ol.form == "col":
        labv.update(km0=ol.km0, tm0_s=ol.tm0_s, to_s=ol.to_s)
    fb = feedback.value
    if fb is not None and fb.form == "p":
        labv["kc"] = fb.kc
    whole_pf = pf
    if pf is not None and "controllers" in pf.data and (
            file_ctrl is not None or not _file_controllers(pf)[1]):
        pf = dataclasses.replace(pf, data={k: v for k, v in pf.data.items()
                                           if k != "controllers"})
    cfg, notes = build_config(pf, lab=labv, allow_implausible=allow_implausible,
                              base=base, **cfg_opts)
    if whole_pf is not pf:  # the file's doubts are of all it sets, its controller included
        from ev3drive.lab.runconfig import file_doubts

        dropped = set(file_doubts(pf, cfg))
        notes = (*(n for n in notes if n not in dropped), *file_doubts(whole_pf, cfg))
    if uses == "run":
        by = ("the default scenario " + cfg.mode + " (no --mode given)" if run is None
              else f"--mode {cfg.mode}" if run[1] == "--mode"
              else f"the switches' {cfg.mode} ({run[1]})" if run[1].startswith("--sw")
              else f"{run[1]} = {cfg.mode}")
        _refuse_unused(asked, cfg.mode, by, ol, uses)
    ctrl_over: dict[str, Any] = {}
    if cfg.mode == "closed-loop" and fb is not None and fb.form != "p":
        c = fb.discrete(cfg.lab.ts_s)
        ctrl_over = {"controller_left": c, "controller_right": c}
    elif cfg.mode == "open-loop" and ol.form != "col":
        c = ol.discrete(cfg.lab.ts_s)
        ctrl_over = {"controller_left": c, "controller_right": c}
    if ctrl_over:
        cfg = cfg.replace(**ctrl_over)
    return dataclasses.replace(res, config=cfg, notes=notes)
