"""``ev3drive identify``: Km and Tm by hand, by least squares, or across operating conditions.

Files written to ``--out`` (all or nothing, through :func:`ev3drive.io.output.staged_output`):

* by hand (``--km`` and ``--tm``): ``identify.json``, ``compare.png``;
* fit (default): ``identify.json``, ``residuals.csv``, ``fit.png``, ``mismatch.png``; with
  ``--log`` the JSON also holds ``real`` (the per-direction analysis of
  :func:`ev3drive.ident.real.analyse_log`: Km and dead zone per direction, breakaway, Tm, dead
  time, per-segment fits), ``flags`` (what the data cannot support) and ``notes`` (what the
  test cannot show with no estimate wrong for it: too few reversals, a dead zone consistent
  with none); ``--strict`` exits 1 when there is a flag, never for a note (after writing the
  files);
* ``--sweep``: ``sweep.json`` (ranges, provenance and the table), ``ranges.json`` (what the design
  step reads), ``sweep.png``.
"""

from __future__ import annotations

import csv
import math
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
)
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    LabOpt,
    MaxFileMbOpt,
    PresetOpt,
    allow_implausible_opt,
    battery_opt,
    mass_opt,
    number,
    number_list,
    preset_name,
)
from ev3drive.apps.figure_worker import draw, stopped_on_error
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir

__all__ = ["identify_command", "parse_list"]

_SCHEMA = 1


def parse_list(name: str, text: str) -> list[float]:
    """Parse a comma-separated list of numbers or fractions (``"1/12,1/6,1"``)."""
    vals = number_list(name, text)
    assert vals is not None  # text is a str
    return vals


def _table(title: str, columns: list[str], rows: list[list[str]]) -> Table:
    t = Table(title=title)
    for c in columns:
        t.add_column(c, justify="right" if c not in ("wheel", "effect") else "left")
    for r in rows:
        t.add_row(*r)
    return t


def _ci(ci: tuple[float, float] | list[Any], digits: int) -> str:
    lo, hi = ci
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return "-"
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _write_residuals(path: Path, res: Any) -> None:
    d = res.data
    cols = ["time_s"]
    for w in d.wheels:
        cols += [f"angle_{w}_deg", f"model_{w}_deg", f"residual_{w}_deg"]
        if res.shared is not None:
            cols.append(f"shared_model_{w}_deg")
    with path.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(cols)
        for k in range(d.n_samples):
            row = [float(d.time_s[k])]
            for i, w in enumerate(res.wheels):
                row += [float(d.angle_deg[k, i]), float(w.model_angle_deg[k]),
                        float(w.residual_deg[k])]
                if res.shared is not None:
                    row.append(float(res.shared.model_angle_deg[k, i]))
            wr.writerow([f"{v:.10g}" for v in row])


def _source(log: Path | None, cfg: Any) -> dict[str, Any]:
    if log is not None:
        return {"type": "log", "path": str(log)}
    return {"type": "simulator", "config": cfg.to_dict()}


@app.command("identify")
@handle_errors
def identify_command(
    vm: float | None = typer.Option(None, "--vm", "--Vm", parser=number,
                                    help="Test voltage magnitude Vm, % of supply (0 < Vm <= "
                                         "100). (default: the lab's, else 30)"),
    freq: float | None = typer.Option(None, "--freq", "--SqWaveFreq", parser=number,
                                      help="Square-wave frequency SqWaveFreq, Hz (a number or "
                                           "a fraction such as 1/6). (default: the lab's, "
                                           "else 1/6)"),
    km: float | None = typer.Option(None, "--km", "--Km", parser=number,
                                    help="By hand: model gain Km, deg/(s %) (with --tm)."),
    tm: float | None = typer.Option(None, "--tm", "--Tm", parser=number,
                                    help="By hand: model time constant Tm, s (with --km)."),
    sweep: bool = typer.Option(False, "--sweep",
                               help="Sweep operating conditions (Vm, frequency, optionally "
                                    "battery, mass) and write ranges.json for the design."),
    sweep_vm: str = typer.Option("10,20,30,40,50,60,70,80", "--sweep-vm",
                                 help="Sweep test voltages, % of supply (comma list)."),
    sweep_freq: str = typer.Option("1/12,1/6,1/3,1,2", "--sweep-freq",
                                   help="Sweep square-wave frequencies, Hz (comma list, "
                                        "fractions allowed)."),
    sweep_battery: str | None = typer.Option(None, "--sweep-battery",
                                             help="Sweep battery open-circuit voltages, V "
                                                  "(comma list; default: the robot's 7.4 V)."),
    sweep_mass: str | None = typer.Option(None, "--sweep-mass",
                                          help="Sweep robot masses, kg (comma list; default: "
                                               "the robot's 0.9 kg)."),
    logs: list[Path] | None = typer.Option(None, "--log",
                                           help="Identify from a real EV3 log instead of the "
                                                "simulator: CSV (Pybricks DataLog or "
                                                "header-named) with time in s or ms, command in "
                                                "%, encoder angle in deg. One log per run."),
    columns: str | None = typer.Option(None, "--columns",
                                       help="Column names of a log without a header line, "
                                            "comma list (e.g. time_ms,command,angle_left,"
                                            "angle_right)."),
    command: float | None = typer.Option(None, "--command", parser=number,
                                         help="Command of a log without a command column, % "
                                              "(one duty level per file, held from the first "
                                              "sample)."),
    strict: bool = typer.Option(False, "--strict",
                                help="With --log: exit 1 when the data do not support an "
                                     "estimate (a flag: parameter at a bound, interval "
                                     "including zero, stuck or saturated sensor, ...); notes "
                                     "(too few reversals, a dead zone consistent with none) "
                                     "do not fail."),
    duration: float | None = typer.Option(None, "--duration", parser=number,
                                          help="Simulated test length, s (default: the "
                                               "handout's 10 s, or 2 periods if 10 s holds fewer "
                                               "than 1.5)."),
    delay: str = typer.Option("auto", "--delay",
                              help="Fit an input delay, s: 'fit', 'none', or 'auto' (fit for "
                                   "logs; none for the simulator, which has no latency)."),
    battery: Annotated[float | None, battery_opt("Of the simulated robot (default 7.4).")
                       ] = None,
    mass: Annotated[float | None, mass_opt("Of the simulated robot (default 0.9).")] = None,
    preset: PresetOpt = None,
    out: str | None = typer.Option(None, "--out",
                                   help="Folder for the figures and the results file (checked "
                                        "before the run). (default: LAB/identify in a lab, "
                                        "else out/identify)"),
    lab: LabOpt = None,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: bool = typer.Option(False, "--json",
                                  help="Print the results as JSON on stdout (no table)."),
    figures: bool = typer.Option(True, "--figures/--no-figures",
                                 help="Write the PNG figures (fit.png and mismatch.png; "
                                      "compare.png by hand; sweep.png with --sweep); without "
                                      "them only the numbers, and no plotting library is "
                                      "loaded."),
    max_file_mb: MaxFileMbOpt = None,
) -> None:
    """Identify G(s) = Km/(s(Tm s+1)) of both drive motors: by hand, automatically, or across
    operating conditions (Vm in %, frequency in Hz, battery in V, mass in kg)."""
    from ev3drive.io.output import staged_output, versions, write_json
    from ev3drive.lab import find_lab

    if logs and len(logs) > 1:
        # one fit is one test: two logs are two tests, never one of them dropped unsaid
        raise ParameterError("--log", ", ".join(map(str, logs)), f"given {len(logs)} times: "
                             "identify fits one log per run; run it once per log (each "
                             "with its own --out) and compare the fits")
    log = logs[0] if logs else None
    state = find_lab(lab)
    out_path = check_out_dir("--out", out if out is not None else (
        state.root / "identify" if state is not None else "out/identify"))
    if (km is None) != (tm is None):
        raise ParameterError("--km/--tm", (km, tm), "by hand needs both --km and --tm")
    if delay not in ("auto", "fit", "none"):
        raise ParameterError("--delay", delay, "must be 'auto', 'fit' or 'none'")
    if sweep and (log is not None or km is not None):
        raise ParameterError("--sweep", True, "runs the simulator; not with --log or --km/--tm")
    for opt, v in (("--vm", vm), ("--freq", freq)):
        if v is not None and (log is not None or sweep):
            # the test signal of the simulated test: a log has its own, a sweep its lists
            raise ParameterError(opt, v, "sets the simulated test's signal; not with "
                                 + ("--log (the log holds its own command)" if log is not None
                                    else f"--sweep (use --sweep-{opt[2:]})"))
    if sweep and duration is not None:
        raise ParameterError("--duration", duration, "sets the simulated test's length; not "
                             "with --sweep (each run of the sweep lasts its frequency's test)")
    if log is not None:
        for opt, v in (("--duration", duration), ("--battery-v", battery), ("--mass-kg", mass),
                       ("--preset", preset)):
            if v is not None:
                # the simulated test's settings: a real log's robot and length are its own
                raise ParameterError(opt, v if not hasattr(v, "value") else v.value,
                                     "sets the simulated test; not with --log (the log holds "
                                     "the real robot's test)")
    f_hz = freq
    cfg = None
    # the simulated robot's options, checked before any work; a log never uses them, and with
    # none given there is nothing to check (so a log's fit loads no simulator, nor numba)
    if log is None or battery is not None or mass is not None or preset is not None \
            or allow_implausible:
        cfg, _ = _robot_config(state, mode="identify", battery_v=battery, mass_kg=mass,
                              allow_implausible=allow_implausible, preset=preset_name(preset))

    if sweep:
        _run_sweep(cfg.robot, sweep_vm, sweep_freq, sweep_battery, sweep_mass, delay, out_path,
                   json_out, figures, state, allow_implausible=allow_implausible)
        return

    from ev3drive.ident.fit import compare_by_hand, identify
    from ev3drive.ident.logs import IdentData, read_log

    if log is not None:
        cols = [c.strip() for c in columns.split(",")] if columns else None
        data = read_log(log, columns=cols, command=command)
        for n in data.notes:  # e.g. a time that restarts at every level, stitched
            note(n)
        cfg = None
    else:
        from ev3drive.sim.run import simulate

        lab = {"km": km or 7.0, "tm_s": tm or 0.1}
        signal = {"vm_pct": vm, "sq_wave_freq_hz": f_hz}  # option > the lab's > built-in
        # validated first without the duration, which is derived from a frequency that must
        # be known good (> 0) to divide by
        cfg, _ = _robot_config(state, mode="identify", lab=lab, battery_v=battery, mass_kg=mass,
                              allow_implausible=allow_implausible, preset=preset_name(preset),
                              conditions=signal)
        vm, f_hz = cfg.lab.vm_pct, cfg.lab.sq_wave_freq_hz
        dur = duration if duration is not None else _default_duration(f_hz, cfg.lab.ts_s)
        cfg, _ = _robot_config(state, mode="identify", lab=lab, sim={"duration_s": round(dur, 9)},
                              battery_v=battery, mass_kg=mass,
                              allow_implausible=allow_implausible, preset=preset_name(preset),
                              conditions=signal)
        data = IdentData.from_sim(simulate(cfg),
                                  source=f"simulator: Vm={vm:g} %, SqWaveFreq={f_hz:.4g} Hz")
    doc: dict[str, Any] = {"kind": "ev3drive.identify", "schema_version": _SCHEMA,
                           "source": _source(log, cfg), "versions": versions()}
    if km is not None and tm is not None:
        cmp = compare_by_hand(data, km, tm)
        doc.update(mode="by_hand", data=_data_summary(data), **cmp.to_dict())
        with staged_output(out_path, owner="identify") as stage, stopped_on_error():
            doc["files"] = ["identify.json"]
            fig = draw("ident:write_figure", "compare", cmp, stage / "compare.png",
                       run=figures)
            if figures:
                fig.result()
                doc["files"].append("compare.png")
            write_json(stage / "identify.json", doc)
        if json_out:
            print_json(doc)
            return
        rows = [[w, f"{cmp.fit_pct[i]:.2f}", f"{cmp.to_dict()['rms_residual_deg'][w]:.2f}"]
                for i, w in enumerate(data.wheels)]
        out_console.print(_table(f"By hand: Km = {km:g} deg/(s %), Tm = {tm:g} s",
                                 ["wheel", "fit (%)", "RMS error (deg)"], rows))
        _files_line(out_path, doc["files"])
        return

    from ev3drive.ident.mismatch import explain_mismatch

    fit_delay = delay == "fit" or (delay == "auto" and log is not None)
    res = identify(data, fit_delay=fit_delay)
    # each figure is drawn as soon as its result exists (from the console, by the figure
    # processes, apps/figure_worker.py, while the rest is computed here)
    with staged_output(out_path, owner="identify") as stage, stopped_on_error():
        fit_fig = draw("ident:write_figure", "fit", res, stage / "fit.png", run=figures)
        real = None
        if log is not None:
            from ev3drive.ident.real import analyse_log, headline_flags

            real = analyse_log(data, fit_delay=fit_delay)
        # the reversal lag is measured against the dead-zone model where there is one
        mis = explain_mismatch(res, config=cfg, analysis=real)
        mis_fig = draw("ident:write_figure", "mismatch", mis, stage / "mismatch.png",
                       run=figures)
        doc.update(mode="fit", fit_delay=fit_delay, **res.to_dict(), mismatch=mis.to_dict())
        if real is not None:
            flags = [f.to_dict() for f in (*headline_flags(res, real), *real.flags)]
            # notes say what the test cannot show; only flags mean an estimate is not supported
            doc.update(real=real.to_dict(), flags=flags,
                       notes=[f.to_dict() for f in real.notes], supported=not flags)
        doc["files"] = ["identify.json", "residuals.csv"]
        _write_residuals(stage / "residuals.csv", res)
        if figures:
            fit_fig.result()
            mis_fig.result()
            doc["files"] += ["fit.png", "mismatch.png"]
        write_json(stage / "identify.json", doc)
    if state is not None:
        from ev3drive.lab.recording import record_model

        recorded = record_model(state, out_path / "identify.json", "identify" + (
            " --log" if log is not None else ""), str(log) if log is not None else data.source,
            log=log, flags=[f"{f['wheel']} {f['subject']}: {f['reason']}"
                            for f in doc.get("flags") or []])
        note(recorded)
    failed = strict and bool(doc.get("flags"))
    if json_out:
        print_json(doc)
        if failed:
            raise typer.Exit(code=1)
        return
    if cfg is not None:
        print_sources(_State.robot_line)
    rows = []
    for w in res.wheels:
        bound = dict(w.at_bound)  # an estimate at a fitter bound is shown as the bound
        rows.append([w.wheel, f"{w.km:.3f}" if "Km" not in bound else f"bound {bound['Km']:g}",
                     _ci(w.km_ci95, 3), f"{w.tm_s:.4f}" if "Tm" not in bound else
                     f"bound {bound['Tm']:g}", _ci(w.tm_ci95_s, 4),
                     ("-" if not fit_delay else f"{w.delay_s * 1000:.1f}" if "delay" not in
                      bound else f"bound {1000 * bound['delay']:g}"), f"{w.fit_pct:.2f}"])
    if res.shared is not None:
        sh = res.shared
        rows.append(["shared", f"{sh.km:.3f}", "-", f"{sh.tm_s:.4f}", "-", "-",
                     f"{sh.worst_fit_pct:.2f} (worst)"])
    out_console.print(_table(f"Fit of G(s) = Km/(s(Tm s+1)): {escape(data.source)}",
                             ["wheel", "Km (deg/(s %))", "95 % CI", "Tm (s)", "95 % CI",
                              "G(s) delay (ms)", "fit (%)"], rows))
    out_console.print("[bold]What the model misses[/]")
    out_console.print(mis.text(), soft_wrap=True, markup=False)
    if real is not None:
        out_console.print("[bold]Per direction (dead zone, then Km/(s(Tm s+1)) with a dead "
                          "time)[/]")
        lines = real.text().splitlines()
        extra = [f"- FLAG {f['wheel']} {f['subject']}: {f['message']}"
                 for f in doc["flags"][:len(doc["flags"]) - len(real.flags)]]
        if extra:  # the headline's flags: then not every estimate is supported
            lines = [ln for ln in lines if not ln.startswith("- every estimate is supported")]
        lines += extra
        out_console.print("\n".join(lines), soft_wrap=True, markup=False, highlight=False)
    _files_line(out_path, doc["files"])
    if failed:
        raise typer.Exit(code=1)


def _files_line(out: Path, files: list[str]) -> None:
    out_console.print(f"files in {out}: {', '.join(files)}", markup=False, highlight=False,
                      soft_wrap=True)


def _default_duration(f_hz: float, ts_s: float) -> float:
    """The handout's 10 s, or 2 periods when 10 s holds fewer than 1.5 periods."""
    if 10.0 * f_hz >= 1.5:
        return 10.0
    return math.ceil(2.0 / f_hz / ts_s - 1e-9) * ts_s


def _data_summary(data: Any) -> dict[str, Any]:
    return {"source": data.source, "n_samples": data.n_samples, "ts_s": data.ts_s,
            "duration_s": data.duration_s, "uniform_sampling": data.uniform,
            "restarts": list(data.restarts), "notes": list(data.notes)}


def _robot_config(state: Any, **kw: Any) -> tuple[Any, tuple[str, ...]]:
    """The simulated robot of the test: the lab's (its parameter file), else the built-in
    one, through the one resolution; the options in ``kw`` win."""
    from ev3drive.lab import resolve

    allow = kw.pop("allow_implausible", False)
    cond = kw.pop("conditions", None)
    r = resolve(lab=state, config=kw, allow_implausible=allow, conditions=cond)
    _State.robot_line = r.lines(model=False, controllers="none", conditions=cond is not None,
                                robot=True)
    return r.config, r.notes


class _State:
    robot_line: list[str] = []


def _run_sweep(robot: Any, sweep_vm: str, sweep_freq: str, sweep_battery: str | None,
               sweep_mass: str | None, delay: str, out: Path, json_out: bool,
               figures: bool = True, state: Any = None, allow_implausible: bool = False
               ) -> None:
    from ev3drive.ident.sweep import run_sweep as run
    from ev3drive.io.output import staged_output, write_json
    from ev3drive.io.schema import check_plausible
    from ev3drive.sim.bounds import check_work

    vms = parse_list("--sweep-vm", sweep_vm)
    freqs = parse_list("--sweep-freq", sweep_freq)
    bats = parse_list("--sweep-battery", sweep_battery) if sweep_battery else None
    masses = parse_list("--sweep-mass", sweep_mass) if sweep_mass else None
    # each entry meets the rule of the setting it sets, as in a parameter file
    for opt, key, values in (("--sweep-vm", "lab.vm_pct", vms),
                             ("--sweep-freq", "lab.sq_wave_freq_hz", freqs),
                             ("--sweep-battery", "robot.battery.open_circuit_v", bats or []),
                             ("--sweep-mass", "robot.body.mass_kg", masses or [])):
        for v in values:
            check_plausible(key, v, opt, allow_implausible=allow_implausible)
    lists = [(o, v) for o, v in (("--sweep-vm", vms), ("--sweep-freq", freqs),
                                 ("--sweep-battery", bats), ("--sweep-mass", masses)) if v]
    check_work("runs", math.prod(len(v) for _, v in lists),
               " x ".join(f"{o} ({len(v)})" for o, v in lists), allow=allow_implausible)
    with progress("sweep", total=1) as update:
        sw = run(vm_pct=vms, freq_hz=freqs, battery_v=bats, mass_kg=masses, robot=robot,
                 fit_delay=delay == "fit",
                 progress=lambda done, total, msg: update(done, msg, total=total))
    doc = {**sw.to_dict(), "mode": "sweep",
           "files": ["sweep.json", "ranges.json", *(["sweep.png"] if figures else [])]}
    with staged_output(out, owner="identify") as stage, stopped_on_error():
        fig = draw("ident:write_figure", "sweep", sw, stage / "sweep.png", run=figures)
        sw.write_ranges(stage / "ranges.json")
        write_json(stage / "sweep.json", doc)
        fig.result()
    if state is not None:
        from ev3drive.lab.recording import record_model

        note(record_model(state, out / "ranges.json", "identify --sweep",
                          f"sweep of {len(sw.points)} runs: Vm {sweep_vm} %, SqWaveFreq "
                          f"{sweep_freq} Hz"))
    if json_out:
        print_json(doc)
        return
    print_sources(_State.robot_line)
    rows = []
    for r in sw.table():
        rows.append([f"{r['vm_pct']:g}", f"{r['freq_hz']:.3g}", f"{r['battery_v']:g}",
                     f"{r['mass_kg']:g}"]
                    + [f"{r[f'km_{w}']:.3f}" for w in sw.wheels]
                    + [f"{r[f'tm_{w}_s']:.4f}" for w in sw.wheels]
                    + [f"{min(r[f'fit_{w}_pct'] for w in sw.wheels):.1f}"])
    cols = (["Vm (%)", "f (Hz)", "bat. (V)", "mass (kg)"]
            + [f"Km {w[0].upper()}" for w in sw.wheels]
            + [f"Tm {w[0].upper()} (s)" for w in sw.wheels] + ["worst fit (%)"])
    out_console.print(_table("Km (deg/(s %)) and Tm across conditions (L = "
                             f"{sw.wheels[0]}, R = {sw.wheels[-1]})", cols, rows))
    rg = sw.ranges
    out_console.print(f"nominal Km0 = {rg.km0:.3f} deg/(s %), Tm0 = {rg.tm0_s:.4f} s; "
                      f"Km in [{rg.km_min:.3f}, {rg.km_max:.3f}], "
                      f"Tm in [{rg.tm_min_s:.4f}, {rg.tm_max_s:.4f}] s")
    if len(set(vms)) > 1:
        from ev3drive.analysis.sweep import km_correlation

        km_vm = km_correlation(sw, "vm_pct")
        out_console.print(f"Km against Vm: correlation {km_vm:+.2f}")
    _files_line(out, doc["files"])
