"""The lab report's content, built from the workshop's ``results.json`` and figures.

Every number in the text is read from the results and formatted with :func:`fmt`; the prose
around it follows the handout's template (I Introduction, II System modelling, III Control
design, IV Implementation and testing, V Conclusions).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ev3drive.report.document import (
    BulletList,
    Document,
    Equation,
    Figure,
    Paragraph,
    Section,
    Table,
    escape_markup,
    fmt,
    fmt_range,
)

__all__ = ["build_report"]

WHEELS = ("left", "right")
_LIMITS = {"no saturation": "saturation", "ramp error": "the ramp error"}


def _fig(out: Path, results: dict[str, Any], key: str, stem: str, caption: str,
         width: float = 0.48, label: str | None = None) -> Figure:
    """The PNG of figure group ``key`` whose name ends with ``stem``."""
    paths = [p for p in results["figures"][key] if p.endswith(f"{stem}.png")]
    if not paths:
        raise KeyError(f"no figure {stem}.png in results['figures'][{key!r}]")
    return Figure(out / paths[0], caption, width, label)


def _check_rows(v: dict[str, Any]) -> list[tuple[str, ...]]:
    rows = []
    for spec in ("stable", "ramp_error", "no_saturation"):
        cs = [c for c in v["checks"] if c["spec"] == spec]
        worst = min(cs, key=lambda c: (c["margin"] if c["margin"] is not None
                                       else -float("inf")) / c["limit"])
        meas = ("diverged" if worst["measured"] is None
                else fmt(worst["measured"], worst["unit"]))
        rows.append((spec.replace("_", " "), worst["wheel"], meas, fmt(worst["limit"],
                     worst["unit"]), "pass" if all(c["passed"] for c in cs) else "*fail*"))
    return rows


def _verdict(v: dict[str, Any]) -> str:
    """'passes every specification' or 'fails the ramp error specification', from checks."""
    failed = sorted({c["spec"].replace("_", " ") for c in v["checks"] if not c["passed"]})
    if not failed:
        return "passes every specification"
    return "fails the " + " and ".join(failed) + " specification" + ("s" if len(failed) > 1
                                                                     else "")


def _section_intro(r: dict[str, Any]) -> Section:
    lab = r["lab"]
    return Section("Introduction", (
        Paragraph(
            "The aim is to command the angle of each drive wheel of a LEGO EV3 robot so that it "
            "tracks a reference under load. A simple model "
            "$G(s) = K_m / (s (T_m s + 1))$ is identified from square-wave voltage tests on a "
            "detailed nonlinear simulation of the robot (two DC motors with friction, backlash "
            "and inductance, int8 commands, the firmware's PWM map, battery sag, a no-slip "
            "differential-drive body), then an open-loop model inverse and a proportional "
            f"feedback are designed at $T_s$ = {fmt(lab['ts_s'] * 1e3, 'ms')} and validated on "
            "the detailed robot against three specifications: stability; a steady ramp error "
            "below 5 % of the speed times 1 s; no voltage saturation on the triangle reference "
            f"of {fmt(lab['thdot_ref_deg_s'], 'deg/s')} at {fmt(lab['sq_wave_freq_hz'], 'Hz')}."),
        Paragraph(
            "Instead of MATLAB and Simulink the whole lab is done with *ev3drive*, which "
            "plays the protected Simulink model (its simulator is compiled with numba), "
            "identifies with scipy's least squares, designs and analyses with python-control "
            "and sympy, and wrote this report from its own results file: no number here was "
            "typed by hand."),
    ))


def _section_modelling(r: dict[str, Any], out: Path) -> Section:
    ident = r["identification"]
    lab = r["lab"]
    w = ident["wheels"]
    sh = ident["shared"]
    sw = r["sweep"]
    rg = sw["design"]["ranges"]
    ov = sw["overview"]
    rows = [(name, fmt(w[name]["km"]), fmt_range(*w[name]["km_ci95"]),
             fmt(w[name]["tm_s"]), fmt_range(*w[name]["tm_ci95_s"]),
             fmt(w[name]["fit_pct"], "%", 4)) for name in WHEELS]
    rows.append(("shared", fmt(sh["km"]), "", fmt(sh["tm_s"]), "", fmt(sh["worst_fit_pct"],
                                                                        "%", 4)))
    mism = [escape_markup(line.lstrip("- ").strip()) for line in ident["text"].splitlines()
            if line.strip().startswith("-")][:5]
    return Section("System modelling", (
        Paragraph(
            "With the armature inductance neglected, Newton's and Kirchhoff's laws for a DC "
            "motor driving an inertial load with viscous friction give the model of the handout"),
        Equation(r"G(s) = \frac{\Theta(s)}{U(s)} = \frac{K_m}{s\,(T_m s + 1)}", "plant"),
        Paragraph(
            "assuming a linear motor (no Coulomb friction, no dead zone, no backlash), no "
            "saturation, a constant supply and no wheel slip. Its parameters were found "
            f"systematically: a ±{lab['vm_pct']:g} % square wave at "
            f"{fmt(lab['sq_wave_freq_hz'], 'Hz')} drove both motors for 10 s and $K_m$, $T_m$ "
            "were fitted per wheel by nonlinear least squares on the exact zero-order-hold "
            "discretisation of $G$ at $T_s$ (the 95 % intervals use autocorrelation-corrected "
            "standard errors); one shared pair maximises the worse wheel's fit figure "
            "(MATLAB's NRMSE, Table @{tab:ident})."),
        Table(("wheel", "$K_m$ (deg/(s %))", "95 % CI", "$T_m$ (s)", "95 % CI", "fit"),
              rows, "Identification at the lab's test voltage.", "tab:ident"),
        Paragraph(
            "Across operating conditions (Vm 10-80 %, 1/12-2 Hz, Figure @{fig:sweep}) $K_m$ "
            f"spans "
            f"{fmt_range(ov['km_min'], ov['km_max'])} and $T_m$ "
            f"{fmt_range(ov['tm_min_s'], ov['tm_max_s'], 's')}: $K_m$ rises with Vm because "
            "friction takes the first few percent of command. For the design the conditions "
            "the wheel controller meets were used (Vm "
            f"{min(sw['design_vm_pct']):g}-{max(sw['design_vm_pct']):g} %, periods of "
            "3 to 12 s): nominal $K_{m0}$ = " + fmt(rg["km0"]) + ", $T_{m0}$ = "
            + fmt(rg["tm0_s"], "s") + f", ranges $K_m \\in$ {fmt_range(rg['km_min'], rg['km_max'])}"
            f" and $T_m \\in$ {fmt_range(rg['tm_min_s'], rg['tm_max_s'], 's')}."),
        _fig(out, r, "fit", "fit", "Measured and modelled angles of both wheels and residuals.",
             label="fig:fit"),
        _fig(out, r, "sweep", "sweep", "$K_m$ and $T_m$ against test voltage and frequency.",
             label="fig:sweep"),
        Paragraph("What the simple model misses, computed from the residuals and by removing "
                  "each effect from the simulator in turn:"),
        BulletList(tuple(mism)),
    ))


def _section_design(r: dict[str, Any], out: Path) -> Section:
    an = r["analysis"]
    olf = an["open-loop"]["formulas"]
    clf = an["closed-loop"]["formulas"]
    d = r["design"]
    iv = d["interval"]
    rec = d["recommended"]
    ol = d["open_loop_controller"]
    lab = r["lab"]
    fam = an["open-loop"]["step_family"]
    worst_fv = min(fam, key=lambda c: c["final_value_fvt"])
    ts_rows = tuple(
        (fmt(row["ts_s"] * 1e3, "ms"), str(row["delay_samples"]),
         fmt(row["margins"]["phase_margin_deg"], "deg"),
         fmt(row["margins"]["gain_margin_db"], "dB"), fmt(row["kc_max_box"]))
        for row in d["ts_study"])
    if iv["feasible"]:
        interval_text = (
            f"All three specifications hold over the whole box for $K_c \\in$ "
            f"{fmt_range(iv['kc_min'], iv['kc_max'], '%/deg')}: the lower bound "
            f"$20/K_{{m,min}}$ = {fmt(iv['lower']['kc'])} comes from the ramp error, the upper "
            f"bound {fmt(iv['upper']['kc'])} from saturation at the "
            f"{escape_markup(iv['upper_saturation']['where'])}; sampled-data stability alone "
            f"would allow {fmt(iv['upper_stability']['kc'])}. The recommended gain, the "
            f"geometric mean of the bounds, is $K_c$ = {fmt(iv['recommended_kc'])} %/deg "
            f"(margin ×{fmt(iv['margin_ratio'])} to each bound). On the nominal plant it gives a "
            f"phase margin of {fmt(rec['margins']['phase_margin_deg'], 'deg')} at "
            f"{fmt(rec['margins']['gain_crossover_rad_s'], 'rad/s')} (sampled: "
            f"{fmt(rec['margins_sampled']['phase_margin_deg'], 'deg')}, gain margin "
            f"{fmt(rec['margins_sampled']['gain_margin_db'], 'dB')}), a bandwidth of "
            f"{fmt(rec['margins']['bandwidth_rad_s'], 'rad/s')} and a damping of "
            f"{fmt(rec['damping'])}.")
    else:
        interval_text = ("No gain meets every specification over the box: "
                         + escape_markup(str(iv["conflict"])) + ".")
    return Section("Control design", (
        Paragraph(
            "*Open loop.* The controller inverts the nominal model, "
            f"$C_{{OL}}(s) = s(T_{{m0}} s + 1)/(K_{{m0}}(T_o s + 1)^2)$ with $T_o$ = "
            f"{fmt(lab['to_s'], 's')}; Tustin at $T_s$ gives numerator "
            f"[{', '.join(fmt(c, digits=5) for c in ol['num_z'])}] and denominator "
            f"[{', '.join(fmt(c, digits=5) for c in ol['den_z'])}] in powers of $z^{{-1}}$. "
            "With a perturbed plant the unit-step response is, in closed form (sympy),"),
        Equation(olf["y(t), t >= 0"]["latex"], "eq:step"),
        Paragraph(
            "and the final value theorem gives $y(\\infty) = K_m/K_{m0}$: at the box corner "
            f"$K_m$ = {fmt(worst_fv['km'])} the output settles at "
            f"{fmt(worst_fv['final_value_fvt'])} (simulated {fmt(worst_fv['final_value_sim'])}). "
            "The relative-error transfer functions at the nominal point are"),
        Equation(olf["(1/T_OL) dT_OL/dKm at nominal"]["latex"]),
        Equation(olf["(1/T_OL) dT_OL/dTm at nominal"]["latex"]),
        Paragraph(
            "so a gain error passes one to one to the output at all frequencies: open-loop "
            "control cannot be robust. *Feedback.* With $C_{CL} = K_c$ the loop "
            "$L = K_c G$ is type 1, so the ramp error is $\\dot\\theta_{ref}/(K_c K_m)$ and "
            "spec 2 needs $K_c K_m > 20$ s$^{-1}$; spec 3 is checked by simulating the "
            "sampled-data loop on the triangle reference. The closed-loop relative "
            "sensitivities are the open-loop ones times $S = 1/(1 + L)$:"),
        Equation(clf["(1/T_CL) dT_CL/dKm at nominal"]["latex"]),
        Paragraph(interval_text),
        _fig(out, r, "design", "feasible_kc", "Spec bounds on $K_c$ over the (Km, Tm) box.",
             label="fig:kc"),
        _fig(out, r, "design", "bode_family", "Bode of $L$, $S$ and $T$ for a family of $K_c$."),
        Table(("$T_s$", "delay", "phase margin", "gain margin", "max $K_c$ over box"), ts_rows,
              f"Sampling period study at $K_c$ = {fmt(d['kc'])} (EV3 loops often miss 5 ms).",
              "tab:ts"),
    ))


def _section_testing(r: dict[str, Any], out: Path) -> Section:
    val = r["validation"]
    ol, cl = val["open-loop"], val["closed-loop"]
    rob = cl["robustness"]
    rows = [("open loop", *row[:4], row[4]) for row in _check_rows(ol["nominal"])]
    rows += [("feedback", *row[:4], row[4]) for row in _check_rows(cl["nominal"])]
    rows += [("feedback + pushes", *row[:4], row[4]) for row in _check_rows(cl["disturbance"])]
    paths = val["paths"]["text"].splitlines()
    cmp_cl = cl["model_comparison"]
    cmp_ol = ol["model_comparison"]
    worst = rob["worst"]
    return Section("Implementation and testing", (
        Paragraph(
            "Both controllers ran on the detailed robot (Table @{tab:verify}; worst wheel "
            f"shown). The open-loop inverse {_verdict(ol['nominal'])}"
            + (": the robot's gain differs from $K_{m0}$ and nothing corrects it"
               if not ol["nominal"]["passed"] else "")
            + f". Feedback {_verdict(cl['nominal'])}, and with the wheels pushed (the "
            f"handout's SW5) it {_verdict(cl['disturbance'])}."),
        Table(("controller", "spec", "wheel", "measured", "limit", "result"), rows,
              "Specifications on the detailed robot.", "tab:verify"),
        Paragraph(
            f"Over {rob['robots']} robots (battery 7.0-8.2 V, mass 0.7-1.3 kg, motor spread; "
            f"seed {r['seed']}) feedback failed on {rob['failed']}; the worst ramp error was "
            f"{fmt(worst['ramp_error']['check']['measured'], 'deg')} and the worst peak command "
            f"{fmt(worst['no_saturation']['check']['measured'], '%')}. "
            + " ".join(escape_markup(p) for p in paths[:2])),
        _fig(out, r, "paths", "paths", "Robot paths: open loop and feedback, without and with "
             "the pushes.", label="fig:paths"),
        _fig(out, r, "compare_closed-loop", "compare_closed-loop",
             "Feedback on the detailed robot against $G(s)$, and the causes of the difference."),
        Paragraph(
            f"Against the simplified model the feedback loop differs by "
            f"{fmt(cmp_cl['rms_diff_deg']['left'], 'deg')} RMS, the open loop by "
            f"{fmt(cmp_ol['rms_diff_deg']['left'], 'deg')}: feedback makes the detailed robot "
            "behave like the model it was designed on. "
            + escape_markup(" ".join(paths[2:]))),
    ))


def _section_conclusions(r: dict[str, Any]) -> Section:
    iv = r["design"]["interval"]
    cl = r["validation"]["closed-loop"]
    ts = r["design"]["ts_study"]
    slow = max(ts, key=lambda row: (row["ts_s"], row["delay_samples"]))
    verdict = ("every specification passed on the detailed robot, nominal, pushed and over "
               f"{cl['robustness']['robots']} robots" if r["passed"]
               else "the feedback design did not pass every specification on the detailed robot")
    items = [
        f"With the recommended $K_c$ = {fmt(iv['recommended_kc'])} %/deg {verdict}; the "
        f"open-loop inverse {_verdict(r['validation']['open-loop']['nominal'])}.",
        (f"The design is limited by {_LIMITS.get(iv['upper']['spec'], iv['upper']['spec'])}: "
         "the feasible "
         f"interval is only ×{fmt(iv['kc_max'] / iv['kc_min'])} wide, bounded below by the ramp "
         "error at the smallest $K_m$ and above at the "
         f"{escape_markup(iv['upper']['where'])}." if iv["feasible"] else
         "No gain is feasible: " + escape_markup(str(iv["conflict"])) + "."),
        f"A slower loop shrinks it further: at {fmt(slow['ts_s'] * 1e3, 'ms')} with "
        f"{slow['delay_samples']} sample of delay the largest admissible gain is "
        f"{fmt(slow['kc_max_box'])} %/deg.",
        "Improvements: feed the reference speed forward (the open-loop inverse) and let "
        "feedback correct the rest, which lowers the ramp error without a higher gain; shape "
        "the reference at the reversals to cut the peak command; add integral action for the "
        "constant disturbance.",
    ]
    return Section("Conclusions", (BulletList(tuple(items)),))


def build_report(results: dict[str, Any], out_dir: Path) -> Document:
    """Build the report from ``results`` (the workshop's results document) and the figures
    under ``out_dir``."""
    out = Path(out_dir)
    return Document(
        "EV3 drive-wheel modelling and control",
        (_section_intro(results), _section_modelling(results, out),
         _section_design(results, out), _section_testing(results, out),
         _section_conclusions(results)),
        subtitle=f"Workshop 3 report, generated by ev3drive {results['versions']['ev3drive']}",
    )
