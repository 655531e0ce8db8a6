"""``ev3drive simulate``: one run of the detailed robot, written as CSV, sidecar and figures."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from ev3drive.apps.cli.app import app, escape, handle_errors, note, out_console, print_json
from ev3drive.apps.cli.common import print_sources
from ev3drive.apps.cli.options import (
    LabOpt,
    MaxFileMbOpt,
    MaxStepsOpt,
    PresetOpt,
    allow_implausible_opt,
    battery_opt,
    mass_opt,
    number,
    preset_name,
    thdot_ref_opt,
    whole,
)
from ev3drive.apps.figure_worker import draw, processes, stopped_on_error
from ev3drive.errors import ParameterError
from ev3drive.io.output import check_out_dir, staged_output
from ev3drive.sim.run import simulate


class ModeOpt(StrEnum):
    """The handout's three scenarios."""

    identify = "identify"
    open_loop = "open-loop"
    closed_loop = "closed-loop"


class Switch(StrEnum):
    """A magenta switch position."""

    up = "up"
    down = "down"


Opt = typer.Option


@app.command("simulate")
@handle_errors
def simulate_cmd(
    mode: Annotated[ModeOpt | None, Opt("--mode", help="Scenario: identify (test voltage), "
                    "open-loop (C_OL(z) on the reference) or closed-loop (Kc feedback). "
                    "(default identify)")] = None,
    disturbance: Annotated[bool | None, Opt("--disturbance/--no-disturbance",
                           help="The handout's SW5: push the wheels (load-torque profile).")
                           ] = None,
    vm: Annotated[float | None, Opt("--vm", "--Vm", parser=number, help="Test voltage "
                  "magnitude Vm, % of supply. (default 30)")] = None,
    freq: Annotated[float | None, Opt("--freq", "--SqWaveFreq", parser=number,
                    help="Square-wave / triangle frequency SqWaveFreq in Hz; fractions such as "
                    "1/6 accepted. (default 1/6)")] = None,
    km: Annotated[float | None, Opt("--km", "--Km", parser=number, help="Km of the model G(s) "
                  "shown next to the measurement, deg/(s %). (default 7)")] = None,
    tm: Annotated[float | None, Opt("--tm", "--Tm", parser=number, help="Tm of the model G(s), "
                  "s. (default 0.1)")] = None,
    kc: Annotated[float | None, Opt("--kc", "--Kc", parser=number, help="Proportional gain Kc, "
                  "%/deg. (default 4)")] = None,
    km0: Annotated[float | None, Opt("--km0", "--Km0", parser=number, help="Km0 of the "
                   "open-loop controller, deg/(s %). (default 6.95)")] = None,
    tm0: Annotated[float | None, Opt("--tm0", "--Tm0", parser=number, help="Tm0 of the "
                   "open-loop controller, s. (default 0.095)")] = None,
    to: Annotated[float | None, Opt("--to", "--To", parser=number, help="Roll-off time "
                  "constant To of the open-loop controller, s. (default 0.02)")] = None,
    thdot: Annotated[float | None, thdot_ref_opt("Triangle reference speed ThDotRef, deg/s. "
                     "(default 210)", "--thdot")] = None,
    ts: Annotated[float | None, Opt("--ts", "--Ts", parser=number, help="Sample period Ts, s. "
                  "(default 0.005)")] = None,
    duration: Annotated[float | None, Opt("--duration", parser=number, help="Run length, s (a "
                        "whole number of Ts). (default 10)")] = None,
    substeps: Annotated[int | None, Opt("--substeps", parser=whole(1), help="RK4 steps per "
                        "sample period (>= 1). (default ceil(Ts / 1.25 ms), 4 at Ts = 5 ms)")
                        ] = None,
    delay: Annotated[int | None, Opt("--delay", parser=whole(0, 1), help="Computation delay "
                     "in samples, 0 or 1. (default 0)")] = None,
    battery_v: Annotated[float | None, battery_opt("(default 7.4)")] = None,
    mass_kg: Annotated[float | None, mass_opt("(default 0.9)")] = None,
    preset: PresetOpt = None,
    sw1: Annotated[Switch | None, Opt("--sw1", help="Handout switch SW1 (up/down).")] = None,
    sw2: Annotated[Switch | None, Opt("--sw2", help="Handout switch SW2.")] = None,
    sw3: Annotated[Switch | None, Opt("--sw3", help="Handout switch SW3.")] = None,
    sw4: Annotated[Switch | None, Opt("--sw4", help="Handout switch SW4.")] = None,
    sw5: Annotated[Switch | None, Opt("--sw5", help="Handout switch SW5 (up = disturbance; "
                   "the same as --disturbance, so the two must agree).")] = None,
    params: Annotated[Path | None, Opt("--params", help="Parameter file: TOML, a run's "
                      ".params.json sidecar, or the lab's Robot_model_param.m.")] = None,
    sync: Annotated[str | None, Opt("--sync", help="Wheel synchronisation layer, closed-loop "
                    "only: GAIN (kp on the wheels' error difference, %/deg, >= 0) or auto "
                    "(the design rule for this controller over the handout's box). Also runs "
                    "without it and writes MODE_sync_xy.png, the path with and without.")
                    ] = None,
    out: Annotated[str, Opt("--out", help="Output folder (checked before the run).")] = "out",
    figures: Annotated[bool, Opt("--figures/--no-figures", help="Write the scope and XY "
                       "figures (PNG).")] = True,
    svg: Annotated[bool, Opt("--svg", help="Also write figures as SVG.")] = False,
    allow_implausible: Annotated[bool, allow_implausible_opt()] = False,
    json_out: Annotated[bool, Opt("--json", help="Print the run summary and written files as "
                        "JSON on stdout.")] = False,
    lab: LabOpt = None,
    max_file_mb: MaxFileMbOpt = None,
    max_steps: MaxStepsOpt = None,
) -> None:
    """Run the detailed EV3 robot once and write CSV, parameters and the lab's scopes.

    Writes OUT/MODE[-disturbance].csv (columns described in the user guide), its .params.json
    sidecar (reproduce with --params), and *_angles.png (measured vs modelled), *_voltages.png
    (motor commands) and *_xy.png (robot path). The summary on stdout gives both command
    signals: the controller output (CSV controller_*_pct, before rounding and the +/-100 %
    clamp) and the applied command (CSV command_*_pct).
    """
    out_path = check_out_dir("--out", out)
    if sw5 is not None and disturbance is not None and (sw5 is Switch.up) != disturbance:
        raise ParameterError("--sw5", sw5.value, "conflicts with --"
                             + ("disturbance" if disturbance else "no-disturbance")
                             + " (SW5 up is the disturbance): give one of them")
    sw = tuple(s.value if s is not None else None for s in (sw1, sw2, sw3, sw4, sw5))
    from ev3drive.lab import resolve

    # the one resolution: the run's controller is the one its mode needs (the feedback for
    # closed-loop, C_OL for open-loop), from an option, the file, the lab or the default
    res = resolve(kind=None, kc=kc, km0=km0, tm0_s=tm0, to_s=to,
                  conditions={"vm_pct": vm, "sq_wave_freq_hz": freq, "thdot_ref_deg_s": thdot,
                              "ts_s": ts},
                  params=params, lab=lab, use_cwd_lab=True, allow_implausible=allow_implausible,
                  config={"mode": mode.value if mode else None, "switches": sw,
                          "lab": {"km": km, "tm_s": tm},
                          "sim": {"disturbance": disturbance, "duration_s": duration,
                                  "substeps": substeps, "delay_samples": delay},
                          "battery_v": battery_v, "mass_kg": mass_kg,
                          "preset": preset_name(preset)})
    config = res.config
    for n in res.notes:
        note(n)
    comp = rule = None
    if sync is not None:
        from ev3drive.validate.straight import sync_comparison, sync_gain

        kp, rule = sync_gain(sync, config)
        comp = sync_comparison(config, kp)
        result = comp.with_sync
        config = result.config
    else:
        result = simulate(config)
    formats = ("png", "svg") if svg else ("png",)
    with staged_output(out_path, owner="simulate") as stage, stopped_on_error():
        # matplotlib is imported only when figures are asked for; from the console they are
        # drawn by the figure processes (apps/figure_worker.py) while the CSV is written here
        n = processes()
        shares = [draw("sim:write_scopes", result, stage, formats, run=figures, part=k,
                       parts=n) for k in range(n)]
        if comp is not None:
            shares.append(draw("sim:write_sync_xy", comp.without, comp.with_sync, comp.kp,
                               stage / f"{result.stem}_sync_xy", formats, run=figures))
        written = list(result.write_csv(stage / f"{result.stem}.csv"))
        for share in shares:
            written += share.result() or []
    files = [str(out_path / p.name) for p in written]
    applied = [float(abs(result.command_pct[:, i]).max()) for i in (0, 1)]
    sync_doc = None if comp is None else comp.to_dict() | {
        "rule": None if rule is None else rule.to_dict()}
    if json_out:
        print_json({"summary": result.summary_json(), "sources": res.to_dict(),
                    "peak_applied_command_pct": {"left": applied[0], "right": applied[1]},
                    "files": files, "config": config.to_dict(),
                    **({"sync": sync_doc} if sync_doc is not None else {})})
        return
    s = result.summary
    say = out_console.print
    # the controller line names the one this mode runs
    shown = {"closed-loop": "kind", "open-loop": "kind"}.get(config.mode, "none")
    if config.mode == "open-loop" and res.kind == "closed-loop":
        lines = [ln for ln in res.lines(controllers="both", robot=True)
                 if not ln.startswith("controller:")]
    else:
        lines = res.lines(controllers=shown, robot=True)
    print_sources(lines)
    say(f"[bold]{config.mode}[/] run of {config.duration_s:g} s ({config.n_steps} samples at "
        f"Ts = {config.lab.ts_s * 1e3:g} ms)" + (", disturbance on" if config.disturbance else ""),
        soft_wrap=True)
    say(f"  final angles: left {result.angle_deg[-1, 0]:.0f} deg, right "
        f"{result.angle_deg[-1, 1]:.0f} deg", soft_wrap=True)
    say(f"  peak controller output (before rounding and the +/-100 % clamp): left "
        f"{s['max_abs_controller_left_pct']:.1f} %, right "
        f"{s['max_abs_controller_right_pct']:.1f} %", soft_wrap=True)
    say(f"  peak applied command (the CSV's command column): left {applied[0]:.0f} %, right "
        f"{applied[1]:.0f} %", soft_wrap=True)
    say(f"  robot at x = {s['final_x_m'] * 100:.1f} cm, y = {s['final_y_m'] * 100:.1f} cm, "
        f"heading {s['final_heading_deg']:+.1f} deg", soft_wrap=True)
    if comp is not None:
        for line in sync_lines(comp, rule):
            say("  " + escape(line), soft_wrap=True, highlight=False)
    for f in files:
        say(f"  wrote {escape(f)}", soft_wrap=True, highlight=False)


def sync_lines(comp: Any, rule: Any) -> list[str]:
    """What ``--sync`` did: the gain (and the rule's prediction), the path error before and
    after on the detailed robot."""
    how = "" if rule is None else (
        f" (auto: difference-loop stability headroom {100 * rule.stability_headroom:.1f} % over "
        f"the handout's box; linear straight run with motors {100 * rule.mismatch:g} % apart: "
        f"path error {rule.path_error_mm[0]:.3g} -> {rule.path_error_mm[1]:.3g} mm)")
    pe, hd = comp.path_error_mm, comp.final_heading_deg
    ad = comp.max_angle_difference_deg
    return [f"sync kp {comp.kp:.4g} %/deg{how}",
            f"path error (max |y|) without sync {pe[0]:.3g} mm -> with {pe[1]:.3g} mm; "
            f"final heading {hd[0]:+.3g} -> {hd[1]:+.3g} deg; largest wheel angle difference "
            f"{ad[0]:.0f} -> {ad[1]:.0f} deg"]
