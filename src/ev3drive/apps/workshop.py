"""The whole lab in one call: identification -> design -> analysis -> validation -> report.

Orchestration only: every number comes from the public API of the other modules. The results
and figures go under one output folder (see :func:`run_workshop`); ``results.json`` holds every
number the report quotes, so a test (or a grader) can read the verdicts without the prose.

Why the design ranges use a narrower sweep than the overview: the wheel controller works with
commands of about 20-60 % (the 210 deg/s triangle needs about 30 %, its reversals briefly more)
and on motions of seconds, like the 6 s reference. At 10 % friction dominates (the fitted Tm
collapses to 0.02 s) and at 1-2 Hz the motor never reaches speed; those conditions are shown in
the overview sweep but would make the box so wide that no gain could be certified.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ev3drive.analysis.derivations import (
    closed_loop_derivation,
    design_bundle,
    open_loop_derivation,
)
from ev3drive.encoding import jsonable
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import IdentData
from ev3drive.ident.mismatch import explain_mismatch
from ev3drive.ident.sweep import run_sweep
from ev3drive.io.digest import stamp_digest
from ev3drive.io.output import versions, write_json
from ev3drive.model.params import FeedbackSpecs, LabParams, RobotParams
from ev3drive.model.signals import triangle_wave
from ev3drive.report.build import check_report_meta, write_report
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate
from ev3drive.sim.timing import ON_BRICK_TIMING  # the on-brick check's timing, one home
from ev3drive.validate.detailed_vs_linear import compare_with_model, path_study
from ev3drive.validate.population import RobotPopulation
from ev3drive.validate.verify import make_controller, verify_controller, verify_robustness

__all__ = ["DESIGN_VM_PCT", "DESIGN_FREQ_HZ", "ON_BRICK_TIMING", "STAGES", "WorkshopOutcome",
           "record_workshop_lab", "run_lab_workshop", "run_workshop"]

DESIGN_VM_PCT: tuple[float, ...] = (20.0, 30.0, 40.0, 50.0, 60.0)
DESIGN_FREQ_HZ: tuple[float, ...] = (1 / 12, 1 / 6, 1 / 3)
STAGES = ("scenarios", "identification", "sweep", "design", "analysis", "validation",
          "robustness", "figures", "report")

Progress = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class WorkshopOutcome:
    """What :func:`run_workshop` computed: the results document and the objects behind it."""

    results: dict[str, Any]
    objects: dict[str, Any]

    @property
    def passed(self) -> bool:
        """True when the validated feedback gain (the lab's or the given Kc, else the
        recommended one) passes every spec on the detailed robot, nominal, pushed and across
        the robustness sample."""
        v = self.results["validation"]["closed-loop"]
        return bool(v["nominal"]["passed"] and v["disturbance"]["passed"]
                    and v["robustness"]["passed"])


def _scenarios(base: SimConfig, out: Path) -> tuple[dict[str, Any], list[Any]]:
    from ev3drive.plots.sim import write_run  # the same files as `ev3drive simulate`

    summary, runs = {}, []
    for mode in ("identify", "open-loop", "closed-loop"):
        for dist in (False, True):
            r = simulate(base.replace(mode=mode, disturbance=dist))
            write_run(r, out / "simulate", figures=False)  # figures with the others, later
            summary[r.stem] = r.summary_json()
            runs.append(r)
    return summary, runs


def run_workshop(out: Path, *, robot: RobotParams | None = None, lab: LabParams | None = None,
                 seed: int = 0, n_robots: int = 200, formats: tuple[str, ...] = ("png",),
                 meta: dict[str, str] | None = None,
                 progress: Progress | None = None,
                 population: RobotPopulation | None = None,
                 kc: float | None = None, kc_source: str = "",
                 templates: Path | None = None, lab_figures: bool = True) -> WorkshopOutcome:
    """Run the lab on ``robot`` and write every result under ``out``.

    Parameters
    ----------
    out : Path
        Output folder (the caller stages it, so a failure leaves nothing half-written).
    robot, lab : optional
        The detailed robot and the lab's parameters (defaults: the built-in robot and the lab
        script's values; Km0, Tm0 and Kc are then replaced by the identified and designed ones).
    seed, n_robots : int
        The random robots of the robustness study.
    formats : tuple of str
        Formats of the lab's figures (PNG by default; add ``"svg"`` for vector copies). The
        report's own figures are PNG drawn at their printed size.
    meta : dict, optional
        The report's title block: ``author`` (several separated by ``;``), ``group``,
        ``date``; without them the report is titled "ev3drive reference solution".
    progress : callable, optional
        Called with the name of each stage as it starts.
    population : RobotPopulation, optional
        Where the robustness study's random robots come from (default: ``sample_robots``' own;
        ``--preset bench`` passes its population, with the motor speed spread).
    kc : float, optional
        The user's chosen gain: validated, analysed and reported as given (the recommended
        one beside it as the tool's suggestion); a failing choice fails the workshop. Without
        it, the recommended gain.
    kc_source : str
        Where ``kc`` came from (``--params mine.toml: lab.Kc``, ``lab.toml``), for the record.
    templates : Path, optional
        The lab's report templates (``LAB/report/templates``): the report is written from the
        student's text where it exists (:func:`ev3drive.report.build.write_report`).
    lab_figures : bool
        Draw each stage's figures (``simulate/``, ``identify/``, ``design/``, ``analysis/``,
        ``validation/``; ``results["figures"]`` lists them). False draws only the report's
        figures (``report/figures/``), which is most of the run's saving when the figures
        are seen elsewhere (a notebook draws its own).

    Returns
    -------
    WorkshopOutcome
    """
    robot = robot or RobotParams()
    lab = lab or LabParams()
    say = progress or (lambda _stage: None)
    out = Path(out)
    objs: dict[str, Any] = {}
    meta = check_report_meta(meta or {})
    res: dict[str, Any] = {"kind": "ev3drive.workshop", "schema_version": 2,
                           "report_meta": meta,
                           "seed": seed, "n_robots": n_robots, "versions": versions(),
                           "robot": dataclasses.asdict(robot), "lab": dataclasses.asdict(lab)}

    with _Figures(out, objs, formats, lab_figures) as figures:
        return _run(out, robot, lab, seed, n_robots, objs, res, say, figures, population,
                    kc, kc_source, templates)


def run_lab_workshop(lab: Any, *, n_robots: int = 200, seed: int = 0,
                     formats: tuple[str, ...] = ("png",), lab_figures: bool = True,
                     author: str | None = None, group: str | None = None,
                     date: str | None = None, progress: Progress | None = None,
                     notes: Callable[[str], None] | None = None) -> WorkshopOutcome:
    """Run the whole lab on a lab folder and write its report there, as
    ``ev3drive workshop --out LAB --robots N``: from a script or a notebook.

    What the lab holds is what is validated and reported: its robot, its chosen gain
    (``[controller]``, e.g. :func:`ev3drive.record_design`) and its title block
    (``[report]``). Every result goes into the lab as the command writes it (``results.json``,
    the figures, ``report/report.pdf`` and ``.html``), the identified box is recorded as the
    lab's model and the section templates (``report/templates/``, the student's text) are
    written where missing and never replaced; after editing them, :func:`ev3drive.build_lab_report`
    rebuilds the report in seconds.

    Parameters
    ----------
    lab : LabState or path
        The lab (:func:`ev3drive.open_lab`).
    n_robots : int
        Random robots of the robustness study, besides its 7 structured variations (>= 0):
        its cost grows with them, and the report states how many were run.
    seed : int
        Their seed.
    formats : tuple of str
        Formats of the lab's figures (``("png", "svg")`` for vector copies too).
    lab_figures : bool
        Draw each stage's figures into the lab too (True, as the command does); False draws
        only the report's (``report/figures/``), at a fifth of the cost, for a notebook that
        shows its own (the lab holds one run's files: those of an earlier run with them go).
    author, group, date : str, optional
        The report's title block (default: the lab's ``[report]`` table), as
        :func:`ev3drive.build_lab_report` takes it; ``date`` as YYYY-MM-DD. Without an author
        or a group, and with the reference templates, the report is the reference solution.
    progress : callable, optional
        Called with the name of each stage (:data:`STAGES`) as it starts.
    notes : callable, optional
        Called with each note (which sources were used, a model the run replaced, a report
        over the page limit).

    Returns
    -------
    WorkshopOutcome
        ``results["report"]`` names the report's files (relative to the lab).

    Raises
    ------
    ParameterError
        No lab there, a lab whose chosen controller is not a proportional gain, or a bad
        ``n_robots`` or ``seed``.
    """
    from ev3drive.errors import ParameterError
    from ev3drive.io.output import staged_output
    from ev3drive.lab import load_lab, resolve
    from ev3drive.lab.state import LabState
    from ev3drive.report.templates import TEMPLATE_DIR, ensure_templates

    state = lab if isinstance(lab, LabState) else load_lab(lab)
    for name, v in (("n_robots", n_robots), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ParameterError(name, repr(v), "must be a whole number >= 0")
    say = notes or (lambda _text: None)
    r = resolve(lab=state, config={})
    for n in r.notes:
        say(n)
    fb = r.feedback
    if fb.value is not None and fb.value.form != "p":
        raise ParameterError("lab", fb.source, f"the workshop designs and validates a "
                             f"proportional gain; {fb.value.describe()} is checked with "
                             "`ev3drive verify`")
    chosen = fb.value.kc if fb.level != "default" and fb.value is not None else None
    meta = check_report_meta(dict(state.table("report")), f"{state.file} [report]")
    meta.update(check_report_meta({"author": author, "group": group, "date": date},
                                  "author/group/date"))
    with staged_output(state.root, owner="workshop", name="lab") as stage:
        outcome = run_workshop(stage, robot=r.config.robot, lab=r.config.lab, seed=seed,
                               n_robots=n_robots, formats=formats, meta=meta, kc=chosen,
                               kc_source=fb.source, templates=state.root / TEMPLATE_DIR,
                               lab_figures=lab_figures, progress=progress)
    said = record_workshop_lab(state.root, state, outcome.results)
    if said:
        say(said)
    ensure_templates(state.root)
    for w in outcome.results["report"].get("warnings", ()):
        say(f"warning: {w}")
    return outcome


def record_workshop_lab(out: Path, state: Any, res: dict[str, Any], params: Path | None = None,
                        preset: str | None = None, meta: dict[str, str] | None = None
                        ) -> str | None:
    """After a workshop run into ``out``: start the lab there if ``state`` is None (its robot
    and title block), then record the run's identified box as the lab's model, unless the lab
    already holds that very box, identified on this robot (its record, who identified it and
    how, is kept).

    Returns
    -------
    str or None
        A note when the run's box replaced a different model the lab held (a design chosen
        on it is then stale), else None.
    """
    from ev3drive.lab import init_lab, load_lab
    from ev3drive.lab.files import read_ranges_file
    from ev3drive.lab.recording import record_model
    from ev3drive.lab.state import model_digest

    if state is None:
        init_lab(out, robot_params=params, preset=preset, report=meta or {}, exist_ok=True)
    before = state.model if state is not None else None
    box, _ = read_ranges_file(out / "identify" / "ranges.json")
    if (before is not None and model_digest(before) == model_digest(box)
            and not state.model_on_other_robot()):
        return None
    said = record_model(load_lab(out), out / "identify" / "ranges.json", "workshop",
                        "the workshop's design sweep")
    if before is not None:
        return (f"the workshop identified its own box on the lab's robot, which replaces "
                f"the model the lab held (Km0 = {before.km0:.4g}): {said}")
    return None


def _run(out: Path, robot: RobotParams, lab: LabParams, seed: int, n_robots: int,
         objs: dict[str, Any], res: dict[str, Any], say: Progress,
         figures: _Figures, population: RobotPopulation | None,
         chosen_kc: float | None = None, kc_source: str = "",
         templates: Path | None = None) -> WorkshopOutcome:
    say("scenarios")
    base = SimConfig(robot=robot, lab=lab)
    res["scenarios"], objs["scenarios"] = _scenarios(base, out)

    say("identification")
    test = simulate(SimConfig(mode="identify", robot=robot, lab=lab))
    data = IdentData.from_sim(test, source=f"simulator: Vm={lab.vm_pct:g} %, "
                                           f"SqWaveFreq={lab.sq_wave_freq_hz:.4g} Hz")
    test.write_csv(out / "identify" / "test.csv")
    ident = identify(data, fit_delay=False)
    mis = explain_mismatch(ident, config=test.config)
    objs.update(ident=ident, mismatch=mis)
    res["identification"] = {**ident.to_dict(), "mismatch": mis.to_dict(), "text": mis.text()}

    say("sweep")
    overview = run_sweep(robot=robot, lab=lab)
    chosen = run_sweep(vm_pct=DESIGN_VM_PCT, freq_hz=DESIGN_FREQ_HZ, robot=robot, lab=lab)
    ranges = chosen.ranges
    objs.update(overview=overview, sweep=chosen, ranges=ranges)
    res["sweep"] = {"overview": overview.ranges_document()["ranges"],
                    "overview_table": overview.table(), "design": chosen.ranges_document(),
                    "design_vm_pct": list(DESIGN_VM_PCT), "design_freq_hz": list(DESIGN_FREQ_HZ)}
    figures.submit("identification")  # drawn on the other core while the design computes

    say("design")
    specs = FeedbackSpecs.from_lab(lab)
    from ev3drive.design.proportional import feasible_kc_interval

    interval = feasible_kc_interval(ranges, specs)
    kc = interval.recommended_kc
    # the user's gain wins: it is what is validated, analysed and reported; the recommendation
    # stays beside it as the tool's suggestion
    kc_used = chosen_kc if chosen_kc is not None else (kc if kc is not None else lab.kc)
    bundle = design_bundle(ranges, specs, kc=kc_used, to_s=lab.to_s, interval=interval)
    objs.update(design=bundle)
    res["design"] = {**bundle.result.to_dict(), "specs": specs.to_dict(),
                     "chosen": {"kc": kc_used, "recommended_kc": kc,
                                "source": kc_source if chosen_kc is not None else (
                                    "the recommended gain (no Kc chosen)" if kc is not None
                                    else "the lab script's Kc (none is feasible)"),
                                "users_choice": chosen_kc is not None}}

    say("analysis")
    ol_der = open_loop_derivation(ranges, lab.to_s, lab.ts_s, kc_used)
    cl_der = closed_loop_derivation(ranges, lab.to_s, lab.ts_s, kc_used, interval=interval)
    objs.update(ol_derivation=ol_der, cl_derivation=cl_der)
    res["analysis"] = {"open-loop": ol_der.data, "closed-loop": cl_der.data}
    figures.submit("design")

    say("validation")
    lab_d = dataclasses.replace(lab, km0=ranges.km0, tm0_s=ranges.tm0_s, kc=kc_used)
    ref = triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz)
    n = round(2 / lab.sq_wave_freq_hz / lab.ts_s)
    val: dict[str, Any] = {}
    for kind in ("open-loop", "closed-loop"):
        ctrl = make_controller(kind, lab_d)
        nominal = verify_controller(kind, robot=robot, lab=lab_d, controller=ctrl)
        pushed = verify_controller(kind, robot=robot, lab=lab_d, controller=ctrl, disturbance=True)
        cfg = SimConfig(mode=kind, robot=robot, lab=lab_d, duration_s=n * lab.ts_s,
                        reference=ref, controller_left=ctrl, controller_right=ctrl)
        cmp = compare_with_model(cfg, ranges.km0, ranges.tm0_s)
        for tag, v in (("", nominal), ("-disturbance", pushed)):
            v.triangle.write_csv(out / "validation" / f"{kind}{tag}_triangle.csv")
            v.ramp.write_csv(out / "validation" / f"{kind}{tag}_ramp.csv")
        objs[f"verify_{kind}"] = nominal
        objs[f"verify_{kind}_disturbance"] = pushed
        objs[f"compare_{kind}"] = cmp
        val[kind] = {"nominal": nominal.to_dict(), "disturbance": pushed.to_dict(),
                     "model_comparison": {**cmp.to_dict(), "text": cmp.text()}}
    # the feedback design on the detailed robot under on-brick loop timing (the Ts study's
    # companion: jitter and gaps instead of a slower fixed period)
    from ev3drive.sim.timing import Timing

    timing = Timing("jitter", seed=seed, **ON_BRICK_TIMING)
    on_brick = verify_controller("closed-loop", robot=robot, lab=lab_d,
                                 controller=make_controller("closed-loop", lab_d), timing=timing)
    val["closed-loop"]["on_brick_timing"] = {"timing": timing.to_dict(),
                                             **on_brick.to_dict()}
    paths = path_study(make_controller("open-loop", lab_d), make_controller("closed-loop", lab_d),
                       robot=robot, lab=lab_d)
    objs["paths"] = paths
    val["paths"] = {"metrics": paths.metrics(), "text": paths.text()}

    say("robustness")
    for kind in ("open-loop", "closed-loop"):
        rob = verify_robustness(kind, n_robots=n_robots, seed=seed, robot=robot, lab=lab_d,
                                controller=make_controller(kind, lab_d), population=population)
        objs[f"robustness_{kind}"] = rob
        val[kind]["robustness"] = rob.to_dict()
    res["validation"] = val

    from ev3drive.ident.sweep import DEFAULT_FREQ_HZ, DEFAULT_VM_PCT
    from ev3drive.specs import judge
    from ev3drive.validate.verify import ROBOT_BATTERY_V, ROBOT_MASS_KG

    # the test protocols the report describes, so every number it prints has a source
    res["protocol"] = {
        "ident_test_duration_s": test.config.duration_s,
        "overview_vm_pct": list(DEFAULT_VM_PCT), "overview_freq_hz": list(DEFAULT_FREQ_HZ),
        "ramp_duration_s": judge.RAMP_DURATION_S, "ramp_window_s": judge.RAMP_WINDOW_S,
        "hold_s": judge.HOLD_S, "settle_s": judge.SETTLE_S,
        "settle_band_deg": judge.SETTLE_BAND_DEG, "settle_reversals": judge.SETTLE_REVERSALS,
        "robot_battery_v": list(ROBOT_BATTERY_V), "robot_mass_kg": list(ROBOT_MASS_KG),
    }

    say("figures")
    res["figures"], res["report_figures"] = figures.finish()
    res["data"] = sorted(str(p.relative_to(out)) for p in out.rglob("*.csv"))
    res["passed"] = WorkshopOutcome(res, objs).passed
    res = jsonable(res)  # plain JSON data: what results.json holds and the report reads

    say("report")
    res["report"] = write_report(res, out, templates=templates)
    # the digest of every number, so an edited results file is refused by `report --from`
    res = stamp_digest(res)
    write_json(out / "results.json", res)
    write_json(out / "identify" / "ranges.json", res["sweep"]["design"])
    return WorkshopOutcome(res, objs)


class _Figures:
    """The lab's and the report's figures, started stage by stage in parallel processes.

    Each stage's figures are submitted as soon as the objects they draw exist (they draw on
    the second core while the next stage computes; see
    :class:`ev3drive.plots.parallel.FigurePipeline`), the validation figures at the end.
    """

    def __init__(self, out: Path, objs: dict[str, Any], formats: tuple[str, ...],
                 lab_figures: bool = True) -> None:
        from ev3drive.plots.parallel import FigurePipeline

        self.out, self.objs, self.formats = out, objs, formats
        self.lab_figures = lab_figures
        self.pipe = FigurePipeline()
        self.groups: list[str] = []

    def __enter__(self) -> _Figures:
        return self

    def __exit__(self, *exc: object) -> None:
        # a failed or interrupted stage: cancel the drawing (not wait for it) before the folder
        # is removed
        self.pipe.close(abort=exc[0] is not None)

    def _jobs(self, stage: str) -> list[tuple[str, Callable[[], list[Path]]]]:
        from ev3drive.plots.common import save_figure
        from ev3drive.plots.design import design_figure_jobs, write_analysis_figures
        from ev3drive.plots.ident import plot_fit, plot_mismatch, plot_sweep
        from ev3drive.plots.paper import PAPER_FIGURE_NEEDS, paper_figure_jobs
        from ev3drive.plots.sim import plot_angles, plot_commands, plot_xy
        from ev3drive.plots.validation import (
            plot_model_comparison,
            plot_paths,
            plot_robustness,
            plot_verification,
        )

        out, objs, formats = self.out, self.objs, self.formats
        jobs: list[tuple[str, Callable[[], list[Path]]]] = []

        def add(group: str, make: Callable[[], Any], path: Path) -> None:
            jobs.append((group, lambda: save_figure(make(), path, formats)))

        if not self.lab_figures:
            pass  # the report's figures only (below)
        elif stage == "identification":
            for r in objs["scenarios"]:
                for suffix, plot in (("angles", plot_angles), ("voltages", plot_commands),
                                     ("xy", plot_xy)):
                    add("simulate", lambda r=r, plot=plot: plot(r),
                        out / "simulate" / f"{r.stem}_{suffix}")
            ident_dir = out / "identify"
            add("fit", lambda: plot_fit(objs["ident"]), ident_dir / "fit")
            add("mismatch", lambda: plot_mismatch(objs["mismatch"]), ident_dir / "mismatch")
            add("sweep", lambda: plot_sweep(objs["overview"]), ident_dir / "sweep")
            add("sweep_design", lambda: plot_sweep(objs["sweep"]), ident_dir / "sweep_design")
        elif stage == "design":
            b = objs["design"]
            jobs += [("design", j) for j in design_figure_jobs(b.result, b.root, b.family,
                                                               out / "design", formats)]
            for key in ("open-loop", "closed-loop"):
                der = objs["ol_derivation" if key == "open-loop" else "cl_derivation"]
                # the closed loop's Bode family and root locus are the design's: drawn once
                kw = {k: v for k, v in der.figures.items() if k not in ("bode", "root")}
                jobs.append((f"analysis_{key}", lambda key=key, kw=kw: write_analysis_figures(
                    key, out / "analysis" / key, formats=formats, **kw)))
        else:
            val = out / "validation"
            for kind in ("open-loop", "closed-loop"):
                add(f"verify_{kind}", lambda kind=kind: plot_verification(
                    objs[f"verify_{kind}"]), val / f"verify_{kind}")
                add(f"compare_{kind}", lambda kind=kind: plot_model_comparison(
                    objs[f"compare_{kind}"]), val / f"compare_{kind}")
                add(f"robustness_{kind}", lambda kind=kind: plot_robustness(
                    objs[f"robustness_{kind}"], kind), val / f"robustness_{kind}")
            add("paths", lambda: plot_paths(objs["paths"]), val / "paths")
        # the report's figures whose objects all exist now and were not started before
        started = {g.removeprefix("report:") for g in self.groups if g.startswith("report:")}
        ready = [k for k, needs in PAPER_FIGURE_NEEDS.items()
                 if k not in started and all(n in objs for n in needs)]
        paper = paper_figure_jobs(out / "report" / "figures", objs, ready)
        jobs += [(f"report:{key}", run) for key, run in paper.items()]
        return jobs

    def submit(self, stage: str) -> None:
        """Start the figures of ``stage`` ("identification" or "design") now."""
        jobs = self._jobs(stage)
        self.groups += [g for g, _ in jobs]
        self.pipe.submit([j for _, j in jobs])

    def finish(self) -> tuple[dict[str, list[str]], dict[str, str]]:
        """Draw the remaining figures, wait for all of them and return them.

        Returns the lab's figures by group and the report's by key, as paths relative to
        ``out``.
        """
        jobs = self._jobs("validation")
        self.groups += [g for g, _ in jobs]
        written = self.pipe.finish([j for _, j in jobs])
        figs: dict[str, list[str]] = {}
        report: dict[str, str] = {}
        for group, paths in zip(self.groups, written, strict=True):
            rel = [str(p.relative_to(self.out)) for p in paths]
            if group.startswith("report:"):
                report[group.removeprefix("report:")] = rel[0]
            else:
                figs.setdefault(group, []).extend(rel)
        order = _paper_order()
        return figs, dict(sorted(report.items(), key=lambda kv: order[kv[0]]))


def _paper_order() -> dict[str, int]:
    from ev3drive.plots.paper import PAPER_FIGURE_NEEDS

    return {k: i for i, k in enumerate(PAPER_FIGURE_NEEDS)}
