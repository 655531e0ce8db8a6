"""Logs whose time restarts at every level (per-step files concatenated into one).

Two fixtures, both built here from material in the repository so their derivation is in plain
sight: per-step runs of the simulator written one after the other, each with its own clock from
0; and the public ev3dev step logs of ``tests/data/real_logs`` (SOURCE.md) concatenated, or the
sine log with its clock reset at four command changes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import RESTART_GAP_S, read_log
from ev3drive.ident.real import analyse_log

DATA = Path(__file__).parent / "data" / "real_logs"
runner = CliRunner()


def _sim_runs() -> list[IdentData]:
    """Three identification runs of the simulated robot, each from rest: +Vm for 1 s, then -Vm
    for 0.5 s, at Vm = 20, 40, 60 %."""
    from ev3drive.apps.cli.common import build_config
    from ev3drive.sim.run import simulate

    runs = []
    for vm in (20.0, 40.0, 60.0):
        cfg, _ = build_config(None, mode="identify", lab={"vm_pct": vm, "sq_wave_freq_hz": 0.5},
                              sim={"duration_s": 1.5})
        runs.append(IdentData.from_sim(simulate(cfg)))
    return runs


def _write_restarting(path: Path, runs: list[IdentData]) -> Path:
    """The runs as one CSV whose time starts again at 0 for each run (a concatenation of
    per-step files)."""
    lines = ["time_s,command,angle_left,angle_right"]
    for d in runs:
        for k in range(d.n_samples):
            lines.append(f"{float(d.time_s[k])!r},{d.command_pct[k, 0]:g},"
                         f"{d.angle_deg[k, 0]:g},{d.angle_deg[k, 1]:g}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def sim_runs() -> list[IdentData]:
    return _sim_runs()


def _real_steps(path: Path) -> Path:
    """ev3dev_step_m50.txt then ev3dev_step_p40_ms.txt (time converted to s, command column 40
    added): two per-step files of the same motor, each with its clock and encoder from 0."""
    lines = (DATA / "ev3dev_step_m50.txt").read_text().splitlines()
    for ln in (DATA / "ev3dev_step_p40_ms.txt").read_text().splitlines()[1:]:
        pos, t_ms = ln.split()
        lines.append(f"{pos} {float(t_ms) / 1000!r} 40")
    path.write_text("\n".join(lines) + "\n")
    return path


def _sine_reset(path: Path) -> tuple[Path, list[int]]:
    """ev3dev_sine_1pi.txt with its clock reset to its first time stamp at the first command
    change after 2, 4, 6 and 8 s (the motor keeps running across them; angles untouched)."""
    head, *body = (DATA / "ev3dev_sine_1pi.txt").read_text().splitlines()
    rows = [ln.split() for ln in body]
    t = np.array([float(r[1]) for r in rows])
    u = np.array([float(r[2]) for r in rows])
    cuts = []
    for at in (2.0, 4.0, 6.0, 8.0):
        k = int(np.searchsorted(t, at))
        while u[k] == u[k - 1]:
            k += 1
        cuts.append(k)
    out, shift = [head], 0.0
    for k, r in enumerate(rows):
        if k in cuts:
            shift = float(t[k] - t[0])
        out.append(f"{r[0]} {float(t[k] - shift)!r} {r[2]}")
    path.write_text("\n".join(out) + "\n")
    return path, cuts


# --- reading ----------------------------------------------------------------------------------


def test_simulated_per_step_files_are_stitched_with_a_gap_and_a_note(
        tmp_path: Path, sim_runs: list[IdentData]) -> None:
    d = read_log(_write_restarting(tmp_path / "steps.csv", sim_runs))
    assert d.restarts == (301, 602) and d.n_samples == 903
    assert d.notes == (
        "time restarts where the command changes (steps.csv:303, 0 s after 1.5 s; "
        "steps.csv:604, 0 s after 1.5 s): read as 3 parts stitched end to end with a 1 s gap, "
        "each its own experiment from its own measured state (at rest when it starts at rest) "
        "with its own encoder offset in the fits",)
    assert d.parts == ((0, 301), (301, 602), (602, 903)) and not d.moving_start.any()
    # each segment keeps its own steps; the gap is RESTART_GAP_S and no sample step
    assert np.array_equal(d.time_s[:301], sim_runs[0].time_s)
    assert d.time_s[301] - d.time_s[300] == pytest.approx(RESTART_GAP_S, abs=1e-12)
    assert d.time_s[903 - 1] == pytest.approx(3 * 1.5 + 2 * RESTART_GAP_S, abs=1e-9)
    assert d.ts_s == 0.005 and d.uniform
    assert d.continuous.tolist().count(False) == 2 and not d.continuous[300]


def test_each_segment_of_a_stitched_log_fits_as_its_own_run(
        tmp_path: Path, sim_runs: list[IdentData]) -> None:
    # with the dead time held at 0, a constant-command segment is fitted on its own samples
    # only, so the stitched log's segments are the separate runs' segments (to rounding: the
    # stitched clock is the run's shifted by whole seconds)
    whole = analyse_log(read_log(_write_restarting(tmp_path / "s.csv", sim_runs)),
                        fit_delay=False)
    alone = [analyse_log(r, fit_delay=False) for r in sim_runs]
    for wi in range(2):
        got = [(s.command_pct, s.km, s.tm_s) for s in whole.wheels[wi].segments]
        want = [(s.command_pct, s.km, s.tm_s) for a in alone for s in a.wheels[wi].segments]
        assert len(got) == 6 and [g[0] for g in got] == [20, -20, 40, -40, 60, -60]
        assert np.allclose(got, want, rtol=1e-9, atol=0)
    # together the three levels separate the dead zone from Km, which no run alone can
    w = whole.wheel("left")
    assert [round(x.km, 3) for x in w.directions] == [8.268, 7.645]
    assert [round(x.u0_pct, 1) for x in w.directions] == [5.3, 1.4]
    assert all(not x.u0_fitted for a in alone for x in a.wheels[0].directions)
    assert w.direction("+").breakaway_starts == 3  # every file starts from rest
    assert round(w.tm_s, 4) == 0.1057 and round(w.fit_pct, 1) == 99.2
    assert whole.flags == ()
    # each part starts from rest on its own: no state crosses the stitched gap, so its length
    # changes nothing
    import ev3drive.ident.logs as logs

    gap = logs.RESTART_GAP_S
    try:
        logs.RESTART_GAP_S = 7.0
        w7 = analyse_log(read_log(_write_restarting(tmp_path / "s7.csv", sim_runs)),
                         fit_delay=False).wheel("left")
    finally:
        logs.RESTART_GAP_S = gap
    assert [x.km for x in w7.directions] == pytest.approx([x.km for x in w.directions],
                                                          rel=1e-6)
    assert w7.tm_s == pytest.approx(w.tm_s, rel=1e-6)


def test_stitched_real_step_files_give_the_single_files_gains(tmp_path: Path) -> None:
    d = read_log(_real_steps(tmp_path / "steps.txt"))
    assert d.restarts == (967,)
    assert d.notes[0].startswith("time restarts where the command changes (steps.txt:969, "
                                 "0.0133789 s after 5.00115 s): read as 2 parts")
    w = analyse_log(d).wheels[0]
    # alone (tests/test_real_logs.py): Km- 8.019 at -50 %, Km+ 7.731 at +40 %
    assert round(w.direction("-").km, 3) == 8.019 and round(w.direction("+").km, 3) == 7.730
    assert w.direction("+").breakaway_starts == 1  # the second file starts from rest too
    assert round(w.tm_s, 4) == 0.0626 and round(w.fit_pct, 1) == 99.9
    lin = identify(d).wheels[0]
    assert round(lin.km, 3) == 8.021 and round(lin.fit_pct, 1) == 99.8


def test_a_real_log_with_its_clock_reset_while_running(tmp_path: Path) -> None:
    path, cuts = _sine_reset(tmp_path / "sine.txt")
    d = read_log(path)
    assert d.restarts == tuple(cuts) and len(d.restarts) == 4
    w = analyse_log(d, fit_delay=False).wheels[0]
    # each later segment starts in motion: its own initial speed absorbs that
    assert [round(x.km, 3) for x in w.directions] == [9.022, 8.044]
    assert round(w.tm_s, 4) == 0.0647 and round(w.fit_pct, 1) == 99.4


# --- what stays an error ----------------------------------------------------------------------


def _lines() -> list[str]:
    """Two levels of 30 samples each, the time restarting at the second (line 33)."""
    out = ["time_s,command,angle"]
    out += [f"{0.01 * k:.2f},30,{2 * k}" for k in range(30)]
    out += [f"{0.01 * k:.2f},-30,{-2 * k}" for k in range(30)]
    return out


def test_the_two_level_log_reads_as_two_segments(tmp_path: Path) -> None:
    (tmp_path / "log.csv").write_text("\n".join(_lines()) + "\n")
    d = read_log(tmp_path / "log.csv")
    assert d.restarts == (30,) and d.time_s[30] == pytest.approx(0.29 + RESTART_GAP_S)


@pytest.mark.parametrize(("line", "text", "message"), [
    # backwards within the second level
    (45, "0.05,-30,-24", "time_s = 'log.csv:45: 0.05 after 0.12': time stamps go backwards "
                         "(not monotonic)"),
    # backwards within the first level, before any restart
    (20, "0.02,30,36", "time_s = 'log.csv:20: 0.02 after 0.17': time stamps go backwards "
                       "(not monotonic)"),
])
def test_time_going_back_mid_level_stays_an_error_naming_the_line(
        tmp_path: Path, line: int, text: str, message: str) -> None:
    lines = _lines()
    lines[line - 1] = text
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError) as exc:
        read_log(tmp_path / "log.csv")
    assert str(exc.value) == message


def test_a_drop_to_zero_without_a_command_change_is_not_a_restart(tmp_path: Path) -> None:
    lines = _lines()
    lines[31:] = [ln.replace(",-30,", ",30,") for ln in lines[31:]]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError) as exc:
        read_log(tmp_path / "log.csv")
    assert str(exc.value) == ("time_s = 'log.csv:32: 0.0 after 0.29': time stamps go backwards "
                              "(not monotonic)")


def test_a_restart_with_a_late_first_sample_is_read_with_its_own_note(tmp_path: Path) -> None:
    lines = _lines()
    lines[31:] = [f"{0.10 + 0.01 * k:.2f},-30,{-2 * k}" for k in range(30)]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    d = read_log(tmp_path / "log.csv")
    assert d.restarts == (30,)
    assert d.notes[1] == ("log.csv:32: the first sample after the restart is late, 0.1 s after "
                          "the clock's start (10 sample periods; the others start within 5): "
                          "read as a restart, its part's start state measured from its own "
                          "samples")
    # the angle runs at 2 deg a sample from each part's first sample: both parts start in
    # motion, so each gets its own initial speed
    assert d.moving_start.tolist() == [[True], [True]]


def test_a_drop_past_half_the_part_is_time_going_back(tmp_path: Path) -> None:
    lines = _lines()
    lines[31:] = [f"{0.20 + 0.01 * k:.2f},-30,{-2 * k}" for k in range(30)]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError) as exc:
        read_log(tmp_path / "log.csv")
    assert str(exc.value) == ("time_s = 'log.csv:32: 0.2 after 0.29': time stamps go backwards "
                              "(not monotonic)")


# --- the command line -------------------------------------------------------------------------


def test_cli_identify_prints_the_stitching_note(tmp_path: Path) -> None:
    r = runner.invoke(app, ["identify", "--log", str(_real_steps(tmp_path / "steps.txt")),
                            "--json", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "time restarts where the command changes (steps.txt:969" in r.stderr
    doc = json.loads(r.stdout)
    assert doc["data"]["restarts"] == [967]
    assert doc["data"]["notes"][0].startswith("time restarts where the command changes")


def test_verify_replays_a_restarting_log_without_the_stitching_gap(tmp_path: Path) -> None:
    # the two files' own intervals are replayed as loop passes; between them the loop's pass is
    # unknown and taken as the median, never the reader's 1 s gap. The longest pass, 15.2 ms,
    # skips to the next grid sample at Ts = 5 ms: 20 ms between the samples it runs
    r = runner.invoke(app, ["verify", "--timing", f"replay:{_real_steps(tmp_path / 's.txt')}",
                            "--json"])
    assert r.exit_code == 0, r.output
    tim = json.loads(r.stdout)["timing"]
    assert tim["max_interval_ms"] == pytest.approx(20.0, abs=1e-9)


def test_cli_strict_passes_the_stitched_real_steps(tmp_path: Path) -> None:
    # one reversal (-50 % then +40 %): a note, not a failure
    r = runner.invoke(app, ["identify", "--log", str(_real_steps(tmp_path / "steps.txt")),
                            "--strict", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "- NOTE motor reversals: 1 reversal of the command (need >= 2)" in r.stdout
    assert "every estimate is supported by the data (no flag)" in r.stdout


@pytest.mark.parametrize("layout", ["csv", "pybricks"])
def test_write_log_keeps_the_restarts(tmp_path: Path, sim_runs: list[IdentData],
                                      layout: str) -> None:
    from ev3drive.ident.logs import write_log

    d = read_log(_write_restarting(tmp_path / "s.csv", sim_runs))
    back = read_log(write_log(tmp_path / f"back.{layout}", d, layout=layout))
    assert back.restarts == d.restarts == (301, 602)
    assert np.array_equal(back.angle_deg, d.angle_deg)
    assert np.allclose(back.time_s, d.time_s, rtol=0, atol=1e-9)
