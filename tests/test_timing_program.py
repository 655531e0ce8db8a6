"""The timing model against the exported program on overruns, under the SIL harness.

The simulator's timing model (:mod:`ev3drive.sim.timing`) runs the grid samples the exported
programs run when their passes take given durations: sample k at k Ts, the reference at k Ts, and
after a pass that overruns, the first grid sample not yet begun (no catch-up). Here the program
itself (:func:`ev3drive.export.sil.run_python_program`, a virtual clock: every angle read costs
a set virtual time, nothing sleeps) is fed the encoder angles of the simulation of the same
controller under a replay of the same pass durations: if it runs the same samples with the same
commands at every one, the simulated loop is the program's loop, overruns included.
"""

from __future__ import annotations

import numpy as np
import pytest

from ev3drive.export import build_spec, write_programs
from ev3drive.export.runlog import read_control_log
from ev3drive.export.sil import run_python_program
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


@pytest.mark.parametrize("target", ["ev3dev", "pybricks"])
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
    run = run_python_program(tmp_path / "p" / "control_loop.py", sim.angle_deg, tmp_path / "r",
                             read_costs_s=READS_S)
    log = read_control_log(run.workdir / "control.csv")
    assert np.array_equal(log.sample, k_sim)  # the same samples ...
    assert np.array_equal(run.commands, sim.command_pct)  # ... the same commands, bit for bit
    assert np.array_equal(log.controller_pct, sim.controller_pct)
    assert np.array_equal(log.ref_deg, sim.ref_deg)  # the reference at k Ts
    assert log.overrun[:-1].sum() == k_sim[-1] + 1 - k_sim.size  # the skipped ones
    # and a replay of the program's own log runs its samples again (then cycles the log)
    again = Timing.replay(log.time_s).sample_times(spec.lab.ts_s, spec.duration_s)
    assert np.array_equal(again[:k_sim.size], sim.time_s)
