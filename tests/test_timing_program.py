"""The timing model against the exported program on overruns, under the SIL harness.

The simulator's timing model (:mod:`ev3drive.sim.timing`) runs the grid samples the exported
programs run when their passes take given durations: sample k at k Ts, the reference at k Ts, and
after a pass that overruns, the first grid sample not yet begun (no catch-up). Here the program
itself (:func:`ev3drive.export.sil.run_python_program`, and for the C target
:func:`ev3drive.export.sil_c.run_c_program`: a virtual clock, every angle read costs a set
virtual time, nothing sleeps) is fed the encoder angles of the simulation of the same
controller under a replay of the same pass durations: if it runs the same samples with the same
commands at every one, the simulated loop is the program's loop, overruns included.
"""

from __future__ import annotations

import numpy as np
import pytest

from ev3drive.export import build_spec, write_programs
from ev3drive.export.runlog import read_control_log
from ev3drive.export.sil import find_c_compiler, run_python_program
from ev3drive.export.sil_c import run_c_program
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate
from ev3drive.sim.timing import Timing

#: Costs of the two angle reads of each pass (left, right), s: passes of 1 ms (on time),
#: 6.2 ms (one sample skipped), 21.6 ms (four skipped) and 11.8 ms (two skipped). None ends
#: within 1 ms after a grid instant, where Pybricks' whole-ms StopWatch would see the pass end
#: on the instant itself.
READS_S = (0.0005, 0.0005, 0.0031, 0.0031, 0.0005, 0.0005, 0.0108, 0.0108, 0.0059, 0.0059,
           0.0005, 0.0005)
PASSES_S = tuple(READS_S[i] + READS_S[i + 1] for i in range(0, len(READS_S), 2))


NEEDS_CC = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (gcc, cc, clang "
                              "or $CC) on PATH")


@pytest.mark.parametrize("target", ["ev3dev", "pybricks", pytest.param("c", marks=NEEDS_CC)])
def test_the_timing_model_runs_the_programs_samples_and_commands_on_overruns(
        tmp_path, target: str) -> None:
    spec = build_spec(kc=4.0, duration_s=2.0, ident_duration_s=2.0, abort_error_deg=0.0,
                      abort_command_pct=0.0)
    timing = Timing("replay", intervals_s=PASSES_S, source="the passes")
    sim = simulate(SimConfig(mode="closed-loop", lab=spec.lab, reference=spec.reference,
                             controller_left=spec.controller, controller_right=spec.controller,
                             duration_s=spec.duration_s, timing=timing))
    k_sim = np.round(sim.time_s / spec.lab.ts_s).astype(int)
    assert np.array_equal(sim.time_s, k_sim * spec.lab.ts_s)  # on the grid, as k * TS
    steps = sorted(set(np.diff(k_sim).tolist()))
    assert steps == [1, 2, 3, 5]  # on time, and 1, 2 and 4 samples skipped
    write_programs(spec, target, tmp_path / "p")
    if target == "c":
        run, rc = run_c_program(tmp_path / "p", sim.angle_deg, tmp_path / "r",
                                read_costs_s=READS_S)
        assert rc == 0, run.stdout
    else:
        run = run_python_program(tmp_path / "p" / "control_loop.py", sim.angle_deg,
                                 tmp_path / "r", read_costs_s=READS_S)
    log = read_control_log(run.workdir / "control.csv")
    assert np.array_equal(log.sample, k_sim)  # the same samples ...
    assert np.array_equal(run.commands, sim.command_pct)  # ... the same commands, bit for bit
    assert np.array_equal(log.controller_pct, sim.controller_pct)
    assert np.array_equal(log.ref_deg, sim.ref_deg)  # the reference at k Ts
    assert log.overrun[:-1].sum() == k_sim[-1] + 1 - k_sim.size  # the skipped ones
    # and a replay of the program's own log runs its samples again (then cycles the log)
    again = Timing.replay(log.time_s).sample_times(spec.lab.ts_s, spec.duration_s)
    assert np.array_equal(again[:k_sim.size], sim.time_s)


def test_the_loop_probe_logs_what_verify_timing_replay_reads(tmp_path) -> None:
    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app

    spec = build_spec(duration_s=2.0, ident_duration_s=2.0)
    write_programs(spec, "ev3dev", tmp_path / "p")
    probe = (tmp_path / "p" / "loop_probe.py").read_text()
    assert "LOOP-TIME PROBE" in probe and 'main(run, "probe.csv")' in probe
    # the wheels hold still: the probe's encoders read 0 throughout
    run = run_python_program(tmp_path / "p" / "loop_probe.py", np.zeros((401, 2)),
                             tmp_path / "r", read_costs_s=READS_S)
    log = read_control_log(run.workdir / "probe.csv")
    assert (log.ref_deg == 0).all() and (log.command_pct == 0).all()
    assert log.end.startswith("completed:")
    # the probe's samples are the passes' own: replayed by the timing model, again
    want = Timing("replay", intervals_s=PASSES_S).sample_times(spec.lab.ts_s, spec.duration_s)
    assert np.array_equal(log.sample * spec.lab.ts_s, want)
    res = CliRunner().invoke(app, ["verify", "--timing", f"replay:{run.workdir / 'probe.csv'}",
                                   "--json"])
    assert res.exit_code in (0, 1), res.output
    import json

    tim = json.loads(res.stdout)["timing"]
    assert tim["kind"] == "replay" and tim["source"].endswith("probe.csv")
    assert round(tim["max_interval_ms"], 6) == 25.0  # the 21.6 ms pass: five grid intervals
    # and verify --log gives the probe's loop-time statistics
    res = CliRunner().invoke(app, ["verify", "--log", str(run.workdir / "probe.csv"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["checks"] == [] and len(doc["not_judged"]) == 3
    assert doc["timing"]["max_ms"] == pytest.approx(25.0, abs=1e-6)
    assert doc["timing"]["skipped"] == int(log.overrun[:-1].sum() + log.overrun[-1])


@NEEDS_CC
def test_the_c_loop_probe_logs_the_python_probes_rows(tmp_path) -> None:
    """The C target's loop_probe (the C control loop with a reference of 0) on the same passes
    writes the ev3dev2 probe's log: the same samples, skipped samples and times, which verify
    --timing replay: reads."""
    spec = build_spec(duration_s=2.0, ident_duration_s=2.0)
    write_programs(spec, "c", tmp_path / "c")
    write_programs(spec, "ev3dev", tmp_path / "p")
    assert "LOOP-TIME PROBE" in (tmp_path / "c" / "loop_probe.c").read_text()
    still = np.zeros((401, 2))
    run, rc = run_c_program(tmp_path / "c", still, tmp_path / "rc", read_costs_s=READS_S,
                            program="loop_probe")
    assert rc == 0, run.stdout
    run_python_program(tmp_path / "p" / "loop_probe.py", still, tmp_path / "rp",
                       read_costs_s=READS_S)
    c_text = (tmp_path / "rc" / "probe.csv").read_text().splitlines()
    py_text = (tmp_path / "rp" / "probe.csv").read_text().splitlines()
    assert c_text[0] == py_text[0] and c_text[-1] == py_text[-1]  # header and end line
    c, py = (read_control_log(tmp_path / d / "probe.csv") for d in ("rc", "rp"))
    assert np.array_equal(c.sample, py.sample) and np.array_equal(c.overrun, py.overrun)
    assert np.array_equal(c.time_s, py.time_s) and (c.ref_deg == 0).all()
    want = Timing("replay", intervals_s=PASSES_S).sample_times(spec.lab.ts_s, spec.duration_s)
    assert np.array_equal(c.sample * spec.lab.ts_s, want)
    replay = Timing.replay(c.time_s).sample_times(spec.lab.ts_s, spec.duration_s)
    assert np.array_equal(replay[:c.n_rows], c.sample * spec.lab.ts_s)
