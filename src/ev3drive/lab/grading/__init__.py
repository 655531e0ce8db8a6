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

The package's modules: :mod:`~ev3drive.lab.grading.conditions` (the instructor's conditions),
:mod:`~ev3drive.lab.grading.submissions` (finding and reading them),
:mod:`~ev3drive.lab.grading.grade` (one submission's row), :mod:`~ev3drive.lab.grading.classgrade`
(the class, its copies and summary), :mod:`~ev3drive.lab.grading.tables` (the CSV tables).
"""

from ev3drive.lab.grading.classgrade import (
    ClassGrade,
    class_summary,
    cluster_copies,
    grade_class,
    row_dict,
)
from ev3drive.lab.grading.conditions import RUBRIC, GradeConditions, load_conditions
from ev3drive.lab.grading.grade import GradeRow, design_key, grade_submission
from ev3drive.lab.grading.submissions import (
    SUFFIXES,
    ReadDesign,
    Submission,
    find_submissions,
    read_submission,
)
from ev3drive.lab.grading.tables import (
    CSV_COLUMNS,
    MARKS_COLUMNS,
    csv_row,
    marks_row,
    store_key,
    write_tables,
)

__all__ = ["SUFFIXES", "RUBRIC", "GradeConditions", "Submission", "ReadDesign", "GradeRow",
           "ClassGrade", "load_conditions", "find_submissions", "read_submission",
           "grade_submission", "grade_class", "cluster_copies", "class_summary",
           "write_tables", "CSV_COLUMNS", "MARKS_COLUMNS", "design_key", "row_dict", "csv_row",
           "marks_row", "store_key"]
