"""Parameter files: the lab's MATLAB script (never executed), TOML and JSON."""

from __future__ import annotations

import pytest

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.io.paramfile import load_param_file, parse_matlab_script, safe_eval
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
    assert "Robot_model_param.m:16" in text and "not a numeric assignment" in text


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
