"""The files a user gives on the command line for a model box, a design or a controller
(``--ranges``, ``--design``, ``--params``), read and checked into typed objects."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.controller import Controller
from ev3drive.model.params import ModelRanges

__all__ = ["ControllerFile", "NotAControllerFile", "finite_number", "read_controller_file",
           "read_design_file", "read_ranges_file"]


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


def finite_number(where: str, v: Any, *, positive: bool = False) -> float:
    """``v`` as a float, if it is a finite number (and > 0 with ``positive``): the one check of
    a number read from a user's file, its message naming ``where`` in the file."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
            positive and v <= 0):
        raise ParameterError(where, v, "must be a finite number" + (" > 0" if positive else ""))
    return float(v)


def _coeffs(where: str, v: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise ParameterError(where, v, "must be a non-empty list of numbers")
    return tuple(finite_number(f"{where}[{i}]", x) for i, x in enumerate(v))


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
    aw = finite_number(at("aw_beta"), entry["aw_beta"]) if entry.get("aw_beta") else 0.0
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
        return None if v is None else finite_number(f"{name}: {key}", v, positive=True)

    if isinstance(doc.get("design"), dict) and "family" in doc["design"]:
        c = read_design_file(p, option)
        fam = doc["design"]
        return ControllerFile(c, "family design.json", ts_of(fam),
                              fam.get("delay_samples") if isinstance(
                                  fam.get("delay_samples"), int) else None)
    if doc.get("command") == "design" and "kc" in doc:
        kc = finite_number(f"{name}: kc", doc["kc"], positive=True)
        return ControllerFile(Controller("closed-loop", "p", kc=kc), "Kc design.json")
    if doc.get("kind") == "ev3drive.workshop":
        from ev3drive.io.results import validate_results

        # the results file's one schema, as `report --from` and `check` read it: a malformed
        # file or one of a version this ev3drive does not read is refused naming the entry,
        # never read for its Kc alone
        validate_results(doc, name)
        kc = finite_number(f"{name}: design.chosen.kc", doc["design"]["chosen"]["kc"],
                           positive=True)
        return ControllerFile(Controller("closed-loop", "p", kc=kc), "workshop results.json",
                              ts_of(doc["lab"]))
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
