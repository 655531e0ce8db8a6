"""``ev3drive fidelity``: the detailed robot against a real log (ident/fidelity.py).

A log the simulator made itself must be reproduced exactly, and a robot with a known gain
error must show that error as the steady-speed ratio of every segment; on the public ev3dev
logs kept as fixtures the ``bench`` preset must reach the issue's 85 % fit figure and the
calibrated robot 95 %; the CLI keeps its exit codes (1 below --min-fit, 2 for bad input, with
nothing written).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.ident.calibrate import simulate_log
from ev3drive.ident.data import IdentData
from ev3drive.ident.fidelity import replay_fidelity
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import preset

LOGS = Path(__file__).parent / "data" / "real_logs"
runner = CliRunner()


def _staircase() -> IdentData:
    # three levels and a reversal, 5 ms sampling: the shape of an ev3dev bench test
    t = np.arange(0, 6.0, 0.005)
    u = np.select([t < 1.5, t < 3.0, t < 4.5], [30.0, 60.0, -40.0], 80.0)
    # the replay reads only the time stamps and commands: the angle is a placeholder
    return IdentData(t, u, 100.0 * t, source="staircase")


def test_a_log_the_robot_made_is_reproduced_and_a_gain_error_is_named():
    bench = preset("bench")
    shape = _staircase()
    made = IdentData(shape.time_s, shape.command_pct, simulate_log(bench, shape),
                     source="made by bench")
    same = replay_fidelity(made, bench)
    assert same.angle_fit_pct == pytest.approx(100.0, abs=1e-9)
    assert [s.kind for s in same.segments] == ["level"] * 4
    assert [s.command_pct for s in same.segments] == [30.0, 60.0, -40.0, 80.0]
    assert all(s.speed_ratio == pytest.approx(1.0, abs=1e-9) for s in same.segments)
    assert same.misses == ()
    # a motor with 10 % more back-EMF runs slower at every level in the steady state: about
    # 1/1.1 (0.909), a little less slowed where friction takes a larger share of the torque
    motor = dataclasses.replace(bench.left, ke_v_s_rad=1.1 * bench.left.ke_v_s_rad)
    weak = replay_fidelity(made, dataclasses.replace(bench, left=motor, right=motor))
    ratios = [s.speed_ratio for s in weak.segments]
    assert all(0.90 < r < 0.94 for r in ratios), ratios
    assert weak.angle_fit_pct < 95.0
    assert weak.misses[0].startswith("steady speed off by more than 5 % in 4 of 4 moving")


@pytest.mark.parametrize(("name", "command", "lab_fit", "bench_fit"), [
    ("ev3dev_step_m50.txt", None, 91.76, 86.98),
    ("ev3dev_step_p40_ms.txt", 40.0, 92.79, 98.46),
    ("ev3dev_sine_1pi.txt", None, 63.04, 86.63),
])
def test_public_logs_bench_preset_reaches_85_percent(name, command, lab_fit, bench_fit):
    # the fit figures of benchmarks/bench_calibrate.py's table (the same replay), to 0.01 %
    data = read_log(LOGS / name, command=command)
    lab, bench = replay_fidelity(data, preset("lab")), replay_fidelity(data, preset("bench"))
    assert lab.angle_fit_pct == pytest.approx(lab_fit, abs=0.01)
    assert bench.angle_fit_pct == pytest.approx(bench_fit, abs=0.01)
    assert bench.angle_fit_pct >= 85.0  # the bench preset's goal: at least 85 %


def test_sine_log_is_judged_per_half_cycle():
    fid = replay_fidelity(read_log(LOGS / "ev3dev_sine_1pi.txt"), preset("bench"))
    assert [s.kind for s in fid.segments] == ["half-cycle"] * 10
    assert [s.command_pct for s in fid.segments] == [99.0, -99.0] * 5
    assert fid.speed_fit_pct == pytest.approx(91.96, abs=0.01)
    assert fid.misses[0].startswith("peak speed off by more than 5 % in 10 of 10")


def test_calibrated_robot_reaches_95_percent_through_the_cli(tmp_path):
    cal = runner.invoke(app, ["calibrate", "--log", str(LOGS / "ev3dev_step_m50.txt"),
                              "--out", str(tmp_path / "cal")])
    assert cal.exit_code == 0, cal.output
    res = runner.invoke(app, ["fidelity", "--log", str(LOGS / "ev3dev_step_m50.txt"),
                              "--params", str(tmp_path / "cal" / "calibrated.toml"),
                              "--min-fit", "95", "--json", "--out", str(tmp_path / "fid")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["angle_fit_pct"] == pytest.approx(99.91, abs=0.01)
    assert sorted(p.name for p in (tmp_path / "fid").iterdir() if p.name != ".ev3drive") == [
        "fidelity.json", "fidelity.png"]


def test_cli_exit_codes_and_nothing_written(tmp_path):
    log = str(LOGS / "ev3dev_step_p40_ms.txt")
    below = runner.invoke(app, ["fidelity", "--log", log, "--command", "40", "--min-fit", "95"])
    assert below.exit_code == 1
    assert "angle fit 92.79 % is below --min-fit 95 %" in below.output
    for args, message in (
        (["--wheel", "3"], "--wheel = 3: the log has 1 angle column(s)"),
        (["--min-fit", "101"], "--min-fit = 101.0: must be a number <= 100 (%)"),
        (["--wheel", "-1"], "--wheel = -1: must be >= 0"),
    ):
        out = tmp_path / "never"
        res = runner.invoke(app, ["fidelity", "--log", log, "--command", "40", *args,
                                  "--out", str(out)])
        assert res.exit_code == 2, res.output
        assert message in res.output
        assert not out.exists()


def test_first_replay_on_a_cold_cache_gives_the_bytes_of_every_later_one(tmp_path):
    # the replay kernel is compiled by a child process and run from numba's cache
    # (_jitcache.ensure_cached), as the engine's are: the first replay of a process with an
    # empty cache folder gives the document of a later one, here this process's replay from
    # the suite's cache (compiled by a child too)
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}
    env.pop("EV3DRIVE_COMPILING", None)
    args = ["fidelity", "--log", str(LOGS / "ev3dev_sine_1pi.txt"), "--json"]
    res = subprocess.run([sys.executable, "-m", "ev3drive", *args], capture_output=True,
                         text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr
    later = runner.invoke(app, args)
    assert later.exit_code == 0, later.output
    assert json.loads(res.stdout) == json.loads(later.stdout)
    assert list((tmp_path / "cache").glob("ev3drive-*/warm-replay"))


def test_a_log_whose_time_restarts_is_compared_part_by_part():
    # the joined per-step files: each part is replayed from rest as its own file would be
    joined = read_log(LOGS / "ev3dev_steps_joined.txt")
    assert len(joined.restarts) == 5
    bench = preset("bench")
    whole = replay_fidelity(joined, bench)
    assert [s.command_pct for s in whole.segments] == [10.0, 20.0, 30.0, -10.0, -20.0, -30.0]
    for (a, b), seg in zip(joined.parts, whole.segments, strict=True):
        alone = IdentData(joined.time_s[a:b], joined.command_pct[a:b],
                          joined.angle_deg[a:b], source="one file")
        (one,) = replay_fidelity(alone, bench).segments
        assert seg.speed_measured_deg_s == pytest.approx(one.speed_measured_deg_s, rel=1e-9)
        assert seg.speed_simulated_deg_s == pytest.approx(one.speed_simulated_deg_s, rel=1e-9)
        assert seg.angle_rms_deg == pytest.approx(one.angle_rms_deg, rel=1e-9)
    # the angles compared: each part from its own first sample, the replay from rest
    for a, _ in joined.parts:
        assert whole.measured_deg[a] == 0.0 and whole.simulated_deg[a] == 0.0


def test_the_old_name_fidelity_warns_and_is_replay_fidelity() -> None:
    import ev3drive
    import ev3drive.ident.fidelity as module

    for owner in (module, ev3drive):
        with pytest.warns(DeprecationWarning, match=r"fidelity is deprecated and will be removed "
                          r"in ev3drive 0\.3\.0; use ev3drive\.ident\.fidelity\.replay_fidelity"):
            old = owner.fidelity
        assert old is replay_fidelity
    assert "fidelity" not in ev3drive.__all__ and "replay_fidelity" in ev3drive.__all__


def test_a_fast_sine_is_judged_per_half_cycle_and_by_a_window():
    # the 1.5 Hz sine: half-cycles of 0.33 s, under the 0.5 s a level needs
    data = read_log(LOGS / "ev3dev_sine_3pi.txt")
    fid = replay_fidelity(data, preset("bench"))
    assert [s.kind for s in fid.segments] == ["half-cycle"] * 30
    assert [s.command_pct for s in fid.segments] == [99.0, -99.0] * 15
    assert all(0.30 < s.end_s - s.start_s < 0.34 for s in fid.segments[1:-1])
    assert fid.segment_note == ""
    # the half-cycles take the zero the rounded command passes through: they tile the log
    ends = [(s.start_s, s.end_s) for s in fid.segments]
    assert all(b < c for (_, b), (c, _) in zip(ends[:-1], ends[1:], strict=True))
    win = replay_fidelity(data, preset("bench"), window_s=2.0)
    assert [s.kind for s in win.segments] == ["window"] * 5
    assert [round(s.start_s) for s in win.segments] == [0, 2, 4, 6, 8]
    # a window's mean speed is the angle's slope over it (both, alike)
    s0 = win.segments[0]
    assert s0.speed_ratio == pytest.approx(s0.speed_simulated_deg_s / s0.speed_measured_deg_s)


def test_a_sine_too_fast_to_segment_says_why_in_the_result_and_the_cli(tmp_path):
    # 12.5 Hz at 5 ms around +20 %: half-cycles of 30-50 ms, under the 0.1 s a peak speed
    # needs (the bias makes the motor drift, as a log's check wants a turning motor)
    t = np.arange(0, 2.0, 0.005)
    u = np.round(20.0 + 80.0 * np.sin(2 * np.pi * 12.5 * t + 0.3))
    shape = IdentData(t, u, 160.0 * t, source="fast")  # the replay reads times and commands
    made = IdentData(t, u, simulate_log(preset("bench"), shape), source="fast")
    fid = replay_fidelity(made, preset("bench"))
    assert fid.segments == ()
    changes = int(np.count_nonzero(np.diff(np.sign(u)) != 0))
    assert changes == 50
    assert fid.segment_note == (
        f"no segments: no constant command lasting 0.5 s, and its {changes} sign changes "
        "leave half-cycles of 0.039 s on average, under the 0.1 s a peak speed needs: set "
        "--window")
    assert fid.to_dict()["segment_note"] == fid.segment_note
    path = tmp_path / "fast.csv"
    path.write_text("time,command,angle\n" + "".join(
        f"{a:.3f},{b:g},{c:.0f}\n" for a, b, c in zip(t, u, np.round(made.angle_deg[:, 0]),
                                                     strict=True)))
    res = runner.invoke(app, ["fidelity", "--log", str(path), "--preset", "bench"],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "segments: no segments: no constant command lasting 0.5 s" in res.stdout
    res = runner.invoke(app, ["fidelity", "--log", str(path), "--preset", "bench", "--window",
                              "0.5", "--json"])
    assert [s["kind"] for s in json.loads(res.stdout)["segments"]] == ["window"] * 4
    bad = runner.invoke(app, ["fidelity", "--log", str(path), "--window", "0"])
    assert bad.exit_code == 2
    assert "--window = 0.0: must be a positive number of seconds" in bad.output


def test_a_part_too_short_to_judge_is_named_beside_the_judged_ones():
    # a 1.5 s step, then (the time restarts) a 0.3 s one: the second is under a level's 0.5 s
    t1, t2 = np.arange(0, 1.5, 0.005), np.arange(0, 0.3, 0.005)
    t = np.concatenate([t1, t2])
    u = np.concatenate([np.full(t1.size, 40.0), np.full(t2.size, 30.0)])
    shape = IdentData(t, u, 100.0 * t, restarts=(t1.size,), source="two")
    made = IdentData(t, u, simulate_log(preset("bench"), shape), restarts=(t1.size,),
                     source="two")
    fid = replay_fidelity(made, preset("bench"))
    assert [s.command_pct for s in fid.segments] == [40.0]
    assert fid.segment_note == ("no segments in 1 of 2 parts: no constant command lasting "
                                "0.5 s and the command never changes sign in 0.295 s: set "
                                "--window")
