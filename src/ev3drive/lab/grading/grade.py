"""Grading one submission under the instructor's conditions: its row (each spec's verdict on
the nominal robot and over the population, the box certificate, feedback and points)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.controller import Controller
from ev3drive.lab.grading.conditions import GradeConditions
from ev3drive.lab.grading.submissions import ReadDesign, Submission, read_submission
from ev3drive.model.params import LAB_MODEL_BOX
from ev3drive.validate.runner import SPECS

__all__ = ["GradeRow", "design_key", "grade_submission"]


_SPEC_WORDS = {"stable": "spec 1 (stable)", "ramp_error": "spec 2 (ramp error)",
               "no_saturation": "spec 3 (no saturation)"}
_SPEC_UNITS = {"stable": "reversals", "ramp_error": "deg", "no_saturation": "%"}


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
               self.nominal.get(s, {}).get("verdict") == "pass" else 0.0 for s in SPECS}
        out["nominal"] = rubric["nominal"] if all(
            self.nominal.get(s, {}).get("verdict") == "pass" for s in SPECS) else 0.0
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
    failing = tuple(s for s in SPECS if not (cert.worst[s]["passed"]
                                              and nom.get(s, {}).get("verdict") == "pass"))
    status = "pass" if not failing else "fail"
    return GradeRow(sub, status, ", ".join(_SPEC_WORDS[s] for s in failing), d, nom, pop, box,
                    failing)
