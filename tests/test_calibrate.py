"""``ev3drive calibrate``: the detailed motor fitted to a real log (ident/calibrate.py).

Checked on a synthetic log first (a robot with known parameters, replayed on the real log's
time stamps and commands, encoder rounded to whole degrees: the fit must find them), then on
the public ev3dev step log kept as a fixture, and through the CLI (the parameter file it
writes is read back by every command's ``--params``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.ident.calibrate import calibrate_log, simulate_log
from ev3drive.ident.data import IdentData
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import preset
from ev3drive.sim.config import SimConfig

LOGS = Path(__file__).parent / "data" / "real_logs"
STEP = LOGS / "ev3dev_step_m50.txt"


def test_a_synthetic_step_log_gives_back_the_robot_that_made_it():
    real = read_log(STEP)
    bench = preset("bench")
    motor = dataclasses.replace(bench.left, ke_v_s_rad=1.1 * bench.left.ke_v_s_rad,
                                inertia_kg_m2=0.8 * bench.left.inertia_kg_m2)
    # both motors alike, as the calibration models a one-motor log (the lifted robot's two
    # wheels still share its 1 g body)
    truth = dataclasses.replace(bench, left=motor, right=motor)
    angle = np.round(simulate_log(truth, real))  # whole degrees, as an encoder reads
    data = IdentData(real.time_s, real.command_pct, angle, source="synthetic")
    cal = calibrate_log(data, bench, preset="bench")
    got = {p.name: p for p in cal.parameters}
    assert set(got) == {"ke_v_s_rad", "inertia_kg_m2"}  # one level: the rest is held
    assert got["ke_v_s_rad"].value == pytest.approx(truth.left.ke_v_s_rad, rel=1e-3)
    assert got["inertia_kg_m2"].value == pytest.approx(truth.left.inertia_kg_m2, rel=1e-2)
    for p in got.values():  # and the intervals hold the truth
        lo, hi = p.ci95
        assert lo <= getattr(truth.left, p.name) <= hi, p
    assert cal.fit_after_pct > 99.9
    assert "coulomb_n_m" in cal.held and "resistance_ohm" in cal.held


def test_the_public_step_log_is_fitted_from_92_to_99p9_percent():
    cal = calibrate_log(read_log(STEP), preset("lab"), preset="lab")
    assert cal.fit_before_pct == pytest.approx(91.76, abs=0.01)
    assert cal.fit_after_pct == pytest.approx(99.91, abs=0.01)
    assert cal.rms_after_deg < 0.6 < 47.0 < cal.rms_before_deg
    got = {p.name: p for p in cal.parameters}
    assert got["ke_v_s_rad"].value == pytest.approx(0.5045, abs=1e-4)
    assert got["inertia_kg_m2"].value == pytest.approx(1.770e-3, abs=1e-5)
    assert not any(p.at_bound for p in cal.parameters)
    assert cal.correlated == ()
    # both motors are the calibrated one
    assert cal.robot.right == cal.robot.left


def test_cli_calibrate_writes_a_parameter_file_every_command_reads(tmp_path):
    out = tmp_path / "cal"
    res = CliRunner().invoke(app, ["calibrate", "--log", str(STEP), "--preset", "bench",
                                   "--json", "--out", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["fit_before_pct"] == pytest.approx(86.98, abs=0.01)
    assert doc["fit_after_pct"] == pytest.approx(99.91, abs=0.01)
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "calibrated.toml", "calibration.json", "calibration.png"]
    from ev3drive.apps.cli.common import build_config
    config, _ = build_config(out / "calibrated.toml")
    ke = next(p["value"] for p in doc["parameters"] if p["name"] == "ke_v_s_rad")
    assert config.robot.left.ke_v_s_rad == config.robot.right.ke_v_s_rad == ke
    assert config.robot.left.static_friction_n_m == 0.04  # the bench preset's, held
    assert isinstance(config, SimConfig)
    sim = CliRunner().invoke(app, ["simulate", "--params", str(out / "calibrated.toml"),
                                   "--no-figures", "--duration", "1", "--json", "--out",
                                   str(tmp_path / "sim")])
    assert sim.exit_code == 0, sim.output
    assert json.loads(sim.stdout)["config"]["robot"]["left"]["ke_v_s_rad"] == ke
    # a sine replayed on the step's calibration is a prediction beyond what the step held
    fid = CliRunner().invoke(app, ["fidelity", "--params", str(out / "calibrated.toml"),
                                   "--log", str(LOGS / "ev3dev_sine_1pi.txt"), "--json"])
    assert fid.exit_code == 0, fid.output
    got = json.loads(fid.stdout)
    assert got["calibrated_on_this_log"] is False
    assert got["extrapolation"].startswith("the fit held reverse_gain, coulomb_n_m, "
                                           "pwm_offset_pct, static_friction_n_m at the preset's")
    assert doc["fitted_content"]["command_max_pct"] == 50.0


def test_cli_calibrate_of_a_missing_log_exits_2_naming_it_and_writes_nothing(tmp_path):
    out = tmp_path / "cal"
    missing = tmp_path / "nope.txt"
    res = CliRunner().invoke(app, ["calibrate", "--log", str(missing), "--out", str(out)])
    assert res.exit_code == 2
    assert "nope.txt" in res.output
    assert not out.exists()


def test_the_calibrations_repr_gives_the_fit_before_and_after():
    cal = calibrate_log(read_log(STEP), preset("lab"))
    assert repr(cal) == "Calibration(fit before 91.8 %, fit after 99.9 %)"
