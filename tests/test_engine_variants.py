"""The compiled loop's variants (sim/engine.py: PLAIN, STICK, BODY) and how a run picks one.

Each variant leaves out the code of effects its runs cannot have, so that a first run compiles
only what it uses; a run without those effects must come out the same in every variant.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ev3drive.model.params import RobotParams
from ev3drive.model.presets import preset
from ev3drive.sim import engine
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import BODY, LOOPS, N_CH, N_SUM, PLAIN, STICK, kernel_kind
from ev3drive.sim.packing import pack_params, pushes_array
from ev3drive.sim.run import simulate_batch

#: Channels that are whole numbers by construction (integer-percent commands, integer-degree
#: encoders): a variant that ran other physics would move them by at least one count.
_WHOLE = [4, 5, 6, 7]


def _body_robot() -> RobotParams:
    r = RobotParams()
    return dataclasses.replace(r, body=dataclasses.replace(r.body, caster_friction_n=0.3,
                                                           caster_distance_m=0.1))


def _run(loop, cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    traces = np.empty((cfg.n_steps + 1, N_CH))
    summary = np.empty(N_SUM)
    # the loop's arrays have a leading axis of lanes (one here)
    loop(pack_params(cfg)[np.newaxis], pushes_array(cfg), cfg.n_steps, traces[np.newaxis],
         True, summary[np.newaxis], cfg.schedule())
    return traces, summary


def test_each_robot_runs_in_the_smallest_variant_that_has_its_effects():
    lab = pack_params(SimConfig())
    bench = pack_params(SimConfig(robot=preset("bench")))
    body = pack_params(SimConfig(robot=_body_robot()))
    assert kernel_kind(lab) == PLAIN
    assert kernel_kind(bench) == STICK
    assert kernel_kind(body) == BODY
    # a batch runs in the variant its most demanding row needs
    assert kernel_kind(np.vstack([lab, lab])) == PLAIN
    assert kernel_kind(np.vstack([lab, bench])) == STICK
    assert kernel_kind(np.vstack([bench, body, lab])) == BODY
    # static friction on one motor only is enough
    one = lab.copy()
    one[engine.RIGHT + engine.M_TS] = 0.04
    assert kernel_kind(one) == STICK


@pytest.mark.parametrize("mode", ["closed-loop", "identify"])
def test_the_lab_robot_runs_the_same_in_every_variant(mode):
    cfg = SimConfig(mode=mode, disturbance=True, duration_s=4.0)
    for kind in (PLAIN, STICK, BODY):  # compiled by a child, as every run's kernel is
        engine._from_cache("loop", kind)
    plain_tr, plain_sum = _run(LOOPS[PLAIN], cfg)
    for kind in (STICK, BODY):
        tr, sm = _run(LOOPS[kind], cfg)
        assert np.array_equal(tr[:, _WHOLE], plain_tr[:, _WHOLE])
        # numba's freshly compiled code and the same code loaded from its cache can differ in
        # the last bits (tests/test_workshop.py), so the continuous channels get 1e-9
        assert np.allclose(tr, plain_tr, rtol=0.0, atol=1e-9)
        assert np.allclose(sm, plain_sum, rtol=0.0, atol=1e-9, equal_nan=True)


def test_a_batch_with_one_stick_slip_row_runs_the_lab_rows_as_the_lab_batch():
    cfg = SimConfig(mode="closed-loop", duration_s=3.0)
    lab = simulate_batch(cfg, {"robot.left.static_friction_n_m": [0.0, 0.0]})
    mixed = simulate_batch(cfg, {"robot.left.static_friction_n_m": [0.0, 0.04]})
    assert np.array_equal(lab.traces[1, :, _WHOLE], mixed.traces[0, :, _WHOLE])
    assert np.allclose(lab.traces[1], mixed.traces[0], rtol=0.0, atol=1e-9)
    # and the stick-slip row did run with static friction: its left motor starts later
    first_move = [int(np.argmax(b.traces[-1, :, 6] != 0.0)) for b in (lab, mixed)]
    assert first_move[1] > first_move[0]


def test_first_run_on_a_cold_cache_gives_the_bytes_of_every_later_run(tmp_path):
    """numba's freshly compiled code and its cached copy differ in the last bits; the engine
    compiles a cold kernel in a child process and runs it from the cache, so the first run of
    a fresh machine (a process with an empty cache folder) writes the CSV of a later run (this
    process, from the suite's cache).
    The runs draw no figures: they are drawn from the run and change nothing in its CSV."""
    import os
    import subprocess
    import sys

    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}
    env.pop("EV3DRIVE_COMPILING", None)
    args = ["simulate", "--mode", "closed-loop", "--disturbance", "--no-figures", "--out"]
    res = subprocess.run([sys.executable, "-m", "ev3drive", *args, str(tmp_path / "run0")],
                         capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr
    # a later run: this process's, from the suite's cache (compiled by a child as well)
    later = CliRunner().invoke(app, [*args, str(tmp_path / "run1")])
    assert later.exit_code == 0, later.output
    csvs = [(tmp_path / f"run{i}" / "closed-loop-disturbance.csv").read_bytes() for i in (0, 1)]
    assert csvs[0] == csvs[1]
    assert list((tmp_path / "cache").glob("ev3drive-*/warm-loop-0"))  # compiled by a child


def test_each_motor_helper_is_compiled_once_for_both_motors(tmp_path):
    """The motor helpers of model/plant.py take the motor's block of the coefficients, a tuple
    of one type for both motors; an offset argument made numba compile each helper once per
    literal offset (0 and 17), 1.5 s more of a stick-slip robot's first run. Compiled here in
    a fresh interpreter with an empty cache, so that numba types every callee in process."""
    import os
    import subprocess
    import sys

    code = """
from ev3drive.model import body, plant
from ev3drive.model.presets import preset
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
p = pack_params(SimConfig.lab_run("closed-loop").replace(robot=preset("bench")))
q, c, s = plant.derive_coeffs(p), body.derive_body(p), plant.INITIAL_STATE
plant.robot_rhs(s, 0.3, 0.3, 0.0, 0.0, q)
plant.robot_rhs_st(s, 0.3, 0.3, 0.0, 0.0, q, 0.0, 1.0)
plant.event_value(q, s, 1, 0.0)
plant.switch_mode(q, s, 0, 0.0)
body.body_rhs(s, body.BODY_INITIAL, 0.3, 0.3, 0.0, 0.0, q, c, (0.0, 1.0, 0.0, 0.0))
body._traction_now(s, body.BODY_INITIAL, 0.0, 0.0, q, c, 0.0, 0.0)
for f in (plant._gear_torque, plant._motor, plant._motor_st, plant.drive_torque_j):
    print(f.__name__, len(f.signatures))
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["_gear_torque", "1", "_motor", "1", "_motor_st", "1",
                                  "drive_torque_j", "1"]
