"""``ev3drive simulate`` and ``ev3drive workshop`` as a user runs them."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.sim.results import SimResult

runner = CliRunner()


def test_simulate_writes_csv_sidecar_and_scopes(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--disturbance", "--Kc", "3",
                              "--duration", "4", "--out", str(out)])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in out.iterdir() if p.name != ".ev3drive")
    assert names == ["closed-loop-disturbance.csv", "closed-loop-disturbance.params.json",
                     "closed-loop-disturbance_angles.png", "closed-loop-disturbance_voltages.png",
                     "closed-loop-disturbance_xy.png"]
    run = SimResult.read_csv(out / "closed-loop-disturbance.csv")
    assert run.config.lab.kc == 3 and run.config.disturbance and run.time_s[-1] == 4.0


def test_simulate_json_and_sidecar_reproduce_the_run(tmp_path):
    a = runner.invoke(app, ["simulate", "--mode", "open-loop", "--freq", "1/4", "--duration",
                            "4", "--no-figures", "--json", "--out", str(tmp_path / "a")])
    assert a.exit_code == 0, a.output
    data = json.loads(a.stdout)
    assert data["config"]["lab"]["sq_wave_freq_hz"] == 0.25
    side = tmp_path / "a" / "open-loop.params.json"
    b = runner.invoke(app, ["simulate", "--params", str(side), "--no-figures", "--json",
                            "--out", str(tmp_path / "b")])
    assert b.exit_code == 0, b.output
    assert json.loads(b.stdout)["summary"] == data["summary"]
    assert (tmp_path / "a" / "open-loop.csv").read_text() == \
        (tmp_path / "b" / "open-loop.csv").read_text()


def test_switches_select_the_mode_and_conflicts_are_refused(tmp_path):
    ok = runner.invoke(app, ["simulate", "--sw1", "up", "--sw2", "down", "--sw3", "up", "--sw4",
                             "down", "--sw5", "up", "--duration", "1", "--no-figures",
                             "--out", str(tmp_path)])
    assert ok.exit_code == 0, ok.output
    assert (tmp_path / "closed-loop-disturbance.csv").exists()
    bad = runner.invoke(app, ["simulate", "--sw1", "up", "--sw2", "up", "--sw3", "up", "--sw4",
                              "down", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2
    assert "SW1=up SW2=up" in bad.output


@pytest.mark.parametrize("args", [
    ["--tm", "-0.1"], ["--ts", "abc"], ["--duration", "10.001"], ["--substeps", "0"],
    ["--mode", "feedback"], ["--ts", "4", "--duration", "8"], ["--vm", "nan"],
    ["--params", "missing.toml"], ["--kc", "0"],
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, args):
    out = tmp_path / "never"
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", *args, "--out", str(out)]
                        if "--mode" not in args else ["simulate", *args, "--out", str(out)])
    assert res.exit_code == 2, res.output  # bad input, never a traceback (exit 1)
    assert not out.exists()
    assert not list(tmp_path.glob(".ev3drive-staging-*"))


def test_matlab_script_as_params(tmp_path):
    m = tmp_path / "Robot_model_param.m"
    m.write_text("Ts = 0.005;\nKm = 6.8; Tm = 0.095;\nCOL = tf([1], [1 1]);\n")
    res = runner.invoke(app, ["simulate", "--params", str(m), "--duration", "2", "--json",
                              "--no-figures", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["config"]["lab"]["km"] == 6.8
    assert "Robot_model_param.m:3" in res.stderr


def test_every_option_documents_its_unit():
    res = runner.invoke(app, ["simulate", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for unit in ("% of supply", "deg/(s %)", "%/deg", "deg/s", "Hz", "s.", "V", "kg"):
        assert unit in res.output, unit
