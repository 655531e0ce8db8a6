"""A class's submissions: found in the class folder (a design file or a lab folder each, with
its group), and each read through the one resolution of "which controller", never run."""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.controller import Controller
from ev3drive.lab.files import NotAControllerFile, read_controller_file
from ev3drive.lab.grading.conditions import GradeConditions
from ev3drive.lab.resolution import CONDITION_NAMES, CONDITIONS, Resolution, resolve
from ev3drive.lab.state import LAB_FILE, load_lab

__all__ = ["SUFFIXES", "Submission", "ReadDesign", "find_submissions", "read_submission"]


_UNITS = {"ts_s": "s", "thdot_ref_deg_s": "deg/s", "sq_wave_freq_hz": "Hz", "vm_pct": "%"}

#: The file types read as designs; a folder holding ``lab.toml`` is one submission too.
SUFFIXES = (".toml", ".json", ".m")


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
    return f"{CONDITION_NAMES[k]} {v:.4g} {_UNITS[k]}"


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
