"""The grading run's tables: grade.csv (every row) and marks.csv (the rubric, for an LMS)."""

from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path
from typing import Any

from ev3drive.lab.grading.classgrade import ClassGrade
from ev3drive.lab.grading.conditions import RUBRIC, RUBRIC_TITLES, GradeConditions
from ev3drive.lab.grading.grade import _SPEC_WORDS, GradeRow, _finite
from ev3drive.validate.runner import SPECS

__all__ = ["CSV_COLUMNS", "MARKS_COLUMNS", "csv_row", "marks_row", "write_tables", "store_key"]


#: Columns of grade.csv (every number finite; an empty cell where there is none).
CSV_COLUMNS = ("group", "file", "status", "controller", "conditions", "failing", "deviations",
               *(f"{s}_{c}" for s in SPECS for c in ("verdict", "measured", "limit",
                                                      "margin")),
               "nominal", "robots", "robots_failed", "certificate", "worst_robot",
               "worst_battery_v", "worst_mass_kg", "box", "box_binding", "copies", "reason")
#: Columns of marks.csv (one row per submission, the rubric's points, for an LMS import).
MARKS_COLUMNS = ("group", "file", *(f"{k} ({RUBRIC_TITLES[k]})" for k in RUBRIC), "total",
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
    for s in SPECS:
        w = worst[s]
        meas = _finite(w["measured"])
        lim = _finite(w["limit"])
        out[f"{s}_verdict"] = ("pass" if w["passed"] and r.nominal[s]["verdict"] == "pass"
                               else "fail")
        out[f"{s}_measured"] = _cell(meas) if meas is not None else "diverged"
        out[f"{s}_limit"] = _cell(lim)
        out[f"{s}_margin"] = _cell(lim - meas) if meas is not None and lim is not None \
            else "diverged"
    out["nominal"] = "pass" if all(r.nominal[s]["verdict"] == "pass" for s in SPECS) \
        else "fail"
    out["robots"] = r.population["robots"]
    out["robots_failed"] = r.population["failed"]
    out["certificate"] = "holds" if r.population["holds"] and r.population["passed"] \
        else "fails"
    binding = min(SPECS, key=lambda s: (worst[s]["passed"], worst[s]["relative_margin"]))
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
        out[f"{k} ({RUBRIC_TITLES[k]})"] = _cell(pts[k])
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
