"""Parameter files: the lab's MATLAB script (never executed), TOML and JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.io.matlab import ExpressionError, TransferFunction, evaluate
from ev3drive.io.paramfile import load_param_file, parse_matlab_script, safe_eval
from ev3drive.model.controllers import tustin_open_loop_coeffs
from ev3drive.sim.config import SimConfig

# The public Robot_model_param.m as reference.md section 1 describes it.
LAB_SCRIPT = """\
clear all; close all; clc
% Robot model parameters
Ts = 0.005;          % sampling period (s)
SqWaveFreq = 1/6;    % Hz
Vm = 30;
Km = 7; Tm = 0.4;
Km0 = 6.95;
Tm0 = 0.095;
To = 2*Ts + 0.01;
COL = tf([Tm0 1 0], Km0*[To*To 2*To 1]);
COLdisc = c2d(COL, Ts, 'tustin');
[COLnum, COLden] = tfdata(COLdisc, 'v');
ThDotRef = 210;
Kc = 4;
x0 = 0;
open_system('Robot_model')
"""


def test_lab_script_is_read_with_arithmetic_and_line_numbered_notes():
    values, notes = parse_matlab_script(LAB_SCRIPT)
    assert values == {"Ts": 0.005, "SqWaveFreq": pytest.approx(1 / 6), "Vm": 30, "Km": 7,
                      "Tm": 0.4, "Km0": 6.95, "Tm0": 0.095, "To": pytest.approx(0.02),
                      "ThDotRef": 210, "Kc": 4}
    text = "\n".join(notes)
    assert "Robot_model_param.m:10" in text and "computed by ev3drive" in text  # tf line
    assert "Robot_model_param.m:12" in text  # tfdata line
    assert "Robot_model_param.m:15: 'x0' is not a lab parameter" in text
    assert "Robot_model_param.m:16: 'open_system('Robot_model')' is a Simulink command" in text


@pytest.mark.parametrize("line", ["Km = 7 +", "Km = 'seven'", "Km = undefined_name * 2",
                                  "Km = __import__('os')", "Km = 1/0"])
def test_malformed_assignment_is_refused_with_its_line_number(line):
    with pytest.raises(ParameterError) as info:
        parse_matlab_script(f"Ts = 0.005;\n{line};\n")
    assert info.value.name == "Robot_model_param.m:2"


def test_safe_eval_is_arithmetic_only():
    assert safe_eval("2^3 + 1/4", {}) == 8.25
    assert safe_eval("2*Ts", {"Ts": 0.005}) == 0.01
    for bad in ("open('x')", "Ts.real", "[1, 2]", "1 if 1 else 2", "lambda: 1"):
        with pytest.raises(ValueError):
            safe_eval(bad, {"Ts": 0.005})


def test_files_of_each_kind_build_a_config(tmp_path):
    m = tmp_path / "Robot_model_param.m"
    m.write_text(LAB_SCRIPT)
    cfg = SimConfig.from_dict(load_param_file(m).data)
    assert cfg.lab.tm_s == 0.4 and cfg.lab.to_s == pytest.approx(0.02)
    toml = tmp_path / "p.toml"
    toml.write_text('[sim]\nmode = "closed-loop"\n[lab]\nKc = 3.5\n[robot.battery]\n'
                    "open_circuit_v = 7.0\n")
    cfg = SimConfig.from_dict(load_param_file(toml).data)
    assert (cfg.mode, cfg.lab.kc, cfg.robot.battery.open_circuit_v) == ("closed-loop", 3.5, 7.0)


@pytest.mark.parametrize(("name", "text", "match"), [
    ("p.toml", "[lab\nKc = 3", "malformed TOML"),
    ("p.toml", "[lab]\nKp = 3\n", "unknown lab parameter"),
    ("p.toml", "[robot.body]\nmass_kg = -1\n", "body.mass_kg"),
    ("p.toml", "[sim]\nspeed = 3\n", "unknown simulation setting"),
    ("p.json", "[1, 2]", "object of sections"),
    ("p.yaml", "a: 1", "unknown file type"),
])
def test_bad_parameter_files_are_refused(tmp_path, name, text, match):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(Ev3DriveError, match=match):
        SimConfig.from_dict(load_param_file(f).data)


# --- what a lab script holds  ----------------------------------------------

SCRIPTS = Path(__file__).parent / "data" / "lab_scripts"


def test_the_2020_script_loads_with_a_note_for_each_skipped_statement():
    pf = load_param_file(SCRIPTS / "Robot_model_param_2020.m")
    assert pf.data == {"lab": {"ts_s": 0.005, "sq_wave_freq_hz": 1 / 6, "vm_pct": 30.0,
                               "km": 7.0, "tm_s": 0.4, "km0": 14.7, "tm0_s": 0.028,
                               "to_s": 0.02, "thdot_ref_deg_s": 210.0, "kc": 4.0}}
    src = "Robot_model_param_2020.m"
    assert pf.notes[:4] == (
        f"{src}:17: COL is C_OL(s) of the lab's Km0, Tm0, To (checked equal); ev3drive's "
        "open-loop controller C_OL is computed by ev3drive itself from Km0, Tm0, To and Ts; "
        "skipped",
        f"{src}:18: COLdisc is C_OL(z) of the lab's Km0, Tm0, To, Ts (checked equal); "
        "ev3drive's open-loop controller C_OL is computed by ev3drive itself from Km0, Tm0, To "
        "and Ts; skipped",
        f"{src}:19: COLnum, COLden are the coefficients of C_OL(z) (checked equal); ev3drive's "
        "open-loop controller C_OL is computed by ev3drive itself from Km0, Tm0, To and Ts; "
        "skipped",
        f"{src}:25: 'figure(1)' is plotting; skipped")
    # the plotting loop whose body uses i (Kmm = Km*2^i) is skipped, not refused
    assert (f"{src}:26-30: for loop over i skipped (ev3drive evaluates the script's "
            "assignments; it does not run loops or branches); it assigns Kmm, G") in pf.notes
    assert pf.notes[-1] == (f"{src}:33: 'open_system('Robot_model')' is a Simulink command "
                            "(ev3drive is the simulator); skipped")
    assert len(pf.notes) == 12


def test_the_next_workshop_script_evaluates_vectors_sind_and_the_s_idiom():
    pf = load_param_file(SCRIPTS / "workshop4_param.m")
    assert pf.data["lab"] == {"ts_s": 0.005, "sq_wave_freq_hz": 1 / 6, "vm_pct": 30.0,
                              "km": 6.95, "tm_s": 0.095, "km0": 6.95, "tm0_s": 0.095,
                              "to_s": 0.02, "thdot_ref_deg_s": 210.0, "kc": 4.0}
    text = "\n".join(pf.notes)
    src = "workshop4_param.m"
    assert f"{src}:19: 'initcond' is not a lab parameter ev3drive uses; ignored" in text
    assert f"{src}:20: 'K' is not a lab parameter" in text  # a matrix continued with ...
    assert f"{src}:25: s = tf('s'), the transform variable" in text
    assert f"{src}:26: C is C_OL(s) of the lab's Km0, Tm0, To (checked equal)" in text
    assert f"{src}:28: numCOLd, denCOLd are the coefficients of C_OL(z) (checked equal)" in text
    assert f"{src}:30-32: if block skipped" in text
    assert f"{src}:33: 'sim('Robot_model_ws4')' is a Simulink command" in text


def test_the_script_notes_reach_the_cli(tmp_path):
    res = CliRunner().invoke(app, ["simulate", "--params", str(SCRIPTS / "workshop4_param.m"),
                                   "--duration", "1", "--no-figures", "--json",
                                   "--out", str(tmp_path / "o")], env={"COLUMNS": "500"})
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["config"]["lab"]["km"] == 6.95
    assert "workshop4_param.m:26: C is C_OL(s)" in res.stderr


@pytest.mark.parametrize(("expr", "value"), [
    ("[0; -0.05; 0; 0]", [[0.0], [-0.05], [0.0], [0.0]]),
    ("[1 -2]", [[1.0, -2.0]]), ("[1 - 2]", -1.0), ("[a' b']", [[1.0, 3.0], [2.0, 4.0]]),
    ("[1 2; 3 4]*[1; 1]", [[3.0], [7.0]]), ("0:0.5:1.5", [[0.0, 0.5, 1.0, 1.5]]),
    ("Km0*[To*To 2*To 1]", [[6.95 * 0.02 * 0.02, 6.95 * 2 * 0.02, 6.95]]),
    ("9^9^9", 387420489.0 ** 9), ("-2^2", -4.0), ("2^-1", 0.5), ("sind(30)", 0.5),
    ("cosd(90)", 0.0), ("sind(180)", 0.0), ("sqrt(2)^2", 2.0000000000000004),
    ("exp(1)", math.e), ("pi/2", math.pi / 2), ("x(3)", 3.0), ("c(2, 1)", 3.0), ("c(2)", 3.0),
])
def test_evaluate_reads_matlab_values(expr, value):
    env = {"Km0": 6.95, "To": 0.02, "x": evaluate("[1 2 3]"), "a": evaluate("[1 2]"),
           "b": evaluate("[3 4]"), "c": evaluate("[1 2; 3 4]")}
    got = evaluate(expr, env)
    if isinstance(value, list):
        assert got.tolist() == value
    else:
        assert got == pytest.approx(value, rel=1e-15, abs=0.0)


@pytest.mark.parametrize(("expr", "message"), [
    ("10^400", "10^400 overflows (beyond 1.8e+308)"),
    ("1e400", "1e400 is too large (beyond 1.8e+308)"),
    ("exp(1000)", "the result overflows (beyond 1.8e+308) or is undefined"),
    ("(-8)^(1/3)", "(-8)^(0.333333) is complex: complex values are not supported"),
    ("sqrt(-1)", "sqrt(-1) is complex: complex values are not supported"),
    ("3 + 2i", "2i is complex: complex numbers are not supported"),
    ("2*i", "i is the imaginary unit here: complex values are not supported"),
    ("(" * 50 + "1" + ")" * 50, "nested more than 40 levels deep"),
    ("1" + "+1" * 2000, "an expression of 4001 characters (at most 4000)"),
    ("zeros(1000, 1000)", "zeros of 1000000 elements (at most 10000)"),
    ("1:1e6", "a range of 1000000 elements (at most 10000)"),
    ("Inf", "Inf is not finite"), ("1/0", "division by zero"),
    ("Km > 3", "comparisons and logical operators ('>') are not evaluated"),
    ("system('rm -rf /')", "calls system, which ev3drive does not evaluate"),
    ("__import__('os')", "unexpected character '_'"),
    ("[1 2] * [3 4]", "inner sizes do not match for '*': 1x2 times 1x2"),
])
def test_evaluate_is_bounded_and_refuses_what_it_cannot_compute(expr, message):
    with pytest.raises(ExpressionError) as exc:
        evaluate(expr, {"Km": 7.0})
    assert str(exc.value) == message


def test_transfer_function_idioms_match_the_closed_form_tustin():
    env = {"Km0": 6.95, "Tm0": 0.095, "To": 0.02, "Ts": 0.005}
    env["s"] = evaluate("tf('s')")
    c = evaluate("(Tm0*s + 1)*s/(Km0*(To*s + 1)^2)", env)
    assert isinstance(c, TransferFunction) and c.ts_s is None
    env["Cd"] = evaluate("c2d(C, Ts, 'tustin')", {**env, "C": c})
    num, den = evaluate("tfdata(Cd, 'v')", env, nargout=2)
    want_num, want_den = tustin_open_loop_coeffs(6.95, 0.095, 0.02, 0.005)
    assert num.ravel() == pytest.approx(want_num, rel=1e-12)
    assert den.ravel() == pytest.approx(want_den, rel=1e-12)


def test_a_script_controller_other_than_c_ol_is_noted_with_how_to_run_it():
    _, notes = parse_matlab_script("Ts = 0.01;\nCd = tf([2 -1], [1 -0.5], Ts);\n"
                                   "[n, d] = tfdata(Cd, 'v');\n", "p.m")
    assert notes[-1] == (
        "p.m:3: n = [2 -1], d = [1 -0.5] are not the coefficients of the lab's C_OL(z) "
        "(ev3drive's open-loop controller C_OL is computed by ev3drive itself from Km0, Tm0, "
        "To and Ts); ev3drive does not use them: to run them, give a TOML file with a "
        "controllers.left and a controllers.right table holding num = [2 -1], den = [1 -0.5] "
        "and input = \"reference\"")


@pytest.mark.parametrize(("script", "message"), [
    ("x = load('fit.mat');\nKm = x*2;\n",
     "p.m:2 = 'Km = x*2': Km cannot be evaluated: x (line 1) is not evaluated: calls load, "
     "which ev3drive does not evaluate"),
    ("Km = [6.9 7.1];\n", "p.m:1 = 'Km = [6.9 7.1]': Km must be a number, not a 1x2 matrix"),
    ("Kc = 4;\nKc(2) = 3;\n", "p.m:2 = 'Kc(2) = 3': Kc must be a single number; "
     "'Kc(2) = ...' makes it an array"),
    ("Km = 7;\nfor i = 1:3\n  Kmm = Km*2^i;\nend\nKm = Kmm;\n",
     "p.m:5 = 'Km = Kmm': Km cannot be evaluated: Kmm is assigned only inside the for loop "
     "at lines 2-4, which ev3drive does not run"),
])
def test_a_value_the_run_needs_is_refused_naming_file_line_and_why(script, message):
    with pytest.raises(ParameterError) as exc:
        parse_matlab_script(script, "p.m")
    assert str(exc.value) == message


def test_utf8_bom_and_continuations_and_block_comments_are_accepted(tmp_path):
    toml = tmp_path / "bom.toml"
    toml.write_bytes(b"\xef\xbb\xbf[lab]\nKc = 3.5\n")
    assert load_param_file(toml).data == {"lab": {"kc": 3.5}}
    m = tmp_path / "bom.m"
    m.write_bytes(b"\xef\xbb\xbf%{\nKm = 999\n%}\nKm = 6 + ...\n  1; % seven\n")
    pf = load_param_file(m)
    assert pf.data == {"lab": {"km": 7.0}}
    assert pf.origins.name("lab.km") == "bom.m:4: Km"


def test_km_copied_from_a_plausible_ke_is_accepted_with_a_note():
    values, notes = parse_matlab_script("Ke = 7.1;\nKm = Ke;\n", "p.m")
    assert values == {"Km": 7.1}
    assert notes[-1] == ("p.m:2: Km = Ke copies Ke (line 1), which looks like a back-EMF or "
                         "torque constant (V s/rad, N m/A), not the gain of G(s) = "
                         "Km/(s(Tm s+1)) in deg/(s %): check its units")


def test_the_schema_sim_section_is_simconfigs_settings():
    import dataclasses

    from ev3drive.io.schema import _Sim

    # objects have their own sections; the timing model is sim.timing, a table of its own
    # (tests/test_timing.py reads a jittered run's sidecar back)
    objects = {"robot", "lab", "reference", "test_signal", "controller_left",
               "controller_right"}
    assert set(_Sim.model_fields) == {f.name for f in dataclasses.fields(SimConfig)} - objects
