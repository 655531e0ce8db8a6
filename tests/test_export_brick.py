"""Exported programs on a fake brick: the real python-ev3dev2 on a fake sysfs tree.

:func:`ev3drive.export.sil.run_on_fake_brick` runs a generated ev3dev2 program under the real
python-ev3dev2 (PyPI ``python-ev3dev2`` 2.1) with ``Device.DEVICE_ROOT_PATH`` pointing at a
directory laid out like ``/sys/class``; a virtual clock drives the brick's motors and fires the
events (SIGINT, SIGTERM, a garbled encoder file) at given virtual times, so nothing depends on
the machine's timing. The Pybricks programs are compiled by ``mpy-cross`` as the brick would.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.export import build_spec, programs, write_programs
from ev3drive.export.program_core import END_MARK
from ev3drive.export.sil import find_c_compiler, run_on_fake_brick, run_python_program
from ev3drive.sim.run import simulate

pytest.importorskip("ev3dev2")
runner = CliRunner()
START_S = 3.0  # the default countdown: the run's sample 0 is at this virtual time
TS = 0.005


def _log(path: Path) -> tuple[dict[str, np.ndarray], str]:
    lines = path.read_text().splitlines()
    end = [ln for ln in lines if ln.startswith(END_MARK)]
    rows = [ln for ln in lines[1:] if not ln.startswith("#")]
    header = lines[0].split(",")
    data = np.array([[float(c) for c in ln.split(",")] for ln in rows]).reshape(-1, len(header))
    return {h: data[:, j] for j, h in enumerate(header)}, (end[-1] if end else "")


def _stopped(run) -> None:
    for port in ("B", "C"):
        assert run.motors[port]["command"] == "stop", run.motors
        assert run.motors[port]["duty"] == 0, run.motors


@pytest.fixture(scope="module")
def ev3dev_prog(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("ev3dev")
    write_programs(build_spec(duration_s=4.0, ident_duration_s=4.0), "ev3dev", d)
    return d


def test_a_whole_run_completes_stops_and_logs_every_sample(ev3dev_prog: Path,
                                                           tmp_path: Path) -> None:
    run = run_on_fake_brick(ev3dev_prog / "control_loop.py", tmp_path)
    assert run.returncode == 0, run.stderr
    _stopped(run)
    log, end = _log(tmp_path / "control.csv")
    assert np.array_equal(log["sample"], np.arange(801))
    assert end.startswith(END_MARK + "completed: 801 samples")
    assert (log["battery_v"] == 8.0).all()
    # the countdown: nothing is written to the motors before it ends
    first = min(t for t, port, attr, v in run.events if attr == "duty_cycle_sp")
    assert first == pytest.approx(START_S)
    # the loop followed the reference: the fake's motor is the lab model, Kc = 4 (a lag of
    # 210 / (4 * 7) = 7.5 deg on the slopes, more at the reversal)
    assert np.abs(log["ref_left_deg"] - log["angle_left_deg"]).max() < 25.0
    assert np.median(np.abs(log["ref_left_deg"] - log["angle_left_deg"])) < 9.0


@pytest.mark.parametrize("kind,code,why", [("SIGINT", 130, "interrupted (SIGINT, Ctrl-C)"),
                                           ("SIGTERM", 143, "interrupted (signal 15)")])
def test_a_signal_stops_the_motors_and_keeps_the_log(ev3dev_prog: Path, tmp_path: Path,
                                                     kind: str, code: int, why: str) -> None:
    # two seconds into the run, the motors driving at about 31 %
    run = run_on_fake_brick(ev3dev_prog / "control_loop.py", tmp_path,
                            events=[{"t": START_S + 2.0, "kind": kind}])
    assert run.returncode == code, run.stderr
    _stopped(run)
    log, end = _log(tmp_path / "control.csv")
    assert end == END_MARK + why
    assert np.array_equal(log["sample"], np.arange(400))  # every sample before the signal
    assert abs(log["command_left_pct"][-1]) > 20


def test_an_exception_stops_the_motors_and_keeps_the_log(ev3dev_prog: Path,
                                                         tmp_path: Path) -> None:
    run = run_on_fake_brick(ev3dev_prog / "control_loop.py", tmp_path,
                            events=[{"t": START_S + 2.0, "kind": "garble", "port": "B"}])
    assert run.returncode == 1 and "ValueError" in run.stderr
    _stopped(run)
    log, end = _log(tmp_path / "control.csv")
    assert end.startswith(END_MARK + "error: ValueError(")
    assert log["sample"].size == 400


def test_a_motor_counting_against_its_drive_is_aborted_within_a_second(
        ev3dev_prog: Path, tmp_path: Path) -> None:
    run = run_on_fake_brick(ev3dev_prog / "control_loop.py", tmp_path,
                            motors={"B": {"reversed": True}, "C": {}})
    assert run.returncode == 1
    _stopped(run)
    log, end = _log(tmp_path / "control.csv")
    stop_t = max(t for t, port, attr, v in run.events if attr == "command" and v == "stop")
    assert stop_t - START_S <= 1.0
    assert log["time_s"][-1] <= 1.0
    assert end.startswith(END_MARK + "aborted: at sample ") and "left wheel" in end


def test_an_empty_battery_is_refused_before_anything_moves(ev3dev_prog: Path,
                                                           tmp_path: Path) -> None:
    run = run_on_fake_brick(ev3dev_prog / "control_loop.py", tmp_path, battery_v=6.2)
    assert run.returncode == 1
    assert not [e for e in run.events if e[2] == "duty_cycle_sp" and e[3] != "0"]
    _, end = _log(tmp_path / "control.csv")
    assert end == END_MARK + ("aborted: battery 6.20 V below 6.5 V: charge it (Km falls with "
                              "the voltage)")


def test_medium_motors_polarity_and_the_wrong_motor_type(tmp_path: Path) -> None:
    medium = {"B": {"driver": "lego-ev3-m-motor"}, "C": {"driver": "lego-ev3-m-motor"}}
    write_programs(build_spec(duration_s=1.0, ident_duration_s=1.0, motor="medium",
                              right_polarity="inversed"), "ev3dev", tmp_path / "m")
    run = run_on_fake_brick(tmp_path / "m" / "control_loop.py", tmp_path / "rm", motors=medium)
    assert run.returncode == 0, run.stderr
    assert ("C", "polarity", "inversed") in {(p, a, v) for _, p, a, v in run.events}
    assert ("B", "polarity", "normal") in {(p, a, v) for _, p, a, v in run.events}
    write_programs(build_spec(duration_s=1.0, ident_duration_s=1.0, motor="auto"), "ev3dev",
                   tmp_path / "a")
    assert run_on_fake_brick(tmp_path / "a" / "control_loop.py", tmp_path / "ra",
                             motors=medium).returncode == 0
    write_programs(build_spec(duration_s=1.0, ident_duration_s=1.0), "ev3dev", tmp_path / "l")
    wrong = run_on_fake_brick(tmp_path / "l" / "control_loop.py", tmp_path / "rl",
                              motors=medium)
    assert wrong.returncode == 1 and "LargeMotor(outB) is not connected" in wrong.stderr


def test_ident_program_runs_on_the_brick_and_stops(tmp_path: Path, ev3dev_prog: Path) -> None:
    run = run_on_fake_brick(ev3dev_prog / "ident_test.py", tmp_path)
    assert run.returncode == 0, run.stderr
    _stopped(run)
    _, end = _log(tmp_path / "ident.csv")
    assert end.startswith(END_MARK + "completed: 801 samples")


PARAMS = """\
[robot.firmware]
command_limit_pct = 50.0
[sim]
mode = "closed-loop"
sync_kp = 0.5
sync_ki = 2.0
delay_samples = 1
duration_s = 4.0
"""


@pytest.fixture(scope="module")
def from_params(tmp_path_factory):
    d = tmp_path_factory.mktemp("params")
    (d / "p.toml").write_text(PARAMS)
    r = runner.invoke(app, ["export", "--target", "ev3dev", "--params", str(d / "p.toml"),
                            "--out", str(d / "prog"), "--json"])
    assert r.exit_code == 0, r.output
    r2 = runner.invoke(app, ["simulate", "--params", str(d / "p.toml"), "--out",
                             str(d / "sim"), "--json"])
    assert r2.exit_code == 0, r2.output
    return d, json.loads(r.stdout)


def test_export_carries_the_limit_sync_and_delay_of_a_parameter_file(from_params) -> None:
    d, manifest = from_params
    assert manifest["command_limit_pct"] == 50.0
    assert manifest["sync"] == {"kp": 0.5, "ki": 2.0}
    assert manifest["delay_samples"] == 1 and manifest["duration_s"] == 4.0
    # the program equals simulate --params on the same file, sample for sample
    from ev3drive.apps.cli.common import build_config

    config, _ = build_config(d / "p.toml")
    res = simulate(config)
    assert np.abs(res.command_pct).max() == 50.0  # the limit binds in this run
    assert np.abs(res.command_pct[:, 0] - res.command_pct[:, 1]).max() > 0  # the layer acts
    run = run_python_program(d / "prog" / "control_loop.py", res.angle_deg, d / "sil")
    assert np.array_equal(run.commands, res.command_pct)


def test_the_brick_honours_the_limit_and_the_sync_layer(from_params, tmp_path: Path) -> None:
    d, _ = from_params
    # motors 10 % apart: the layer drives the weaker one harder to keep the wheels together
    apart = {"B": {"km": 7.0}, "C": {"km": 6.3}}
    run = run_on_fake_brick(d / "prog" / "control_loop.py", tmp_path, motors=apart)
    assert run.returncode == 0, run.stderr
    log, _ = _log(tmp_path / "control.csv")
    assert np.abs(log["command_left_pct"]).max() == 50
    assert np.abs(log["command_right_pct"]).max() == 50
    # (at the limit both wheels are driven flat out and no layer helps: judge the mean)
    diff = np.abs(log["angle_left_deg"] - log["angle_right_deg"]).mean()
    # the same program without the layer lets the wheels drift further apart
    (tmp_path / "nosync.toml").write_text(PARAMS.replace("sync_kp = 0.5", "sync_kp = 0.0")
                                          .replace("sync_ki = 2.0", "sync_ki = 0.0"))
    r = runner.invoke(app, ["export", "--target", "ev3dev", "--params",
                            str(tmp_path / "nosync.toml"), "--out", str(tmp_path / "ns")])
    assert r.exit_code == 0, r.output
    off = run_on_fake_brick(tmp_path / "ns" / "control_loop.py", tmp_path / "off",
                            motors=apart)
    assert off.returncode == 0, off.stderr
    log_off, _ = _log(tmp_path / "off" / "control.csv")
    diff_off = np.abs(log_off["angle_left_deg"] - log_off["angle_right_deg"]).mean()
    assert diff < 0.85 * diff_off, (diff, diff_off)  # measured 1.24 vs 1.56 deg


@pytest.mark.parametrize("text,option", [
    ("[robot.firmware]\ninteger_command = false\n", "robot.firmware.integer_command"),
    ("[signals.reference_left]\nkind = \"ramp\"\namplitude = 100.0\n"
     "[signals.reference_right]\nkind = \"ramp\"\namplitude = 90.0\n",
     "signals.reference_right"),
])
def test_a_setting_a_program_cannot_carry_is_refused_by_name(tmp_path: Path, text: str,
                                                             option: str) -> None:
    (tmp_path / "p.toml").write_text(text)
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", "--target", "ev3dev", "--params",
                            str(tmp_path / "p.toml"), "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert option in " ".join(r.output.split())
    assert not out.exists()


# the test extra installs mpy-cross into the venv, whose bin/ need not be on PATH (make test
# runs .venv/bin/python directly): look beside the interpreter too
MPY = shutil.which("mpy-cross") or shutil.which("mpy-cross", path=str(Path(sys.executable).parent))
_ON_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.mark.skipif(MPY is None and not _ON_CI, reason="mpy-cross not installed (the test extra)")
@pytest.mark.parametrize("case", [{}, {"delay_samples": 1, "sync_kp": 0.3, "sync_ki": 1.0,
                                       "right_polarity": "inversed", "start_button": True}])
def test_pybricks_programs_compile_with_mpy_cross(tmp_path: Path, case: dict) -> None:
    assert MPY is not None, "mpy-cross is part of the test extra: CI must have it"
    for name, text in programs(build_spec(**case), "pybricks").items():
        if not name.endswith(".py"):
            continue
        (tmp_path / name).write_text(text)
        r = subprocess.run([MPY, str(tmp_path / name)], capture_output=True, text=True)
        assert r.returncode == 0, (name, r.stderr)
        assert (tmp_path / name).with_suffix(".mpy").stat().st_size > 0


@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (gcc, cc, clang or $CC)")
def test_the_c_target_carries_the_parameter_file_and_logs_the_brick_runs_rows(
        from_params, tmp_path: Path) -> None:
    """The C program exported from the same parameter file (limit 50 %, the synchronisation
    layer, one sample of delay) equals simulate --params sample for sample; and given the
    encoder angles the ev3dev2 program read on the fake brick (motors 10 % apart, so the layer
    acts), it logs that run's rows: every cell equal, the times to the nanosecond of its
    clock."""
    from ev3drive.apps.cli.common import build_config
    from ev3drive.export.sil_c import run_c_program

    d, _ = from_params
    r = runner.invoke(app, ["export", "--target", "c", "--params", str(d / "p.toml"), "--out",
                            str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    config, _ = build_config(d / "p.toml")
    res = simulate(config)
    sil, rc = run_c_program(tmp_path / "c", res.angle_deg, tmp_path / "sil")
    assert rc == 0 and np.array_equal(sil.commands, res.command_pct)
    brick = run_on_fake_brick(d / "prog" / "control_loop.py", tmp_path / "brick",
                              motors={"B": {"km": 7.0}, "C": {"km": 6.3}})
    assert brick.returncode == 0, brick.stderr
    py, py_end = _log(tmp_path / "brick" / "control.csv")
    assert np.abs(py["angle_left_deg"] - py["angle_right_deg"]).max() > 0
    angles = np.column_stack([py["angle_left_deg"], py["angle_right_deg"]])
    run, rc = run_c_program(tmp_path / "c", angles, tmp_path / "replay")
    assert rc == 0, run.stdout
    c, c_end = _log(tmp_path / "replay" / "control.csv")
    assert list(c) == list(py) and c_end == py_end
    for col in py:
        if col in ("time_s", "period_s"):  # the fake brick's clock is a float, C's counts ns
            assert c[col] == pytest.approx(py[col], abs=1e-9), col
        else:
            assert np.array_equal(c[col], py[col]), col
    assert (c["controller_left_pct"] != c["controller_right_pct"]).any()
