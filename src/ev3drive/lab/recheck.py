"""``ev3drive check FILE``: rerun what a results file claims and name every number that does
not reproduce.

A workshop's ``results.json`` claims the nominal verdicts of its two controllers (the chosen Kc
and C_OL of the identified model) on its robot: they are rerun from the file's own robot, lab
parameters, model and gain. A ``grade.json`` claims, per submission, the nominal verdicts and
the population certificate under the instructor's conditions: each row is rerun from the
conditions and the controller it names. The digest (:mod:`ev3drive.io.digest`) is checked as
well; it detects editing, the rerun detects numbers that are not what the file's own inputs
give.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError
from ev3drive.io.digest import DIGEST_NOTE, verify_results_digest

__all__ = ["Mismatch", "ResultsCheck", "check_results", "load_results_file"]

#: Relative tolerance of a rerun number (the engine is deterministic; this absorbs only the
#: last digits of a JSON round trip).
REL_TOL = 1e-6


@dataclass(frozen=True)
class Mismatch:
    """One number the file states that the rerun does not give.

    Attributes
    ----------
    where : str
        The entry, as a path in the file (``validation.closed-loop.nominal.checks[3].measured``).
    stated, rerun : object
    """

    where: str
    stated: Any
    rerun: Any

    def text(self) -> str:
        """``where: the file says X, the rerun gives Y``."""

        def show(v: Any) -> str:
            return f"{v:.6g}" if isinstance(v, float) else repr(v)

        return (f"{self.where}: the file says {show(self.stated)}, the rerun gives "
                f"{show(self.rerun)}")


@dataclass(frozen=True)
class ResultsCheck:
    """What :func:`check_results` found.

    Attributes
    ----------
    kind : str
        The file's kind (``ev3drive.workshop``, ``ev3drive.grade``).
    digest : str
        ``matches``, or why it does not.
    compared : int
        How many numbers were rerun and compared.
    mismatches : tuple of Mismatch
    """

    kind: str
    digest: str
    compared: int
    mismatches: tuple[Mismatch, ...] = field(default_factory=tuple)

    @property
    def passed(self) -> bool:
        """The digest matches and every number reproduces."""
        return self.digest == "matches" and not self.mismatches

    def lines(self) -> list[str]:
        """The check in words, one line each."""
        out = [f"digest: {self.digest}"]
        out += [m.text() for m in self.mismatches]
        out.append(f"{self.compared} numbers rerun: {len(self.mismatches)} do not reproduce")
        out.append(f"note: {DIGEST_NOTE}")
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready check."""
        return {"kind": self.kind, "digest": self.digest, "compared": self.compared,
                "passed": self.passed,
                "mismatches": [dataclasses.asdict(m) for m in self.mismatches],
                "note": DIGEST_NOTE}


def load_results_file(path: str | Path) -> dict[str, Any]:
    """Read a results file (any kind) by its schema, naming it in every refusal."""
    from ev3drive.io.results import read_results

    return read_results(path, option="FILE")


class _Cmp:
    def __init__(self) -> None:
        self.n = 0
        self.bad: list[Mismatch] = []

    def same(self, where: str, stated: Any, rerun: Any) -> None:
        self.n += 1
        if isinstance(rerun, float) and not math.isfinite(rerun):
            rerun = None
        if isinstance(stated, int | float) and not isinstance(stated, bool) and isinstance(
                rerun, int | float) and not isinstance(rerun, bool):
            if math.isclose(float(stated), float(rerun), rel_tol=REL_TOL, abs_tol=1e-9):
                return
        elif stated == rerun:
            return
        self.bad.append(Mismatch(where, stated, rerun))


def _get(doc: Mapping[str, Any], path: str) -> Any:
    cur: Any = doc
    for k in path.split("."):
        if not isinstance(cur, Mapping) or k not in cur:
            raise Ev3DriveError(f"the file has no {path} (not a complete results file)")
        cur = cur[k]
    return cur


def _compare_verification(cmp: _Cmp, where: str, stated: Mapping[str, Any], rerun: Any) -> None:
    cmp.same(f"{where}.passed", stated.get("passed"), rerun.passed)
    checks = stated.get("checks") or []
    by = {(c.get("spec"), c.get("wheel")): (i, c) for i, c in enumerate(checks)
          if isinstance(c, Mapping)}
    for c in rerun.checks:
        i, s = by.get((c.spec, c.wheel), (None, None))
        if s is None:
            cmp.same(f"{where}.checks[{c.spec}, {c.wheel}]", None, "present")
            continue
        cmp.same(f"{where}.checks[{i}].measured", s.get("measured"), c.measured)
        cmp.same(f"{where}.checks[{i}].status", s.get("status"), c.status)


def _check_workshop(doc: Mapping[str, Any], cmp: _Cmp) -> None:
    from ev3drive.model.params import LabParams, RobotParams, from_dict
    from ev3drive.validate.verify import make_controller, verify_controller

    robot = from_dict(RobotParams, dict(_get(doc, "robot")))
    lab = from_dict(LabParams, dict(_get(doc, "lab")))
    box = _get(doc, "sweep.design.ranges")
    kc = _get(doc, "design.chosen.kc")
    lab_d = dataclasses.replace(lab, km0=float(box["km0"]), tm0_s=float(box["tm0_s"]),
                                kc=float(kc))
    for kind in ("open-loop", "closed-loop"):
        v = verify_controller(kind, robot=robot, lab=lab_d, controller=make_controller(kind, lab_d))
        _compare_verification(cmp, f"validation.{kind}.nominal", _get(
            doc, f"validation.{kind}.nominal"), v)
    v = doc.get("validation", {}).get("closed-loop", {})
    cmp.same("passed", doc.get("passed"), bool(
        _get(doc, "validation.closed-loop.nominal.passed") and v.get("disturbance", {}).get(
            "passed") and v.get("robustness", {}).get("passed")))


def _check_grade(doc: Mapping[str, Any], cmp: _Cmp) -> None:
    from ev3drive.lab.controller import Controller
    from ev3drive.lab.grading import RUBRIC, GradeConditions
    from ev3drive.lab.runconfig import build_config
    from ev3drive.model.params import LabParams, from_dict
    from ev3drive.validate.bounds import CertificatePlan
    from ev3drive.validate.certificate import certify_population
    from ev3drive.validate.population import RobotPopulation
    from ev3drive.validate.runner import Design
    from ev3drive.validate.verify import verify_controller

    c = _get(doc, "conditions")
    # the population as its file would hold it (to_dict writes "parameters" and a note)
    pop_d = {"description": c["population"].get("description", ""),
             "parameter": c["population"]["parameters"]}
    pop = RobotPopulation.from_dict(pop_d, "grade.json conditions.population")
    plan_d = c["plan"]
    plan = CertificatePlan.make(plan_d["bound"], plan_d["epsilon"], plan_d["delta"])
    lab = from_dict(LabParams, dict(c["lab"]))
    robot = build_config(None, preset=c["preset"])[0].robot
    cond = GradeConditions(lab, int(c["delay_samples"]), bool(c["disturbance"]), c["preset"],
                           robot, pop, int(c["seed"]), plan, dict(c.get("rubric") or RUBRIC),
                           str(c.get("source", "")))
    fields = {f.name for f in dataclasses.fields(Controller)}
    for i, row in enumerate(_get(doc, "rows")):
        if row.get("status") == "unreadable" or not row.get("controller"):
            continue
        cd = {k: v for k, v in row["controller"].items() if k in fields}
        for k in ("num", "den", "ff_num"):
            if k in cd:
                cd[k] = tuple(cd[k])
        ctrl = Controller(**cd)
        lab_r = lab
        if ctrl.form == "col":
            lab_r = dataclasses.replace(lab, km0=ctrl.km0, tm0_s=ctrl.tm0_s, to_s=ctrl.to_s)
        if ctrl.form == "p":
            lab_r = dataclasses.replace(lab, kc=float(ctrl.kc))  # type: ignore[arg-type]
        d = ctrl.discrete(lab_r.ts_s)
        where = f"rows[{i}] ({row.get('file')})"
        nominal = verify_controller(ctrl.kind, robot=cond.robot, lab=lab_r, controller=d,
                                    delay_samples=cond.delay_samples, disturbance=cond.disturbance)
        from ev3drive.specs.judge import worst_by_spec

        for s, chk in worst_by_spec(nominal.checks).items():
            stated = (row.get("nominal") or {}).get(s) or {}
            cmp.same(f"{where}.nominal.{s}.measured", stated.get("measured"), chk.measured)
            cmp.same(f"{where}.nominal.{s}.verdict", stated.get("verdict"), chk.status)
        cert = certify_population(Design(ctrl.kind, d, lab_r, cond.robot, cond.delay_samples,
                                         cond.disturbance), epsilon=plan.epsilon,
                                  delta=plan.delta, bound=plan.bound, population=pop,
                                  seed=cond.seed)
        p = row.get("population") or {}
        cmp.same(f"{where}.population.robots", p.get("robots"), cert.n_robots)
        cmp.same(f"{where}.population.failed", p.get("failed"), cert.n_failed)
        for s, w in cert.worst.items():
            cmp.same(f"{where}.population.worst.{s}.measured",
                     ((p.get("worst") or {}).get(s) or {}).get("measured"), w["measured"])
        status = "pass" if nominal.passed and cert.passed else "fail"
        cmp.same(f"{where}.status", row.get("status"), status)


def check_results(doc: Mapping[str, Any], where: str = "FILE") -> ResultsCheck:
    """Check the digest of a results document and rerun what it claims.

    Parameters
    ----------
    doc : mapping
        A workshop's results or a grade, as read from its file.
    where : str
        Its name, for the digest's message.

    Returns
    -------
    ResultsCheck
    """
    try:
        verify_results_digest(doc, where)
        digest = "matches"
    except Ev3DriveError as exc:
        digest = str(exc).split(": ", 1)[-1].split(". Note:", 1)[0]
    cmp = _Cmp()
    kind = str(doc.get("kind"))
    try:
        if kind == "ev3drive.workshop":
            _check_workshop(doc, cmp)
        else:
            _check_grade(doc, cmp)
    except (KeyError, TypeError, ValueError) as exc:
        raise Ev3DriveError(f"{where}: cannot rerun its claims: an entry is missing or "
                            f"malformed ({type(exc).__name__}: {exc})") from None
    return ResultsCheck(kind, digest, cmp.n, tuple(cmp.bad))
