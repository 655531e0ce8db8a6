"""Four runs per vector register (model/lanes.py) and the batch kernel that uses them.

The claim under test: a lane of the ``F4`` arithmetic gives the bits of the same arithmetic on
floats, so the parallel batch (four runs at once on the lab robot) equals the single-run loop
row for row, bit for bit, whatever the rows' parameters, pushes, schedule or divergence.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from ev3drive.model import lanes
from ev3drive.model.lanes import copysign, fabs, lane_of, pack4, pack_lanes, select, sqrt
from ev3drive.model.params import DisturbanceParams, Push, RobotParams
from ev3drive.model.plant import INITIAL_STATE, derive_coeffs, flush_tiny, rk4_step
from ev3drive.model.presets import preset
from ev3drive.sim import engine
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.run import simulate, simulate_batch
from ev3drive.sim.timing import parse_timing

# operands with the awkward cases: signed zeros, subnormals, huge, infinite, not a number
_AWKWARD = [0.0, -0.0, 5e-324, -5e-324, 1e-300, -2.5, 3.0, 1e300, -math.inf, math.inf, math.nan]


# F4 arithmetic always carries the plant's licences (lanes.FASTMATH); the scalar side gets them
# from its function, as the plant's functions do
@njit(cache=True, error_model="numpy", fastmath=set(lanes.FASTMATH))
def _prims4(a, b):  # noqa: ANN001, ANN202
    """The primitives on F4, lane by lane into an array (one column per primitive)."""
    x = pack4(a[0], a[1], a[2], a[3])
    y = pack4(b[0], b[1], b[2], b[3])
    out = np.empty((4, 9))
    r = (sqrt(fabs(x)), fabs(x), copysign(x, y), select(x <= y, x, y), select(x > y, 1.5, y),
         x + y, x * y - 2.0, x / y, -x)
    for i in range(4):
        sl = lane_of(r, i)
        for j in range(9):
            out[i, j] = sl[j]
    return out


@njit(cache=True, error_model="numpy", fastmath=set(lanes.FASTMATH))
def _prims1(a, b):  # noqa: ANN001, ANN202
    """The same on floats, one element at a time."""
    out = np.empty((4, 9))
    for i in range(4):
        x, y = a[i], b[i]
        r = (sqrt(fabs(x)), fabs(x), copysign(x, y), select(x <= y, x, y),
             select(x > y, 1.5, y), x + y, x * y - 2.0, x / y, -x)
        for j in range(9):
            out[i, j] = r[j]
    return out


@given(st.lists(st.sampled_from(_AWKWARD) | st.floats(allow_nan=True), min_size=8,
                max_size=8))
@settings(max_examples=60, deadline=None)
def test_each_lane_of_the_vector_primitives_is_the_scalar_result(vals):
    a, b = np.array(vals[:4]), np.array(vals[4:])
    v4, v1 = _prims4(a, b), _prims1(a, b)
    # bit for bit, NaN payload aside, and the sign of every zero too
    assert np.array_equal(v4, v1, equal_nan=True)
    assert np.array_equal(np.signbit(v4), np.signbit(v1))


def test_the_plain_python_versions_are_the_same_functions():
    # what a loop rebuilt as plain Python (benchmarks/bench_sim.py) runs
    assert sqrt(4.0) == 2.0 and fabs(-3.0) == 3.0 and copysign(2.0, -0.0) == -2.0
    assert select(True, 1.0, 2.0) == 1.0 and select(np.float64(1.0) > 2.0, 1.0, 2.0) == 2.0
    x = pack4(1.0, -2.0, 3.0, -4.0)
    np.testing.assert_array_equal(select(x > 0.0, x, 0.0), [1.0, 0.0, 3.0, 0.0])
    s = pack_lanes((1.0, 2.0), (3.0, 4.0), (5.0, 6.0), (7.0, 8.0))
    assert lane_of(s, 2) == (5.0, 6.0)
    assert lane_of((1.0, 2.0), 0) == (1.0, 2.0)
    assert lanes.LANES == 4 and "nsz" not in lanes.FASTMATH


@njit(cache=True)
def _step_both(qs, duties, h):  # noqa: ANN001, ANN202
    """Four robots ``qs`` driven by ``duties`` (steps, 4, 2): on F4 and one by one on floats."""
    q4 = pack_lanes(qs[0], qs[1], qs[2], qs[3])
    s4 = pack_lanes(INITIAL_STATE, INITIAL_STATE, INITIAL_STATE, INITIAL_STATE)
    n = duties.shape[0]
    for k in range(n):
        d = duties[k]
        s4 = flush_tiny(rk4_step(h, s4, pack4(d[0, 0], d[1, 0], d[2, 0], d[3, 0]),
                                 pack4(d[0, 1], d[1, 1], d[2, 1], d[3, 1]),
                                 pack4(0.0, 0.1, -0.2, 0.0), 0.0, q4))
    vec = np.empty((4, 14))
    one = np.empty((4, 14))
    for i in range(4):
        sl = lane_of(s4, i)
        s = INITIAL_STATE
        for k in range(n):
            tq = 0.0 if i == 0 else (0.1 if i == 1 else (-0.2 if i == 2 else 0.0))
            s = flush_tiny(rk4_step(h, s, duties[k, i, 0], duties[k, i, 1], tq, 0.0, qs[i]))
        for j in range(14):
            vec[i, j] = sl[j]
            one[i, j] = s[j]
    return vec, one


@given(st.lists(st.floats(-1.0, 1.0), min_size=8, max_size=8),
       st.lists(st.floats(0.2, 5.0), min_size=4, max_size=4),
       st.lists(st.floats(0.5, 1.5), min_size=4, max_size=4))
@settings(max_examples=20, deadline=None)
def test_the_plant_on_four_lanes_is_four_scalar_plants_bit_for_bit(levels, backlash, battery):
    # four different robots (backlash, battery), duty levels switching every 0.1 s with
    # reversals (the gears cross their free play) and a load torque on three of them
    qs = []
    for i in range(4):
        r = RobotParams()
        r = dataclasses.replace(r, left=dataclasses.replace(r.left, backlash_deg=backlash[i]),
                                battery=dataclasses.replace(
                                    r.battery, open_circuit_v=7.5 * battery[i]))
        qs.append(derive_coeffs(pack_params(SimConfig(robot=r))))
    steps = 1600  # 0.5 s at the default sub-step (Ts / 4)
    k = np.arange(steps) // 320
    duties = np.empty((steps, 4, 2))
    for i in range(4):
        duties[:, i, 0] = np.array(levels)[(k + i) % 8]
        duties[:, i, 1] = -np.array(levels)[(k + 2 * i) % 8]
    vec, one = _step_both(tuple(qs), duties, 0.005 / 4)
    assert np.all(np.isfinite(one))
    assert np.array_equal(vec, one)


def _same(a, b) -> None:  # noqa: ANN001
    """Two batch results equal bit for bit (NaN where both are NaN)."""
    assert np.array_equal(a.summary, b.summary, equal_nan=True)
    if a.traces is not None or b.traces is not None:
        assert np.array_equal(a.traces, b.traces, equal_nan=True)


def test_the_parallel_batch_equals_the_single_runs_row_for_row():
    # seven rows (a group of four and three padded), each lane its own robot and controller:
    # gain, battery, backlash, reverse drive, discharge on some rows, the synchronisation
    # layer on others, and the lab's pushes
    cfg = SimConfig.lab_run("closed-loop", disturbance=True).replace(duration_s=4.0)
    var = {"Kc": np.linspace(1.5, 7.0, 7), "battery_v": [7.0, 7.6, 8.1, 7.2, 8.4, 7.9, 7.5],
           "robot.left.backlash_deg": [1.0, 3.0, 2.0, 0.5, 4.0, 2.5, 1.5],
           "robot.right.reverse_gain": [1.0, 0.9, 1.0, 0.8, 1.0, 0.95, 1.0],
           "robot.battery.discharge_v_per_a_s": [0.0, 0.0, 0.002, 0.0, 0.004, 0.0, 0.001],
           "sync.kp": [0.0, 0.5, 0.0, 1.0, 0.0, 0.3, 0.2]}
    par = simulate_batch(cfg, var, parallel=True)
    ser = simulate_batch(cfg, var, parallel=False)
    _same(par, ser)
    assert not par.diverged.any()
    # and a row is the single run of its configuration
    one = simulate(cfg.replace(lab=dataclasses.replace(cfg.lab, kc=float(var["Kc"][5])),
                               sync_kp=0.3,
                               robot=dataclasses.replace(
                                   cfg.robot, battery=dataclasses.replace(
                                       cfg.robot.battery, open_circuit_v=7.9),
                                   left=dataclasses.replace(cfg.robot.left, backlash_deg=2.5),
                                   right=dataclasses.replace(cfg.robot.right,
                                                             reverse_gain=0.95))))
    np.testing.assert_array_equal(par.angle_deg[5], one.angle_deg)


@pytest.mark.parametrize("mode", ["identify", "open-loop"])
def test_a_jittered_schedule_runs_the_same_in_lanes(mode):
    cfg = SimConfig.lab_run(mode).replace(duration_s=3.0,
                                          timing=parse_timing("jitter:6,1,0.01,150", seed=3))
    var = {"battery_v": np.linspace(7.0, 8.2, 9)}  # two groups and one padded row
    _same(simulate_batch(cfg, var, parallel=True), simulate_batch(cfg, var, parallel=False))
    _same(simulate_batch(cfg, var, traces=False, parallel=True),
          simulate_batch(cfg, var, traces=False, parallel=False))


def test_a_lane_that_diverges_leaves_the_other_lanes_alone():
    robot = dataclasses.replace(RobotParams(), disturbance=DisturbanceParams(
        (Push(2.0, 0.5, left_n_m=-300.0),)))
    cfg = SimConfig(mode="closed-loop", robot=robot, disturbance=True, duration_s=4.0)
    var = {"disturbance_scale": [0.001, 1.0, 0.002, 0.5, 0.0015]}  # lanes 1 and 3 diverge
    par = simulate_batch(cfg, var, parallel=True)
    _same(par, simulate_batch(cfg, var, parallel=False))
    np.testing.assert_array_equal(par.diverged, [False, True, False, True, False])
    assert par.summary_of("diverged_at_s")[1] == pytest.approx(2.005)
    assert np.all(np.isfinite(par.angle_deg[[0, 2, 4]]))


def test_a_batch_whose_rows_differ_in_ts_is_refused():
    p = np.vstack([pack_params(SimConfig(mode="closed-loop"))] * 2)
    p[1, engine.L_TS] = 0.01
    with pytest.raises(ValueError, match="every row must have the same Ts"):
        engine.run_batch(p, np.zeros((0, 4)), 10, np.empty((2, 1, engine.N_CH)), False,
                         np.empty((2, engine.N_SUM)), np.empty(0), parallel=True)


def test_the_batch_does_not_depend_on_its_thread_count():
    cfg = SimConfig(mode="closed-loop", duration_s=2.0)
    var = {"Kc": np.linspace(2.0, 6.0, 13)}
    engine.set_batch_threads(1)
    try:
        assert engine.batch_threads() == 1
        one = simulate_batch(cfg, var, traces=False, parallel=True)
    finally:
        engine.set_batch_threads(None)
    assert engine.batch_threads() >= 1
    _same(one, simulate_batch(cfg, var, traces=False, parallel=True))


def test_the_stick_slip_robot_runs_one_row_per_call_on_the_threads():
    # not the lab robot: the one-run loop of the STICK variant on the thread pool
    cfg = SimConfig(mode="closed-loop", robot=preset("bench"), duration_s=2.0)
    var = {"battery_v": np.linspace(7.0, 8.2, 5)}
    _same(simulate_batch(cfg, var, parallel=True), simulate_batch(cfg, var, parallel=False))
