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

from ev3drive.io.title_block import REPORT_META_KEYS
from ev3drive.report.document import (
    Document,
    Equation,
    Figure,
    Section,
    Table,
    escape_markup,
    fmt,
)
from ev3drive.specs.judge import SPEC_TITLES

__all__ = ["build_report", "Sources", "REPORT_META_KEYS", "HANDOUT_ITEMS", "handout_map"]

WHEELS = ("left", "right")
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



# --- the tool's blocks and phrases the templates place -------------------------------------------

#: The report's figures: results key, label and the default caption (a template's
#: ``{% call figure(KEY) %}caption{% endcall %}`` replaces it).
FIGURES: dict[str, tuple[str, str]] = {
    "fit": ("fig:fit", "Test at the lab's voltage: measured angles and the fitted $G(s)$ (top), "
            "residuals (bottom)."),
    "sweep": ("fig:sweep", "$K_m$, $T_m$ against test voltage; grey: the design ranges, "
              "dashed: nominal."),
    "ol_steps": ("fig:olstep", "Open-loop step responses over the box: closed form (lines), "
                 "sampled-data simulation (dots)."),
    "sensitivity": ("fig:sens", "Relative sensitivity to $K_m$ and $T_m$: open loop (solid) "
                    "against feedback (dashed)."),
    "root_locus": ("fig:rl", "Root locus of $K_c G$ at the nominal plant: feasible gains "
                   "thick, chosen poles as squares."),
    "headroom": ("fig:headroom", "Worst headroom of each spec over the box against $K_c$; "
                 "shaded: all specs met."),
    "bode": ("fig:bode", "Bode of $L = K_c G$ (sampled) and of $S = 1/(1+L)$ for a family of "
             "gains; the phase does not depend on $K_c$."),
    "cl_linear": ("fig:cllin", "Linear sampled-data loop at the box corners on the triangle: "
                  "command and tracking error, with the limits."),
    "verify": ("fig:verify", "Feedback on the detailed robot, without (solid) and with "
               "(dotted) the pushes: controller output on the triangle, error on the ramp "
               "(grey: the window spec 2 is judged on)."),
    "compare_ol": ("fig:cmp", "Open loop on the robot against $G(s)$: angles and difference."),
    "paths": ("fig:paths", "Robot paths (XY) of open loop and feedback, without and with the "
              "pushes."),
    "map": ("fig:map", ""),  # ev3drive report --map: the caption is the map's
    "brick": ("fig:brick", "The controller on the brick (solid) and simulated (dashed): "
              "ramp error, loop times."),
}

#: The plain-language effect of each simulator effect on the wheel's angle (section IV).
_EFFECT_WORDS = {
    "backlash": "at each reversal the motor crosses the gear play{play} before the wheel moves, "
                "so the wheel lags the model by up to that play",
    "quantisation": "the encoder reads whole degrees and the brick sends whole percents, so the "
                    "wheel wanders about a degree around the model's angle",
    "dead zone (friction and PWM offset)": "friction holds the wheel until the command passes "
                                           "a few percent, so small corrections do nothing",
    "battery sag": "the battery sags under load, so a percent of command gives fewer volts",
    "left/right spread": "the two motors differ by a few percent; one model cannot fit both",
}


def _tables(s: Sources) -> dict[str, Any]:
    """Builders of the report's tables by name (``{{ table("ident") }}``): each returns
    ``(header, rows, default caption, label)``."""

    def ident() -> tuple[Any, ...]:
        w = ("identification", "wheels")
        rows = [(name, s.num(*w, name, "km"), s.rng((*w, name, "km_ci95", 0),
                                                    (*w, name, "km_ci95", 1)),
                 s.num(*w, name, "tm_s"), s.rng((*w, name, "tm_ci95_s", 0),
                                                 (*w, name, "tm_ci95_s", 1)),
                 s.num(*w, name, "fit_pct", unit="%", digits=4)) for name in WHEELS]
        rows.append(("shared", s.num("identification", "shared", "km"), "",
                     s.num("identification", "shared", "tm_s"), "",
                     s.num("identification", "shared", "worst_fit_pct", unit="%", digits=4)))
        return (("wheel", "$K_m$ (deg/(s %))", "95 % CI", "$T_m$ (s)", "95 % CI", "fit"),
                rows, "Identification at the lab's test voltage.", "tab:ident")

    def head() -> tuple[Any, ...]:
        hd = ("design", "headroom")
        rows = [(_CONDITION_TEXT.get(h["condition"], escape_markup(h["condition"])),
                 s.pct(*hd, i, "ramp"), s.pct(*hd, i, "saturation"),
                 s.pct(*hd, i, "stability")) for i, h in enumerate(s.get(*hd))]
        return (("condition", "ramp error", "saturation", "stability"), rows,
                "Worst-case headroom over the box at $K_c$ = "
                f"{s.num('design', 'interval', 'recommended_kc')}.", "tab:head")

    def ts() -> tuple[Any, ...]:
        bad = _infeasible_ts_rows(s)
        rows = []
        for i, row in enumerate(s.get("design", "ts_study")):
            rows.append((s.num("design", "ts_study", i, "ts_s", unit="ms", scale=1e3),
                         str(row["delay_samples"]),
                         s.num("design", "ts_study", i, "margins", "phase_margin_deg",
                               unit="deg"),
                         s.num("design", "ts_study", i, "margins", "gain_margin_db", unit="dB"),
                         s.num("design", "ts_study", i, "kc_max_box"),
                         "*no*" if i in bad else "yes"))
        return (("$T_s$", "delay", "phase margin", "gain margin", "$K_{c,max}$ over box",
                 "feasible"), rows, "Sampling period study at $K_c$ = "
                f"{s.num('design', 'ts_study_kc')} (margins at the nominal plant).", "tab:ts")

    def verify() -> tuple[Any, ...]:
        v = ("validation",)
        rows = [_check_row(s, "open loop", (*v, "open-loop", "nominal")),
                _check_row(s, "open loop, pushed", (*v, "open-loop", "disturbance")),
                _check_row(s, "feedback", (*v, "closed-loop", "nominal")),
                _check_row(s, "feedback, pushed", (*v, "closed-loop", "disturbance"))]
        lim = ("validation", "closed-loop", "nominal", "checks")
        li = {c["spec"]: i for i, c in reversed(list(enumerate(s.get(*lim))))}
        header = ("controller",
                  f"1: reversals (limit {s.num(*lim, li['stable'], 'limit', digits=1)})",
                  f"2: ramp error (limit {s.num(*lim, li['ramp_error'], 'limit', unit='deg')})",
                  f"3: peak output (limit "
                  f"{s.num(*lim, li['no_saturation'], 'limit', unit='%')})")
        return (header, rows, "Specifications on the detailed robot (worst wheel).",
                "tab:verify")

    def families() -> tuple[Any, ...]:
        _text, tab = _compare_parts(s)
        return (tab.header, tab.rows, tab.caption, tab.label)

    def brick() -> tuple[Any, ...]:
        b = ("brick_run",)
        if "brick_run" not in s.results:
            from ev3drive.report.templates import TemplateError

            raise TemplateError("table('brick'): only when the lab has a run verified by "
                                "`ev3drive brick verify`")
        sim = {(c["spec"], c["wheel"]): i for i, c in enumerate(s.get(*b, "simulated"))}
        rows = []
        for i, c in enumerate(s.get(*b, "checks")):
            unit = "" if c["unit"] == "reversals" else escape_markup(str(c["unit"]))
            j = sim.get((c["spec"], c["wheel"]))
            rows.append((_SPEC_NAMES.get(c["spec"], escape_markup(str(c["spec"]))),
                         escape_markup(str(c["wheel"])),
                         "n/a" if c["measured"] is None
                         else s.num(*b, "checks", i, "measured", unit=unit),
                         "-" if j is None or s.get(*b, "simulated", j, "measured") is None
                         else s.num(*b, "simulated", j, "measured", unit=unit),
                         s.num(*b, "checks", i, "limit", unit=unit),
                         "pass" if c["passed"] else "*fail*"))
        return (("spec", "wheel", "brick", "simulated", "limit", "brick's verdict"), rows,
                f"Run {s.count(*b, 'run')} on the brick beside its simulation, judged by the "
                "simulator's judge.", "tab:brick")

    return {"ident": ident, "head": head, "ts": ts, "verify": verify, "families": families,
            "brick": brick}


def _equations(r: dict[str, Any]) -> dict[str, tuple[str, str]]:
    """The report's displayed equations by name: ``(latex, label)`` (sympy's, from the
    results)."""
    olf = r["analysis"]["open-loop"]["formulas"]
    clf = r["analysis"]["closed-loop"]["formulas"]
    return {
        "plant": (r"G(s) = \frac{\Theta(s)}{U(s)} = \frac{K_m}{s\,(T_m s + 1)}", "plant"),
        "step": (olf["y(t), t >= 0"]["latex"], "eq:step"),
        "olkm": (olf["(1/T_OL) dT_OL/dKm at nominal"]["latex"], "eq:olkm"),
        "oltm": (olf["(1/T_OL) dT_OL/dTm at nominal"]["latex"], "eq:oltm"),
        "clkm": (clf["(1/T_CL) dT_CL/dKm at nominal"]["latex"], "eq:clkm"),
        "cltm": (clf["(1/T_CL) dT_CL/dTm at nominal"]["latex"], "eq:cltm"),
    }


def _ts_verdict(s: Sources) -> str:
    ts = s.get("design", "ts_study")
    bad = _infeasible_ts_rows(s)
    if not bad:
        return "Every period and delay studied keeps a feasible interval."
    cases = "; ".join(
        f"{s.num('design', 'ts_study', i, 'ts_s', unit='ms', scale=1e3)} with "
        f"{_plural(ts[i]['delay_samples'], 'sample')} of delay ($K_{{c,max}}$ "
        f"{s.num('design', 'ts_study', i, 'kc_max_box')})" for i in bad)
    return (f"No $K_c$ meets the specifications at {cases}, below $K_{{c,min}}$ = "
            f"{s.num('design', 'interval', 'kc_min')}: a slower or late loop saturates earlier.")


def _slow_loops(s: Sources) -> str:
    """The conclusions' "slow or late loop" sentence ("" when every loop studied is
    feasible)."""
    ts = s.get("design", "ts_study")
    bad = _infeasible_ts_rows(s)
    if not bad:
        return ""
    return ("A slow or late loop has no feasible gain at all: "
            + "; ".join(f"{s.num('design', 'ts_study', i, 'ts_s', unit='ms', scale=1e3)}"
                        f" with {_plural(ts[i]['delay_samples'], 'sample')} of delay"
                        for i in bad)
            + ". The loop must run at "
            + s.num("lab", "ts_s", unit="ms", scale=1e3, digits=1)
            + " without a computation delay, or the specs be relaxed.")


def _model_difference(s: Sources, kind: str) -> str:
    """What makes the detailed robot's angle differ from G(s), in a student's terms: what
    taking each effect out of the simulator does to the difference, and why."""
    base = ("validation", kind, "model_comparison")
    effects = s.get(*base, "effects")
    rms = float(s.get(*base, "rms_diff_deg", "left"))
    parts = []
    for i, e in enumerate(effects):
        if e["share_pct"] <= 0.5:
            continue
        words = _EFFECT_WORDS.get(e["name"], escape_markup(e["explanation"]))
        if "{play}" in words:
            words = words.replace("{play}", " of " + s.num("robot", "left", "backlash_deg",
                                                           unit="deg", digits=2))
        parts.append(
            f"without the {escape_markup(e['name'])} it falls to "
            f"{s.num(*base, 'effects', i, 'rms_without_deg', unit='deg')} ("
            f"{s.num(*base, 'effects', i, 'share_pct', unit='%', digits=2)}): {words}")
    named = [e for e in effects if e["share_pct"] > 0.5]
    rest = 100.0 - sum(e["share_pct"] for e in named)
    if parts:
        parts[0] = parts[0][0].upper() + parts[0][1:].replace(" it falls", " the difference "
                                                              "falls", 1)
    text = (("; ".join(parts) if parts else "No single effect of the simulator accounts for "
             "more than 1 % of the difference") + ". The other "
            + s.value(f"validation/{kind}/100 - sum of shares", rest, "%", 2)
            + " is what one pair ($K_{m0}$, $T_{m0}$) cannot describe: gain and time constant "
            "change with speed and load, and the effects interact.")
    worse = [i for i, e in enumerate(effects) if e["rms_without_deg"] > rms * 1.05]
    if worse:
        text += (" Removing the " + " and the ".join(escape_markup(effects[i]["name"])
                                                     for i in worse)
                 + " makes it larger: $K_{m0}$ was fitted with it present.")
    return text


def _mismatch_items(s: Sources, r: dict[str, Any]) -> list[str]:
    """Section II's list of what the simple model misses (from the identification's text)."""
    mism = [escape_markup(line.lstrip("- ").strip())
            for line in r["identification"]["text"].splitlines()
            if line.strip().startswith("-")]
    s.used.append(("identification/text", r["identification"]["text"]))
    return [_sentences(m, 1) for m in mism
            if m.startswith(("reversals", "dead zone", "left/right"))]


def _functions(s: Sources, r: dict[str, Any], out: Path, blocks: list[Any],
               name: str) -> dict[str, Any]:
    """What a template may call, besides the results: the blocks and the tool's phrases."""
    from ev3drive.report.templates import _NOTE, Num, Raw, TemplateError

    tables = _tables(s)
    eqs = _equations(r)
    raw = {k: v for k, v in r.items()}

    def place(block: Any) -> Raw:
        blocks.append(block)
        # on lines of their own, whatever the whitespace control around the call
        return Raw(f"\n\x00{len(blocks) - 1}\x00\n")

    def _caption(caller: Any, default: str) -> str:
        return " ".join(caller().split()) if caller is not None else default

    def figure(key: str, caller: Any = None) -> Raw:
        if key not in FIGURES:
            raise TemplateError(f"figure({key!r}): no such figure (the report's figures: "
                                f"{', '.join(FIGURES)})")
        label, default = FIGURES[key]
        if key == "map":
            if "pass_rate_map" not in raw:
                raise TemplateError("figure('map'): only with `ev3drive report --map`")
            path, default = out / raw["pass_rate_map"]["figure"], _map_parts(s)[1]
        elif key == "brick":
            if "brick_run" not in raw:
                raise TemplateError("figure('brick'): only when the lab has a run verified by "
                                    "`ev3drive brick verify`")
            if raw["brick_run"]["figure"] is None:
                return Raw("")  # verified with --no-figures: the paragraph says so
            path = out / raw["brick_run"]["figure"]
        else:
            path = out / raw["report_figures"][key]
        return place(Figure(path, _caption(caller, default), 1.0, label))

    def table(key: str, caller: Any = None) -> Raw:
        if key not in tables:
            raise TemplateError(f"table({key!r}): no such table (the report's tables: "
                                f"{', '.join(tables)})")
        header, rows, default, label = tables[key]()
        return place(Table(header, tuple(rows), _caption(caller, default), label))

    def equation(key: str) -> Raw:
        if key not in eqs:
            raise TemplateError(f"equation({key!r}): no such equation (the report's "
                                f"equations: {', '.join(eqs)})")
        latex, label = eqs[key]
        return place(Equation(latex, label))

    def note(caller: Any) -> Raw:
        # each paragraph and each item of the note is marked as ev3drive's (parse_rendered)
        lines, out_lines, fresh = caller().splitlines(), [], True
        for line in lines:
            st = line.strip()
            if st and (fresh or st.startswith(("- ", "* "))):
                out_lines.append(_NOTE + st)
            else:
                out_lines.append(line)
            fresh = not st
        return Raw("\n".join(out_lines) + "\n")

    def numbers(node: Any, digits: int = 3) -> Raw:
        return Raw(", ".join(str(v._with(digits=int(digits))) for v in node))

    def rng(lo: Num, hi: Num, unit: str = "", digits: int = 3) -> Raw:
        body = f"[{lo._with(digits=int(digits))}, {hi._with(digits=int(digits))}]"
        return Raw(f"{body}\u00a0{unit}" if unit else body)

    def verdict(node: Any) -> Raw:
        return Raw(_verdict(node._d))

    def weakest_step() -> Any:
        from ev3drive.report.templates import wrap

        fam = r["analysis"]["open-loop"]["step_family"]
        iw = min(range(len(fam)), key=lambda i: fam[i]["final_value_fvt"])
        return wrap(fam[iw], f"analysis/open-loop/step_family/{iw}",
                    lambda p, t: s.used.append((p, t)), _undefined)

    return {
        "figure": figure, "table": table, "equation": equation, "note": note,
        "numbers": numbers, "rng": rng, "verdict": verdict, "weakest_step": weakest_step,
        "plural": lambda n, word: Raw(_plural(int(n), str(word))),
        "push_text": lambda key, who: Raw(_push_text(s, str(key), str(who))),
        "on_brick_sentence": lambda: Raw(_on_brick_sentence(s)),
        "ts_verdict": lambda: Raw(_ts_verdict(s)),
        "slow_loops": lambda: Raw(_slow_loops(s)),
        "model_difference": lambda kind="closed-loop": Raw(_model_difference(s, str(kind))),
        "mismatch_items": lambda: [Raw(m) for m in _mismatch_items(s, r)],
        "map_paragraph": lambda: Raw(_map_parts(s)[0]),
        "brick_paragraph": lambda: Raw(_brick_paragraph(s)),
        "compare_paragraph": lambda: Raw(_compare_parts(s)[0]),
        "failed_checks": lambda: Raw(", ".join(
            k for k in ("nominal", "disturbance", "robustness")
            if not r["validation"]["closed-loop"][k]["passed"])),
        "condition_text": lambda c: Raw(_CONDITION_TEXT.get(str(c), escape_markup(str(c)))),
    }


def _undefined(hint: str) -> Any:
    from jinja2 import StrictUndefined

    return StrictUndefined(hint=hint)


def build_report(results: dict[str, Any], out_dir: Path,
                 meta: dict[str, str] | None = None, *,
                 templates: Path | None = None) -> Document:
    """Build the report from ``results`` (the workshop's results document), the figures under
    ``out_dir`` and the section templates (:mod:`ev3drive.report.templates`).

    Parameters
    ----------
    results : dict
        The workshop's results (``results.json``).
    out_dir : Path
        The folder the figure paths in ``results["figures"]`` are relative to.
    meta : dict, optional
        ``author``, ``group``, ``date`` for the title block (default: ``results["report_meta"]``).
    templates : Path, optional
        The lab's template folder (:data:`~ev3drive.report.templates.TEMPLATE_DIR`); a section
        whose file is not there is the reference text. Without it, the reference text.

    The report is the *reference* report (titled "ev3drive reference solution", the tool's
    notes read as its text) when it has no author or group and no template differs from the
    reference; otherwise it is the student's (the notes are marked as ev3drive's).

    Raises
    ------
    TemplateError
        A template that cannot be rendered, naming its file and line.
    """
    from ev3drive.report.templates import (
        brick_part,
        load_templates,
        parse_rendered,
        places_brick_run,
        render_template,
        wrap,
    )

    out = Path(out_dir)
    meta = dict(meta if meta is not None else results.get("report_meta") or {})
    texts = load_templates(templates)
    reference = not (meta.get("author") or meta.get("group")) and \
        not any(t.edited for t in texts)
    s = Sources(results)

    def rec(path: str, text: str) -> None:
        s.used.append((path, text))

    context = {k.replace("-", "_"): wrap(v, k, rec, _undefined) for k, v in results.items()}
    context["reference"] = reference
    sections = []
    for t in texts:
        blocks: list[Any] = []
        functions = _functions(s, results, out, blocks, t.name)
        rendered = render_template(t, context, functions)
        if t.key == "testing" and "brick_run" in results and not places_brick_run(t.text):
            # a section IV of the student's own, written before the run: the package's part
            # at its end, rendered with the section's blocks (the student's words kept)
            rendered += "\n\n" + render_template(brick_part(), context, functions)
        title, body = parse_rendered(rendered, blocks, t.name, reference=reference)
        sections.append(Section(title, tuple(body)))
    version = results["versions"]["ev3drive"]
    parts = ["Workshop 3 report"]
    if meta.get("group"):
        parts.append("Group " + escape_markup(meta["group"]))
    if meta.get("date"):
        parts.append(escape_markup(meta["date"]))
    if reference:
        parts = ["ev3drive reference solution"] + parts[1:]
    subtitle = " · ".join(parts) + f" (generated by ev3drive {escape_markup(version)})"
    authors = tuple(a.strip() for a in meta.get("author", "").split(";") if a.strip())
    return Document("EV3 drive-wheel modelling and control", tuple(sections), subtitle=subtitle,
                    authors=authors, sources=tuple(s.used))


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
            f"{s.num(*tm, 'gap_ms', unit='ms')} gaps)")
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




def _push_text(s: Sources, key: str, who: str) -> str:
    m = ("validation", "paths", "metrics", key)
    left = float(s.get(*m, "push_offset_left_deg"))
    right = float(s.get(*m, "push_offset_right_deg"))
    if max(abs(left), abs(right)) < 0.5:
        return f"with the pushes {who} returns each wheel to its reference (no lasting offset)"
    return (f"with the pushes {who} leaves the wheels "
            f"{s.num(*m, 'push_offset_left_deg', digits=2)} / "
            f"{s.num(*m, 'push_offset_right_deg', unit='deg', digits=2)} behind for good")




def _brick_paragraph(s: Sources) -> str:
    """The lab's newest verified run on the brick (``results["brick_run"]``, from
    :func:`ev3drive.lab.runs.latest_verified_run`) in section IV: what ran where, its verdict
    beside the simulation's, spec by spec at the worse wheel, and its provenance."""
    b = ("brick_run",)
    r = s.get(*b)
    p = (*b, "provenance")
    checks, sim = r["checks"], r["simulated"]
    failed = sorted({_SPEC_NAMES.get(c["spec"], str(c["spec"])) for c in checks
                     if not c["passed"]})
    verdict = ("passes every specification it judges" if not failed else
               "fails the " + " and ".join(failed) + " specification"
               + ("s" if len(failed) > 1 else ""))
    sim_ok = all(c["passed"] for c in sim)
    simi = {(c["spec"], c["wheel"]): i for i, c in enumerate(sim)}
    side = []
    for spec in ("stable", "ramp_error", "no_saturation"):
        idx = [i for i, c in enumerate(checks) if c["spec"] == spec and c["measured"] is not None]
        if not idx:
            continue
        i = max(idx, key=lambda k: checks[k]["measured"])  # the worse wheel
        c = checks[i]
        unit = "" if c["unit"] == "reversals" else escape_markup(str(c["unit"]))
        j = simi.get((spec, c["wheel"]))
        simulated = ("" if j is None or sim[j]["measured"] is None else
                     f" against {s.num(*b, 'simulated', j, 'measured', unit=unit)} simulated")
        side.append(f"{_SPEC_NAMES[spec]} {s.num(*b, 'checks', i, 'measured', unit=unit)} "
                    f"({escape_markup(str(c['wheel']))}){simulated}, limit "
                    f"{s.num(*b, 'checks', i, 'limit', unit=unit)}")
    where = s.text(*p, "target") if r["provenance"]["target"] else "the brick"
    kernel = f", {s.text(*p, 'kernel')}" if r["provenance"]["kernel"] else ""
    # the specs the log cannot judge by name only: the reasons are in the run's verify/
    unjudged = (" Not judged by this log: " + ", ".join(
        _SPEC_NAMES.get(k, escape_markup(k)) for k in r["not_judged"]) + "."
        if r["not_judged"] else "")
    figure = " (Figure @{fig:brick})" if r["figure"] is not None else ""
    digest = r["provenance"]["log_sha256"] or ""
    intact = ("" if r["provenance"]["log_intact"] else
              " *The log on disk is no longer the one the run wrote.*")
    return (f"*On the brick.* Run {s.count(*b, 'run')} of the lab ran the controller on "
            f"{where} ({s.count(*p, 'rows')} samples, {s.text(*b, 'reference')}, "
            f"{s.text(*b, 'outcome')}{kernel}): it {verdict} ({'; '.join(side)}), and its "
            f"simulation {'passes' if sim_ok else 'fails'}{figure}.{unjudged} Kept in "
            f"{s.text(*b, 'folder')}, log {escape_markup(digest)}, verified by "
            f"ev3drive {s.text(*p, 'verify_ev3drive')}.{intact}")


def _axis_text(s: Sources, n_key: str, lo: str, hi: str, symbol: str, unit: str,
               scale: float = 1.0) -> str:
    """``"81 $K_c$ from 2.00 to 6.00 %/deg"``, or ``"$K_c$ = 3.00 %/deg"`` for one value."""
    m = ("pass_rate_map", "summary")
    if int(s.get(*m, n_key)) == 1:
        return f"{symbol} = {s.num(*m, lo, unit=unit, scale=scale)}"
    return (f"{s.count(*m, n_key)} {symbol} from {s.num(*m, lo, scale=scale)} to "
            f"{s.num(*m, hi, unit=unit, scale=scale)}")




def _map_parts(s: Sources) -> tuple[str, str]:
    """The precomputed pass-rate map (``ev3drive report --map map.json``) in section IV: one
    short paragraph and the figure (room is tight within the 6 pages). Every number is the
    map's, summarised by :meth:`ev3drive.validate.passmap.PassRateMap.summary`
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
    return text, caption




def _compare_parts(s: Sources) -> tuple[str, Table]:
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
    text = ("*Beyond proportional control.* On $K_m \\in$ "
            f"{s.rng((*rg, 'km_min'), (*rg, 'km_max'))}, $T_m \\in$ "
            f"{s.rng((*rg, 'tm_min_s'), (*rg, 'tm_max_s'), 's')} with "
            f"{s.pct(*c, 'min_headroom', digits=2)} headroom (Table @{{tab:families}}), "
            + _winners(designs) + ".")
    return text, Table(("design", "parameters", "headroom", "tracking RMS (deg)", robots),
                       tuple(rows), f"Families optimised for the worst {metric}, at {t0} / "
                       f"at {t1} with {d1} of delay.", "tab:families")


