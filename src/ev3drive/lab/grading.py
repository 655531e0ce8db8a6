"""Grading a class: the instructor's conditions, every submission read, marks to give.

``ev3drive grade`` and a notebook share this module::

    from ev3drive.lab.grading import find_submissions, grade_class, load_conditions
    cond = load_conditions("conditions.toml")          # or load_conditions(seed=1234)
    subs, skipped = find_submissions("class/")
    result = grade_class(subs, cond)

The rules:

* **The instructor fixes the conditions** (:class:`GradeConditions`: Ts, ThDotRef, SqWaveFreq,
  Vm, the delay, the wheel pushes, the nominal robot, the population, the certificate and the
  seed). Every submission is graded under them; whatever a submission sets itself (its
  ``[lab]`` conditions, its ``[robot]``, its ``[sim]`` delay or pushes, the Ts a discrete
  controller was designed at) is listed as a *deviation* and not applied. The seed has no
  default: a student who runs ``grade`` cannot reproduce the instructor's robots.
* **Every submission is read, or reported**: each file (or lab folder) is read through the one
  resolution of "which controller" (:func:`ev3drive.lab.resolve`), and any failure becomes that
  submission's row with the reason. Nothing a submission contains is run or rendered: grading
  reads the controller only.
* **Marks**: per submission the controller as the student wrote it, each spec's verdict, worst
  measured value over the population, limit and margin, the failing specs, the worst robot
  and its parameters, the box certificate beside the population's, a feedback paragraph and the
  rubric's points; and a class summary (counts, the Kc choices against the feasible interval,
  the margins).
* **Integrity hints**: submissions whose controllers are identical after normalisation are
  clustered (:func:`cluster_copies`); files identical but for whitespace and comments are said
  to be so.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.resolution import (
    CONDITIONS,
    Controller,
    NotAControllerFile,
    Resolution,
    build_config,
    read_controller_file,
    resolve,
)
from ev3drive.lab.state import LAB_FILE, load_lab
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs, LabParams, RobotParams

__all__ = ["SUFFIXES", "RUBRIC", "GradeConditions", "Submission", "ReadDesign", "GradeRow",
           "ClassGrade", "load_conditions", "find_submissions", "read_submission",
           "grade_submission", "grade_class", "cluster_copies", "class_summary",
           "write_tables", "CSV_COLUMNS", "MARKS_COLUMNS"]

#: The file types read as designs; a folder holding ``lab.toml`` is one submission too.
SUFFIXES = (".toml", ".json", ".m")
#: The rubric's items (from the handout's three specifications, section 3, and the two
#: certificates) and their default points (10 in all: the workshop's share of the mark).
RUBRIC: dict[str, float] = {"stable": 2.0, "ramp_error": 2.0, "no_saturation": 2.0,
                            "nominal": 2.0, "box": 2.0}
_RUBRIC_TITLES = {"stable": "spec 1 stable (every robot)",
                  "ramp_error": "spec 2 ramp error (every robot)",
                  "no_saturation": "spec 3 no saturation (every robot)",
                  "nominal": "the nominal robot passes", "box": "the box certificate holds"}
_SPECS = ("stable", "ramp_error", "no_saturation")
_SPEC_WORDS = {"stable": "spec 1 (stable)", "ramp_error": "spec 2 (ramp error)",
               "no_saturation": "spec 3 (no saturation)"}
_SPEC_UNITS = {"stable": "reversals", "ramp_error": "deg", "no_saturation": "%"}
_SHORT = {"ts_s": "Ts", "thdot_ref_deg_s": "ThDotRef", "sq_wave_freq_hz": "SqWaveFreq",
          "vm_pct": "Vm"}
_UNITS = {"ts_s": "s", "thdot_ref_deg_s": "deg/s", "sq_wave_freq_hz": "Hz", "vm_pct": "%"}
#: The keys of a conditions file, with the lab's spellings.
_KEYS = {"seed": "seed", "ts_s": "ts_s", "Ts": "ts_s", "thdot_ref_deg_s": "thdot_ref_deg_s",
         "ThDotRef": "thdot_ref_deg_s", "sq_wave_freq_hz": "sq_wave_freq_hz",
         "SqWaveFreq": "sq_wave_freq_hz", "vm_pct": "vm_pct", "Vm": "vm_pct",
         "delay_samples": "delay_samples", "delay": "delay_samples",
         "disturbance": "disturbance", "preset": "preset", "population": "population",
         "epsilon": "epsilon", "delta": "delta", "bound": "bound", "rubric": "rubric",
         "description": "description"}


# --------------------------------------------------------------------------------------------
# The instructor's conditions
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GradeConditions:
    """What every submission is graded under (the instructor's, never a submission's).

    Attributes
    ----------
    lab : LabParams
        The lab's parameters with the instructor's Ts, ThDotRef, SqWaveFreq and Vm.
    delay_samples : int
        The computation delay (0 or 1).
    disturbance : bool
        The wheel pushes (SW5) on.
    preset : str
        The nominal robot (``lab`` or ``bench``) the population varies.
    robot : RobotParams
    population : RobotPopulation
    seed : int
        The instructor's seed (no default).
    plan : CertificatePlan
        The population certificate's bound, epsilon, delta and number of robots.
    rubric : dict of str to float
        Points of each rubric item (:data:`RUBRIC`).
    source : str
        Where the conditions come from: the conditions file, or the lab's defaults.
    sources : dict of str to str
        Per setting: ``conditions.toml``, ``--seed``, ``lab default``.
    """

    lab: LabParams
    delay_samples: int
    disturbance: bool
    preset: str
    robot: RobotParams = field(repr=False)
    population: Any = field(repr=False)
    seed: int
    plan: Any
    rubric: dict[str, float]
    source: str
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def conditions(self) -> dict[str, float]:
        """Ts, ThDotRef, SqWaveFreq, Vm as :func:`~ev3drive.lab.resolve` takes them."""
        return {k: getattr(self.lab, k) for k in CONDITIONS}

    @property
    def specs(self) -> FeedbackSpecs:
        """The specs (and the sampled loop) of the box certificate under these conditions."""
        return FeedbackSpecs.from_lab(self.lab, delay_samples=self.delay_samples)

    def lines(self) -> list[str]:
        """The conditions in words, as ``grade`` prints them before its table."""
        lab = self.lab
        return [
            f"conditions ({self.source}): Ts = {1e3 * lab.ts_s:g} ms, ThDotRef = "
            f"{lab.thdot_ref_deg_s:g} deg/s, SqWaveFreq = {lab.sq_wave_freq_hz:.4g} Hz, "
            f"delay {self.delay_samples} sample(s), wheel pushes "
            f"{'on' if self.disturbance else 'off'}, nominal robot: the {self.preset} preset",
            f"population ({self.sources.get('population', 'lab default')}): "
            f"{self.population.describe()}",
            f"certificate: {self.plan.statement()} (seed from "
            f"{self.sources.get('seed', '?')})",
        ]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready conditions (the seed included: the instructor's files keep it)."""
        return {"source": self.source, "sources": dict(self.sources),
                "lab": dataclasses.asdict(self.lab), "delay_samples": self.delay_samples,
                "disturbance": self.disturbance, "preset": self.preset, "seed": self.seed,
                "population": self.population.to_dict(), "plan": self.plan.to_dict(),
                "rubric": dict(self.rubric)}


def _read_conditions_file(path: Path) -> dict[str, Any]:
    from ev3drive.io.files import read_user_text

    text = read_user_text(path, option="--conditions", kind="parameter file")
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ParameterError("--conditions", str(path), f"malformed: {exc}") from None
    if not isinstance(data, dict):
        raise ParameterError("--conditions", str(path), "must hold a table of settings")
    out: dict[str, Any] = {}
    for k, v in data.items():
        if k == "lab" and isinstance(v, dict):  # the lab's names in a [lab] table too
            for k2, v2 in v.items():
                if _KEYS.get(k2) not in CONDITIONS:
                    raise ParameterError(f"--conditions {path.name}: lab.{k2}", v2,
                                         "not a condition (Ts, ThDotRef, SqWaveFreq, Vm)")
                out[_KEYS[k2]] = (v2, f"lab.{k2}")
            continue
        if k not in _KEYS:
            raise ParameterError(f"--conditions {path.name}: {k}", v, "unknown setting "
                                 f"(known: {', '.join(sorted(set(_KEYS) - {'lab'}))})")
        if _KEYS[k] in out:
            raise ParameterError(f"--conditions {path.name}: {k}", v, "given twice")
        out[_KEYS[k]] = (v, k)
    return out


def _num(where: str, v: Any, *, positive: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
            positive and v <= 0):
        raise ParameterError(where, v, "must be a finite number" + (" > 0" if positive else ""))
    return float(v)


def load_conditions(path: str | Path | None = None, *, seed: int | None = None,
                    epsilon: float | None = None, delta: float | None = None,
                    bound: str | None = None, population: str | Path | None = None,
                    preset: str | None = None) -> GradeConditions:
    """The instructor's conditions: the file ``path`` (``--conditions``), the options, and the
    lab's defaults for whatever neither gives.

    An option and the file that both give a setting must agree (two answers are refused, not
    chosen between). The seed has no default.

    Raises
    ------
    ParameterError
        No seed, an unknown or bad setting (named as written in the file), an option that
        contradicts the file.
    """
    from ev3drive.validate.bounds import CertificatePlan
    from ev3drive.validate.population import RobotPopulation, load_population, preset_population

    p = Path(path) if path is not None else None
    given = _read_conditions_file(p) if p is not None else {}
    fname = p.name if p is not None else ""
    sources: dict[str, str] = {}

    def pick(key: str, opt_name: str, opt: Any, default: Any) -> Any:
        if key in given:
            v, spelled = given[key]
            if opt is not None and opt != v:
                raise ParameterError(opt_name, opt, f"conflicts with {spelled} = {v!r} in "
                                     f"--conditions {fname}: give it once")
            sources[key] = f"--conditions {fname}: {spelled}"
            return v
        if opt is not None:
            sources[key] = opt_name
            return opt
        sources[key] = "lab default"
        return default

    s = pick("seed", "--seed", seed, None)
    if s is None:
        raise ParameterError("--seed", "not given", "grading needs the instructor's seed: give "
                             "--seed N or `seed = N` in --conditions (there is no default, so "
                             "a student cannot reproduce the robots)")
    if isinstance(s, bool) or not isinstance(s, int) or s < 0:
        raise ParameterError(sources["seed"], s, "must be a whole number >= 0")
    base = LabParams()
    lab_kw: dict[str, float] = {}
    for k in CONDITIONS:
        v = pick(k, k, None, getattr(base, k))
        lab_kw[k] = _num(sources[k], v) if sources[k] != "lab default" else v
    try:
        lab = dataclasses.replace(base, **lab_kw)
        FeedbackSpecs.from_lab(lab)
    except ParameterError as exc:
        key = next((k for k in CONDITIONS if k == exc.name or exc.name in _SHORT.get(k, "")),
                   exc.name)
        raise ParameterError(sources.get(key, key), exc.value, exc.reason) from None
    delay = pick("delay_samples", "delay", None, 0)
    if isinstance(delay, bool) or delay not in (0, 1):
        raise ParameterError(sources["delay_samples"], delay, "must be 0 or 1")
    dist = pick("disturbance", "disturbance", None, False)
    if not isinstance(dist, bool):
        raise ParameterError(sources["disturbance"], dist, "must be true or false")
    pre = pick("preset", "--preset", preset, "lab")
    if not isinstance(pre, str):
        raise ParameterError(sources["preset"], pre, "must be a preset name")
    robot = build_config(None, preset=pre)[0].robot
    # the population: a table in the file, a file named there or by --population, or the
    # preset's
    if "population" in given and population is not None:
        raise ParameterError("--population", str(population), f"conflicts with population in "
                             f"--conditions {fname}: give it once")
    if "population" in given:
        v, _ = given["population"]
        sources["population"] = f"--conditions {fname}: population"
        if isinstance(v, str):
            pop = load_population((p.parent if p else Path()) / v)
        else:
            pop = RobotPopulation.from_dict(v, f"--conditions {fname}: population")
    elif population is not None:
        pop, sources["population"] = load_population(population), "--population"
    else:
        pop, sources["population"] = preset_population(pre), f"the {pre} preset's robots"
    eps = pick("epsilon", "--epsilon", epsilon, 0.05)
    dlt = pick("delta", "--delta", delta, 1e-3)
    bnd = pick("bound", "--bound", bound, "worst-case")
    plan = CertificatePlan.make(str(bnd), eps, dlt)
    rubric = dict(RUBRIC)
    if "rubric" in given:
        v, _ = given["rubric"]
        if not isinstance(v, dict):
            raise ParameterError(f"--conditions {fname}: rubric", v, "must be a table of points")
        for k, pts in v.items():
            if k not in RUBRIC:
                raise ParameterError(f"--conditions {fname}: rubric.{k}", pts,
                                     f"unknown item (known: {', '.join(RUBRIC)})")
            rubric[k] = _num(f"--conditions {fname}: rubric.{k}", pts, positive=False)
    source = (f"--conditions {fname}" if p is not None else
              "the lab's defaults (no --conditions given)")
    return GradeConditions(lab, int(delay), dist, pre, robot, pop, int(s), plan, rubric,
                           source, sources)


# --------------------------------------------------------------------------------------------
# Finding the submissions
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Submission:
    """One submission: a design file or a lab folder, and the group it belongs to.

    Attributes
    ----------
    group : str
    path : Path
    file : str
        The path relative to the class folder (what every row names).
    group_source : str
        ``folder``, ``roster``, ``[report] group`` or ``file name``.
    """

    group: str
    path: Path
    file: str
    group_source: str


def _read_roster(path: Path) -> dict[str, str]:
    """``{folder or file: group}`` from a CSV with a ``group`` column and a ``folder`` or
    ``file`` column (an LMS's group export)."""
    from ev3drive.io.files import read_user_text

    text = read_user_text(path, option="--roster", kind="parameter file")
    rows = list(csv.DictReader(text.splitlines()))
    cols = set(rows[0]) if rows else set()
    key = "folder" if "folder" in cols else "file" if "file" in cols else None
    if "group" not in cols or key is None:
        raise ParameterError("--roster", str(path), "needs a header with 'group' and "
                             "'folder' (or 'file') columns")
    out = {}
    for i, r in enumerate(rows, 2):
        name, group = (r.get(key) or "").strip(), (r.get("group") or "").strip()
        if not name or not group:
            raise ParameterError(f"--roster {path.name}:{i}", dict(r), f"needs a {key} and "
                                 "a group")
        out[name.strip("/")] = group
    return out


def _report_group(path: Path) -> str | None:
    """The ``[report] group`` of a TOML design (read as TOML only: nothing is rendered)."""
    from ev3drive.io.files import read_user_text

    if path.suffix.lower() != ".toml":
        return None
    try:
        doc = tomllib.loads(read_user_text(path, option="", kind="parameter file"))
    except (Ev3DriveError, tomllib.TOMLDecodeError, RecursionError):
        return None  # the file's own row says why it cannot be read
    g = (doc.get("report") or {}).get("group") if isinstance(doc.get("report"), dict) else None
    return g.strip() if isinstance(g, str) and g.strip() else None


def find_submissions(folder: str | Path, roster: str | Path | None = None
                     ) -> tuple[list[Submission], list[str]]:
    """Walk a class folder the way a learning-management system exports it.

    One folder per group (the group is the folder's name), design files anywhere inside it
    (nested folders included); a folder holding ``lab.toml`` is one submission (the lab). A
    design file at the top is its own group: its ``[report] group``, else its file name. A
    roster (``--roster``, CSV ``folder,group`` or ``file,group``) names the groups instead.
    Hidden files, symbolic links and files of other types are skipped, each with a note.

    Returns
    -------
    submissions : list of Submission
        In path order.
    skipped : list of str
        One note per file not read.
    """
    root = Path(folder)
    if not root.is_dir():
        raise ParameterError("DIR", str(root), "is not a folder")
    names = _read_roster(Path(roster)) if roster is not None else {}
    subs: list[Submission] = []
    skipped: list[str] = []

    def rel(p: Path) -> str:
        return p.relative_to(root).as_posix()

    def group_of(p: Path) -> tuple[str, str]:
        r = rel(p)
        top = r.split("/", 1)[0]
        for key in (r, top):
            if key in names:
                return names[key], "roster"
        if "/" in r:
            return top, "folder"
        g = _report_group(p) if p.is_file() else None
        if g:
            return g, "[report] group"
        return (p.stem if p.is_file() else p.name), "file name"

    def walk(d: Path) -> None:
        for p in sorted(d.iterdir()):
            if p.name.startswith(".") or p.name == "__MACOSX":
                skipped.append(f"skipped {rel(p)} (hidden)")
            elif p.is_symlink():
                skipped.append(f"skipped {rel(p)} (a symbolic link: not followed)")
            elif p.is_dir():
                if (p / LAB_FILE).is_file():
                    g, src = group_of(p)
                    subs.append(Submission(g, p, rel(p) + "/", src))
                else:
                    walk(p)
            elif p.suffix.lower() in SUFFIXES:
                g, src = group_of(p)
                subs.append(Submission(g, p, rel(p), src))
            else:
                skipped.append(f"skipped {rel(p)} (not {'/'.join(SUFFIXES)})")

    if (root / LAB_FILE).is_file():
        subs.append(Submission(root.name, root, "./", "folder"))
    else:
        walk(root)
    return subs, skipped


# --------------------------------------------------------------------------------------------
# Reading one submission: through the one resolution, never running it
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ReadDesign:
    """The controller a submission gives and what it tried to set.

    Attributes
    ----------
    controller : Controller
        As the student wrote it (a Kc, C_OL's parameters, coefficients, a family design).
    source : str
        Where in the submission it was found.
    deviations : tuple of str
        What the submission set that the instructor's conditions replace (not applied).
    notes : tuple of str
        Anything else worth knowing (a C_OL beside the graded Kc, a default input).
    """

    controller: Controller
    source: str
    deviations: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def kind(self) -> str:
        """``closed-loop`` or ``open-loop``."""
        return self.controller.kind


def _fmt(k: str, v: float) -> str:
    if k == "ts_s":
        return f"Ts {1e3 * v:g} ms"
    return f"{_SHORT[k]} {v:.4g} {_UNITS[k]}"


def _condition_deviations(values: Mapping[str, Any], cond: GradeConditions, where: str
                          ) -> list[str]:
    out = []
    for k in CONDITIONS:
        v = values.get(k)
        if isinstance(v, int | float) and not isinstance(v, bool) and not math.isclose(
                float(v), getattr(cond.lab, k), rel_tol=1e-9):
            out.append(f"{where}{_fmt(k, float(v))} (graded at "
                       f"{_fmt(k, getattr(cond.lab, k)).split(' ', 1)[1]})")
    return out


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            out += _flatten(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k} {v}")
    return out


def _run_deviations(sim: Mapping[str, Any], robot: Mapping[str, Any], cond: GradeConditions,
                    where: str) -> list[str]:
    out = []
    d = sim.get("delay_samples")
    if d is not None and d != cond.delay_samples:
        out.append(f"{where}delay {d} sample(s) (graded at {cond.delay_samples})")
    dist = sim.get("disturbance")
    if dist is not None and bool(dist) != cond.disturbance:
        out.append(f"{where}wheel pushes {'on' if dist else 'off'} (graded "
                   f"{'on' if cond.disturbance else 'off'})")
    if sim.get("timing") not in (None, "fixed"):
        out.append(f"{where}timing {sim['timing']} (graded at a fixed Ts)")
    if robot:
        shown = _flatten(robot)
        out.append(f"{where}robot {', '.join(shown[:4])}{', ...' if len(shown) > 4 else ''} "
                   f"(graded on the instructor's robots)")
    return out


def _designed_ts(c: Controller, ts: float | None, cond: GradeConditions, where: str, *,
                 any_form: bool = False) -> list[str]:
    """A discrete controller's own Ts differing from the instructor's (its coefficients are
    graded as submitted); ``any_form``: a gain's stated Ts too (a controller file's)."""
    if c.form == "family":
        v = (c.family or {}).get("ts_s")
        ts = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else ts
    if ts is None or math.isclose(ts, cond.lab.ts_s, rel_tol=1e-9):
        return []
    if c.form in ("tf", "family"):
        return [f"{where}controller designed at Ts {1e3 * ts:g} ms (its coefficients graded "
                f"as submitted at {1e3 * cond.lab.ts_s:g} ms)"]
    if any_form:
        return [f"{where}controller designed at Ts {1e3 * ts:g} ms (graded at "
                f"{1e3 * cond.lab.ts_s:g} ms)"]
    return []


def _controller_of(r: Resolution, what: str) -> Controller:
    c = r.controller.value
    if c is None:
        raise Ev3DriveError(f"{what} gives no controller: no Kc, no [controllers] section, no "
                            "design")
    return c


def read_submission(sub: Submission, cond: GradeConditions) -> ReadDesign:
    """The controller of one submission, read through :func:`ev3drive.lab.resolve`, with what
    the submission tried to set beside it.

    A parameter file's or a lab's feedback controller is graded (a studio save from any tab
    holds the lab's Kc); a file whose only controller is on the reference (C_OL
    coefficients) is graded as open loop.

    Raises
    ------
    Ev3DriveError
        The submission cannot be read or carries no controller (the message is the row's
        reason).
    """
    from ev3drive.io.paramfile import load_param_file

    p = sub.path
    name = p.name
    if p.is_dir():
        state = load_lab(p)
        r = resolve(lab=state, conditions=cond.conditions, default_feedback=False)
        c = _controller_of(r, f"the lab {sub.file}")
        robot_t = state.table("robot")
        robot = {k: v for k, v in robot_t.items() if k in ("preset", "params")}
        dev = (_condition_deviations(state.table("conditions"), cond, "lab.toml ")
               + _run_deviations({}, robot, cond, "lab.toml ")
               + _designed_ts(c, None, cond, ""))
        return ReadDesign(c, r.controller.source, tuple(dev))
    if p.suffix.lower() == ".json":
        try:
            cf = read_controller_file(p, "")
        except NotAControllerFile as not_ctrl:
            try:
                pf = load_param_file(p)
            except Ev3DriveError as exc:
                raise Ev3DriveError(f"neither a design ({not_ctrl.reason}) nor a parameter "
                                    f"file ({exc})") from None
        else:
            r = resolve(controller_file=p, conditions=cond.conditions)
            c = _controller_of(r, name)
            dev = _designed_ts(c, cf.ts_s, cond, "", any_form=True)
            if cf.delay_samples is not None and cf.delay_samples != cond.delay_samples:
                dev.append(f"delay {cf.delay_samples} sample(s) (graded at "
                           f"{cond.delay_samples})")
            return ReadDesign(c, r.controller.source, tuple(dev), cf.notes)
    else:
        pf = load_param_file(p)
    r = resolve(params=pf, conditions=cond.conditions, default_feedback=False)
    c = _controller_of(r, name)
    lab = pf.data.get("lab") or {}
    dev = (_condition_deviations(lab, cond, "")
           + _run_deviations(pf.data.get("sim") or {}, pf.data.get("robot") or {}, cond, "")
           + _designed_ts(c, lab.get("ts_s"), cond, ""))
    notes = list(pf.notes)  # what a .m script's reader skipped, line by line
    mode = (pf.data.get("sim") or {}).get("mode")
    if mode == "open-loop" and c.kind == "closed-loop":
        notes.append("saved from the open-loop tab: its feedback Kc is graded (C_OL is not)")
    return ReadDesign(c, r.controller.source, tuple(dev), tuple(notes))


# --------------------------------------------------------------------------------------------
# Grading one design
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GradeRow:
    """One submission's row: read or not, graded under the instructor's conditions.

    Attributes
    ----------
    submission : Submission
    status : {"pass", "fail", "unreadable"}
    reason : str
        Why it could not be read (unreadable) or which specs fail.
    design : ReadDesign or None
    nominal : dict
        Per spec on the nominal robot: ``verdict``, ``measured``, ``limit``, ``margin``.
    population : dict
        The population certificate (:meth:`Certificate.to_dict`) and per spec the worst robot.
    box : dict or None
        The box certificate's summary (feedback only).
    failing : tuple of str
        The specs that fail on some robot (or the nominal one).
    copies : tuple of str
        Other submissions with the same controller (after normalisation).
    copy_kind : str
        ``identical files`` or ``same controller`` (or "").
    """

    submission: Submission
    status: str
    reason: str = ""
    design: ReadDesign | None = None
    nominal: dict[str, Any] = field(default_factory=dict)
    population: dict[str, Any] = field(default_factory=dict)
    box: dict[str, Any] | None = None
    failing: tuple[str, ...] = ()
    copies: tuple[str, ...] = ()
    copy_kind: str = ""

    @property
    def passed(self) -> bool:
        """Every robot (nominal and the population) passes every spec."""
        return self.status == "pass"

    @property
    def failing_text(self) -> str:
        """The failing specs in words (``spec 3 (no saturation)``)."""
        return ", ".join(_SPEC_WORDS[s] for s in self.failing)

    def points(self, rubric: Mapping[str, float]) -> dict[str, float]:
        """The rubric's points this row earns."""
        if self.status == "unreadable":
            return {k: 0.0 for k in rubric}
        worst = self.population.get("worst", {})
        out = {s: rubric[s] if worst.get(s, {}).get("passed") and
               self.nominal.get(s, {}).get("verdict") == "pass" else 0.0 for s in _SPECS}
        out["nominal"] = rubric["nominal"] if all(
            self.nominal.get(s, {}).get("verdict") == "pass" for s in _SPECS) else 0.0
        out["box"] = rubric["box"] if self.box is not None and self.box.get("passed") else 0.0
        return out

    def feedback(self, cond: GradeConditions) -> str:
        """A short paragraph for the group: what was graded, how it did, what to look at."""
        if self.status == "unreadable":
            return (f"{self.submission.file} could not be graded: {self.reason}. Submit a file "
                    "ev3drive reads (a studio save, a parameter file with [lab] Kc, a "
                    "design.json or export.json).")
        d = self.design
        assert d is not None
        lab = cond.lab
        n = self.population.get("robots", 0)
        parts = [f"Graded: {d.controller.describe()}, at Ts {1e3 * lab.ts_s:g} ms, ThDotRef "
                 f"{lab.thdot_ref_deg_s:g} deg/s, delay {cond.delay_samples}, wheel pushes "
                 f"{'on' if cond.disturbance else 'off'}, on the nominal robot and {n} random "
                 "robots."]
        if self.passed:
            m = min(self.population["worst"].values(), key=lambda w: w["relative_margin"])
            spec = next(s for s, w in self.population["worst"].items() if w is m)
            parts.append(f"Every robot meets the three specifications; the smallest margin is "
                         f"{_SPEC_WORDS[spec]}, {_num_text(m['limit'] - m['measured'])} "
                         f"{_SPEC_UNITS[spec]} on robot #{m['robot']}.")
        else:
            for s in self.failing:
                w = self.population.get("worst", {}).get(s, {})
                nom = self.nominal.get(s, {})
                who = (f"robot #{w['robot']} ({_robot_text(w.get('values', {}))})"
                       if w and not w.get("passed") else "the nominal robot")
                meas = w.get("measured") if w and not w.get("passed") else nom.get("measured")
                parts.append(f"It fails {_SPEC_WORDS[s]}: {_num_text(meas)} "
                             f"{_SPEC_UNITS[s]} against the limit "
                             f"{_num_text(w.get('limit', nom.get('limit')))} {_SPEC_UNITS[s]} "
                             f"on {who}.")
        if self.box is not None:
            parts.append("The box certificate over the handout's (Km, Tm) box "
                         + ("holds" if self.box["passed"] else
                            f"fails (binding: {self.box['binding']}, at "
                            f"{self.box['worst_where']})") + ".")
        if d.deviations:
            parts.append("Not applied (every design is graded under the same conditions): "
                         + "; ".join(d.deviations) + ".")
        if self.copies:
            parts.append(f"Note: the same controller as {', '.join(self.copies)} "
                         f"({self.copy_kind}).")
        return " ".join(parts)


def _num_text(v: Any) -> str:
    if not isinstance(v, int | float) or not math.isfinite(v):
        return "unbounded (diverged)"
    return f"{v:.4g}"


def _robot_text(values: Mapping[str, float]) -> str:
    shown = []
    if "battery_v" in values:
        shown.append(f"battery {values['battery_v']:.3g} V")
    if "mass_kg" in values:
        shown.append(f"mass {values['mass_kg']:.3g} kg")
    others = len(values) - len(shown)
    return ", ".join(shown) + (f", {others} motor factors" if others > 0 else "")


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def design_key(c: Controller, ts_s: float) -> str:
    """The normalised controller (the discrete law at ``ts_s``, the denominator's leading
    coefficient 1, 9 significant digits): equal keys are the same design."""
    from ev3drive.model.controllers import DiscreteController

    d: DiscreteController = c.discrete(ts_s)
    a0 = d.den[0] if d.den and d.den[0] else 1.0

    def norm(v: Sequence[float]) -> list[str]:
        return [f"{x / a0:.9g}" for x in v]

    return json.dumps([c.kind, d.input, norm(d.num), norm(d.den), norm(d.ff_num),
                       f"{d.aw_beta:.9g}"])


def grade_submission(sub: Submission, cond: GradeConditions, *,
                     run: Callable[[Any], Any] | None = None,
                     cache: dict[str, Any] | None = None) -> GradeRow:
    """Read and grade one submission; any failure becomes its row.

    Parameters
    ----------
    sub : Submission
    cond : GradeConditions
    run : callable, optional
        ``run(design) -> Certificate``: how the population certificate runs (a cluster, a
        store); default :func:`~ev3drive.validate.certificate.certify_population` in this process.
    cache : dict, optional
        Results by normalised design, so copies are simulated once.
    """
    try:
        d = read_submission(sub, cond)
        return _grade(sub, d, cond, run, cache if cache is not None else {})
    except _RunError as exc:
        raise exc.error from None  # the grading run's own failure (a store, a cluster)
    except Ev3DriveError as exc:
        return GradeRow(sub, "unreadable", _reason(exc))
    except RecursionError:
        return GradeRow(sub, "unreadable", "is nested too deeply to be a design file")
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError,
            ArithmeticError, OSError) as exc:
        # a file the readers let through in a shape they did not expect: still its own row
        return GradeRow(sub, "unreadable", f"could not be read as a design ({type(exc).__name__}"
                        f": {' '.join(str(exc).split())[:200]})")


class _RunError(Exception):
    """An error of the grading run itself (its store, its cluster): never a submission's row."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


def _reason(exc: Ev3DriveError) -> str:
    """The message in the row (which names the file already)."""
    if isinstance(exc, ParameterError) and exc.name in ("", "--params", "--lab", "--design"):
        text = exc.reason
    else:
        text = str(exc)
    return " ".join(text.split())


def _grade(sub: Submission, d: ReadDesign, cond: GradeConditions,
           run: Callable[[Any], Any] | None, cache: dict[str, Any]) -> GradeRow:
    from ev3drive.validate.certificate import certify_population
    from ev3drive.validate.runner import Design
    from ev3drive.validate.verify import verify_controller

    lab = cond.lab
    c = d.controller
    if c.form == "col":
        lab = dataclasses.replace(lab, km0=c.km0, tm0_s=c.tm0_s, to_s=c.to_s)
    if c.form == "p":
        lab = dataclasses.replace(lab, kc=float(c.kc))  # type: ignore[arg-type]
    ctrl = c.discrete(lab.ts_s)
    key = design_key(c, lab.ts_s)
    if key not in cache:
        design = Design(c.kind, ctrl, lab, cond.robot, cond.delay_samples, cond.disturbance)
        nominal = verify_controller(c.kind, robot=cond.robot, lab=lab, controller=ctrl,
                                    delay_samples=cond.delay_samples, disturbance=cond.disturbance)
        try:
            cert = (run(design) if run is not None else certify_population(
                design, epsilon=cond.plan.epsilon, delta=cond.plan.delta,
                bound=cond.plan.bound, population=cond.population, seed=cond.seed))
        except Ev3DriveError as exc:
            raise _RunError(exc) from None
        box = None
        if c.kind == "closed-loop":
            from ev3drive.design.certify import certify_box

            try:
                box = certify_box(ctrl, LAB_MODEL_BOX, cond.specs, metrics=False,
                                  robot=cond.robot).summary()
            except Ev3DriveError as exc:
                box = {"passed": False, "binding": "not computed", "worst_where": _reason(exc)}
        cache[key] = (nominal, cert, box)
    nominal, cert, box = cache[key]
    nom: dict[str, Any] = {}
    from ev3drive.specs.judge import worst_by_spec

    for s, chk in worst_by_spec(nominal.checks).items():
        nom[s] = {"verdict": chk.status, "measured": _finite(chk.measured),
                  "limit": _finite(chk.limit), "margin": _finite(chk.margin),
                  "unit": chk.unit, "wheel": chk.wheel}
    pop = cert.to_dict()
    failing = tuple(s for s in _SPECS if not (cert.worst[s]["passed"]
                                              and nom.get(s, {}).get("verdict") == "pass"))
    status = "pass" if not failing else "fail"
    return GradeRow(sub, status, ", ".join(_SPEC_WORDS[s] for s in failing), d, nom, pop, box,
                    failing)


# --------------------------------------------------------------------------------------------
# The class
# --------------------------------------------------------------------------------------------

def _normalised_text(path: Path) -> str | None:
    """The file without comments and whitespace (None for a folder or an unreadable file)."""
    from ev3drive.io.files import read_user_text

    if not path.is_file():
        return None
    try:
        text = read_user_text(path, option="", kind="design file")
    except Ev3DriveError:
        return None
    text = re.sub(r"(?m)(#|%).*$", "", text)
    return re.sub(r"\s+", "", text)


def cluster_copies(rows: Sequence[GradeRow], cond: GradeConditions) -> list[GradeRow]:
    """Flag submissions whose controllers are the same after normalisation (:func:`design_key`),
    each with the other files of its cluster; a file identical to this one but for whitespace
    and comments is marked ``(identical file)``. ``copy_kind`` is ``identical files`` when
    every file of the cluster is the same, else ``same controller`` (a hint to look, not a
    verdict: two groups may choose the same gain)."""
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(rows):
        if r.design is not None:
            groups.setdefault(design_key(r.design.controller, cond.lab.ts_s), []).append(i)
    out = list(rows)
    for members in groups.values():
        if len(members) < 2:
            continue
        texts = {i: _normalised_text(rows[i].submission.path) for i in members}
        kind = ("identical files" if len(set(texts.values())) == 1 and None not in
                texts.values() else "same controller")
        for i in members:
            others = tuple(rows[j].submission.file + (
                " (identical file)" if texts[i] is not None and texts[j] == texts[i] else "")
                for j in members if j != i)
            out[i] = dataclasses.replace(rows[i], copies=others, copy_kind=kind)
    return out


@dataclass(frozen=True)
class ClassGrade:
    """The graded class: the conditions, one row per submission, the skipped files and the
    summary."""

    conditions: GradeConditions
    rows: tuple[GradeRow, ...]
    skipped: tuple[str, ...]
    summary: dict[str, Any]

    @property
    def exit_code(self) -> int:
        """2 when any submission could not be read (it takes precedence), else 1 when any
        design fails, else 0."""
        if any(r.status == "unreadable" for r in self.rows):
            return 2
        return 1 if any(r.status == "fail" for r in self.rows) else 0

    def counts_line(self) -> str:
        """``12 submissions: 8 pass, 3 fail, 1 unreadable; 2 clusters of copies``."""
        s = self.summary
        return (f"{s['submissions']} submissions: {s['passed']} pass, {s['failed']} fail, "
                f"{s['unreadable']} unreadable; {s['clusters']} cluster(s) of copies")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready grade (what grade.json holds, before its digest)."""
        return {"kind": "ev3drive.grade", "conditions": self.conditions.to_dict(),
                "summary": self.summary, "skipped": list(self.skipped),
                "rows": [row_dict(r, self.conditions) for r in self.rows]}


def row_dict(r: GradeRow, cond: GradeConditions) -> dict[str, Any]:
    """One row as JSON (every number finite or None)."""
    d = r.design
    return {"group": r.submission.group, "file": r.submission.file,
            "group_source": r.submission.group_source, "status": r.status, "reason": r.reason,
            "controller": None if d is None else d.controller.to_dict(),
            "controller_source": None if d is None else d.source,
            "deviations": [] if d is None else list(d.deviations),
            "notes": [] if d is None else list(d.notes),
            "nominal": r.nominal, "population": _finite_tree(r.population),
            "box": None if r.box is None else _finite_tree(r.box),
            "failing": list(r.failing), "failing_text": r.failing_text,
            "copies": list(r.copies), "copy_kind": r.copy_kind,
            "points": r.points(cond.rubric), "feedback": r.feedback(cond)}


def _finite_tree(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _finite_tree(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite_tree(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def class_summary(rows: Sequence[GradeRow], cond: GradeConditions) -> dict[str, Any]:
    """Counts, the Kc choices against the feasible interval (the handout's box under the
    instructor's conditions), the binding margins and the clusters of copies."""
    from ev3drive.design.proportional import feasible_kc_interval

    fi = feasible_kc_interval(LAB_MODEL_BOX, cond.specs)
    kcs = [{"file": r.submission.file, "kc": float(r.design.controller.kc),  # type: ignore
            "status": r.status} for r in rows
           if r.design is not None and r.design.controller.form == "p"]
    margins = []
    for r in rows:
        worst = r.population.get("worst") if r.status != "unreadable" else None
        if worst:
            rel = min(w["relative_margin"] for w in worst.values())
            margins.append({"file": r.submission.file,
                            "relative_margin": rel if math.isfinite(rel) else -1.0})
    clusters = {tuple(sorted((r.submission.file, *(c.removesuffix(" (identical file)")
                                                    for c in r.copies))))
                for r in rows if r.copies}
    return {"submissions": len(rows), "passed": sum(r.status == "pass" for r in rows),
            "failed": sum(r.status == "fail" for r in rows),
            "unreadable": sum(r.status == "unreadable" for r in rows),
            "groups": len({r.submission.group for r in rows}),
            "feasible_kc": {"kc_min": _finite(fi.kc_min) if fi.feasible else None,
                            "kc_max": _finite(fi.kc_max) if fi.feasible else None,
                            "recommended": _finite(fi.recommended_kc)
                            if fi.recommended_kc is not None else None,
                            "box": dataclasses.asdict(LAB_MODEL_BOX)},
            "kc_choices": kcs, "margins": margins, "clusters": len(clusters),
            "cluster_files": [list(c) for c in sorted(clusters)],
            "out_of": sum(cond.rubric.values())}


def grade_class(subs: Sequence[Submission], cond: GradeConditions, *,
                skipped: Sequence[str] = (), run: Callable[[Any], Any] | None = None,
                on_row: Callable[[int, int, Submission], None] | None = None) -> ClassGrade:
    """Grade every submission under ``cond`` (copies simulated once), cluster the copies and
    summarise the class."""
    cache: dict[str, Any] = {}
    rows = []
    for i, s in enumerate(subs, 1):
        if on_row is not None:
            on_row(i, len(subs), s)
        rows.append(grade_submission(s, cond, run=run, cache=cache))
    rows = cluster_copies(rows, cond)
    return ClassGrade(cond, tuple(rows), tuple(skipped), class_summary(rows, cond))


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------

#: Columns of grade.csv (every number finite; an empty cell where there is none).
CSV_COLUMNS = ("group", "file", "status", "controller", "conditions", "failing", "deviations",
               *(f"{s}_{c}" for s in _SPECS for c in ("verdict", "measured", "limit",
                                                      "margin")),
               "nominal", "robots", "robots_failed", "certificate", "worst_robot",
               "worst_battery_v", "worst_mass_kg", "box", "box_binding", "copies", "reason")
#: Columns of marks.csv (one row per submission, the rubric's points, for an LMS import).
MARKS_COLUMNS = ("group", "file", *(f"{k} ({_RUBRIC_TITLES[k]})" for k in RUBRIC), "total",
                 "out_of", "feedback")


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return round(v, 4) if math.isfinite(v) else ""
    return v


def csv_row(r: GradeRow, conditions_text: str = "") -> dict[str, Any]:
    """One row of grade.csv (``conditions_text``: the conditions it was graded under)."""
    out: dict[str, Any] = {"group": r.submission.group, "file": r.submission.file,
                           "status": r.status, "reason": r.reason if r.status == "unreadable"
                           else ""}
    if r.design is None:
        return out
    out["controller"] = r.design.controller.describe()
    out["conditions"] = conditions_text
    out["failing"] = "; ".join(_SPEC_WORDS[s] for s in r.failing)
    out["deviations"] = "; ".join(r.design.deviations)
    worst = r.population["worst"]
    for s in _SPECS:
        w = worst[s]
        meas = _finite(w["measured"])
        lim = _finite(w["limit"])
        out[f"{s}_verdict"] = ("pass" if w["passed"] and r.nominal[s]["verdict"] == "pass"
                               else "fail")
        out[f"{s}_measured"] = _cell(meas) if meas is not None else "diverged"
        out[f"{s}_limit"] = _cell(lim)
        out[f"{s}_margin"] = _cell(lim - meas) if meas is not None and lim is not None \
            else "diverged"
    out["nominal"] = "pass" if all(r.nominal[s]["verdict"] == "pass" for s in _SPECS) \
        else "fail"
    out["robots"] = r.population["robots"]
    out["robots_failed"] = r.population["failed"]
    out["certificate"] = "holds" if r.population["holds"] and r.population["passed"] \
        else "fails"
    binding = min(_SPECS, key=lambda s: (worst[s]["passed"], worst[s]["relative_margin"]))
    w = worst[binding]
    out["worst_robot"] = f"#{w['robot']} ({_SPEC_WORDS[binding]})"
    out["worst_battery_v"] = _cell(w["values"].get("battery_v"))
    out["worst_mass_kg"] = _cell(w["values"].get("mass_kg"))
    if r.box is None:
        out["box"] = "n/a (open loop)"
    else:
        out["box"] = "holds" if r.box["passed"] else "fails"
        out["box_binding"] = f"{r.box['binding']} at {r.box['worst_where']}"
    out["copies"] = (f"{r.copy_kind}: {', '.join(r.copies)}" if r.copies else "")
    return out


def marks_row(r: GradeRow, cond: GradeConditions) -> dict[str, Any]:
    """One row of marks.csv."""
    pts = r.points(cond.rubric)
    out: dict[str, Any] = {"group": r.submission.group, "file": r.submission.file}
    for k in RUBRIC:
        out[f"{k} ({_RUBRIC_TITLES[k]})"] = _cell(pts[k])
    out["total"] = _cell(sum(pts.values()))
    out["out_of"] = _cell(sum(cond.rubric.values()))
    out["feedback"] = r.feedback(cond)
    return out


def write_tables(grade: ClassGrade, folder: Path) -> list[str]:
    """Write grade.csv (the full table) and marks.csv (the rubric, for an LMS) into
    ``folder``; return their names."""
    with open(folder / "grade.csv", "w", newline="", encoding="utf-8") as f:
        wr = csv.DictWriter(f, fieldnames=list(CSV_COLUMNS), restval="")
        wr.writeheader()
        c = grade.conditions
        text = (f"Ts {1e3 * c.lab.ts_s:g} ms, ThDotRef {c.lab.thdot_ref_deg_s:g} deg/s, "
                f"SqWaveFreq {c.lab.sq_wave_freq_hz:.4g} Hz, delay {c.delay_samples}, pushes "
                f"{'on' if c.disturbance else 'off'}, {c.plan.n_robots} robots, seed "
                f"{c.seed}")
        wr.writerows(csv_row(r, text) for r in grade.rows)
    with open(folder / "marks.csv", "w", newline="", encoding="utf-8") as f:
        wr = csv.DictWriter(f, fieldnames=list(MARKS_COLUMNS), restval="")
        wr.writeheader()
        wr.writerows(marks_row(r, grade.conditions) for r in grade.rows)
    return ["grade.csv", "marks.csv"]


def store_key(design: Any) -> str:
    """A store sub-folder name for one design's chunks (copies share it)."""
    from ev3drive.encoding import dumps

    return hashlib.sha256(dumps(design.to_dict()).encode()).hexdigest()[:16]
