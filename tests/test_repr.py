"""Results in a notebook: one-line reprs with the key numbers, HTML tables, and ``.plot()``.

The objects are the real ones of the lab (the built-in robot, the handout's default box), so the
reprs are asserted with the numbers the README and the CLI print.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import subprocess
import sys
import warnings
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from matplotlib.figure import Figure

import ev3drive
from ev3drive import (
    LAB_MODEL_BOX,
    FeedbackSpecs,
    IdentData,
    SimConfig,
    command_response,
    compare_by_hand,
    compare_with_model,
    design_feedback,
    explain_mismatch,
    identify,
    ol_step_family,
    open_loop_inverse,
    path_study,
    proportional,
    relative_sensitivity_tfs,
    root_locus,
    run_sweep,
    simulate,
    simulate_batch,
    verify_controller,
    verify_robustness,
)
from ev3drive.analysis.derivations import closed_loop_derivation, design_bundle
from ev3drive.design.certify import certify_box
from ev3drive.design.comparison import compare_families, comparison_timings
from ev3drive.design.families import (
    LeadLagDesign,
    PIDDesign,
    PIDesign,
    ProportionalDesign,
    TwoDOFDesign,
)
from ev3drive.design.optimise import optimise_family
from ev3drive.design.region import feasible_region
from ev3drive.design.sync import design_sync
from ev3drive.display import PlotMixin, Summary, freq, html_table
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.plots import dispatch


@pytest.fixture(scope="module")
def objs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One instance of every result class with a summary, built the way a notebook would."""
    run_id = simulate(SimConfig.lab_run("identify"))
    run_cl = simulate(SimConfig.lab_run("closed-loop", disturbance=True))
    data = IdentData.from_sim(run_id)
    fit = identify(data, fit_delay=False)
    sweep = run_sweep(vm_pct=[20, 40], freq_hz=[1 / 6])
    design = design_feedback(LAB_MODEL_BOX, FeedbackSpecs(), kc=4.0)
    lab = LabParams()
    kc = design.interval.recommended_kc
    mismatch = explain_mismatch(fit, config=run_id.config)
    robust = verify_robustness("closed-loop", n_robots=2, seed=0)
    family = ol_step_family(6.95, 0.095, 0.02, 0.005, km_values=[6.5, 7.5],
                            tm_values=[0.08, 0.12])
    bundle = design_bundle(LAB_MODEL_BOX, FeedbackSpecs(), kc=4.0, to_s=0.02)
    pid = PIDDesign(0.005, kp=2.69, ti_s=0.41, td_s=0.024)
    cert = certify_box(pid, LAB_MODEL_BOX, n=2, refine=False)
    from ev3drive.ident.calibrate import calibrate_log
    from ev3drive.ident.crossval import CrossValidation
    from ev3drive.ident.fidelity import replay_fidelity
    from ev3drive.ident.logs import read_log
    from ev3drive.ident.real import analyse_log

    real = analyse_log(data, fit_delay=False)
    # a program's log: the exported ev3dev2 loop on the fake brick, a ramp long enough to judge
    from ev3drive.export import build_spec, write_programs
    from ev3drive.export.runlog import judge_log, loop_timing, read_control_log
    from ev3drive.export.sil import run_on_fake_brick

    brick = tmp_path_factory.mktemp("brick")
    write_programs(build_spec(reference="ramp", duration_s=6.5, ident_duration_s=2.0), "ev3dev",
                   brick / "exp")
    assert run_on_fake_brick(brick / "exp" / "control_loop.py", brick / "run").returncode == 0
    run_log = read_control_log(brick / "run" / "control.csv")
    return {
        "LoopTiming": loop_timing(run_log, 0.005),
        "RunJudgement": judge_log(run_log),
        "ProportionalDesign": ProportionalDesign(0.005, kc=3.36),
        "LeadLagDesign": LeadLagDesign(0.005, k=3.6, zero_rad_s=9.5, pole_rad_s=20.3),
        "PIDesign": PIDesign(0.005, kp=2.7, ti_s=0.41),
        "PIDDesign": pid,
        "TwoDOFDesign": TwoDOFDesign(0.005),
        "Certificate": cert,
        "PointCertificate": cert.worst,
        "Optimum": optimise_family("p", LAB_MODEL_BOX, metric="margin", max_evals=2),
        "Comparison": compare_families(LAB_MODEL_BOX, comparison_timings(FeedbackSpecs()),
                                       ["p"]),
        "SyncDesign": design_sync(proportional(kc), LAB_MODEL_BOX, FeedbackSpecs()),
        "FeasibleRegion": feasible_region(
            LeadLagDesign(0.005, k=3.6, zero_rad_s=9.5, pole_rad_s=20.3), LAB_MODEL_BOX,
            FeedbackSpecs(), x_values=[9.5, 30.0], y_values=[2.9, 3.8]),
        "SimResult": run_cl,
        "SimResult(identify)": run_id,
        "BatchResult": simulate_batch(SimConfig(mode="closed-loop"),
                                      {"Kc": np.array([2.0, 4.0, 6.0])}, traces=False),
        "CompareResult": compare_by_hand(data, 7.0, 0.4),
        "WheelFit": fit.wheels[0],
        "SharedFit": fit.shared,
        "IdentResult": fit,
        "SweepPoint": sweep.points[0],
        "SweepResult": sweep,
        "MismatchReport": mismatch,
        "MismatchItem": mismatch.items[0],
        "Ablation": mismatch.ablations[0],
        "OpenLoopDesign": design.open_loop,
        "PointCheck": design.kc_check.worst_saturation,
        "KcCheck": design.kc_check,
        "Bound": design.interval.upper,
        "FeasibleInterval": design.interval,
        "TsStudyRow": design.ts_rows[1],
        "FeedbackDesign": design,
        "Margins": design.nominal.margins_d,
        "FeedbackAnalysis": design.nominal,
        "CommandResponse": command_response(4.0, 6.5, 0.12, FeedbackSpecs()),
        "SpecCheck": design.kc_check.worst_saturation.checks[2],
        "Verification": verify_controller("closed-loop"),
        "RobotVariant": robust.variants[1],
        "RobustnessResult": robust,
        "ModelComparison": compare_with_model(SimConfig.lab_run("closed-loop", Kc=kc), 6.95,
                                              0.095),
        "PathStudy": path_study(open_loop_inverse(6.95, 0.095, 0.02, 0.005), proportional(kc),
                                robot=RobotParams(), lab=lab),
        "RootLocus": root_locus(6.95, 0.095, kc, 0.005, interval=design.interval),
        "OpenLoopStepFamily": family,
        "StepCase": family.cases[0],
        "RelativeSensitivityTFs": relative_sensitivity_tfs(6.95, 0.095, 0.02, kc),
        "Derivation": closed_loop_derivation(LAB_MODEL_BOX, 0.02, 0.005, 4.0),
        "DesignBundle": bundle,
        "LogAnalysis": real,
        "WheelAnalysis": real.wheels[0],
        "DirectionFit": real.wheels[0].directions[0],
        "SegmentFit": real.wheels[0].segments[0],
        "Calibration": (cal := calibrate_log(read_log(Path(__file__).parent / "data"
                                                      / "real_logs" / "ev3dev_step_m50.txt"),
                                             RobotParams())),
        # a cross-validation's container, without the replays (they add no repr)
        "CrossValidation": CrossValidation(cal, (), (), "one log"),
        "Fidelity": replay_fidelity(read_log(Path(__file__).parent / "data" / "real_logs"
                                      / "ev3dev_step_m50.txt"), RobotParams()),
    }


def _all_subclasses(cls: type) -> set[type]:
    out = set()
    for sub in cls.__subclasses__():
        out |= {sub, *_all_subclasses(sub)}
    return out


def _import_everything() -> None:
    for mod in pkgutil.walk_packages(ev3drive.__path__, "ev3drive."):
        if not mod.name.endswith("__main__"):  # python -m entry points run the CLI
            with warnings.catch_warnings():  # a moved module's old name warns on import
                warnings.simplefilter("ignore", DeprecationWarning)
                importlib.import_module(mod.name)


# --- reprs -----------------------------------------------------------------------------------


def test_every_summary_class_is_tested_here(objs: dict[str, Any]) -> None:
    # a new result class with a summary must join the fixture (and the length bound below)
    _import_everything()
    assert {type(o) for o in objs.values()} == _all_subclasses(Summary)


def test_no_generated_dataclass_repr_hides_the_summary() -> None:
    # a dataclass declared without repr=False would replace Summary.__repr__ silently
    _import_everything()
    loud = sorted(c.__name__ for c in _all_subclasses(Summary) if c.__repr__ is not
                  Summary.__repr__)
    assert loud == []


def test_reprs_are_one_short_line(objs: dict[str, Any]) -> None:
    for key, o in objs.items():
        text = repr(o)
        name = type(o).__name__
        assert text.startswith(f"{name}(") and text.endswith(")"), key
        assert "\n" not in text and len(text) < 200, (key, len(text), text)


def test_design_repr_names_the_interval_margins_and_the_failing_corner(objs) -> None:
    assert repr(objs["FeedbackDesign"]) == (
        "FeedbackDesign(recommended Kc 3.36 in (3.08, 3.91), PM 34.9 deg nominal, 30.1 at "
        "(Km 7.5, Tm 0.12 s), Kc 4 fails the box: peak 101.2 % at (Km 6.5, Tm 0.12 s))")
    assert repr(objs["FeasibleInterval"]) == (
        "FeasibleInterval(Kc in (3.08, 3.91) %/deg, recommended 3.36, lower ramp error, upper "
        "no saturation at (Km 6.5, Tm 0.12 s), Ts 5 ms, delay 0)")
    assert repr(objs["KcCheck"]) == (
        "KcCheck(Kc 4, fails at 1 of 25 points, worst peak 101.2 % at (Km 6.5, Tm 0.12 s), "
        "worst ramp error 8.08 deg at (Km 6.5, Tm 0.08 s))")
    assert repr(objs["Bound"]) == "Bound(upper Kc 3.914, no saturation, at corner (Km_min, " \
                                  "Tm_max))"
    assert repr(objs["OpenLoopDesign"]) == (
        "OpenLoopDesign(from Km0 6.95, Tm0 0.095 s, To 0.02 s, Tustin at Ts 5 ms, COLnum "
        "[27.71, -54, 26.29], COLden [1, -1.556, 0.6049])")
    assert repr(objs["TsStudyRow"]) == (
        "TsStudyRow(Ts 5 ms, delay 1, GM 15.3 dB, PM 30.9 deg, stable up to Kc 19.5, "
        "peak 83.35 %, box Kc_max 3.55)")


def test_infeasible_design_says_which_specs_conflict() -> None:
    from ev3drive.model.params import ModelRanges

    d = design_feedback(ModelRanges(7.0, 0.09, 3.9, 8.0, 0.02, 0.12))
    assert repr(d.interval) == (
        "FeasibleInterval(no feasible Kc, ramp error needs Kc > 5.13, no saturation needs "
        "Kc < 2.71 at (Km 3.9, Tm 0.12 s), Ts 5 ms, delay 0)")
    assert repr(d).startswith("FeedbackDesign(no feasible Kc (ramp error needs > 5.13, no "
                              "saturation < 2.71), Kc 4 fails the box: peak 125.3 %")


def test_run_fit_and_verdict_reprs(objs: dict[str, Any]) -> None:
    assert repr(objs["SimResult"]) == (
        "SimResult(closed-loop + disturbance, Kc 4, 10 s at Ts 5 ms, peak controller output "
        "84.6/80.8 %, max error 21.1/20.2 deg, final x 0.210 m, heading -0.1 deg)")
    assert repr(objs["SimResult(identify)"]) == (
        "SimResult(identify, Vm 30 % at 1/6 Hz, 10 s at Ts 5 ms, peak controller output 30/30 %, "
        "final x 0.216 m, heading 5.4 deg)")
    assert repr(objs["BatchResult"]) == (
        "BatchResult(3 runs of closed-loop, Kc 2..6, summaries only, diverged 0)")
    assert repr(objs["IdentResult"]) == (
        "IdentResult(left Km 6.88, Tm 0.0933 s, fit 99.6 %, right Km 7.24, Tm 0.0935 s, fit "
        "99.7 %, shared Km 7.06, Tm 0.0934 s, worst fit 97.4 %)")
    assert repr(objs["CompareResult"]) == (
        "CompareResult(by hand Km 7, Tm 0.4 s, fit left 72.1 %, fit right 69.5 %)")
    assert repr(objs["Verification"]) == (
        "Verification(Kc 4 on the detailed robot, PASS, stable 0/0 reversals (limit 4) pass, "
        "ramp error 7.59/7.27 deg (limit 10.5) pass, peak controller output 81.6/81 % "
        "(limit 100) pass)")
    w = objs["WheelFit"]
    assert repr(w).startswith("WheelFit(left, Km 6.883 (") and repr(w).endswith(
        "fit 99.65 %)")


def test_reprs_read_the_numbers_the_object_holds(objs: dict[str, Any]) -> None:
    # no recomputation: change a held number and the repr follows it
    iv = dataclasses.replace(objs["FeasibleInterval"], recommended_kc=3.25)
    assert "recommended 3.25," in repr(iv)
    run = objs["SimResult"]
    fake = dataclasses.replace(run, summary={**run.summary, "max_abs_controller_left_pct": 12.5,
                                             "diverged": 1.0, "diverged_at_s": 2.5})
    assert "peak controller output 12.5/80.8 %" in repr(fake)
    assert repr(fake).endswith("DIVERGED at 2.5 s)")


def test_a_failed_verdict_is_loud(objs: dict[str, Any]) -> None:
    v = verify_controller("closed-loop", controller=proportional(60.0))
    assert repr(v) == (
        "Verification(Kc 60 on the detailed robot, FAIL, stable 44/44 reversals (limit 4) FAIL, "
        "ramp error not meaningful, peak controller output not meaningful)")
    r = verify_robustness("closed-loop", n_robots=0, controller=proportional(12.0))
    assert repr(r) == (
        "RobustnessResult(7 robots, failed 7, tightest ramp error 2.75 deg (mass 1.3 kg), "
        "tightest peak controller output 191 % FAIL (battery 7.0 V))")


class _Table(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.text: list[str] = []
        self.rows = 0

    def handle_starttag(self, tag: str, attrs: Any) -> None:
        self.tags.append(tag)
        self.rows += tag == "tr"

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def test_html_is_a_table_of_the_summary_and_details(objs: dict[str, Any]) -> None:
    for key, o in objs.items():
        page = o._repr_html_()
        p = _Table()
        p.feed(page)
        assert page.startswith("<table") and page.endswith("</table>"), key
        assert set(p.tags) <= {"table", "caption", "b", "tbody", "tr", "th", "td"}, key
        assert p.rows == len(o._summary_items()) + len(o._detail_items()) > 0, key
        assert p.text[0] == type(o).__name__, key
    p = _Table()
    p.feed(objs["FeasibleInterval"]._repr_html_())
    # "<" in a value is escaped, so the parser gives it back as text
    assert "Kc < 3.914 at corner (Km_min, Tm_max)" in p.text
    assert "Ts = 5 ms, no computation delay (u[k] = Kc e[k])" in p.text


def test_html_table_escapes_everything() -> None:
    assert html_table("a<b", [("x&y", "<script>")]) == (
        '<table class="ev3drive-summary"><caption style="text-align:left"><b>a&lt;b</b>'
        '</caption><tbody><tr><th style="text-align:left">x&amp;y</th>'
        '<td style="text-align:left">&lt;script&gt;</td></tr></tbody></table>')


def test_frequencies_print_as_the_lab_writes_them() -> None:
    assert [freq(f) for f in (1 / 6, 1 / 12, 1 / 3, 0.25, 2.0, 0.3)] == [
        "1/6 Hz", "1/12 Hz", "1/3 Hz", "1/4 Hz", "2 Hz", "3/10 Hz"]
    assert freq(0.123456) == "0.123 Hz" and freq(1 / 6, "") == "1/6"


# --- .plot() -------------------------------------------------------------------------------


def test_every_class_with_plot_is_registered() -> None:
    _import_everything()
    with_plot = _all_subclasses(PlotMixin)
    assert with_plot == set(dispatch.KINDS)
    default = dispatch.plot.dispatch(object)
    assert all(dispatch.plot.dispatch(c) is not default for c in with_plot)


def test_every_kind_draws_a_figure(objs: dict[str, Any]) -> None:
    drawn = set()
    for o in objs.values():
        if not isinstance(o, PlotMixin):
            continue
        for kind in dispatch.KINDS[type(o)]:
            fig = o.plot(kind)
            assert isinstance(fig, Figure) and fig.axes, (type(o).__name__, kind)
            drawn.add(type(o))
    assert drawn == set(dispatch.KINDS)


def test_plot_draws_the_object_it_is_called_on(objs: dict[str, Any]) -> None:
    fig = objs["FeedbackDesign"].plot()  # default kind: the feasible interval
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "Kc_min=3.08 (ramp error, edge Km_min (any Tm), e.g. corner (Km_min, Tm_max))" in labels
    assert "Kc under study=4" in labels
    assert objs["SimResult"].plot("xy").axes[0].get_title() == "Robot path (XY)"
    assert objs["Verification"].plot().axes[0].get_title() == (
        "closed-loop on the detailed robot: triangle reference (PASS)")


def test_unknown_kind_and_unknown_object_are_refused(objs: dict[str, Any]) -> None:
    with pytest.raises(ParameterError) as err:
        objs["SimResult"].plot("bode")
    assert str(err.value) == "kind = 'bode': a SimResult draws ['angles', 'commands', 'xy']"
    with pytest.raises(Ev3DriveError, match=r"^no figure for a int; ev3drive draws: "
                                            r"CompareResult, FeasibleInterval, "):
        dispatch.plot(3)


def test_results_do_not_import_the_plotting_layer() -> None:
    # .plot() looks the plotting layer up when called: building and printing results does not
    # load matplotlib
    code = ("import sys\nfrom ev3drive import SimConfig, simulate\n"
            "r = simulate(SimConfig.lab_run('closed-loop'))\nrepr(r); r._repr_html_()\n"
            "print(sorted(m for m in ('matplotlib', 'ev3drive.plots', 'ev3drive.plots.dispatch')"
            " if m in sys.modules))\nr.plot()\n"
            "print('ev3drive.plots.dispatch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "True"]


def test_figures_show_inline_only_in_a_running_kernel(monkeypatch) -> None:
    monkeypatch.delitem(sys.modules, "IPython", raising=False)
    assert dispatch.show_figures_inline() is False
    registered = {}
    png = SimpleNamespace(for_type=lambda cls, f: registered.update({cls: f}))
    shell = SimpleNamespace(display_formatter=SimpleNamespace(formatters={"image/png": png}))
    monkeypatch.setitem(sys.modules, "IPython", SimpleNamespace(get_ipython=lambda: shell))
    assert dispatch.show_figures_inline() is True
    monkeypatch.setitem(sys.modules, "IPython", SimpleNamespace(get_ipython=lambda: None))
    assert dispatch.show_figures_inline() is False  # IPython imported, no kernel running
    monkeypatch.delitem(sys.modules, "IPython")  # matplotlib's savefig looks at IPython too
    fig = Figure()
    fig.subplots().plot([0, 1])
    assert registered[Figure](fig)[:8] == b"\x89PNG\r\n\x1a\n"
