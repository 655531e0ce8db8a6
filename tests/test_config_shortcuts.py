"""SimConfig.lab_run / with_lab: the lab's parameters as keywords, by the script's or the field
names, refused by name when wrong."""

from __future__ import annotations

import numpy as np
import pytest

from ev3drive import LabParams, RobotParams, SimConfig
from ev3drive.errors import ParameterError


def test_lab_names_and_field_names_build_the_same_config() -> None:
    by_lab = SimConfig.lab_run("closed-loop", Kc=3.5, Ts=0.01, SqWaveFreq=1 / 12, Vm=40,
                               Km=6.9, Tm=0.09, Km0=7.1, Tm0=0.1, To=0.03, ThDotRef=180,
                               disturbance=True)
    by_field = SimConfig.lab_run("closed-loop", kc=3.5, ts_s=0.01, sq_wave_freq_hz=1 / 12,
                                 vm_pct=40, km=6.9, tm_s=0.09, km0=7.1, tm0_s=0.1, to_s=0.03,
                                 thdot_ref_deg_s=180, disturbance=True)
    long_hand = SimConfig(mode="closed-loop", disturbance=True, lab=LabParams(
        ts_s=0.01, sq_wave_freq_hz=1 / 12, vm_pct=40.0, km=6.9, tm_s=0.09, km0=7.1, tm0_s=0.1,
        to_s=0.03, thdot_ref_deg_s=180.0, kc=3.5))
    assert by_lab == by_field == long_hand


def test_defaults_are_the_scripts_and_the_robot_knobs_apply() -> None:
    cfg = SimConfig.lab_run()
    assert cfg == SimConfig()
    c = SimConfig.lab_run("identify", battery_v=8.2, mass_kg=1.3, duration_s=5.0,
                          delay_samples=1, Vm=np.float64(45.0))
    assert c.robot == RobotParams().with_battery(8.2).with_mass(1.3)
    assert (c.duration_s, c.delay_samples, c.lab.vm_pct) == (5.0, 1, 45.0)
    assert type(c.lab.vm_pct) is float


def test_with_lab_changes_only_what_is_named() -> None:
    cfg = SimConfig.lab_run("closed-loop", Kc=3.5, disturbance=True)
    again = cfg.with_lab(Kc=5, Ts=0.01)
    assert (again.lab.kc, again.lab.ts_s, again.lab.km0, again.disturbance) == (
        5.0, 0.01, 6.95, True)
    assert cfg.lab.kc == 3.5  # frozen: a copy


@pytest.mark.parametrize(("kw", "message"), [
    ({"Kp": 3}, "Kp = 3: unknown lab parameter (the lab's names: Ts, SqWaveFreq, Vm, Km, Tm, "
                "Km0, Tm0, To, ThDotRef, Kc; or the fields: ts_s, sq_wave_freq_hz, vm_pct, km, "
                "tm_s, km0, tm0_s, to_s, thdot_ref_deg_s, kc)"),
    ({"Kc": True}, "Kc = True: must be a number"),
    ({"Kc": "3.5"}, "Kc = '3.5': must be a number"),
    ({"kc": 3, "Kc": 4}, "Kc = 4: given twice (also as kc)"),
    ({"Kc": -1}, "Kc = -1: must be > 0"),
    ({"Vm": 120}, "Vm = 120: must be <= 100 (percent of supply)"),
])
def test_bad_keywords_are_refused_naming_the_keyword(kw: dict, message: str) -> None:
    with pytest.raises(ParameterError) as err:
        SimConfig.lab_run("closed-loop", **kw)
    assert str(err.value) == message


def test_bad_robot_knobs_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"^battery_v = -7: must be > 0$"):
        SimConfig.lab_run(battery_v=-7)
    with pytest.raises(ParameterError, match=r"^mass_kg = 0: must be > 0$"):
        SimConfig.lab_run(mass_kg=0)
    with pytest.raises(ParameterError, match=r"^mode = 'fast': must be one of"):
        SimConfig.lab_run("fast")
