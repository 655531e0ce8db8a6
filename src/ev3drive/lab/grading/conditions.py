"""The instructor's conditions of a grading run: Ts, ThDotRef, SqWaveFreq, Vm, the delay, the
wheel pushes, the nominal robot, the population, the certificate, the rubric and the seed."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.errors import ParameterError
from ev3drive.lab.files import finite_number
from ev3drive.lab.resolution import CONDITION_NAMES, CONDITIONS
from ev3drive.lab.runconfig import build_config
from ev3drive.model.params import FeedbackSpecs, LabParams, RobotParams

__all__ = ["RUBRIC", "RUBRIC_TITLES", "GradeConditions", "load_conditions"]


#: The rubric's items (from the handout's three specifications, section 3, and the two
#: certificates) and their default points (10 in all: the workshop's share of the mark).
RUBRIC: dict[str, float] = {"stable": 2.0, "ramp_error": 2.0, "no_saturation": 2.0,
                            "nominal": 2.0, "box": 2.0}
RUBRIC_TITLES = {"stable": "spec 1 stable (every robot)",
                  "ramp_error": "spec 2 ramp error (every robot)",
                  "no_saturation": "spec 3 no saturation (every robot)",
                  "nominal": "the nominal robot passes", "box": "the box certificate holds"}
#: The keys of a conditions file, with the lab's spellings.
_KEYS = {"seed": "seed", "ts_s": "ts_s", "Ts": "ts_s", "thdot_ref_deg_s": "thdot_ref_deg_s",
         "ThDotRef": "thdot_ref_deg_s", "sq_wave_freq_hz": "sq_wave_freq_hz",
         "SqWaveFreq": "sq_wave_freq_hz", "vm_pct": "vm_pct", "Vm": "vm_pct",
         "delay_samples": "delay_samples", "delay": "delay_samples",
         "disturbance": "disturbance", "preset": "preset", "population": "population",
         "epsilon": "epsilon", "delta": "delta", "bound": "bound", "rubric": "rubric",
         "description": "description"}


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
        lab_kw[k] = (finite_number(sources[k], v, positive=True)
                     if sources[k] != "lab default" else v)
    try:
        lab = dataclasses.replace(base, **lab_kw)
        FeedbackSpecs.from_lab(lab)
    except ParameterError as exc:
        key = next((k for k in CONDITIONS
                    if k == exc.name or exc.name in CONDITION_NAMES.get(k, "")), exc.name)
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
            rubric[k] = finite_number(f"--conditions {fname}: rubric.{k}", pts)
    source = (f"--conditions {fname}" if p is not None else
              "the lab's defaults (no --conditions given)")
    return GradeConditions(lab, int(delay), dist, pre, robot, pop, int(s), plan, rubric,
                           source, sources)
