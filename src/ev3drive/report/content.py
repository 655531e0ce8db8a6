"""The lab report's content, built from the workshop's ``results.json`` and figures.

Every number in the text is read from the results through :class:`Sources`, which formats it
with :func:`fmt` and records the key it came from (``Document.sources``; the tests check that
every number the report prints has one). The prose follows the handout's template (I
Introduction, II System modelling, III Control design, IV Implementation and testing, V
Conclusions) and its sections 2-4 item by item; the figures are the print-sized ones of
:mod:`ev3drive.plots.paper` (``results["report_figures"]``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
)
from ev3drive.specs.judge import SPEC_TITLES

__all__ = ["build_report", "Sources", "REPORT_META_KEYS", "HANDOUT_ITEMS", "handout_map"]

WHEELS = ("left", "right")
#: The title-block keys (``ev3drive workshop --author/--group/--date``, or a TOML ``[report]``).
REPORT_META_KEYS = ("author", "group", "date")
_SPEC_NAMES = {"stable": "stability", "ramp_error": "ramp error",
               "no_saturation": "no saturation"}
_CONDITION_TEXT = {"as designed": "as designed", "one sample of delay": "one sample of delay",
                   "1-deg encoder, int8 command": "whole-degree encoder, whole-% command"}

#: What the handout asks for, and the labels of the report's blocks that answer it
#: (:func:`handout_map` resolves them to "Figure 3, Table 1"; the README's table is its output).
HANDOUT_ITEMS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("2: Km, Tm of both motors from voltage tests", ("tab:ident", "fig:fit")),
    ("2: parameter ranges across operating conditions", ("fig:sweep",)),
    ("2, II: behaviour the simple model does not capture", ("sec:II", "sec:IV")),
    ("3.1: analytic step response with perturbed Km, Tm", ("eq:step", "fig:olstep")),
    ("3.1: final value theorem, justified by simulation", ("fig:olstep",)),
    ("3.1: relative-error transfer functions of T_OL", ("eq:olkm", "eq:oltm", "fig:sens")),
    ("3.1: open loop on the robot: XY path, SW5 pushes", ("tab:verify", "fig:cmp",
                                                          "fig:paths")),
    ("3.2: Kc meeting the specs over the parameter ranges", ("fig:headroom", "tab:head")),
    ("3.2: Bode of the loop and the sensitivity against Kc", ("fig:bode",)),
    ("3.2: root locus", ("fig:rl",)),
    ("3.2: simulated closed-loop response", ("fig:cllin",)),
    ("3.2: feedback on the robot: XY path, SW5 pushes", ("tab:verify", "fig:verify",
                                                         "fig:paths")),
    ("3.2: relative-error transfer functions of T_CL vs T_OL", ("eq:clkm", "eq:cltm",
                                                                 "fig:sens")),
    ("IV: specifications validated on the detailed robot", ("tab:verify", "fig:verify")),
    ("IV: detailed robot against G(s)", ("fig:cmp",)),
    ("V: directions for improving the design", ("sec:V",)),
    ("(beyond the handout) sampling period and delay", ("tab:ts",)),
)


def handout_map(doc: Document) -> list[tuple[str, str]]:
    """``(handout item, "Figure 3, Table 1")`` for every :data:`HANDOUT_ITEMS` entry."""
    from ev3drive.report.document import number_labels

    nums = number_labels(doc)
    kinds = {"fig": "Figure", "tab": "Table", "eq": "Equation"}
    out = []
    for item, labels in HANDOUT_ITEMS:
        where = []
        for lab in labels:
            if lab.startswith("sec:"):
                where.append(f"Section {lab[4:]}")
                continue
            kind = kinds.get(lab.split(":")[0], "Equation")
            if lab not in nums:
                raise KeyError(f"handout item {item!r}: no block labelled {lab!r}")
            where.append(f"{kind} {nums[lab]}")
        out.append((item, ", ".join(where)))
    return out


class Sources:
    """Read values from the results and format them, recording where each came from.

    Parameters
    ----------
    results : dict
        The workshop's results document.
    """

    def __init__(self, results: dict[str, Any]) -> None:
        self.results = results
        self.used: list[tuple[str, str]] = []

    def get(self, *path: str | int) -> Any:
        """The value at ``path`` (keys and list indexes)."""
        v: Any = self.results
        for p in path:
            v = v[p]
        return v

    def num(self, *path: str | int, unit: str = "", digits: int = 3, scale: float = 1.0) -> str:
        """``fmt(value * scale, unit, digits)``, recorded under ``path``."""
        v = self.get(*path)
        text = fmt(None if v is None else float(v) * scale, unit, digits)
        self.used.append(("/".join(map(str, path)), text))
        return text

    def count(self, *path: str | int) -> str:
        """A whole number at ``path`` (robots, samples), recorded under ``path``."""
        v = self.get(*path)
        text = "n/a" if v is None else str(int(v))
        self.used.append(("/".join(map(str, path)), text))
        return text

    def pct(self, *path: str | int, digits: int = 3) -> str:
        """A fraction at ``path`` as a percentage."""
        return self.num(*path, unit="%", digits=digits, scale=100.0)

    def rng(self, lo: Sequence[str | int], hi: Sequence[str | int], unit: str = "",
            digits: int = 3) -> str:
        """``[lo, hi] unit``."""
        a, b = self.num(*lo, digits=digits), self.num(*hi, digits=digits)
        return f"[{a}, {b}]\u00a0{unit}" if unit else f"[{a}, {b}]"

    def text(self, *path: str | int) -> str:
        """A string from the results (numbers inside it are sourced by the string)."""
        v = str(self.get(*path))
        self.used.append(("/".join(map(str, path)), v))
        return escape_markup(v)

    def value(self, label: str, v: float, unit: str = "", digits: int = 3) -> str:
        """A number derived here from sourced ones (a ratio, a difference); ``label`` says how."""
        text = fmt(v, unit, digits)
        self.used.append((label, text))
        return text


def _paper(out: Path, r: dict[str, Any], key: str, caption: str, label: str) -> Figure:
    """The print-sized figure ``key`` (``results["report_figures"]``)."""
    rel = r["report_figures"][key]
    return Figure(out / rel, caption, 1.0, label)


def _sentences(text: str, n: int) -> str:
    """The first ``n`` sentences of ``text`` (split at ". " followed by a capital)."""
    import re

    parts = re.split(r"(?<=\.) (?=[A-Z])", text)
    return " ".join(parts[:n])


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


# --- I -------------------------------------------------------------------------------------------

def _section_intro(s: Sources) -> Section:
    return Section("Introduction", (
        Paragraph(
            "The aim is to command the angle of each drive wheel of a LEGO EV3 robot so that it "
            "tracks a reference under load. A simple model $G(s) = K_m / (s (T_m s + 1))$ "
            "(motor angle in deg per % of command) is identified from voltage tests, an "
            "open-loop model inverse and a proportional feedback are designed on it, and both "
            "are validated on a detailed nonlinear robot against the handout's three "
            "specifications: (1) stability; (2) a steady error on a ramp reference below "
            f"{s.pct('design', 'specs', 'ramp_error_frac', digits=1)} of the speed times 1 s; "
            "(3) no "
            "voltage saturation (command within ±"
            f"{s.num('design', 'specs', 'u_limit_pct', unit='%')}) on a triangle reference of "
            f"{s.num('lab', 'thdot_ref_deg_s', unit='deg/s')} at "
            f"{s.num('lab', 'sq_wave_freq_hz', unit='Hz')}; the controller runs every "
            f"$T_s$ = {s.num('lab', 'ts_s', unit='ms', scale=1e3)}."),
        Paragraph(
            "The lab's MATLAB and Simulink roles are played by the open-source toolkit "
            "*ev3drive*: its compiled simulator of the two motors (friction, gear backlash, "
            "inductance, battery sag, whole-percent (int8) commands, whole-degree encoders, a "
            "differential-drive body with the SW5 pushes) stands in for the protected Simulink "
            "model; scipy fits the model, python-control and sympy do the design and analysis, "
            "and this report was written from the run's results file, so no number was typed "
            "by hand."),
    ))


# --- II ------------------------------------------------------------------------------------------

def _section_modelling(s: Sources, r: dict[str, Any], out: Path) -> Section:
    w = ("identification", "wheels")
    rows = [(name, s.num(*w, name, "km"), s.rng((*w, name, "km_ci95", 0),
                                                (*w, name, "km_ci95", 1)),
             s.num(*w, name, "tm_s"), s.rng((*w, name, "tm_ci95_s", 0),
                                             (*w, name, "tm_ci95_s", 1)),
             s.num(*w, name, "fit_pct", unit="%", digits=4)) for name in WHEELS]
    rows.append(("shared", s.num("identification", "shared", "km"), "",
                 s.num("identification", "shared", "tm_s"), "",
                 s.num("identification", "shared", "worst_fit_pct", unit="%", digits=4)))
    dv = s.get("sweep", "design_vm_pct")
    ov, rg = ("sweep", "overview"), ("sweep", "design", "ranges")
    mism = [escape_markup(line.lstrip("- ").strip())
            for line in r["identification"]["text"].splitlines()
            if line.strip().startswith("-")]
    s.used.append(("identification/text", r["identification"]["text"]))
    keep = [_sentences(m, 2) for m in mism
            if m.startswith(("reversals", "dead zone", "left/right"))]
    return Section("System modelling", (
        Paragraph(
            "Neglecting the armature inductance, Newton's and Kirchhoff's laws for a DC motor "
            "driving an inertia with viscous friction give the handout's model"),
        Equation(r"G(s) = \frac{\Theta(s)}{U(s)} = \frac{K_m}{s\,(T_m s + 1)}", "plant"),
        Paragraph(
            "which also assumes no Coulomb friction, dead zone or backlash, no saturation, a "
            "constant supply and no wheel slip. Instead of trial and error, a ±"
            f"{s.num('lab', 'vm_pct', unit='%', digits=2)} square wave at "
            f"{s.num('lab', 'sq_wave_freq_hz', unit='Hz')} drove both motors for "
            f"{s.num('protocol', 'ident_test_duration_s', unit='s', digits=2)} and "
            "$K_m$, $T_m$ were fitted per wheel by nonlinear least squares on the exact "
            "zero-order-hold discretisation of $G$ at $T_s$. Table @{tab:ident} gives 95 % "
            "confidence intervals (from autocorrelation-corrected standard errors) and the fit "
            "figure, MATLAB's normalised RMS error measure: 100 % means the model reproduces "
            "the measured angle exactly, 0 % no better than its mean. The shared pair "
            "maximises the worse wheel's fit, as the handout asks for one model matching both "
            "motors equally well (Figure @{fig:fit})."),
        Table(("wheel", "$K_m$ (deg/(s %))", "95 % CI", "$T_m$ (s)", "95 % CI", "fit"),
              rows, "Identification at the lab's test voltage.", "tab:ident"),
        Paragraph(
            f"Repeating the test at Vm {s.num('sweep', 'design_vm_pct', 0, digits=2)} to "
            f"{s.num('sweep', 'design_vm_pct', len(dv) - 1, unit='%', digits=2)} and square-wave "
            f"frequencies {s.num('sweep', 'design_freq_hz', 0, digits=2)} to "
            f"{s.num('sweep', 'design_freq_hz', -1, digits=2, unit='Hz')}, the conditions the "
            "wheel controller meets, gives the ranges $K_m \\in$ "
            f"{s.rng((*rg, 'km_min'), (*rg, 'km_max'))} and $T_m \\in$ "
            f"{s.rng((*rg, 'tm_min_s'), (*rg, 'tm_max_s'), 's')} (Figure @{{fig:sweep}}) and "
            f"the nominal $K_{{m0}}$ = {s.num(*rg, 'km0')}, $T_{{m0}}$ = "
            f"{s.num(*rg, 'tm0_s', unit='s')} (medians over the tests). $K_m$ rises with Vm "
            "because friction takes the first few percent of every command. Wider conditions "
            f"(Vm down to {s.num('protocol', 'overview_vm_pct', 0, unit='%', digits=2)}, up to "
            f"{s.num('protocol', 'overview_freq_hz', -1, unit='Hz', digits=2)}) spread $K_m$ "
            "over "
            f"{s.rng((*ov, 'km_min'), (*ov, 'km_max'))}: there friction dominates and no "
            "single gain could be certified, so they were left out of the design box."),
        _paper(out, r, "fit", "Test at the lab's voltage: measured angles and the fitted "
               "$G(s)$ (top), residuals (bottom).", "fig:fit"),
        _paper(out, r, "sweep", "$K_m$, $T_m$ against test voltage; grey: the design ranges, "
               "dashed: nominal.", "fig:sweep"),
        Paragraph("What the simple model misses, from the residuals and by removing each "
                  "effect from the simulator in turn:"),
        BulletList(tuple(keep)),
    ))


# --- III -----------------------------------------------------------------------------------------

def _interval_text(s: Sources) -> str:
    iv = ("design", "interval")
    if not s.get(*iv, "feasible"):
        return ("No gain meets every specification over the box: " + s.text(*iv, "conflict")
                + ". A smaller box (more consistent tests), a faster loop or a controller "
                "with integral action or feedforward would be needed.")
    return (
        "All three specifications hold over the whole box for $K_c \\in$ "
        f"{s.rng((*iv, 'kc_min'), (*iv, 'kc_max'), '%/deg')}: the lower bound "
        "$20/K_{m,min}$ comes from the ramp error at the weakest motor, the upper bound from "
        f"saturation at the {s.text(*iv, 'upper_saturation', 'where')}; sampled-data "
        f"stability alone would allow {s.num(*iv, 'upper_stability', 'kc')} (Figures "
        "@{fig:rl}, @{fig:headroom}).")


def _section_design(s: Sources, r: dict[str, Any], out: Path) -> Section:
    an = r["analysis"]
    olf = an["open-loop"]["formulas"]
    clf = an["closed-loop"]["formulas"]
    fam = an["open-loop"]["step_family"]
    iw = min(range(len(fam)), key=lambda i: fam[i]["final_value_fvt"])
    feasible = bool(s.get("design", "interval", "feasible"))
    blocks: list[Any] = [
        Paragraph(
            "*Open loop.* The controller inverts the nominal model, "
            "$C_{OL}(s) = s(T_{m0} s + 1)/(K_{m0}(T_o s + 1)^2)$ with the roll-off $T_o$ = "
            f"{s.num('lab', 'to_s', unit='s')}, so that $G C_{{OL}} = 1/(T_o s + 1)^2$ when "
            "the plant is nominal. Tustin at $T_s$ gives the difference equation with "
            "numerator ["
            + ", ".join(s.num("design", "open_loop_controller", "num_z", i, digits=5)
                        for i in range(len(s.get("design", "open_loop_controller", "num_z"))))
            + "] and denominator ["
            + ", ".join(s.num("design", "open_loop_controller", "den_z", i, digits=5)
                        for i in range(len(s.get("design", "open_loop_controller", "den_z"))))
            + "] in powers of $z^{-1}$. With a perturbed plant ($K_m$, $T_m$ instead of "
            "$K_{m0}$, $T_{m0}$) the unit-step response is, in closed form (sympy),"),
        Equation(olf["y(t), t >= 0"]["latex"], "eq:step"),
        Paragraph(
            "and the final value theorem gives $y(\\infty) = K_m/K_{m0}$: at the weakest motor "
            f"of the box ($K_m$ = {s.num('analysis', 'open-loop', 'step_family', iw, 'km')}) "
            "the output settles at "
            f"{s.num('analysis', 'open-loop', 'step_family', iw, 'final_value_fvt')} of the "
            "step, and the sampled-data simulation agrees to four digits ("
            f"{s.num('analysis', 'open-loop', 'step_family', iw, 'final_value_sampled', digits=4)}"
            ", Figure @{fig:olstep}). The relative-error transfer functions at the nominal point "
            "are"),
        Equation(olf["(1/T_OL) dT_OL/dKm at nominal"]["latex"], "eq:olkm"),
        Equation(olf["(1/T_OL) dT_OL/dTm at nominal"]["latex"], "eq:oltm"),
        Paragraph(
            "so a relative gain error reaches the output one to one at every frequency and "
            "nothing corrects it: open-loop control cannot be robust. *Feedback.* With "
            "$C_{CL} = K_c$ the loop $L = K_c G$ has one integrator, so a ramp of speed "
            "$\\dot\\theta_{ref}$ leaves the steady error $\\dot\\theta_{ref}/(K_c K_m)$ (final "
            "value theorem; unchanged by sampling and delay) and spec 2 needs "
            "$K_c K_m > 20$ s$^{-1}$; spec 3 is checked by simulating the sampled-data loop on "
            "the triangle, and spec 1 by its poles. The closed-loop relative sensitivities are "
            "the open-loop ones times $S = 1/(1 + L)$, small at low frequency:"),
        Equation(clf["(1/T_CL) dT_CL/dKm at nominal"]["latex"], "eq:clkm"),
        Equation(clf["(1/T_CL) dT_CL/dTm at nominal"]["latex"], "eq:cltm"),
        _paper(out, r, "ol_steps", "Open-loop step responses over the box: closed form "
               "(lines), sampled-data simulation (dots).", "fig:olstep"),
        _paper(out, r, "sensitivity", "Relative sensitivity to $K_m$ and $T_m$: open loop "
               "(solid) against feedback (dashed).", "fig:sens"),
        Paragraph(_interval_text(s)),
    ]
    if feasible:
        iv = ("design", "interval")
        hd = ("design", "headroom")
        rows = []
        for i, h in enumerate(s.get(*hd)):
            rows.append((_CONDITION_TEXT.get(h["condition"], escape_markup(h["condition"])),
                         s.pct(*hd, i, "ramp"), s.pct(*hd, i, "saturation"),
                         s.pct(*hd, i, "stability")))
        delayed = s.get(*hd, 1)
        blocks += [
            Paragraph(
                "*Choice of $K_c$.* For each spec the headroom is how far the worst point of "
                "the box is from its limit, as a fraction of the limit: $1 - K_{c,min}/K_c$ "
                "for the ramp error (also the relative drop of $K_m$ below the box that the "
                "gain tolerates), $1 - \\max|u|/100\\,\\%$ for saturation and "
                "$1 - K_c/K_{c,stab}$ for stability. The recommended gain maximises the "
                f"smallest headroom: $K_c$ = {s.num(*iv, 'recommended_kc')} %/deg leaves "
                f"{s.pct(*hd, 0, 'smallest')} on both the ramp error and saturation (Table "
                "@{tab:head}); the geometric mean of the bounds would leave more on the ramp "
                "error but less on saturation, because the peak command grows about linearly "
                "with $K_c$ while the ramp error falls like $1/K_c$. One sample of "
                f"computation delay cuts the saturation headroom to "
                f"{s.pct(*hd, 1, 'saturation')}"
                + (" and so breaks the design" if delayed["saturation"] < 0 else "")
                + "; the encoder's whole degrees and the whole-percent command change little."),
            Table(("condition", "ramp error", "saturation", "stability"), rows,
                  f"Worst-case headroom over the box at $K_c$ = "
                  f"{s.num(*iv, 'recommended_kc')}.", "tab:head"),
        ]
    blocks += [
        _paper(out, r, "root_locus", "Root locus of $K_c G$ at the nominal plant: feasible "
               "gains thick, chosen poles as squares.", "fig:rl"),
        _paper(out, r, "headroom", "Worst headroom of each spec over the box against $K_c$; "
               "shaded: all specs met.", "fig:headroom"),
    ]
    rec = ("design", "recommended")
    if feasible:
        blocks.append(Paragraph(
            "On the nominal plant the chosen gain gives a phase margin of "
            f"{s.num(*rec, 'margins', 'phase_margin_deg', unit='deg')} at "
            f"{s.num(*rec, 'margins', 'gain_crossover_rad_s', unit='rad/s')} (with sampling: "
            f"{s.num(*rec, 'margins_sampled', 'phase_margin_deg', unit='deg')}), a gain "
            f"margin of {s.num(*rec, 'margins_sampled', 'gain_margin_db', unit='dB')} (from "
            "sampling alone: the continuous loop never reaches -180 deg), a closed-loop "
            f"bandwidth of {s.num(*rec, 'margins', 'bandwidth_rad_s', unit='rad/s')} and a "
            f"damping ratio of {s.num(*rec, 'damping')} (Figure @{{fig:bode}}: a larger $K_c$ "
            "raises $|L|$, not its phase, and so moves the crossover to where the phase is "
            "lower and the peak of $|S|$ higher). Simulating the linear loop on the triangle "
            "at the four corners of the box (Figure @{fig:cllin}) shows the command within "
            f"±{s.num('design', 'specs', 'u_limit_pct', unit='%')} and the steady error on "
            "each ramp of the triangle within the limit of spec 2 ("
            f"{s.num('design', 'specs', 'ramp_error_limit_deg', unit='deg')}); the brief "
            "excursions at the reversals are not ramps and do not count."))
    blocks += [
        _paper(out, r, "bode", "Bode of $L = K_c G$ (sampled) and of $S = 1/(1+L)$ for a "
               "family of gains; the phase does not depend on $K_c$.", "fig:bode"),
        _paper(out, r, "cl_linear", "Linear sampled-data loop at the box corners on the "
               "triangle: command and tracking error, with the limits.", "fig:cllin"),
    ]
    blocks += _ts_blocks(s)
    return Section("Control design", tuple(blocks))


def _infeasible_ts_rows(s: Sources) -> list[int]:
    """Rows of the Ts study where no Kc is feasible (``Kc_max`` over the box <= ``Kc_min``)."""
    kc_min = float(s.get("design", "interval", "kc_min"))
    return [i for i, row in enumerate(s.get("design", "ts_study"))
            if row["kc_max_box"] is None or row["kc_max_box"] <= kc_min]


def _on_brick_sentence(s: Sources) -> str:
    """The feedback design on the detailed robot under on-brick loop timing (jitter, gaps)."""
    base = ("validation", "closed-loop", "on_brick_timing")
    if "on_brick_timing" not in s.get("validation", "closed-loop"):
        return ""  # results written before the check existed
    checks = s.get(*base, "checks")

    def worst(spec: str) -> int:
        rows = [i for i, c in enumerate(checks) if c["spec"] == spec]
        return max(rows, key=lambda i: (checks[i]["measured"] is None,
                                        checks[i]["measured"] or 0.0))

    tm = (*base, "timing")
    when = (f" Under on-brick timing on the detailed robot (loop passes of "
            f"{s.num(*tm, 'mean_ms', unit='ms', digits=2)} $\\pm$ "
            f"{s.num(*tm, 'sd_ms', unit='ms', digits=1)}, "
            f"{s.num(*tm, 'gap_prob', unit='%', scale=100, digits=1)} of them "
            f"{s.num(*tm, 'gap_ms', unit='ms')} gaps, as Python loops on the brick run)")
    failed = [c for c in checks if c["status"] != "pass"]
    if not failed:
        r, u = worst("ramp_error"), worst("no_saturation")
        return (when + f" the recommended gain passes every specification: ramp error "
                f"{s.num(*base, 'checks', r, 'measured', unit='deg')} (limit "
                f"{s.num(*base, 'checks', r, 'limit', unit='deg')}), peak controller output "
                f"{s.num(*base, 'checks', u, 'measured', unit='%')}.")
    parts = []
    for spec in ("stable", "ramp_error", "no_saturation"):
        if any(c["spec"] == spec and c["status"] != "pass" for c in checks):
            i = worst(spec)
            unit = {"stable": "reversals", "ramp_error": "deg", "no_saturation": "%"}[spec]
            what = {"stable": "", "ramp_error": "ramp error ",
                    "no_saturation": "peak controller output "}[spec]
            parts.append(f"{SPEC_TITLES[spec]} ({what}"
                         f"{s.num(*base, 'checks', i, 'measured', unit=unit)})")
    return (when + " the recommended gain fails " + ", ".join(parts) + ": while the reference "
            "moves, a gap lets the error grow unchecked, so the program on the brick must keep "
            "its loop free of such gaps, or the gain be lowered.")


def _ts_blocks(s: Sources) -> list[Any]:
    ts = s.get("design", "ts_study")
    bad = _infeasible_ts_rows(s)
    rows = []
    for i, row in enumerate(ts):
        ok = i not in bad
        rows.append((s.num("design", "ts_study", i, "ts_s", unit="ms", scale=1e3),
                     str(row["delay_samples"]),
                     s.num("design", "ts_study", i, "margins", "phase_margin_deg", unit="deg"),
                     s.num("design", "ts_study", i, "margins", "gain_margin_db", unit="dB"),
                     s.num("design", "ts_study", i, "kc_max_box"),
                     "yes" if ok else "*no*"))
    if bad:
        cases = "; ".join(
            f"{s.num('design', 'ts_study', i, 'ts_s', unit='ms', scale=1e3)} with "
            f"{_plural(ts[i]['delay_samples'], 'sample')} of delay ($K_{{c,max}}$ "
            f"{s.num('design', 'ts_study', i, 'kc_max_box')})" for i in bad)
        verdict = (f"No $K_c$ meets the specifications at {cases}, below $K_{{c,min}}$ = "
                   f"{s.num('design', 'interval', 'kc_min')}: a slower or late loop "
                   "saturates earlier.")
    else:
        verdict = "Every period and delay studied keeps a feasible interval."
    return [
        Paragraph(
            f"EV3 programs often miss the {s.num('lab', 'ts_s', unit='ms', scale=1e3, digits=1)}"
            " period; Table @{tab:ts} repeats the design for "
            "slower loops and one sample of delay. " + verdict + _on_brick_sentence(s)),
        Table(("$T_s$", "delay", "phase margin", "gain margin", "$K_{c,max}$ over box",
               "feasible"), tuple(rows),
              f"Sampling period study at $K_c$ = {s.num('design', 'ts_study_kc')} "
              "(margins at the nominal plant).", "tab:ts"),
    ]


# --- III: beyond proportional control (ev3drive report --compare compare.json) -------------------

#: Parameter names of the comparison's table (the others are fixed by the family's rule).
_PARAM_TEXT = {"kc": "$K_c$", "fb.kc": "$K_c$", "k": "$K$", "zero_rad_s": "$\\omega_z$",
               "pole_rad_s": "$\\omega_p$", "kp": "$K_p$", "ti_s": "$T_i$", "td_s": "$T_d$",
               "to_s": "$T_o$"}


def _params_cell(s: Sources, i: int) -> str:
    """A design's free parameters; for P the recommended gain at each timing."""
    base = ("comparison", "designs", i, "optimum")
    per = s.get(*base).get("designs_per_timing")
    if per:
        return "$K_c$ " + " / ".join(
            s.num(*base, "designs_per_timing", k, "parameters", "kc")
            for k in range(len(per)))
    params = s.get(*base, "design", "parameters")
    return ", ".join(f"{_PARAM_TEXT[k]} {s.num(*base, 'design', 'parameters', k)}"
                     for k in params if k in _PARAM_TEXT)


def _robots_cell(s: Sources, i: int) -> str:
    """Robots failing at each timing (or the nominal robot's verdict without robots)."""
    det = s.get("comparison", "designs", i, "detailed")
    cells = []
    for k, d in enumerate(det):
        if "robots" in d:
            cells.append(s.count("comparison", "designs", i, "detailed", k, "robots_failed"))
        else:
            cells.append("pass" if d["nominal_passed"] else "*fail*")
    return " / ".join(cells)


def _winners(designs: list[dict[str, Any]]) -> str:
    """Which families beat the best Kc (compare-designs' headline rule, without its numbers:
    the table holds them): every box certificate passed, more headroom and less tracking RMS
    than P at the first timing, feasible at the second."""
    p = next((d for d in designs if d["family"] == "p"), None)
    if p is None:
        return "no P design to measure the others against"
    pc = p["optimum"]["certificates"][0]
    wins = []
    for d in designs:
        cs = d["optimum"]["certificates"]
        if d is not p and all(c["passed"] for c in cs) and (
                cs[0]["min_headroom"] > pc["min_headroom"]
                and cs[0]["tracking_rms_deg"] < pc["tracking_rms_deg"]
                and cs[1]["min_headroom"] > 0):
            wins.append(escape_markup(d["family"]))
    if not wins:
        return ("no family beats the best $K_c$ on both headroom and tracking while feasible "
                "at both timings")
    fails = [escape_markup(d["family"]) for d in designs if d["family"] in wins and not all(
        x["nominal_passed"] and x.get("robots_failed", 0) == 0 for x in d["detailed"])]
    text = (" and ".join(wins) + (" beats" if len(wins) == 1 else " beat")
            + " the best $K_c$ on headroom and tracking")
    if fails == wins:
        text += (", but fail" + ("s" if len(wins) == 1 else "") + " on the detailed robot")
    elif fails:
        text += (", but " + " and ".join(fails) + " fail" + ("s" if len(fails) == 1 else "")
                 + " on the detailed robot")
    return text


def _compare_blocks(s: Sources) -> list[Any]:
    """The "Beyond proportional control" subsection (section V), from
    ``results["comparison"]`` (``ev3drive compare-designs --json`` given to ``ev3drive report
    --compare``): one paragraph and one table, short enough for the 6-page limit."""
    c = ("comparison",)
    tm = s.get(*c, "timings")
    t0 = s.num(*c, "timings", 0, "ts_s", unit="ms", scale=1e3, digits=2)
    t1 = s.num(*c, "timings", 1, "ts_s", unit="ms", scale=1e3, digits=2)
    d1 = _plural(int(tm[1]["delay_samples"]), "sample")
    designs = s.get(*c, "designs")
    rows = []
    for i, d in enumerate(designs):
        cert = (*c, "designs", i, "optimum", "certificates")
        rows.append((escape_markup(d["family"]), _params_cell(s, i),
                     f"{s.pct(*cert, 0, 'min_headroom')} / {s.pct(*cert, 1, 'min_headroom')}",
                     f"{s.num(*cert, 0, 'tracking_rms_deg')} / "
                     f"{s.num(*cert, 1, 'tracking_rms_deg')}",
                     _robots_cell(s, i)))
    with_robots = [d for d in designs if all("robots" in x for x in d["detailed"])]
    robots = (f"robots failing (of {s.count(*c, 'designs', 0, 'detailed', 0, 'robots')})"
              if len(with_robots) == len(designs) else "nominal robot")
    rg = (*c, "ranges")
    metric = {"tracking_rms": "tracking RMS", "push": "push recovery",
              "margin": "smallest headroom"}.get(str(s.get(*c, "metric")), "metric")
    return [
        Paragraph(
            "*Beyond proportional control.* On $K_m \\in$ "
            f"{s.rng((*rg, 'km_min'), (*rg, 'km_max'))}, $T_m \\in$ "
            f"{s.rng((*rg, 'tm_min_s'), (*rg, 'tm_max_s'), 's')} with "
            f"{s.pct(*c, 'min_headroom', digits=2)} headroom (Table @{{tab:families}}), "
            + _winners(designs) + "."),
        Table(("design", "parameters", "headroom", "tracking RMS (deg)", robots),
              tuple(rows), f"Families optimised for the worst {metric}, at {t0} / at {t1} "
              f"with {d1} of delay.", "tab:families"),
    ]


# --- IV ------------------------------------------------------------------------------------------

def _check_row(s: Sources, who: str, path: tuple[str, ...]) -> tuple[str, ...]:
    """One controller's row: for each spec the worst wheel's value and the verdict."""
    checks = s.get(*path, "checks")
    cells = [who]
    for spec in ("stable", "ramp_error", "no_saturation"):
        idx = [i for i, c in enumerate(checks) if c["spec"] == spec]
        worst = min(idx, key=lambda i: (checks[i]["margin"] if checks[i]["margin"] is not None
                                        else -math.inf) / checks[i]["limit"])
        c = checks[worst]
        unit = "" if c["unit"] == "reversals" else escape_markup(c["unit"])
        meas = ("diverged" if c["measured"] is None
                else s.num(*path, "checks", worst, "measured", unit=unit))
        ok = all(checks[i]["passed"] for i in idx)
        cells.append(f"{meas} ({c['wheel']}): " + ("pass" if ok else "*fail*"))
    return tuple(cells)


def _verdict(v: dict[str, Any]) -> str:
    failed = sorted({_SPEC_NAMES[c["spec"]] for c in v["checks"] if not c["passed"]})
    if not failed:
        return "passes every specification"
    return ("fails the " + " and ".join(failed) + " specification"
            + ("s" if len(failed) > 1 else ""))


def _effects_text(s: Sources, kind: str) -> str:
    base = ("validation", kind, "model_comparison")
    effects = s.get(*base, "effects")
    rms = float(s.get(*base, "rms_diff_deg", "left"))
    named = [i for i, e in enumerate(effects) if e["share_pct"] > 0.5]
    worse = [i for i, e in enumerate(effects) if e["rms_without_deg"] > rms * 1.05]
    parts = [f"{escape_markup(effects[i]['name'])} "
             f"{s.num(*base, 'effects', i, 'share_pct', unit='%', digits=2)}" for i in named]
    rest = 100.0 - sum(effects[i]["share_pct"] for i in named)
    text = ("Taking each effect out of the simulator in turn removes part of the "
            "difference: " + (", ".join(parts) if parts else "no single effect more than 1 %")
            + "; the other "
            + s.value(f"validation/{kind}/100 - sum of shares", rest, "%", 2)
            + " is what one pair ($K_{m0}$, $T_{m0}$) cannot describe: gain and time constant "
            "change with the operating point (back-EMF, gear efficiency, inductance), and the "
            "effects interact, so their shares do not add up.")
    if worse:
        text += (" Removing the " + " and the ".join(escape_markup(effects[i]["name"])
                                                     for i in worse)
                 + " makes the difference larger, because $K_{m0}$ was fitted with it present.")
    return text


def _push_text(s: Sources, key: str, who: str) -> str:
    m = ("validation", "paths", "metrics", key)
    left = float(s.get(*m, "push_offset_left_deg"))
    right = float(s.get(*m, "push_offset_right_deg"))
    if max(abs(left), abs(right)) < 0.5:
        return f"with the pushes {who} returns each wheel to its reference (no lasting offset)"
    return (f"with the pushes {who} leaves the wheels "
            f"{s.num(*m, 'push_offset_left_deg', digits=2)} / "
            f"{s.num(*m, 'push_offset_right_deg', unit='deg', digits=2)} behind for good")


def _section_testing(s: Sources, r: dict[str, Any], out: Path) -> Section:
    val = r["validation"]
    rows = [_check_row(s, "open loop", ("validation", "open-loop", "nominal")),
            _check_row(s, "feedback", ("validation", "closed-loop", "nominal")),
            _check_row(s, "feedback, pushed", ("validation", "closed-loop", "disturbance"))]
    lim = ("validation", "closed-loop", "nominal", "checks")
    ck = s.get(*lim)
    li = {c["spec"]: i for i, c in reversed(list(enumerate(ck)))}
    header = ("controller",
              f"1: reversals (limit {s.num(*lim, li['stable'], 'limit', digits=1)})",
              f"2: ramp error (limit {s.num(*lim, li['ramp_error'], 'limit', unit='deg')})",
              f"3: peak output (limit {s.num(*lim, li['no_saturation'], 'limit', unit='%')})")
    ol, cl = val["open-loop"], val["closed-loop"]
    rob = ("validation", "closed-loop", "robustness")
    pm = ("validation", "paths", "metrics")
    mc = ("validation", "{}", "model_comparison", "rms_diff_deg", "left")
    rms_ol = s.num(*(p.format("open-loop") for p in mc), unit="deg")
    rms_cl = s.num(*(p.format("closed-loop") for p in mc), unit="deg")
    turn_ol = s.num(*pm, "open-loop", "max_abs_heading_deg", unit="deg", digits=2)
    travel = s.num(*pm, "open-loop", "wheel_travel_diff_pct", unit="%", digits=2)
    turn_olp = s.num(*pm, "open-loop-disturbance", "max_abs_heading_deg", unit="deg", digits=2)
    turn_cl = s.num(*pm, "closed-loop", "max_abs_heading_deg", unit="deg", digits=1)
    pr = ("protocol",)
    battery = s.rng((*pr, "robot_battery_v", 0), (*pr, "robot_battery_v", 1), "V", digits=2)
    mass = s.rng((*pr, "robot_mass_kg", 0), (*pr, "robot_mass_kg", 1), "kg", digits=2)
    return Section("Implementation and testing", (
        Paragraph(
            "Both controllers ran on the detailed robot with the switches of the handout "
            "(Table @{tab:verify}, worst wheel). The robot measures spec 1 as settling after "
            "the triangle (over the last "
            f"{s.num('protocol', 'settle_s', unit='s', digits=1)} of a "
            f"{s.num('protocol', 'hold_s', unit='s', digits=1)} hold: at most "
            f"{s.num('protocol', 'settle_reversals', digits=1)} reversals and "
            f"{s.num('protocol', 'settle_band_deg', unit='deg', digits=1)} peak to peak), "
            "spec 2 as the mean error from "
            f"{s.num('protocol', 'ramp_window_s', unit='s', digits=1)} to "
            f"{s.num('protocol', 'ramp_duration_s', unit='s', digits=1)} of a ramp from rest, "
            "spec 3 as the peak controller output before the brick clips it. "
            f"The open-loop inverse {_verdict(ol['nominal'])}"
            + (": the robot's gain is not $K_{m0}$ and nothing corrects it, so the angle "
               "drifts away along every ramp (Figure @{fig:cmp})"
               if not ol["nominal"]["passed"] else "")
            + f". Feedback {_verdict(cl['nominal'])}, and with the pushes (SW5) it "
            f"{_verdict(cl['disturbance'])} (Figure @{{fig:verify}})."),
        Table(header, tuple(rows), "Specifications on the detailed robot (worst wheel).",
              "tab:verify"),
        _paper(out, r, "verify", "Feedback on the detailed robot, without (solid) and with "
               "(dotted) the pushes: controller output on the triangle, error on the ramp "
               "(grey: the window spec 2 is judged on).", "fig:verify"),
        Paragraph(
            f"Against $G(s)$ under the same controller, the open-loop robot is off by {rms_ol}"
            f" RMS (left wheel), the feedback robot by only {rms_cl}: feedback makes the "
            "detailed robot behave like the model it was designed on "
            "(Figure @{fig:cmp}). " + _effects_text(s, "closed-loop")),
        Paragraph(
            f"The open-loop robot does not drive straight: it turns by up to {turn_ol} because "
            f"the right wheel travels {travel} more than the left (the same command drives "
            "two motors of different $K_m$); "
            + _push_text(s, "open-loop-disturbance", "it")
            + f" and turns by up to {turn_olp}. Feedback turns it by at most {turn_cl}, since "
            "each wheel follows the same angle reference, and "
            + _push_text(s, "closed-loop-disturbance", "it") + " (Figure @{fig:paths}). Over "
            f"{s.num(*rob, 'robots')} robots (battery {battery}, mass {mass}, "
            f"motor spread; seed {s.num('seed')}) feedback failed on "
            f"{s.num(*rob, 'failed')}; the worst ramp error was "
            f"{s.num(*rob, 'worst', 'ramp_error', 'check', 'measured', unit='deg')} and the "
            "worst peak command "
            f"{s.num(*rob, 'worst', 'no_saturation', 'check', 'measured', unit='%')} "
            "."),
        _paper(out, r, "compare_ol", "Open loop on the robot against $G(s)$: angles and "
               "difference.", "fig:cmp"),
        _paper(out, r, "paths", "Robot paths (XY) of open loop and feedback, without and "
               "with the pushes.", "fig:paths"),
        *(_map_blocks(s, out) if "pass_rate_map" in r else ()),
    ))


def _axis_text(s: Sources, n_key: str, lo: str, hi: str, symbol: str, unit: str,
               scale: float = 1.0) -> str:
    """``"81 $K_c$ from 2.00 to 6.00 %/deg"``, or ``"$K_c$ = 3.00 %/deg"`` for one value."""
    m = ("pass_rate_map", "summary")
    if int(s.get(*m, n_key)) == 1:
        return f"{symbol} = {s.num(*m, lo, unit=unit, scale=scale)}"
    return (f"{s.count(*m, n_key)} {symbol} from {s.num(*m, lo, scale=scale)} to "
            f"{s.num(*m, hi, unit=unit, scale=scale)}")


def _map_blocks(s: Sources, out: Path) -> list[Any]:
    """The precomputed pass-rate map (``ev3drive report --map map.json``) in section IV: one
    short paragraph and the figure (room is tight within the 6 pages). Every number is the
    map's, summarised by :meth:`ev3drive.validate.certificate.PassRateMap.summary`
    (``results["pass_rate_map"]``)."""
    m = ("pass_rate_map", "summary")
    sm = s.get(*m)
    delays = {(0,): "no delay", (1,): "one sample of delay",
              (0, 1): "delays 0 and 1"}[tuple(sorted(sm["delays"]))]  # a file may say [1, 0]
    # the population by how many parameters vary (its description may hold identifiers and
    # brackets of its own; the population itself is in map.json)
    pop = f"{s.count(*m, 'population_parameters')} parameters varied"
    ts = s.num(*m, "design_ts_s", unit="ms", scale=1e3)
    at = sm["design_all_pass"]
    if at is None:
        where = f"; the map has no cell at the design's $T_s$ = {ts} without delay"
    elif at["cells"] == 0:
        where = f", and in none at the design's $T_s$ = {ts} without delay"
    else:
        where = (f"; at the design's $T_s$ = {ts} without delay, for $K_c$ from "
                 f"{s.num(*m, 'design_all_pass', 'kc_min')} to "
                 f"{s.num(*m, 'design_all_pass', 'kc_max', unit='%/deg')} ("
                 f"{s.count(*m, 'design_all_pass', 'cells')} of {s.count(*m, 'n_kc')})")
    text = (
        f"*Pass-rate map.* Of the map's {s.count(*m, 'cells')} cells ("
        + _axis_text(s, "n_kc", "kc_min", "kc_max", "$K_c$", "%/deg") + " by "
        + _axis_text(s, "n_ts", "ts_min_s", "ts_max_s", "$T_s$", "ms", 1e3)
        + f", {delays}; {s.count(*m, 'robots')} robots per cell, {pop}) all robots pass in "
        f"{s.count(*m, 'all_pass_cells')} ("
        f"{s.pct(*m, 'all_pass_fraction')}, Figure @{{fig:map}})" + where + ".")
    caption = ("Pass rate per cell, one panel per delay; outlined: every robot passes"
               + ("; star: the design." if sm["design_on_grid"] else "."))
    return [Paragraph(text),
            Figure(out / s.get("pass_rate_map", "figure"), caption, 1.0, "fig:map")]


# --- V -------------------------------------------------------------------------------------------

def _section_conclusions(s: Sources, r: dict[str, Any]) -> Section:
    iv = ("design", "interval")
    cl = r["validation"]["closed-loop"]
    feasible = bool(s.get(*iv, "feasible"))
    ts = s.get("design", "ts_study")
    kc_min = float(s.get(*iv, "kc_min"))
    bad = _infeasible_ts_rows(s)
    if r["passed"]:
        verdict = ("every specification passed on the detailed robot, nominal, pushed and "
                   f"over {s.num('validation', 'closed-loop', 'robustness', 'robots')}"
                   " robots")
    else:
        failed = [k for k in ("nominal", "disturbance", "robustness")
                  if not cl[k]["passed"]]
        verdict = ("the feedback design failed on the detailed robot ("
                   + ", ".join(failed) + "); Section IV names the specs and why")
    items = []
    if feasible:
        chosen = r["design"].get("chosen") or {}
        gain = (f"{s.num('design', 'chosen', 'kc')} %/deg (the chosen gain; the design "
                f"recommends {s.num(*iv, 'recommended_kc')})" if chosen.get("users_choice")
                else f"{s.num(*iv, 'recommended_kc')} %/deg")
        items.append(
            f"With $K_c$ = {gain} {verdict}; the open-loop "
            f"inverse {_verdict(r['validation']['open-loop']['nominal'])}, as the final value "
            "theorem predicts.")
        items.append(
            "The design is tight: the feasible interval is only "
            + s.value("design/interval/kc_max / kc_min",
                      float(s.get(*iv, 'kc_max')) / kc_min)
            + " times wide, bounded by the ramp error at the weakest motor and by saturation "
            f"at the {s.text(*iv, 'upper', 'where')}, with "
            f"{s.pct('design', 'headroom', 0, 'smallest')} headroom on both.")
    else:
        items.append("No proportional gain meets the specifications on the identified box: "
                     + s.text(*iv, "conflict") + ".")
    # A pass-rate map (report --map) needs the room of two bullets within the 6 pages: this
    # one, which repeats section III's verdict on Table 3 and which the map measures on the
    # detailed robots, and the generic "Learned" one below give way to it.
    with_map = "pass_rate_map" in r
    if bad and not with_map:
        items.append(
            "A slow or late loop has no feasible gain at all: "
            + "; ".join(f"{s.num('design', 'ts_study', i, 'ts_s', unit='ms', scale=1e3)}"
                        f" with {_plural(ts[i]['delay_samples'], 'sample')} of delay"
                        for i in bad)
            + ". The loop must run at "
            + s.num("lab", "ts_s", unit="ms", scale=1e3, digits=1)
            + " without a computation delay, or the specs be relaxed.")
    if "comparison" not in r:  # with it, the comparison below measures the improvements
        items.append(
            "Improvements: feed the reference forward through the open-loop inverse and let "
            "feedback correct the rest (the ramp error no longer needs a high gain), add "
            "integral action against the pushes and the dead zone, shape the reference at the "
            "reversals to cut the peak command, and re-identify on the real brick.")
    if not with_map:
        items.append(
            "Learned: a model fitted at one operating point is a range, not a number; "
            "designing for the worst corner of that range, and checking it on a richer model, "
            "is what makes a simple gain trustworthy.")
    blocks: list[Any] = [BulletList(tuple(items))]
    if "comparison" in r:  # ev3drive report --compare compare.json
        blocks += _compare_blocks(s)
    return Section("Conclusions", tuple(blocks))


def build_report(results: dict[str, Any], out_dir: Path,
                 meta: dict[str, str] | None = None) -> Document:
    """Build the report from ``results`` (the workshop's results document) and the figures
    under ``out_dir``.

    Parameters
    ----------
    results : dict
        The workshop's results (``results.json``).
    out_dir : Path
        The folder the figure paths in ``results["figures"]`` are relative to.
    meta : dict, optional
        ``author``, ``group``, ``date`` for the title block (default: ``results["report_meta"]``;
        without them the report is titled as ev3drive's reference solution).
    """
    out = Path(out_dir)
    meta = dict(meta if meta is not None else results.get("report_meta") or {})
    s = Sources(results)
    sections = (_section_intro(s), _section_modelling(s, results, out),
                _section_design(s, results, out), _section_testing(s, results, out),
                _section_conclusions(s, results))
    version = results["versions"]["ev3drive"]
    parts = ["Workshop 3 report"]
    if meta.get("group"):
        parts.append("Group " + escape_markup(meta["group"]))
    if meta.get("date"):
        parts.append(escape_markup(meta["date"]))
    if not (meta.get("author") or meta.get("group")):
        parts = ["ev3drive reference solution"] + parts[1:]
    subtitle = " · ".join(parts) + f" (generated by ev3drive {escape_markup(version)})"
    authors = tuple(a.strip() for a in meta.get("author", "").split(";") if a.strip())
    return Document("EV3 drive-wheel modelling and control", sections, subtitle=subtitle,
                    authors=authors, sources=tuple(s.used))
