"""Joint calibration over several logs, its cross-validation and its intervals
(ident/calibrate.py, ident/crossval.py, apps/cli/calibrate_cmd.py).

The three public ev3dev sine logs of one motor (0.5, 1 and 1.5 Hz, same script and setup,
tests/data/real_logs/SOURCE.md) are fitted together and left out in turn: the reference
figures below were measured on them, with the tolerance a change of scipy's least-squares
path may move them by. A synthetic pair of logs on two batteries (a known motor replayed on
the public step log's time stamps, encoder rounded to whole degrees) checks that each log's
own battery is used.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.ident.calibrate import GAMMA_MAX, calibrate_logs, simulate_log
from ev3drive.ident.crossval import calibrate_and_cross_validate, extrapolation
from ev3drive.ident.data import IdentData
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import preset

LOGS = Path(__file__).parent / "data" / "real_logs"
SINES = [LOGS / f"ev3dev_sine_{k}pi.txt" for k in (1, 2, 3)]
STEP = LOGS / "ev3dev_step_m50.txt"
runner = CliRunner()
#: The left-out parts' angle fit figures, measured (three short steps, see below).
REF_PARTS = [89.58, 97.02, 96.82]


@pytest.fixture(scope="module")
def sines() -> list[IdentData]:
    return [read_log(p) for p in SINES]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory: pytest.TempPathFactory):
    """``ev3drive calibrate`` on the three sines (in-process), with the cross-validation it
    computed: the command's output and the library's result of one computation, asserted by
    the tests below (the fits are the file's cost)."""
    import ev3drive.ident.crossval as crossval

    calls = []

    def spy(*args, **kwargs):
        calls.append((args, kwargs, calibrate_and_cross_validate(*args, **kwargs)))
        return calls[-1][2]

    out = tmp_path_factory.mktemp("cal") / "cal"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(crossval, "calibrate_and_cross_validate", spy)
        res = runner.invoke(app, ["calibrate", *sum((["--log", str(p)] for p in SINES), []),
                                  "--out", str(out)], env={"COLUMNS": "100"})
    return res, out, calls


@pytest.fixture(scope="module")
def loo(cli_run, sines):
    """The three sines fitted jointly, then each left out (four fits): the command's call of
    ``calibrate_and_cross_validate(sines, preset("lab"), preset="lab")``, checked to be it."""
    res, _, calls = cli_run
    assert res.exit_code == 0, res.output
    [(args, kwargs, cv)] = calls
    datas, robot = args
    assert robot == preset("lab")
    assert [d.source for d in datas] == [d.source for d in sines]
    for d, s in zip(datas, sines, strict=True):
        assert np.array_equal(d.angle_deg, s.angle_deg) and np.array_equal(d.time_s, s.time_s)
    assert kwargs.get("preset") == "lab" and kwargs.get("cross_validate", True) is True
    assert list(kwargs.get("battery_v") or [None] * 3) == [None] * 3
    assert kwargs.get("max_nfev", 400) == 400 and kwargs.get("wheel", 0) == 0
    return cv


def test_two_sines_fitted_jointly_predict_the_third_above_80_percent(loo, sines):
    left = {Path(p.source).name: p for p in loo.left_out}
    assert loo.method == "leave-one-out"
    assert [p.held_out for p in loo.left_out] == [True] * 3
    assert all(not p.held_out for p in loo.in_sample)
    # measured: 93.37, 96.97, 96.46 % (angle)
    for name, angle in (("ev3dev_sine_1pi.txt", 93.37), ("ev3dev_sine_2pi.txt", 96.97),
                        ("ev3dev_sine_3pi.txt", 96.46)):
        assert left[name].angle_fit_pct == pytest.approx(angle, abs=0.5)
        assert left[name].speed_fit_pct > 90.0
        assert left[name].angle_fit_pct >= 80.0


def test_every_single_sine_predicts_the_others_above_80_percent(loo, sines):
    # the 0.5 Hz sine alone fitted all six parameters along a direction it does not see
    # (Coulomb friction traded for the offset and Ke) and predicted the 1.5 Hz one at 76.97 %;
    # holding the unidentifiable Coulomb friction it predicts it at 89.86 %
    got = {(Path(p.fitted_on[0]).name, Path(p.source).name): p.angle_fit_pct
           for p in loo.single}
    assert len(got) == 6 and all(p.held_out for p in loo.single)
    assert got[("ev3dev_sine_1pi.txt", "ev3dev_sine_3pi.txt")] == pytest.approx(89.86, abs=0.5)
    assert got[("ev3dev_sine_1pi.txt", "ev3dev_sine_2pi.txt")] == pytest.approx(91.77, abs=0.5)
    assert min(got.values()) >= 80.0
    # each joint fit against the best single one: below it on these three, and the note
    # says which log carries the joint fit and how the logs are weighted
    assert [Path(c.source).name for c in loo.joint_against_single] == [p.name for p in SINES]
    for c in loo.joint_against_single:
        assert not c.joint_at_least_as_good
        assert c.best_single_pct - c.joint_pct < 2.0
        assert "the joint fit is their compromise" in c.note()
        assert "weighted by its angle's spread" in c.note()
        assert 0.0 < c.best_single_share <= c.dominant_share <= 1.0
    assert len(loo.notes()) == 3


def test_the_slow_sine_alone_names_what_it_cannot_identify(sines):
    alone = calibrate_logs([sines[0]], preset("lab"))
    [u] = alone.unidentifiable
    assert u.name == "coulomb_n_m" and u.gamma == pytest.approx(43.2, rel=0.05)
    assert u.gamma > GAMMA_MAX >= alone.collinearity_index
    assert alone.held["coulomb_n_m"].startswith("not identifiable from these logs: ke_v_s_rad "
                                                "undoes its effect on the angle to within 2.3 %")
    assert dict(alone.conditional_on)["coulomb_n_m"] == preset("lab").left.coulomb_n_m
    assert "coulomb_n_m" not in {p.name for p in alone.parameters}
    doc = alone.to_dict()
    assert doc["unidentifiable"][0]["name"] == "coulomb_n_m"
    assert doc["collinearity_limit"] == GAMMA_MAX
    # every parameter fitted, as before: the estimates trade along the unseen direction
    every = calibrate_logs([sines[0]], preset("lab"), identifiable_only=False, max_nfev=60)
    assert every.unidentifiable == () and every.collinearity_index > GAMMA_MAX
    assert len(every.correlated) >= 3


def test_the_joint_fit_weighs_each_log_by_the_spread_of_its_angle(loo, sines):
    cal = loo.calibration
    assert [lg.source for lg in cal.logs] == [d.source for d in sines]
    for lg, d in zip(cal.logs, sines, strict=True):
        y = d.angle_deg[:, 0] - d.angle_deg[0, 0]
        assert lg.weight == pytest.approx(1.0 / np.linalg.norm(y - y.mean()), rel=1e-9)
        assert lg.n_samples == d.n_samples
        assert lg.fit_after_pct > 96.0
        assert 0.0 < lg.cost_share < 1.0 and 0.0 < lg.information_share < 1.0
        assert lg.fit_after_pct > lg.fit_before_pct + 30.0  # the lab preset: 63, 4, 3 %
    assert cal.fit_after_pct == pytest.approx(np.mean([lg.fit_after_pct for lg in cal.logs]))
    assert sum(lg.information_share for lg in cal.logs) == pytest.approx(1.0)
    assert sum(lg.cost_share for lg in cal.logs) == pytest.approx(1.0)
    doc = loo.to_dict()
    assert doc["weighting"].startswith("each log's angle residual divided by ||y - mean(y)||")
    assert doc["cross_validation"]["method"] == "leave-one-out"
    assert len(doc["cross_validation"]["left_out"]) == 3


def test_intervals_say_what_they_are_conditional_on_and_a_bound_is_a_bound(loo):
    cal = loo.calibration
    cond = dict(cal.conditional_on)
    # the Coulomb friction the three sines cannot identify beside Ke and static friction is
    # held at the preset's value, and the intervals say so
    assert cond == {"resistance_ohm": 5.6, "viscous_n_m_s_rad": 1e-4, "gear_efficiency": 0.6,
                    "open_circuit_v": 7.4, "coulomb_n_m": 0.018}
    assert cal.conditional_text() == ("conditional on: resistance_ohm = 5.6, viscous_n_m_s_rad "
                                      "= 0.0001, gear_efficiency = 0.6, open_circuit_v = 7.4, "
                                      "coulomb_n_m = 0.018")
    assert cal.held["coulomb_n_m"].startswith("not identifiable from these logs")
    got = {p.name: p for p in cal.parameters}
    # the sines reverse: static friction and the offset are fitted from them, not held
    assert {"static_friction_n_m", "pwm_offset_pct"} <= set(got)
    off = got["pwm_offset_pct"]  # ev3dev passes the duty through: the offset ends on 0
    assert off.at_bound and off.bound == 0.0
    assert off.interval_text() == "at bound 0"
    assert off.to_dict()["ci95"] is None and off.to_dict()["bound"] == 0.0
    for p in got.values():
        if not p.at_bound:
            assert p.ci95[0] <= p.value <= p.ci95[1], p
    # the intervals stay within each parameter's range: static friction not below Coulomb
    st = got["static_friction_n_m"]
    assert st.ci95[0] >= cond["coulomb_n_m"] * (1 - 1e-9)


def test_one_step_level_holds_friction_with_a_note_and_names_it():
    cal = calibrate_logs([read_log(STEP)], preset("lab"))
    assert {p.name for p in cal.parameters} == {"ke_v_s_rad", "inertia_kg_m2"}
    assert cal.held["coulomb_n_m"].startswith("one command level (50 %) and no reversal: no "
                                              "low-speed data to fit it from")
    assert dict(cal.conditional_on)["coulomb_n_m"] == preset("lab").left.coulomb_n_m


def test_each_log_runs_on_its_own_battery():
    real = read_log(STEP)
    bench = preset("bench")
    motor = dataclasses.replace(bench.left, ke_v_s_rad=1.1 * bench.left.ke_v_s_rad)
    truth = dataclasses.replace(bench, left=motor, right=motor)
    # the first 2 s of the step: a short fit
    k = int(np.searchsorted(real.time_s, real.time_s[0] + 2.0))
    t, u = real.time_s[:k], real.command_pct[:k, 0]
    shape = IdentData(t, u, -100.0 * (t - t[0]))  # the replay reads times and commands only
    logs = [IdentData(t, u, np.round(simulate_log(truth.with_battery(v), shape)),
                      source=f"{v} V") for v in (7.0, 8.2)]
    cal = calibrate_logs(logs, bench, battery_v=[7.0, 8.2], preset="bench", max_nfev=60)
    ke = next(p for p in cal.parameters if p.name == "ke_v_s_rad")
    assert ke.value == pytest.approx(truth.left.ke_v_s_rad, rel=2e-3)
    assert [lg.battery_v for lg in cal.logs] == [7.0, 8.2]
    assert min(lg.fit_after_pct for lg in cal.logs) > 99.5
    # without the batteries one Ke cannot serve both speeds
    blind = calibrate_logs(logs, bench, preset="bench", max_nfev=60)
    assert min(lg.fit_after_pct for lg in blind.logs) < 99.0
    # different batteries: the parameter file keeps the robot's own
    assert "[robot.battery]" not in cal.param_file()


def test_cli_joint_calibration_prints_leave_one_out_and_conditional_intervals(cli_run):
    res, out, _ = cli_run
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert "intervals conditional on: resistance_ohm = 5.6, " in text
    assert "at bound 0" in text
    assert "left out (predicted)" in text
    row = next(ln for ln in text.splitlines() if "ev3dev_sine_3pi.txt" in ln and "/" in ln)
    assert "96.9" in row or "97.0" in row
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "calibrated.toml", "calibration.json", "calibration.png"]
    doc = json.loads((out / "calibration.json").read_text())
    assert [Path(p["source"]).name for p in doc["cross_validation"]["left_out"]] == [
        p.name for p in SINES]
    assert doc["log_files"] == [str(p) for p in SINES]
    # fidelity on the calibrated robot tells a log it was fitted on from a prediction
    params = str(out / "calibrated.toml")
    for log, inside, text in ((SINES[0], True, "in-sample: the robot was calibrated on this log"),
                              (STEP, False, "a prediction: the robot was calibrated on other "
                                            "logs")):
        fid = runner.invoke(app, ["fidelity", "--params", params, "--log", str(log), "--json"])
        assert fid.exit_code == 0, fid.output
        assert json.loads(fid.stdout)["calibrated_on_this_log"] is inside
        assert json.loads(fid.stdout)["extrapolation"] == ""  # nothing the sines held
        fid = runner.invoke(app, ["fidelity", "--params", params, "--log", str(log)],
                            env={"COLUMNS": "200"})
        assert text in fid.stdout


def test_cli_battery_v_must_match_the_logs_and_nothing_is_written(tmp_path):
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", "--log", str(STEP), "--log", str(SINES[0]),
                              "--battery-v", "7.9,8.0,8.1", "--out", str(out)])
    assert res.exit_code == 2
    assert "--battery-v = '7.9,8.0,8.1': give one value or one per --log (2)" in res.output
    assert not out.exists()


def test_cli_one_log_says_there_is_nothing_left_to_predict(tmp_path):
    res = runner.invoke(app, ["calibrate", "--log", str(STEP), "--preset", "bench", "--json",
                              "--out", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    cv = json.loads(res.stdout)["cross_validation"]
    assert cv["method"] == "none" and cv["left_out"] == []
    assert cv["note"].startswith("one log: nothing left to predict; replay another log")
    assert cv["in_sample"][0]["angle_fit_pct"] == pytest.approx(99.91, abs=0.01)


def _three_short_steps(tmp_path: Path) -> Path:
    """The first second of the 10, 20 and 30 % steps of the public joined log, each with its
    own clock (as the original files are): one log of three tests."""
    rows = np.loadtxt(LOGS / "ev3dev_steps_joined.txt", skiprows=1)
    edges = [0, *(np.flatnonzero(np.diff(rows[:, 1]) < 0) + 1)]
    chunks = [c[c[:, 1] < 1.0] for c in (rows[a:b] for a, b in zip(edges[:3], edges[1:4],
                                                                    strict=True))]
    path = tmp_path / "three_steps.txt"
    path.write_text("position time duty_cycle_sp\n" + "".join(
        f"{p:g} {float(t)!r} {u:g}\n" for c in chunks for p, t, u in c))
    return path


def test_one_log_of_several_tests_is_cross_validated_part_by_part(tmp_path):
    path = _three_short_steps(tmp_path)
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", "--log", str(path), "--out", str(out)],
                        env={"COLUMNS": "100"})
    assert res.exit_code == 0, res.output
    assert "cross-validation part by part: each part of the log left out in turn" in res.stdout
    assert "left out (predicted)" in res.stdout
    cv = json.loads((out / "calibration.json").read_text())["cross_validation"]
    assert cv["method"] == "leave-one-part-out"
    names = [p["source"].rpartition(" part ")[2] for p in cv["left_out"]]
    assert [n.split(" ")[0] for n in names] == ["1", "2", "3"]
    for p in cv["left_out"]:  # each part predicted by the fit on the two others
        assert p["held_out"] and len(p["fitted_on"]) == 2
        assert p["source"] not in p["fitted_on"]
    # three parts: each also fitted alone (one level: Ke and inertia), replayed on the others
    assert len(cv["single"]) == 6
    assert len(cv["joint_against_single"]) == 3
    # measured angle fits of the left-out parts; reference with the tolerance a change of
    # least_squares' path may move them by
    got = [p["angle_fit_pct"] for p in cv["left_out"]]
    assert got == pytest.approx(REF_PARTS, abs=1.0)


def test_a_prediction_beyond_what_the_fit_saw_says_so(sines):
    # a step at one level cannot fit friction, the offset or the reverse gain: a sine
    # predicted from it rests on the preset's values there (from the -50 % step alone the
    # 1 Hz sine is predicted at 17.6 %), and the prediction says so
    step = read_log(STEP)
    text = extrapolation(sines[1], [step])
    assert text.startswith("the fit held reverse_gain, coulomb_n_m, pwm_offset_pct, "
                           "static_friction_n_m at the preset's values (its logs could not "
                           "fit them), and this log exercises them")
    assert "; this log's command reaches 99 %, beyond the 50 % of the logs fitted" in text
    # a sine from the other sines: nothing unseen; a log fitted on is in-sample
    assert extrapolation(sines[1], [sines[0], sines[2]]) == ""
    assert extrapolation(step, [step]) == ""
