"""Parameters validate their values; signals have the shapes the handout defines."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ev3drive.errors import ParameterError
from ev3drive.model.params import (
    LabParams,
    ModelRanges,
    MotorParams,
    Push,
    RobotParams,
    from_dict,
    to_dict,
)
from ev3drive.model.signals import Signal, ramp, square_wave, step, triangle_wave


@pytest.mark.parametrize(
    ("factory", "name", "value"),
    [
        (lambda v: MotorParams(resistance_ohm=v), "motor.resistance_ohm", -5.4),
        (lambda v: MotorParams(inductance_h=v), "motor.inductance_h", float("nan")),
        (lambda v: MotorParams(gear_efficiency=v), "motor.gear_efficiency", 1.2),
        (lambda v: LabParams(tm_s=v), "tm_s", -0.1),
        (lambda v: LabParams(ts_s=v), "ts_s", 0.0),
        (lambda v: LabParams(vm_pct=v), "vm_pct", 150.0),
        (lambda v: Push(1.0, v), "push.duration_s", -1.0),
    ],
)
def test_bad_physical_values_are_refused_naming_argument_and_value(factory, name, value):
    with pytest.raises(ParameterError) as info:
        factory(value)
    assert info.value.name == name
    assert repr(value) in str(info.value) or "nan" in str(info.value)


def test_default_motors_differ_by_a_few_percent():
    r = RobotParams()
    for field in ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2"):
        a, b = getattr(r.left, field), getattr(r.right, field)
        assert 0.02 <= abs(a - b) / min(a, b) <= 0.05, field


def test_with_mass_scales_yaw_inertia_and_rolling_load():
    r = RobotParams()
    heavy = r.with_mass(1.8)
    assert heavy.body.mass_kg == 1.8
    assert heavy.body.yaw_inertia_kg_m2 == pytest.approx(2 * r.body.yaw_inertia_kg_m2)
    assert heavy.body.rolling_load_n_m == pytest.approx(2 * r.body.rolling_load_n_m)
    assert r.with_battery(8.2).battery.open_circuit_v == 8.2


def test_robot_round_trips_through_dict_and_rejects_unknown_fields():
    r = RobotParams().with_mass(1.1)
    assert from_dict(RobotParams, to_dict(r)) == r
    with pytest.raises(ParameterError, match="unknown field"):
        from_dict(RobotParams, {"body": {"mass": 1.0}})


def test_lab_params_accept_the_lab_names():
    lab = LabParams.from_mapping({"Km": 6.5, "Tm": 0.09, "SqWaveFreq": 0.25, "Kc": 3})
    assert (lab.km, lab.tm_s, lab.sq_wave_freq_hz, lab.kc) == (6.5, 0.09, 0.25, 3)
    with pytest.raises(ParameterError, match="unknown lab parameter"):
        LabParams.from_mapping({"Kp": 3})


def test_model_ranges_round_trip_and_refuse_inverted_ranges():
    mr = ModelRanges(7.0, 0.1, 6.5, 7.5, 0.08, 0.12)
    assert ModelRanges.from_json(mr.to_json()) == mr
    with pytest.raises(ParameterError, match="km_range"):
        ModelRanges(7.0, 0.1, 7.5, 6.5, 0.08, 0.12)


def test_triangle_reference_matches_the_handout():
    # ThDotRef = 210 deg/s at 1/6 Hz: up for 3 s to 630 deg, back to 0 at 6 s
    tri = triangle_wave(210.0, 1 / 6)
    assert tri(1.0) == pytest.approx(210.0)
    assert tri(3.0 - 1e-9) == pytest.approx(630.0)
    assert tri(4.5) == pytest.approx(315.0)
    assert tri(6.0) == pytest.approx(0.0, abs=1e-6)
    sq = square_wave(30.0, 1 / 6)
    assert (sq(0.0), sq(2.99), sq(3.0), sq(5.99), sq(6.0)) == (30, 30, -30, -30, 30)
    assert ramp(210.0, start_s=1.0)(3.0) == pytest.approx(420.0)
    assert step(5.0, start_s=1.0)(0.5) == 0.0


@given(speed=st.floats(1, 500), freq=st.floats(0.05, 2.0), start=st.floats(0, 2))
def test_triangle_is_the_integral_of_the_square_wave(speed, freq, start):
    t = np.linspace(0, start + 3 / freq, 4001)
    dt = t[1] - t[0]
    tri = triangle_wave(speed, freq, start)(t)
    sq = Signal("square", speed, freq, start)(t)
    slope = np.diff(tri) / dt
    steady = (sq[1:] == sq[:-1]) & (t[:-1] >= start)  # intervals with no switch inside
    np.testing.assert_allclose(slope[steady], sq[:-1][steady], rtol=1e-6, atol=1e-6 * speed)
    assert np.all(np.abs(np.diff(tri)) <= speed * dt * (1 + 1e-9))  # continuous
    assert np.max(tri) <= speed / (2 * freq) + 1e-9


def test_signal_refuses_unknown_kind():
    with pytest.raises(ParameterError, match="signal.kind"):
        Signal("sawtooth", 1.0)
    with pytest.raises(ParameterError):
        dataclasses.replace(square_wave(30, 1 / 6), freq_hz=math.inf)
