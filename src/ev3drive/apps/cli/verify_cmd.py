"""``ev3drive verify``: a controller on the detailed robot against the three specs."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ev3drive.apps.cli.app import (
    app,
    escape,
    handle_errors,
    note,
    out_console,
    print_json,
    progress,
    status,
)
from ev3drive.apps.cli.common import build_config, print_sources
from ev3drive.apps.cli.options import (
    MAX_ROBOTS,
    DenOpt,
    KcOpt,
    Km0Opt,
    LabOpt,
    MaxFileMbOpt,
    NumOpt,
    PresetOpt,
    Tm0Opt,
    ToOpt,
    allow_implausible_opt,
    number,
    number_list,
    preset_name,
    scheduler_address,
    whole,
)
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output, versions, write_json
from ev3drive.specs.judge import SCOPE_NOTE
from ev3drive.validate.runner import DEFAULT_CHUNK, MAX_CERT_ROBOTS


class BoundKind(StrEnum):
    """The form of a probabilistic certificate."""

    worst_case = "worst-case"
    estimate = "estimate"


class Kind(StrEnum):
    """Where the controller sits."""

    open_loop = "open-loop"
    closed_loop = "closed-loop"


Opt = typer.Option


@app.command("verify")
@handle_errors
def verify_cmd(
    controller: Annotated[Kind | None, Opt("--controller", help="open-loop (on the reference) "
                          "or closed-loop (on the angle error). (default: the kind of the "
                          "--params file's [controllers] section, else closed-loop)")] = None,
    kc: KcOpt = None,
    num: NumOpt = None,
    den: DenOpt = None,
    km0: Km0Opt = None,
    tm0: Tm0Opt = None,
    to: ToOpt = None,
    ts: Annotated[float | None, Opt("--ts", "--Ts", parser=number, help="Sample period Ts, s.")
                  ] = None,
    delay: Annotated[int, Opt("--delay", parser=whole(0, 1), help="Computation delay, samples "
                     "(0 or 1).")] = 0,
    disturbance: Annotated[bool, Opt("--disturbance", help="Check with the wheel pushes on "
                           "(SW5).")] = False,
    robots: Annotated[int, Opt("--robots", parser=whole(0, MAX_ROBOTS), help="Also check N "
                      "random robots (plus 7 structured variations: battery, mass, motor "
                      f"spread), 0 to {MAX_ROBOTS}.")] = 0,
    seed: Annotated[int, Opt("--seed", parser=whole(0), help="Seed of the random robots "
                    "(>= 0).")] = 0,
    timing: Annotated[str, Opt("--timing", help="When the controller runs: 'fixed' (every Ts), "
                      "'jitter:MEAN,SD,GAP_PROB,GAP_MS' (loop pass durations in ms, normal, "
                      "with gaps of GAP_MS at probability GAP_PROB; seeded by --seed) or "
                      "'replay:LOG' (the intervals of a real log); a pass that overruns skips "
                      "to the next sample of the Ts grid, as the exported programs do.")
                  ] = "fixed",
    params: Annotated[Path | None, Opt("--params", help="Parameter file (TOML, sidecar JSON "
                      "or Robot_model_param.m).")] = None,
    preset: PresetOpt = None,
    out: Annotated[str | None, Opt("--out", help="Write verify.json and the runs' CSV here "
                   "(checked before the runs).")] = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, Opt("--json", help="Print the results as JSON on stdout.")
                        ] = False,
    epsilon: Annotated[float | None, Opt("--epsilon", parser=number, help="Certify: the "
                       "failure probability (worst-case) or the pass-rate accuracy (estimate) "
                       "to state, in (0, 1); draws the number of robots the bound needs.")
                       ] = None,
    delta: Annotated[float | None, Opt("--delta", parser=number, help="Certificate: one minus "
                     "its confidence, in (0, 1). (default: 1e-6)")] = None,
    bound: Annotated[BoundKind | None, Opt("--bound", help="Certificate form: worst-case (all "
                     "N pass => P(fail) <= E) or estimate (pass rate +/- E). (default: "
                     "worst-case)")] = None,
    dry_run: Annotated[bool, Opt("--dry-run", help="Print the certificate's N and statement "
                       "and stop (nothing runs).")] = False,
    workers: Annotated[int | None, Opt("--workers", parser=whole(1, 64), help="Run the "
                       "certificate on a local Dask cluster of N worker processes (1 to 64).")
                       ] = None,
    scheduler: Annotated[str | None, Opt("--scheduler", parser=scheduler_address,
                         help="Run the certificate on an "
                         "existing Dask cluster, e.g. tcp://host:8786.")] = None,
    store: Annotated[str | None, Opt("--store", help="Write each chunk of the certificate "
                     "as Parquet here; a rerun resumes from the stored chunks.")] = None,
    chunk_size: Annotated[int | None, Opt("--chunk-size", parser=whole(1, 1_000_000),
                          help=f"Robots per chunk. (default: {DEFAULT_CHUNK})")] = None,
    population: Annotated[Path | None, Opt("--population", help="Robot population file "
                          "(TOML/JSON; default: sample_robots' battery, mass and motor "
                          "spread, with --preset bench the bench population).")] = None,
    sync: Annotated[str | None, Opt("--sync", help="Wheel synchronisation layer, closed-loop "
                    "only: GAIN (kp on the wheels' error difference, %/deg, >= 0) or auto "
                    "(the design rule for this controller over the handout's box). The "
                    "checks run with it; the triangle run without it is shown beside (and "
                    "with --out drawn in verify_sync_xy.png).")] = None,
    design: Annotated[Path | None, Opt("--design", help="design.json of `ev3drive design` "
                      "(its Kc, or a family design with --controller FAMILY).")] = None,
    lab: LabOpt = None,
    log: Annotated[Path | None, Opt("--log", help="Judge a real run: the control.csv an "
                   "exported control_loop wrote (the specs its reference allows, loop-time "
                   "statistics, and the simulation of the same controller beside it).")] = None,
    export: Annotated[Path | None, Opt("--export", help="With --log: the program's "
                      "export.json (or its folder). (default: export.json beside the log)")
                      ] = None,
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Run a controller on the detailed nonlinear robot and check: stable (bounded error),
    ramp error < 5 % of ThDotRef x 1 s, no saturation on the 210 deg/s, 1/6 Hz triangle.

    Prints a pass/fail table per wheel with the measured value and the margin; exits 1 when a
    spec fails (2 on bad input)."""
    from ev3drive.validate.verify import verify_controller, verify_robustness

    if log is not None or export is not None:
        from ev3drive.apps.cli.verify_log import refuse_with_log, verify_log

        # --export without --log is refused while the options are read (requires.py)
        refuse_with_log({"--kc": kc, "--num": num, "--den": den, "--Km0": km0, "--Tm0": tm0,
                         "--To": to, "--delay": delay, "--sync": sync,
                         "--disturbance": disturbance, "--robots": robots, "--timing": timing,
                         "--epsilon": epsilon, "--design": design, "--lab": lab})
        config, notes = build_config(params, lab={"ts_s": ts},
                                     allow_implausible=allow_implausible,
                                     preset=preset_name(preset))
        for n in notes:
            note(n)
        verify_log(log, export=export, config=config, json_out=json_out,
                   out_path=check_out_dir("--out", out) if out is not None else None)
        return
    # the certificate's options without --epsilon are refused while the options are read
    # (requires.py)
    if epsilon is not None and robots:
        raise ParameterError("--robots", robots, "conflicts with --epsilon: the certificate "
                             "draws the number of robots its bound needs")
    if sync is not None and epsilon is not None:
        raise ParameterError("--sync", sync, "not with --epsilon: the certificate's robots "
                             "run without the synchronisation layer")
    out_path = check_out_dir("--out", out) if out is not None else None
    r = _resolution(controller, kc, num, den, km0, tm0, to, ts, params, design, lab,
                    preset_name(preset), allow_implausible)
    controller = Kind(r.kind)
    if epsilon is not None:
        _certificate(controller=controller, resolution=r, delay=delay,
            disturbance=disturbance, seed=seed, out_path=out_path,
            json_out=json_out, epsilon=epsilon,
            delta=1e-6 if delta is None else delta,
            bound=(bound or BoundKind.worst_case).value, dry_run=dry_run, workers=workers,
            scheduler=scheduler, store=store, chunk_size=chunk_size or DEFAULT_CHUNK,
            population=population, preset=preset_name(preset))
        return
    config = r.config
    for n in r.notes:  # what the parameter file's reader skipped, as `simulate` prints it
        note(n)
    lab = config.lab
    ctrl = r.discrete()
    gains, rule = (0.0, 0.0), None
    if sync is not None:
        from ev3drive.sim.config import SimConfig
        from ev3drive.validate.straight import sync_gain

        mode = "closed-loop" if controller is Kind.closed_loop else "open-loop"
        kp, rule = sync_gain(sync, SimConfig(mode=mode, robot=config.robot, lab=lab,
                                             controller_left=ctrl, controller_right=ctrl,
                                             delay_samples=delay))
        gains = (kp, 0.0)
    sched = _timing(timing, seed)
    res = verify_controller(controller.value, robot=config.robot, lab=lab, controller=ctrl,
                            delay_samples=delay, disturbance=disturbance, timing=sched, sync=gains)
    doc = {"kind": "ev3drive.verify", "versions": versions(), **res.to_dict(),
           "timing": _timing_summary(sched, res.triangle.time_s), "sources": r.to_dict()}
    plain = None
    if sync is not None:
        from ev3drive.validate.straight import SyncComparison

        # the same checks without the layer: its triangle run is the "before" path
        plain = verify_controller(controller.value, robot=config.robot, lab=lab, controller=ctrl,
                                  delay_samples=delay, disturbance=disturbance, timing=sched)
        comp = SyncComparison(plain.triangle, res.triangle, gains[0], gains[1])
        doc["sync"] = comp.to_dict() | {"rule": None if rule is None else rule.to_dict(),
                                        "passed_without": plain.passed}
    rob = None
    if robots > 0:
        # the bench preset's random robots come from its population (motor speed spread
        # +/-30 %); the lab's are sample_robots' own, as before presets
        from ev3drive.validate.population import robustness_population

        pop = robustness_population(preset_name(preset))
        with status(f"checking {robots + 7} robots"):
            rob = verify_robustness(controller.value, n_robots=robots, seed=seed,
                                    robot=config.robot, lab=lab, controller=ctrl,
                                    delay_samples=delay, disturbance=disturbance,
                                    timing=sched, population=pop, sync=gains)
        doc["robustness"] = rob.to_dict()
    passed = res.passed and (rob is None or rob.passed)
    doc["passed"] = passed
    if out_path is not None:
        with staged_output(out_path, owner="verify") as stage:
            res.triangle.write_csv(stage / "verify_triangle.csv")
            res.ramp.write_csv(stage / "verify_ramp.csv")
            write_json(stage / "verify.json", doc)
            if plain is not None:
                from ev3drive.plots.common import save_figure
                from ev3drive.plots.sim import plot_sync_xy

                save_figure(plot_sync_xy(plain.triangle, res.triangle, gains[0]),
                            stage / "verify_sync_xy")
    if json_out:
        print_json(doc)
    else:
        print_sources(r.lines(robot=True))
        t = Table(title=f"{controller.value} on the detailed robot")
        for c in ("spec", "wheel", "measured", "limit", "margin", "result", "detail"):
            t.add_column(c)
        for c in res.checks:
            t.add_row(escape(c.spec), c.wheel, f"{c.measured:.2f} {c.unit}",
                      f"{c.limit:.4g} {c.unit}", f"{c.margin:+.2f}",
                      "[green]PASS[/]" if c.passed else "[red]FAIL[/]", escape(c.detail))
        out_console.print(t)
        out_console.print(f"timing: {escape(doc['timing']['text'])}", soft_wrap=True)
        if plain is not None:
            from ev3drive.apps.cli.sim_cmd import sync_lines

            gain_line, path_line = sync_lines(comp, rule)
            for line in (gain_line, path_line + " (on the triangle run)"):
                out_console.print(escape(line), soft_wrap=True, highlight=False)
            out_console.print("without sync the checks "
                              + ("pass" if plain.passed else "[red]fail[/]"), soft_wrap=True)
        out_console.print("[bold]Scope:[/] the detailed robot(s) simulated here, not a worst "
                          f"case over a model box. [dim]{escape(SCOPE_NOTE)}[/]", soft_wrap=True)
        if rob is not None:
            out_console.print(f"{len(rob.variants)} robots: {rob.n_failed} failed")
            for spec, (c, v) in rob.worst().items():
                out_console.print(escape(f"  worst {spec}: {c.measured:.2f} {c.unit} (limit "
                                         f"{c.limit:.4g}) on {v.label}, {c.wheel} wheel"),
                                  soft_wrap=True)
    if not passed:
        raise typer.Exit(code=1)


def _resolution(controller: Kind | None, kc: float | None, num: str | None, den: str | None,
                km0: float | None, tm0: float | None, to: float | None, ts: float | None,
                params: Path | None, design: Path | None, lab: Path | None,
                preset: str | None, allow_implausible: bool) -> Any:
    """The one resolution (:func:`ev3drive.lab.resolve`) of the controller, the robot and the
    conditions ``verify`` runs."""
    from ev3drive.lab import resolve

    return resolve(None if controller is None else controller.value, kc=kc,
                   num=number_list("--num", num, "coefficient"),
                   den=number_list("--den", den, "coefficient"), km0=km0, tm0_s=tm0,
                   to_s=to, conditions={"ts_s": ts}, params=params, design=design, lab=lab,
                   use_cwd_lab=True, config={"preset": preset},
                   allow_implausible=allow_implausible, uses="controller")


def _certificate(*, controller: Kind, resolution: Any, delay: int, disturbance: bool,
                 seed: int, out_path: Path | None,
                 json_out: bool, epsilon: float, delta: float, bound: str, dry_run: bool,
                 workers: int | None, scheduler: str | None, store: str | None,
                 chunk_size: int, population: Path | None, preset: str | None) -> None:
    """``verify --epsilon``: plan, (dry run or) run and state a probabilistic certificate."""
    from ev3drive.validate.bounds import CertificatePlan
    from ev3drive.validate.certificate import certify_population
    from ev3drive.validate.population import load_population, preset_population
    from ev3drive.validate.runner import Design, open_client
    from ev3drive.validate.verify import verify_controller

    if workers is not None and scheduler is not None:
        raise ParameterError("--workers", workers, "give --workers or --scheduler, not both")
    plan = CertificatePlan.make(bound, epsilon, delta)
    pop = (load_population(population) if population is not None
           else preset_population(preset or "lab"))
    store_path = check_out_dir("--store", store) if store is not None else None
    config = resolution.config
    lab = config.lab
    ctrl = resolution.discrete()
    if dry_run:
        doc = {"kind": "ev3drive.verify.plan", "plan": plan.to_dict(),
               "sources": resolution.to_dict(),
               "population": pop.to_dict(), "seed": seed, "chunk_size": chunk_size,
               "chunks": -(-plan.n_robots // chunk_size)}
        if json_out:
            print_json(doc)
        else:
            print_sources(resolution.lines(robot=True))
            out_console.print(f"robots needed: {plan.n_robots} ({escape(plan.formula())})",
                              soft_wrap=True)
            out_console.print(escape(plan.statement()), soft_wrap=True)
            out_console.print(f"population: {escape(pop.describe())}", soft_wrap=True)
            out_console.print(f"{doc['chunks']} chunks of up to {chunk_size} robots, seed "
                              f"{seed}; dry run, nothing ran", soft_wrap=True)
        return
    if plan.n_robots > MAX_CERT_ROBOTS:
        raise ParameterError("--epsilon", epsilon, f"the {bound} bound needs {plan.n_robots} "
                             f"robots, above the maximum {MAX_CERT_ROBOTS}; loosen --epsilon "
                             "or --delta")
    where = (f"a local Dask cluster of {workers} workers" if workers else
             f"the Dask cluster at {scheduler}" if scheduler else "this process")
    # connected before the nominal run: a scheduler that cannot be reached is refused at once
    with open_client(workers, scheduler) as (client, threads):
        res = verify_controller(controller.value, robot=config.robot, lab=lab,
                                controller=ctrl, delay_samples=delay, disturbance=disturbance)
        design = Design(controller.value, ctrl, lab, config.robot, delay, disturbance)
        note(f"certificate: {plan.n_robots} robots in chunks of {chunk_size} on {where}")
        with progress(f"{plan.n_robots} robots", -(-plan.n_robots // chunk_size)) as update:
            cert = certify_population(design, epsilon=epsilon, delta=delta, bound=bound,
                                      population=pop, seed=seed, chunk_size=chunk_size,
                                      store=store_path, client=client, threads=threads,
                                      on_chunk=lambda done, total: update(
                                          done, f"chunk {done}/{total}"))
    passed = res.passed and cert.passed
    doc = {"kind": "ev3drive.verify", "versions": versions(), **res.to_dict(),
           "certificate": cert.to_dict(), "passed": passed,
           "sources": resolution.to_dict()}
    if out_path is not None:
        with staged_output(out_path, owner="verify") as stage:
            write_json(stage / "verify.json", doc)
    if json_out:
        print_json(doc)
    else:
        print_sources(resolution.lines(robot=True))
        out_console.print(f"nominal robot: {'PASS' if res.passed else 'FAIL'}")
        out_console.print(f"{cert.n_robots} random robots ({plan.bound} bound): "
                          f"{cert.n_failed} failed", soft_wrap=True)
        out_console.print(escape(cert.statement()), soft_wrap=True)
        for spec, w in cert.worst.items():
            out_console.print(escape(f"  worst {spec}: {w['measured']:.4g} (limit "
                                     f"{w['limit']:.4g}) on robot #{w['robot']}"
                                     f"{'' if w['passed'] else ' FAIL'}"), soft_wrap=True)
        out_console.print(f"population: {escape(pop.describe())}", soft_wrap=True)
        if store_path is not None:
            out_console.print(f"chunks: {escape(str(store_path))}", soft_wrap=True)
    if not passed:
        raise typer.Exit(code=1)


def _timing(text: str, seed: int) -> Any:
    """``--timing`` as a :class:`~ev3drive.sim.timing.Timing` (a replay reads the log's time
    stamps with the identification reader, so any log ``identify --log`` reads will do; in a
    log whose time restarts at every level, the interval between two segments is unknown and
    replayed as the log's median interval, not as the reader's stitching gap)."""
    from ev3drive.sim.timing import parse_timing

    def read_times(path: str) -> Any:
        from ev3drive.analysis.schedule import log_instants
        from ev3drive.export.runlog import is_program_log, read_control_log
        from ev3drive.ident.logs import read_log

        if is_program_log(path):  # an exported control loop's or loop probe's log
            return read_control_log(path).time_s
        d = read_log(path)
        return log_instants(d.time_s, d.continuous, d.ts_s)

    return parse_timing(text, seed=seed, read_times=read_times)


def _timing_summary(sched: Any, t: Any) -> dict[str, Any]:
    """The schedule the triangle run used: its description and interval statistics."""
    from ev3drive.analysis.schedule import interval_stats

    st = interval_stats(t)
    text = (f"{sched.describe()}: {st.n_intervals} intervals, median "
            f"{st.median_interval_ms:.2f} ms, max {st.max_interval_ms:.1f} ms")
    return {**sched.to_dict(), "text": text, "n_intervals": st.n_intervals,
            "median_interval_ms": st.median_interval_ms, "max_interval_ms": st.max_interval_ms}
