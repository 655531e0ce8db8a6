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
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeVar

from ev3drive.errors import Ev3DriveError, ParameterError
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

#: The command-line option of each setting, with all its spellings, for messages that name
#: what the user typed (``--tm/--Tm = -0.1: must be > 0 s``, not ``tm_s = -0.1``). The one
#: place to update when an option is renamed.
OPTION_NAMES: dict[str, str] = {
    "lab.vm_pct": "--vm/--Vm",
    "lab.sq_wave_freq_hz": "--freq/--SqWaveFreq",
    "lab.km": "--km/--Km",
    "lab.tm_s": "--tm/--Tm",
    "lab.kc": "--kc/--Kc",
    "lab.km0": "--km0/--Km0",
    "lab.tm0_s": "--tm0/--Tm0",
    "lab.to_s": "--to/--To",
    "lab.thdot_ref_deg_s": "--thdot/--ThDotRef",
    "lab.ts_s": "--ts/--Ts",
    "sim.mode": "--mode",
    "sim.disturbance": "--disturbance/--no-disturbance",
    "sim.duration_s": "--duration",
    "sim.substeps": "--substeps",
    "sim.delay_samples": "--delay",
    "robot.battery.open_circuit_v": "--battery-v",
    "robot.body.mass_kg": "--mass-kg",
    "robot.preset": "--preset",
}
#: The run conditions (fields of :class:`LabParams`) resolved level by level.
CONDITIONS: tuple[str, ...] = ("ts_s", "thdot_ref_deg_s", "sq_wave_freq_hz", "vm_pct")
_COND_SHORT = {"ts_s": "Ts", "thdot_ref_deg_s": "ThDotRef", "sq_wave_freq_hz": "SqWaveFreq",
               "vm_pct": "Vm"}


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
class Controller:
    """A chosen controller, as the user gave it.

    Attributes
    ----------
    kind : {"closed-loop", "open-loop"}
        On the angle error (feedback) or on the reference (C_OL).
    form : {"p", "tf", "col", "family"}
        A gain Kc, a discrete transfer function, the lab's C_OL, or a family design.
    kc : float, optional
        The gain of ``p``.
    km0, tm0_s, to_s : float, optional
        C_OL's nominal plant and roll-off.
    num, den : tuple of float, optional
        The transfer function of ``tf``, powers of z^-1.
    family : mapping, optional
        The ``design`` entry of a family design.json.
    """

    kind: str
    form: str
    kc: float | None = None
    km0: float | None = None
    tm0_s: float | None = None
    to_s: float | None = None
    num: tuple[float, ...] | None = None
    den: tuple[float, ...] | None = None
    ff_num: tuple[float, ...] = ()
    aw_beta: float = 0.0
    family: Mapping[str, Any] | None = field(default=None, compare=False)

    def describe(self) -> str:
        """One line: ``Kc = 3.8``, ``C_OL Km0 7.41, Tm0 0.095 s, To 0.02 s``, ..."""
        if self.form == "p":
            return f"Kc = {self.kc:.4g}"
        if self.form == "col":
            return (f"C_OL Km0 = {self.km0:.4g}, Tm0 = {self.tm0_s:.4g} s, To = "
                    f"{self.to_s:.4g} s")
        if self.form == "tf":
            return (f"C(z) num = [{', '.join(f'{v:g}' for v in self.num or ())}], den = "
                    f"[{', '.join(f'{v:g}' for v in self.den or ())}] on the "
                    + ("error" if self.kind == "closed-loop" else "reference"))
        fam = self.family or {}
        params = ", ".join(f"{k} {v:.4g}" for k, v in (fam.get("parameters") or {}).items()
                           if isinstance(v, int | float))
        return f"{fam.get('family', 'family')} design" + (f" ({params})" if params else "")

    def discrete(self, ts_s: float) -> DiscreteController:
        """The discrete controller at sample period ``ts_s``."""
        from ev3drive.model.controllers import (
            DiscreteController,
            discrete_tf,
            open_loop_inverse,
            proportional,
        )

        if self.form == "p":
            return proportional(float(self.kc))  # type: ignore[arg-type]
        if self.form == "col":
            return open_loop_inverse(float(self.km0), float(self.tm0_s),  # type: ignore[arg-type]
                                     float(self.to_s), ts_s)  # type: ignore[arg-type]
        if self.form == "tf" and not self.ff_num:
            return discrete_tf(list(self.num or ()), list(self.den or ()),
                               on="error" if self.kind == "closed-loop" else "reference")
        if self.form == "tf":
            return DiscreteController(tuple(self.num or ()), tuple(self.den or ()), "error",
                                      ff_num=self.ff_num, aw_beta=self.aw_beta)
        fam = self.family or {}
        try:
            return DiscreteController(tuple(fam["num_z"]), tuple(fam["den_z"]), "error",
                                      ff_num=tuple(fam.get("ff_num_z") or ()),
                                      aw_beta=float(fam.get("aw_beta") or 0.0))
        except (KeyError, TypeError) as exc:
            raise ParameterError("--design", fam.get("family"), f"is not a family design "
                                 f"({exc})") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the form and its numbers."""
        d: dict[str, Any] = {"kind": self.kind, "form": self.form, "text": self.describe()}
        for k in ("kc", "km0", "tm0_s", "to_s"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.num is not None:
            d |= {"num": list(self.num), "den": list(self.den or ())}
        if self.ff_num:
            d |= {"ff_num": list(self.ff_num), "aw_beta": self.aw_beta}
        if self.family is not None:
            d["family"] = dict(self.family)
        return d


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
# Files given on the command line
# --------------------------------------------------------------------------------------------

def _read_json(option: str, path: Path, kind: str = "design file") -> Any:
    from ev3drive.io.files import read_user_text
    from ev3drive.io.schema import check_nesting

    text = read_user_text(path, option=option, kind=kind)
    deep = ParameterError(option, str(path), "is nested too deeply to be a design or ranges "
                          "file")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParameterError(option, str(path), f"is not JSON: {exc}") from None
    except RecursionError:
        raise deep from None
    try:
        check_nesting(doc, str(path))  # iterative: a document too deep to use is refused too
    except Ev3DriveError:
        raise deep from None
    return doc


def read_ranges_file(path: str | os.PathLike[str], option: str = "--ranges"
                     ) -> tuple[ModelRanges, str]:
    """The box of a file ``identify`` wrote, with a one-line provenance.

    Accepted: ``ranges.json`` and ``sweep.json`` (``identify --sweep``: the ranges over the
    conditions swept), ``identify.json`` of a fit (``identify``, ``identify --log``: the box
    spanned by the wheels' estimates and 95 % confidence intervals, nominal the shared fit),
    and a bare ``{km0, tm0_s, km_min, ...}`` object.

    Raises
    ------
    ParameterError
        Naming ``option`` and the file: unreadable, not JSON, or none of the above.
    """
    p = Path(path)
    doc = _read_json(option, p, kind="ranges file")
    if not isinstance(doc, dict):
        raise ParameterError(option, str(p), "is not a ranges file (a JSON object)")
    names = ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")
    inner = doc.get("ranges") if isinstance(doc.get("ranges"), dict) else doc
    try:
        if all(k in inner for k in names):
            box = ModelRanges(*(float(inner[k]) for k in names))
            prov = doc.get("provenance")
            n = prov.get("n_points") if isinstance(prov, dict) else None
            return box, f"{p}" + (f", sweep of {n} runs" if n else "")
        if isinstance(doc.get("wheels"), dict) and doc.get("mode") == "fit":
            wheels = list(doc["wheels"].values())
            kms = [w["km"] for w in wheels] + [v for w in wheels for v in w["km_ci95"]
                                               if v is not None]
            tms = [w["tm_s"] for w in wheels] + [v for w in wheels for v in w["tm_ci95_s"]
                                                 if v is not None]
            sh = doc.get("shared") or {}
            km0 = float(sh.get("km", sum(w["km"] for w in wheels) / len(wheels)))
            tm0 = float(sh.get("tm_s", sum(w["tm_s"] for w in wheels) / len(wheels)))
            box = ModelRanges(km0, tm0, float(min(kms)), float(max(kms)), float(min(tms)),
                              float(max(tms)))
            src = (doc.get("data") or {}).get("source") or (doc.get("source") or {}).get("path")
            return box, f"{p}, one fit ({src}): the wheels' 95 % intervals"
    except (KeyError, TypeError, ValueError) as exc:
        raise ParameterError(option, str(p), f"is not a ranges file: {exc}") from None
    raise ParameterError(option, str(p), "is not a ranges file: give ranges.json or "
                         "sweep.json of `identify --sweep`, or identify.json of `identify`")


def read_design_file(path: str | os.PathLike[str], option: str = "--design"
                     ) -> Controller:
    """The controller of a design.json ``ev3drive design`` wrote: a family design
    (``--controller FAMILY``), or the proportional design (its studied ``kc``).

    Raises
    ------
    ParameterError
        Naming ``option``: unreadable, not JSON, or not a design.
    """
    p = Path(path)
    doc = _read_json(option, p)
    if isinstance(doc, dict) and isinstance(doc.get("design"), dict):
        return Controller("closed-loop", "family", family=doc["design"])
    if isinstance(doc, dict) and doc.get("command") == "design" and \
            isinstance(doc.get("kc"), int | float) and not isinstance(doc.get("kc"), bool):
        return Controller("closed-loop", "p", kc=float(doc["kc"]))
    raise ParameterError(option, str(p), "is not a family design (nor a Kc design): write "
                         "one with `ev3drive design --controller FAMILY` (or `ev3drive "
                         "design` for a Kc)")


class NotAControllerFile(ParameterError):
    """A readable JSON document that carries no controller :func:`read_controller_file` knows
    (it may still be a parameter file: a run's sidecar)."""


@dataclass(frozen=True)
class ControllerFile:
    """The controller a JSON file ev3drive (or a student) wrote carries, and what it states
    about the conditions it was designed for.

    Attributes
    ----------
    controller : Controller
    what : str
        The kind of file, as the user knows it (``family design.json``, ``export.json``, ...).
    ts_s : float, optional
        The sample period the file says the controller was designed at.
    delay_samples : int, optional
        The computation delay the file states.
    notes : tuple of str
        What else the file holds that is not the controller read.
    """

    controller: Controller
    what: str
    ts_s: float | None = None
    delay_samples: int | None = None
    notes: tuple[str, ...] = ()


def _finite(where: str, v: Any, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
            positive and v <= 0):
        raise ParameterError(where, v, "must be a finite number" + (" > 0" if positive else ""))
    return float(v)


def _coeffs(where: str, v: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise ParameterError(where, v, "must be a non-empty list of numbers")
    return tuple(_finite(f"{where}[{i}]", x) for i, x in enumerate(v))


def _coefficient_controller(where: str, entry: Any, *, num_key: str = "num_z",
                            den_key: str = "den_z", default_input: str | None = None
                            ) -> tuple[Controller, str]:
    """A controller from ``{num_z, den_z, input[, ff_num_z, aw_beta]}`` (``where`` names the
    entry in messages: ``--design x.json: feedback``); and a note when ``input`` was not
    given."""
    if not isinstance(entry, dict):
        raise ParameterError(where, entry, "must be an object with num and den")
    top = where.endswith(":")  # the file's own keys: "x.json: num_z", not "x.json:.num_z"

    def at(k: str) -> str:
        return f"{where} {k}" if top else f"{where}.{k}"

    for k in (num_key, den_key):
        if k not in entry:
            raise ParameterError(at(k), None, "is missing")
    num = _coeffs(at(num_key), entry[num_key])
    den = _coeffs(at(den_key), entry[den_key])
    if den[0] == 0:
        raise ParameterError(at(den_key) + "[0]", 0, "must not be 0 (the coefficient of "
                             "z^0)")
    note = ""
    inp = entry.get("input")
    if inp is None:
        if default_input is None:
            raise ParameterError(at("input"), None, "is missing: say \"error\" "
                                 "(feedback) or \"reference\" (open loop)")
        inp, note = default_input, (f"{at('input')} not given: read as feedback on the angle "
                                    "error" if default_input == "error" else "")
    if inp not in ("error", "reference"):
        raise ParameterError(at("input"), inp, "must be \"error\" (feedback on the "
                             "angle error) or \"reference\" (open loop)")
    ff_key = "ff_num_z" if "ff_num_z" in entry else "ff_num"
    ff = _coeffs(at(ff_key), entry[ff_key]) if entry.get(ff_key) else ()
    aw = _finite(at("aw_beta"), entry["aw_beta"]) if entry.get("aw_beta") else 0.0
    kind = "closed-loop" if inp == "error" else "open-loop"
    if kind == "closed-loop" and len(num) == 1 and len(den) == 1 and not ff:
        return Controller(kind, "p", kc=num[0] / den[0]), note
    return Controller(kind, "tf", num=num, den=den, ff_num=ff, aw_beta=aw), note


def read_controller_file(path: str | os.PathLike[str], option: str = "--design", *,
                         prefer: str = "closed-loop") -> ControllerFile:
    """The controller of any JSON file that carries one.

    Accepted: a ``design.json`` of ``ev3drive design`` (a family design or a Kc), a
    coefficients file ``{"num_z": [...], "den_z": [...], "input": "error" | "reference",
    "ts_s": ...}``, the studio's controller export (``feedback`` and ``open_loop``; the one of
    kind ``prefer`` is read), the ``export.json`` manifest of ``ev3drive export`` (its
    controller, Ts and delay) and a workshop's ``results.json`` (its chosen Kc).

    Raises
    ------
    NotAControllerFile
        A JSON document that is none of these (it may be a run's sidecar).
    ParameterError
        Unreadable, not JSON, too large or too deeply nested, or a controller entry with a
        missing or bad value (named as written in the file).
    """
    p = Path(path)
    name = f"{option} {p.name}" if option else p.name
    doc = _read_json(option, p)
    if not isinstance(doc, dict):
        raise NotAControllerFile(option, str(p), f"is a JSON {type(doc).__name__}, not a "
                                 "design (a JSON object)")
    notes: list[str] = []

    def ts_of(d: dict[str, Any], key: str = "ts_s") -> float | None:
        v = d.get(key)
        return None if v is None else _finite(f"{name}: {key}", v, positive=True)

    if isinstance(doc.get("design"), dict) and "family" in doc["design"]:
        c = read_design_file(p, option)
        fam = doc["design"]
        return ControllerFile(c, "family design.json", ts_of(fam),
                              fam.get("delay_samples") if isinstance(
                                  fam.get("delay_samples"), int) else None)
    if doc.get("command") == "design" and "kc" in doc:
        kc = _finite(f"{name}: kc", doc["kc"], positive=True)
        return ControllerFile(Controller("closed-loop", "p", kc=kc), "Kc design.json")
    if doc.get("kind") == "ev3drive.workshop":
        chosen = (doc.get("design") or {}).get("chosen") if isinstance(
            doc.get("design"), dict) else None
        if not isinstance(chosen, dict) or "kc" not in chosen:
            raise ParameterError(f"{name}: design.chosen.kc", None, "is missing: not a "
                                 "workshop results file ev3drive wrote")
        kc = _finite(f"{name}: design.chosen.kc", chosen["kc"], positive=True)
        lab = doc.get("lab") if isinstance(doc.get("lab"), dict) else {}
        return ControllerFile(Controller("closed-loop", "p", kc=kc), "workshop results.json",
                              ts_of(lab) if "ts_s" in lab else None)
    if doc.get("kind") == "ev3drive.export":
        c, _ = _coefficient_controller(f"{name}: controller", doc.get("controller"),
                                       num_key="num", den_key="den")
        d = doc.get("delay_samples")
        if d is not None and (isinstance(d, bool) or not isinstance(d, int) or d < 0):
            raise ParameterError(f"{name}: delay_samples", d, "must be 0 or 1")
        return ControllerFile(c, "export.json", ts_of(doc), d)
    if "num_z" in doc or "den_z" in doc:
        c, note = _coefficient_controller(f"{name}:", doc, default_input="error")
        return ControllerFile(c, "coefficients", ts_of(doc), None,
                              (note,) if note else ())
    if isinstance(doc.get("feedback"), dict) or isinstance(doc.get("open_loop"), dict):
        key = "feedback" if prefer == "closed-loop" else "open_loop"
        other = "open_loop" if key == "feedback" else "feedback"
        if not isinstance(doc.get(key), dict):
            key, other = other, key
        c, _ = _coefficient_controller(f"{name}: {key}", doc[key],
                                       default_input="error" if key == "feedback"
                                       else "reference")
        if isinstance(doc.get(other), dict):
            notes.append(f"{name} also holds {other} (not the controller read)")
        return ControllerFile(c, "studio controller export", ts_of(doc), None, tuple(notes))
    raise NotAControllerFile(option, str(p), "carries no controller: give a design.json, a "
                             "coefficients file (num_z, den_z, input), the studio's export, "
                             "an export.json or a workshop's results.json")


# --------------------------------------------------------------------------------------------
# The simulator's configuration from a parameter file and options
# --------------------------------------------------------------------------------------------

def merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``extra`` into a copy of ``base`` (``extra`` wins)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def _check_sw5(sim: dict[str, Any] | None, dist: bool) -> None:
    # SW5 and --[no-]disturbance say the same thing: two answers are a mistake, not a choice
    given = (sim or {}).get("disturbance")
    if given is not None and bool(given) != dist:
        raise ParameterError("--sw5", "up" if dist else "down",
                             f"conflicts with {'--disturbance' if given else '--no-disturbance'}")


def build_config(params: Path | ParamFile | None, *, mode: str | None = None,
                 switches: tuple[str | None, ...] = (None,) * 5,
                 lab: dict[str, float | None] | None = None,
                 sim: dict[str, Any] | None = None,
                 battery_v: float | None = None, mass_kg: float | None = None,
                 allow_implausible: bool = False, preset: str | None = None,
                 base: Mapping[str, Any] | None = None,
                 ) -> tuple[SimConfig, tuple[str, ...]]:
    """Build a :class:`SimConfig` from a parameter file and command-line overrides.

    Options given on the command line win over the file; ``None`` means "not given". Both go
    through the one schema (:mod:`ev3drive.io.schema`): a bad value is refused naming the file,
    line and key as written, or the option (:data:`OPTION_NAMES`).

    Parameters
    ----------
    params : Path or ParamFile, optional
        A ``.toml``, ``.json`` or ``.m`` parameter file (or one already read).
    mode, switches, lab, sim, battery_v, mass_kg
        The overrides: ``lab`` and ``sim`` keyed by field names (``tm_s``, ``duration_s``).
    allow_implausible : bool
        Accept values outside their plausible physical ranges (``--allow-implausible``); the
        hard limits still hold.
    preset : str, optional
        ``--preset``: the named robot (:mod:`ev3drive.model.presets`) that the file's robot
        entries and the options modify; it replaces the file's ``robot.preset``.
    base : mapping, optional
        Sections below the file (the lab's: its robot's parameter file, its conditions).

    Returns
    -------
    config : SimConfig
    notes : tuple of str
        Notes from reading the parameter file (skipped MATLAB lines).

    Raises
    ------
    ParameterError
        Any refused value, named as the user wrote it.
    """
    # the schema (pydantic) and the simulator's config load here, not with the module: the
    # options parser imports this module, and `design` or `--help` need neither
    from ev3drive.io.paramfile import ParamFile, load_param_file
    from ev3drive.io.schema import Origins, validate_sections
    from ev3drive.sim.config import SimConfig, mode_from_switches

    data: dict[str, Any] = dict(base or {})
    notes: tuple[str, ...] = ()
    origins = Origins()
    if params is not None:
        pf = params if isinstance(params, ParamFile) else load_param_file(
            params, allow_implausible=allow_implausible)
        data, notes, origins = merge(data, dict(pf.data)), pf.notes, pf.origins
    given: dict[str, str] = {}
    sw = tuple(switches)
    if any(s is not None for s in sw[:4]):
        missing = [f"--sw{i}" for i, s in enumerate(sw[:4], 1) if s is None]
        if missing:
            raise ParameterError("switches", " ".join(missing), "give all of SW1..SW4 or none")
        sw_mode, dist = mode_from_switches(*sw[:4], sw[4] or "down")
        if mode is not None and mode != sw_mode:
            raise ParameterError("--mode", mode, f"conflicts with the switches ({sw_mode})")
        mode = sw_mode
        _check_sw5(sim, dist)
        sim = {**(sim or {}), "disturbance": dist}
        given.update({"sim.mode": "--sw1..--sw4", "sim.disturbance": "--sw5"})
    elif sw[4] is not None:
        dist = mode_from_switches("down", "up", "down", "up", sw[4])[1]
        _check_sw5(sim, dist)
        sim = {**(sim or {}), "disturbance": dist}
        given["sim.disturbance"] = "--sw5"
    over: dict[str, Any] = {"lab": {k: v for k, v in (lab or {}).items() if v is not None},
                            "sim": {k: v for k, v in (sim or {}).items() if v is not None}}
    if mode is not None:
        over["sim"]["mode"] = mode
    if battery_v is not None:
        over["robot"] = {"battery": {"open_circuit_v": battery_v}}
    if preset is not None:
        over.setdefault("robot", {})["preset"] = preset
        given["robot.preset"] = OPTION_NAMES["robot.preset"]
    for section in ("lab", "sim"):
        for k in over[section]:
            given.setdefault(f"{section}.{k}", OPTION_NAMES.get(f"{section}.{k}", k))
    if battery_v is not None:
        given["robot.battery.open_circuit_v"] = OPTION_NAMES["robot.battery.open_circuit_v"]
    if mass_kg is not None:
        # with_mass scales the yaw inertia and rolling load too, so the mass is applied after
        # the config is built; it is checked here like every other value
        given["robot.body.mass_kg"] = OPTION_NAMES["robot.body.mass_kg"]
        validate_sections({"robot": {"body": {"mass_kg": mass_kg}}},
                          origins=Origins({"robot.body.mass_kg": given["robot.body.mass_kg"]}),
                          allow_implausible=allow_implausible)
    origins = origins.merged(Origins(given))
    config = SimConfig.from_dict(merge(data, over), allow_implausible=allow_implausible,
                                 origins=origins)
    if mass_kg is not None:
        try:
            config = config.replace(robot=config.robot.with_mass(mass_kg))
        except ParameterError as exc:
            raise origins.rename(exc) from None
    return config, notes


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
            allow_implausible: bool = False) -> Resolution:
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
        parts.append(", ".join(_COND_SHORT[k] for k in CONDITIONS if k in given) + " as given")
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
    if pf is not None and "controllers" in pf.data and (
            file_ctrl is not None or not _file_controllers(pf)[1]):
        pf = dataclasses.replace(pf, data={k: v for k, v in pf.data.items()
                                           if k != "controllers"})
    cfg, notes = build_config(pf, lab=labv, allow_implausible=allow_implausible,
                              base=base, **cfg_opts)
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
