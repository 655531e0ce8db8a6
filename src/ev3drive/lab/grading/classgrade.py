"""A class graded: every submission's row, copies clustered, and the class summary."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError
from ev3drive.lab.grading.conditions import GradeConditions
from ev3drive.lab.grading.grade import GradeRow, _finite, design_key, grade_submission
from ev3drive.lab.grading.submissions import Submission
from ev3drive.model.params import LAB_MODEL_BOX

__all__ = ["ClassGrade", "cluster_copies", "class_summary", "grade_class", "row_dict"]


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
