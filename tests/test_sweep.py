"""Tests of the sweep across operating conditions, the ranges file, and the mismatch account.

Expectations with provenance: on the default robot Km rises with Vm (foundation issue: Km at
15 % at least 10 % below Km at 60 %; reference.md: about 5.5 at 15 %, 7.8 at 60 %) and with the
battery voltage (reference.md: about 6.5 at 7.0 V, 8.1 at 8.2 V).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import identify
from ev3drive.ident.mismatch import dead_zone_fit, explain_mismatch, steady_speeds
from ev3drive.ident.sweep import DEFAULT_FREQ_HZ, DEFAULT_VM_PCT, run_sweep
from ev3drive.model.params import LabParams, ModelRanges
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate


@pytest.fixture(scope="module")
def default_sweep():
    calls = []
    sw = run_sweep(progress=lambda done, total, msg: calls.append((done, total, msg)))
    return sw, calls


def test_default_sweep_is_the_40_point_grid(default_sweep) -> None:
    sw, calls = default_sweep
    assert len(sw.points) == len(DEFAULT_VM_PCT) * len(DEFAULT_FREQ_HZ) == 40
    # every run lasts >= 10 s and >= 2 periods: 1/12 Hz runs 24 s, 1/6 Hz 12 s
    for p in sw.points:
        assert p.duration_s >= max(10.0, 2 / p.freq_hz) - 1e-9
    assert {p.duration_s for p in sw.points} == {10.0, 12.0, 24.0}
    # progress: non-decreasing, ends at total, one fit message per point
    done = [c[0] for c in calls]
    assert done == sorted(done) and calls[-1][:2] == (40, 40)
    assert sum("fitted" in c[2] for c in calls) == 40


def test_km_rises_with_vm_at_every_frequency_and_wheel(default_sweep) -> None:
    sw, _ = default_sweep
    vm, fr = sw.column("vm_pct"), sw.column("freq_hz")
    for f in DEFAULT_FREQ_HZ:
        sel = np.isclose(fr, f)
        order = np.argsort(vm[sel])
        for w in sw.wheels:
            km = sw.column(f"km_{w}")[sel][order]
            assert np.all(np.diff(km) > 0), (f, w, km)
    # the foundation issue's check, at 1/6 Hz
    sel = np.isclose(fr, 1 / 6)
    for w in sw.wheels:
        km = dict(zip(vm[sel], sw.column(f"km_{w}")[sel], strict=True))
        assert km[20.0] < km[60.0] * 0.9
    km15 = identify(IdentData.from_sim(simulate(SimConfig(lab=LabParams(vm_pct=15)))))
    km60 = identify(IdentData.from_sim(simulate(SimConfig(lab=LabParams(vm_pct=60)))))
    for a, b in zip(km15.wheels, km60.wheels, strict=True):
        assert a.km <= 0.9 * b.km


def test_ranges_bound_every_point_and_nominal_is_the_median(default_sweep) -> None:
    sw, _ = default_sweep
    rg = sw.ranges
    for w in sw.wheels:
        assert np.all(sw.column(f"km_{w}") >= rg.km_min - 1e-12)
        assert np.all(sw.column(f"km_{w}") <= rg.km_max + 1e-12)
        assert np.all(sw.column(f"tm_{w}_s") >= rg.tm_min_s - 1e-12)
        assert np.all(sw.column(f"tm_{w}_s") <= rg.tm_max_s + 1e-12)
    assert rg.km0 == pytest.approx(np.median(sw.column("km_shared")))
    assert rg.tm0_s == pytest.approx(np.median(sw.column("tm_shared_s")))
    assert rg.km_min < rg.km0 < rg.km_max and rg.tm_min_s < rg.tm0_s < rg.tm_max_s
    # the lab's own nominal Km0 = 6.95, Tm0 = 0.095 lies inside the swept box
    assert rg.km_min < 6.95 < rg.km_max and rg.tm_min_s < 0.095 < rg.tm_max_s


def test_ranges_file_round_trips_for_the_design_step(default_sweep, tmp_path) -> None:
    sw, _ = default_sweep
    p = sw.write_ranges(tmp_path / "ranges.json")
    doc = json.loads(p.read_text())
    assert doc["kind"] == "ev3drive.model_ranges" and doc["provenance"]["n_points"] == 40
    assert "versions" in doc["provenance"] and doc["provenance"]["axes"]["vm_pct"][0] == 10.0
    assert ModelRanges.from_json(p.read_text()) == sw.ranges
    # deterministic: the same sweep writes the same ranges
    assert run_sweep().ranges == sw.ranges


def test_battery_and_mass_axes() -> None:
    sw = run_sweep(vm_pct=[30], freq_hz=[1 / 6], battery_v=[7.0, 8.2], mass_kg=[0.9, 1.8])
    assert len(sw.points) == 4
    by = {(p.battery_v, p.mass_kg): p.result for p in sw.points}
    for i in range(2):
        assert by[(7.0, 0.9)].wheels[i].km < by[(8.2, 0.9)].wheels[i].km
        # a heavier robot loads the wheels more: lower speed per percent
        assert by[(7.0, 1.8)].wheels[i].km < by[(7.0, 0.9)].wheels[i].km
    gain = by[(8.2, 0.9)].wheels[0].km / by[(7.0, 0.9)].wheels[0].km
    assert 1.1 < gain < 1.35  # reference.md: about 8.1 / 6.5 = 1.25


def test_min_fit_excludes_points_from_ranges_but_not_from_the_table() -> None:
    sw = run_sweep(vm_pct=[10, 40], freq_hz=[2.0])
    worst = [min(w.fit_pct for w in p.result.wheels) for p in sw.points]
    cut = float(np.mean(worst))
    sw2 = run_sweep(vm_pct=[10, 40], freq_hz=[2.0], min_fit_pct=cut)
    assert sw2.excluded == (int(np.argmin(worst)),)
    assert len(sw2.table()) == 2 and sw2.ranges.km_min > sw.ranges.km_min
    with pytest.raises(ParameterError, match="excludes every"):
        run_sweep(vm_pct=[10], freq_hz=[2.0], min_fit_pct=100.0)


@pytest.mark.parametrize("kw,match", [
    ({"vm_pct": [120]}, "vm_pct"),
    ({"vm_pct": []}, "at least one"),
    ({"freq_hz": [150.0]}, "half its period"),
    ({"freq_hz": [-1.0]}, "freq_hz"),
    ({"battery_v": [0.0]}, "battery_v"),
    ({"min_periods": 1.0}, "min_periods"),
])
def test_bad_sweep_arguments(kw, match) -> None:
    with pytest.raises(ParameterError, match=match):
        run_sweep(**kw)


# --- mismatch ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mismatch_30():
    cfg = SimConfig(mode="identify", lab=LabParams(vm_pct=30), duration_s=10.0)
    res = identify(IdentData.from_sim(simulate(cfg)), fit_delay=False)
    return res, explain_mismatch(res, config=cfg)


def test_mismatch_account_names_every_effect(mismatch_30) -> None:
    res, rep = mismatch_30
    names = [it.effect for it in rep.items]
    for key in ("reversals", "dead zone", "saturation", "drift", "spread", "ablation"):
        assert any(key in n for n in names), names
    json.dumps(rep.to_dict(), allow_nan=False)  # JSON-ready
    assert "dead zone" in rep.text()


def test_mismatch_dead_zone_matches_the_robot_physics(mismatch_30) -> None:
    _, rep = mismatch_30
    dz = rep.item("dead zone (friction vs firmware offset)")
    phys = dz.evidence["u0_from_robot_physics_pct"]
    for w, u0 in dz.evidence["u0_pct"].items():
        assert u0 > 0  # friction outweighs the firmware's 5 % duty offset on this robot
        assert u0 == pytest.approx(phys[w], abs=1.0)


def test_mismatch_ablation_attributes_the_residual(mismatch_30) -> None:
    _, rep = mismatch_30
    ab = {a.name: a for a in rep.ablations}
    assert list(ab)[0] == "as built" and "all removed" in ab

    def rms(a):
        return float(np.sqrt(np.mean(a.residual_deg ** 2)))

    # with every effect removed only the 1-degree encoder steps remain (1/sqrt(12) = 0.29)
    assert rms(ab["all removed"]) == pytest.approx(1 / np.sqrt(12), abs=0.05)
    assert rms(ab["as built"]) > 1.5 * rms(ab["all removed"])
    # friction costs Km (speed lost to it), the firmware offset gives Km back
    assert np.mean(ab["no friction"].km) > np.mean(ab["as built"].km)
    assert np.mean(ab["no firmware offset"].km) < np.mean(ab["as built"].km)
    assert ab["identical motors"].km[0] == pytest.approx(ab["identical motors"].km[1], rel=1e-3)


def test_mismatch_from_a_log_alone(mismatch_30) -> None:
    res, _ = mismatch_30
    rep = explain_mismatch(res)
    assert rep.ablations == ()
    assert rep.item("dead zone (friction vs firmware offset)").value is None  # one level only
    sat = rep.item("saturation")
    assert sat.value == 0.0
    rev = rep.item("reversals (friction, backlash)")
    # the reversal windows hold far more residual than their share of time
    assert rev.value > 2 * rev.evidence["time_share_pct"]


def test_steady_speeds_and_dead_zone_fit_on_exact_data() -> None:
    from ev3drive.ident.response import simulate_model

    t = np.arange(4001) * 0.005
    u = np.where((t / 8) % 1 < 0.5, 40.0, -20.0)
    y = simulate_model(t, u, 7.0, 0.1)
    d = IdentData(t, u, y)
    lv, sp = steady_speeds(d, 0, 0.1)
    np.testing.assert_allclose(sp, 7.0 * lv, rtol=1e-3)
    k, u0 = dead_zone_fit(lv, sp)
    assert k == pytest.approx(7.0, rel=1e-3) and u0 == pytest.approx(0.0, abs=0.05)
    assert dead_zone_fit(np.array([30.0, -30.0]), np.array([200.0, -200.0])) is None
