"""Signals with a hold: from ``hold_s`` on, the value at ``hold_s``; in Python and in the engine."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ev3drive.errors import ParameterError
from ev3drive.model.layout import PARAM_NAMES
from ev3drive.model.params import LabParams
from ev3drive.model.signals import Signal, ramp, square_wave, step, triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.results import SimResult, sidecar_path
from ev3drive.sim.run import simulate


def test_triangle_for_two_periods_then_hold():
    tri = triangle_wave(210.0, 1 / 6, hold_s=12.0)
    free = triangle_wave(210.0, 1 / 6)
    t = np.linspace(0.0, 12.0, 2401)
    np.testing.assert_array_equal(tri(t), free(t))  # identical up to and at the hold
    assert tri(12.0) == pytest.approx(0.0, abs=1e-9)  # two full periods: back at 0
    after = np.linspace(12.0, 30.0, 500)
    np.testing.assert_array_equal(tri(after), np.full(after.size, tri(12.0)))
    # held at the top of the third rise: 13.5 s is 1.5 s into it, 315 deg
    mid = triangle_wave(210.0, 1 / 6, hold_s=13.5)
    assert mid(13.5) == pytest.approx(315.0)
    assert mid(20.0) == mid(13.5) and mid(100.0) == mid(13.5)


@pytest.mark.parametrize(("sig", "hold", "value"), [
    (ramp(10.0, start_s=1.0, hold_s=4.0), 4.0, 30.0),
    (step(5.0, start_s=1.0, hold_s=2.0), 2.0, 5.0),
    (square_wave(30.0, 1 / 6, hold_s=4.0), 4.0, -30.0),
    (square_wave(30.0, 1 / 6, hold_s=2.0), 2.0, 30.0),
])
def test_every_kind_keeps_its_value_at_hold(sig, hold, value):
    assert sig.hold_s == hold
    assert sig(hold) == pytest.approx(value)
    for t in (hold + 1e-6, hold + 1.0, hold + 3.0, hold + 1e4):
        assert sig(t) == sig(hold)


def test_hold_before_start_is_refused():
    with pytest.raises(ParameterError, match=r"^signal\.hold_s = 0\.5: must be >= "
                       r"signal\.start_s = 1\.0 \(inf: no hold\)$"):
        ramp(1.0, start_s=1.0, hold_s=0.5)
    with pytest.raises(ParameterError, match=r"^signal\.hold_s = nan"):
        Signal("ramp", 1.0, 1.0, 0.0, math.nan)
    assert ramp(1.0, start_s=1.0, hold_s=1.0)(5.0) == 0.0  # hold at start: the start value


def test_hold_is_packed_as_the_fifth_slot():
    cfg = SimConfig(mode="closed-loop", reference=triangle_wave(210, 1 / 6, hold_s=12.0),
                    duration_s=15.0)
    p = pack_params(cfg)
    assert p[PARAM_NAMES.index("reference_left.hold_s")] == 12.0
    assert p[PARAM_NAMES.index("reference_right.hold_s")] == 12.0
    assert math.isinf(p[PARAM_NAMES.index("test_left.hold_s")])


def test_closed_loop_reference_is_constant_after_hold(tmp_path):
    cfg = SimConfig(mode="closed-loop", lab=LabParams(kc=4.0), duration_s=15.0,
                    reference=triangle_wave(210, 1 / 6, hold_s=13.5))
    r = simulate(cfg)
    after = r.time_s >= 13.5
    assert after.sum() == 301
    np.testing.assert_array_equal(r.ref_deg[after], np.full((301, 2), r.ref_deg[after][0]))
    assert r.ref_deg[after][0, 0] == pytest.approx(315.0)
    before = r.time_s < 13.5
    np.testing.assert_allclose(r.ref_deg[before, 0],
                               triangle_wave(210, 1 / 6)(r.time_s[before]), atol=1e-9)
    # sidecar: strict JSON, a finite hold written as a number, an infinite one as null
    csv_path, side = r.write_csv(tmp_path / "run.csv")
    meta = json.loads(side.read_text())
    assert meta["signals"]["reference_left"]["hold_s"] == 13.5
    assert meta["signals"]["test_left"]["hold_s"] is None
    back = SimResult.read_csv(csv_path)
    assert back.config.references()[0].hold_s == 13.5
    assert math.isinf(back.config.test_signals()[0].hold_s)
    assert back.config.to_dict() == cfg.to_dict()
    assert sidecar_path(csv_path) == side


def test_from_dict_reads_null_and_missing_hold_as_inf():
    d = SimConfig(mode="closed-loop").to_dict()
    assert d["signals"]["reference_left"]["hold_s"] is None
    json.dumps(d, allow_nan=False)  # strict JSON
    del d["signals"]["reference_right"]["hold_s"]
    cfg = SimConfig.from_dict(d)
    assert all(math.isinf(s.hold_s) for s in cfg.references())
    d["signals"]["reference_left"]["hold_s"] = "soon"
    with pytest.raises(ParameterError, match=r"^signals\.reference_left\.hold_s = 'soon'"):
        SimConfig.from_dict(d)
