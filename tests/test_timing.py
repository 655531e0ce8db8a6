"""Real loop timing: the controller's sample instants as fixed Ts, seeded jitter with gaps, or
a real log's time stamps replayed (sim/timing.py, the engine's schedule, ``verify --timing``).

Fixed timing must leave every run bit for bit as before; the other schedules are checked against
exact references: a replay of uniform time stamps against fixed timing, and the simplified
model's channel against the exact ZOH response over the same non-uniform instants.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import ParameterError
from ev3drive.ident.response import simulate_model
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import CHANNELS
from ev3drive.sim.run import simulate, simulate_batch
from ev3drive.sim.timing import Timing, grid_samples, parse_timing

LOG = Path(__file__).parent / "data" / "real_logs" / "ev3dev_sine_1pi.txt"
runner = CliRunner()
JITTER = "jitter:6,1,0.01,150"


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


def test_fixed_timing_is_bit_identical_to_no_timing() -> None:
    base = SimConfig.lab_run("closed-loop", disturbance=True)
    fixed = base.replace(timing=Timing())
    assert fixed.schedule().size == 0 and fixed.n_steps == base.n_steps == 2000
    a, b = simulate(base), simulate(fixed)
    assert _same(a.traces, b.traces)
    assert _same(np.array(list(a.summary.values())), np.array(list(b.summary.values())))
    assert _same(a.time_s, np.arange(2001) * 0.005)
    ba = simulate_batch(base, {"Kc": np.array([2.0, 4.0])})
    bb = simulate_batch(fixed, {"Kc": np.array([2.0, 4.0])})
    assert _same(ba.traces, bb.traces) and _same(ba.summary, bb.summary)
    assert "timing" not in fixed.to_dict()["sim"]  # sidecars of fixed runs as they were


def test_jitter_schedule_is_seeded_with_its_distribution_and_gaps() -> None:
    # passes of 6 +/- 1 ms at Ts = 5 ms: most overrun and skip one grid sample (10 ms), the
    # short ones keep time (5 ms), a 150 ms gap skips 29 (the programs' rule: no catch-up)
    tj = parse_timing(JITTER, seed=0)
    t = tj.sample_times(0.005, 10.0)
    k = np.round(t / 0.005).astype(int)
    assert _same(t, k * 0.005)  # every instant on the grid, as the program's k * TS
    steps = np.diff(k)
    assert t.size == 968 and t[0] == 0.0 and t[-1] <= 10.0
    assert sorted(set(steps.tolist())) == [1, 2, 30]
    assert int(np.median(steps)) == 2 and int(np.count_nonzero(steps == 30)) == 8
    assert _same(t, parse_timing(JITTER, seed=0).sample_times(0.005, 10.0))
    assert not _same(t[:50], parse_timing(JITTER, seed=1).sample_times(0.005, 10.0)[:50])


def test_replay_cycles_the_log_intervals_as_pass_durations() -> None:
    tr = Timing.replay([0.0, 0.004, 0.010, 0.015], source="x")
    assert tr.intervals_s == pytest.approx((0.004, 0.006, 0.005))
    # 4 ms: on time; 6 ms: overruns sample 2, skipped; 5 ms: ends on the deadline, on time
    np.testing.assert_allclose(tr.sample_times(0.005, 0.04),
                               [0, 0.005, 0.015, 0.020, 0.025, 0.035, 0.040])
    assert grid_samples([0.004, 0.006, 0.005, 0.0151, 0.001], 0.005, 9).tolist() == [
        0, 1, 3, 4, 8, 9]


def test_a_programs_own_log_replays_its_own_samples() -> None:
    # start-to-start intervals of a program's log are whole multiples of Ts (ms-rounded or a
    # float sum): the replay runs the samples it ran
    k = np.array([0, 1, 2, 4, 5, 9, 10, 11])
    for stamps in (k * 0.005, np.round(k * 5.0) / 1000.0,
                   np.cumsum(np.r_[0, np.diff(k) * 0.005])):
        got = Timing.replay(stamps).sample_times(0.005, 0.055)
        assert np.round(got / 0.005).astype(int).tolist() == k.tolist()


def test_uniform_replay_matches_fixed_timing() -> None:
    # the schedule path with every interval = Ts: only the rounding of k Ts differs
    base = SimConfig.lab_run("closed-loop")
    r0 = simulate(base)
    r1 = simulate(base.replace(timing=Timing.replay(np.arange(2001) * 0.005)))
    assert r1.time_s.size == 2001
    assert float(np.nanmax(np.abs(r1.traces - r0.traces))) < 1e-9


def test_jittered_run_holds_the_command_through_gaps_exactly() -> None:
    cfg = SimConfig.lab_run("closed-loop").replace(timing=parse_timing(JITTER, seed=0))
    r = simulate(cfg)
    assert r.time_s.size == 968 and float(np.diff(r.time_s).max()) == pytest.approx(0.150)
    # the green model block over the same instants, exact ZOH of the applied command
    u = r.traces[:, CHANNELS.index("command_left_pct")]
    exact = simulate_model(r.time_s, u, cfg.lab.km, cfg.lab.tm_s)
    assert float(np.max(np.abs(exact - r.traces[:, CHANNELS.index("model_angle_left_deg")]))
                 ) < 1e-9
    # passes of 6 ms (every other sample) and 150 ms gaps (30 Ts) cost the loop: 32.40 deg
    # peak error against 20.40 at fixed Ts
    assert round(r.summary["max_abs_error_left_deg"], 2) == 32.40
    assert round(simulate(SimConfig.lab_run("closed-loop")).summary[
        "max_abs_error_left_deg"], 2) == 20.40
    assert cfg.to_dict()["sim"]["timing"]["gap_ms"] == 150.0


@pytest.mark.parametrize("text,match", [
    ("jitter:6,1,0.01", "jitter needs MEAN,SD,GAP_PROB,GAP_MS"),
    ("jitter:6,1,2,150", "must be in [0, 1)"),
    ("jitter:0.1,1,0,0", "must be >= 0.5 ms"),
    ("jitter:6,x,0,0", "jitter values must be numbers"),
    ("jitter:6,nan,0,0", "jitter values must be finite"),
    ("steady", "must be 'fixed', 'jitter:MEAN,SD,GAP_PROB,GAP_MS' or 'replay:LOG'"),
])
def test_bad_timing_text_names_the_option(text: str, match: str) -> None:
    with pytest.raises(ParameterError, match=r"^--timing = ") as exc:
        parse_timing(text)
    assert match in str(exc.value)


def test_verify_timing_jitter_and_replay(tmp_path: Path) -> None:
    # passes of 6 ms at Ts = 5 ms run every other sample, and a 150 ms gap on a moving
    # reference asks for more than 100 %: Kc = 4 fails spec 3 under on-brick timing
    r = runner.invoke(app, ["verify", "--timing", JITTER, "--json"])
    assert r.exit_code == 1, r.output
    doc = json.loads(r.stdout)
    assert doc["passed"] is False and doc["timing"]["kind"] == "jitter"
    assert {c["spec"] for c in doc["checks"] if not c["passed"]} == {"no_saturation"}
    assert doc["timing"]["max_interval_ms"] == pytest.approx(150.0)
    assert doc["timing"]["median_interval_ms"] == pytest.approx(10.0)
    r = runner.invoke(app, ["verify", "--timing", f"replay:{LOG}", "--json"])
    assert r.exit_code == 0, r.output
    tim = json.loads(r.stdout)["timing"]
    # the log's 5.44 ms median pass overruns 5 ms: the program runs every other sample; its
    # longest, 27.5 ms, ends inside the sixth grid interval
    assert tim["n_intervals"] == 1825 and round(tim["max_interval_ms"], 1) == 30.0
    r = runner.invoke(app, ["verify"])
    assert r.exit_code == 0 and "timing: fixed: 3000 intervals, median 5.00 ms" in r.stdout


def test_verify_fails_under_long_frequent_gaps(tmp_path: Path) -> None:
    r = runner.invoke(app, ["verify", "--timing", "jitter:6,1,0.05,200", "--seed", "1",
                            "--json"])
    assert r.exit_code == 1, r.output
    doc = json.loads(r.stdout)
    assert doc["passed"] is False
    assert [c["passed"] for c in doc["checks"] if c["spec"] == "stable"] == [True, False]


def test_verify_bad_timing_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "never"
    r = runner.invoke(app, ["verify", "--timing", "jitter:6,1,2,200", "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "error: --timing = 'jitter:6,1,2,200': must be in [0, 1)" in r.stderr
    assert not out.exists()


# --- timing in the parameter file -------------------------------------------------------------


def test_a_jittered_runs_sidecar_reruns_the_same_bytes(tmp_path: Path) -> None:
    cfg = SimConfig.lab_run("closed-loop").replace(timing=parse_timing(JITTER, seed=3))
    run = simulate(cfg)
    csv_path, side = run.write_csv(tmp_path / "run" / "jit.csv")
    meta = json.loads(side.read_text())
    assert meta["sim"]["timing"] == {"kind": "jitter", "mean_ms": 6.0, "sd_ms": 1.0,
                                     "gap_prob": 0.01, "gap_ms": 150.0, "seed": 3}
    back = SimConfig.from_dict(meta)
    assert back.timing == cfg.timing and back.to_dict() == cfg.to_dict()
    # and through the command line: --params SIDECAR re-runs the schedule, byte for byte
    out = tmp_path / "again"
    r = runner.invoke(app, ["simulate", "--params", str(side), "--no-figures", "--out",
                            str(out)])
    assert r.exit_code == 0, r.output
    (again,) = out.glob("*.csv")
    assert again.read_bytes() == csv_path.read_bytes()
    assert np.diff(run.time_s).max() == pytest.approx(0.150)  # a gap: not the fixed schedule


def test_a_replays_sidecar_lists_its_intervals_and_reruns() -> None:
    cfg = SimConfig.lab_run("closed-loop").replace(
        timing=Timing.replay([0.0, 0.004, 0.010, 0.015], source="x.csv"))
    table = cfg.to_dict()["sim"]["timing"]
    assert table["kind"] == "replay" and table["source"] == "x.csv"
    assert table["intervals_s"] == pytest.approx([0.004, 0.006, 0.005], abs=1e-15)
    back = SimConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back.timing == cfg.timing
    assert np.array_equal(back.sample_times(), cfg.sample_times())


def test_timing_in_a_toml_file_and_its_errors(tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text('[sim]\nmode = "closed-loop"\n[sim.timing]\nkind = "jitter"\nmean_ms = 6\n'
                 "sd_ms = 1\ngap_prob = 0.01\ngap_ms = 150\n")
    from ev3drive.apps.cli.common import build_config

    cfg, _ = build_config(p)
    assert cfg.timing == Timing("jitter", 6.0, 1.0, 0.01, 150.0)
    p.write_text('[sim.timing]\nkind = "jitter"\nmean_ms = 6\nsd_ms = 1\ngap_prob = 1.5\n'
                 "gap_ms = 150\n")
    out = tmp_path / "never"
    r = runner.invoke(app, ["simulate", "--params", str(p), "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "sim.timing.gap_prob = 1.5: must be in [0, 1)" in r.stderr
    assert not out.exists()
    p.write_text('[sim.timing]\nkind = "fixed"\nseed = 3\n')
    r = runner.invoke(app, ["simulate", "--params", str(p), "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert ("sim.timing.seed = 3: is not a setting of fixed timing (it takes nothing else)"
            in r.stderr)
    p.write_text('[sim.timing]\nkind = "steady"\n')
    r = runner.invoke(app, ["simulate", "--params", str(p), "--out", str(out)])
    assert r.exit_code == 2 and "sim.timing.kind" in r.stderr and not out.exists()


# --- the synchronisation layer's integral under a timing model -------------------------------


def _sync_run(timing: Timing | None, ki: float = 3.0) -> object:
    from ev3drive.design.families import ProportionalDesign

    c = ProportionalDesign(0.005, kc=3.0).controller()
    return simulate(SimConfig("closed-loop", duration_s=10.0, disturbance=True,
                              controller_left=c, controller_right=c, sync_kp=1.5, sync_ki=ki,
                              timing=timing))


def test_sync_integral_sums_the_actual_intervals_under_jitter() -> None:
    r = _sync_run(parse_timing(JITTER, seed=0))
    e_l = r.channel("ref_left_deg") - r.channel("angle_left_deg")
    e_r = r.channel("ref_right_deg") - r.channel("angle_right_deg")
    e_d = e_l - e_r
    dt = np.diff(r.time_s, prepend=r.time_s[0] - 0.005)  # Ts at the first sample
    assert float(dt.max()) == pytest.approx(0.150)  # the schedule has gaps
    actual = 1.5 * e_d + 3.0 * np.cumsum(e_d * dt)
    np.testing.assert_allclose(r.channel("controller_left_pct"), 3.0 * e_l + actual,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.channel("controller_right_pct"), 3.0 * e_r - actual,
                               rtol=0, atol=1e-9)
    nominal = 1.5 * e_d + 3.0 * np.cumsum(e_d) * 0.005
    assert float(np.max(np.abs(actual - nominal))) > 1.0  # the old law is told apart


def test_heading_error_under_jitter_stays_near_fixed_timing() -> None:
    # passes of 8 +/- 2 ms at Ts = 5 ms: the program runs every second or third sample; the
    # synchronisation layer's integral over the actual intervals keeps the heading's RMS over
    # 10 s of the lab's run with pushes (Kc 3, sync kp 1.5, ki 3) within 7 % of fixed Ts's,
    # seeds 0-9 (the values measured with the skip-after-overrun schedule)
    rms = [float(np.sqrt(np.mean(_sync_run(parse_timing("jitter:8,2,0,0", seed=s)).heading_deg
                                 ** 2))) for s in range(10)]
    fixed = _sync_run(None).heading_deg
    base = float(np.sqrt(np.mean(fixed ** 2)))
    assert round(base, 4) == 0.3638
    assert all(base < a < 1.07 * base for a in rms)
    assert [round(v, 4) for v in rms] == [0.3753, 0.3759, 0.3882, 0.3687, 0.3656, 0.3828, 0.3801,
                                          0.3885, 0.3733, 0.3796]
