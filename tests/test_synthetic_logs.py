"""The synthetic logs (tests/data/real_logs/make_synthetic.py): the kinds no public log shows.

Each has a known truth, simulated by the generator without ev3drive and rounded to whole
degrees. The independent checks here are linear least squares written in the test (the
closed-form step response of each part from rest) and the generator's own truth.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import read_log
from ev3drive.ident.mismatch import explain_mismatch
from ev3drive.ident.real import analyse_log
from ev3drive.ident.response import fit_percent

DATA = Path(__file__).parent / "data" / "real_logs"
runner = CliRunner()


def _generator():
    spec = importlib.util.spec_from_file_location("make_synthetic", DATA / "make_synthetic.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _generator()


def test_the_generator_writes_the_committed_files_byte_for_byte(tmp_path: Path) -> None:
    shutil.copy(DATA / "make_synthetic.py", tmp_path / "make_synthetic.py")
    spec = importlib.util.spec_from_file_location("gen_copy", tmp_path / "make_synthetic.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main()
    for name in GEN.TRUTH:
        assert (tmp_path / name).read_bytes() == (DATA / name).read_bytes(), name


# --- a stuck stretch: left out of every output ---------------------------------------------


@pytest.fixture(scope="module")
def stuck():
    d = read_log(DATA / "synthetic_stuck.csv")
    return d, identify(d)


def test_a_stuck_stretch_is_left_out_of_the_headline_fit(stuck) -> None:
    d, res = stuck
    (lo,) = d.left_out
    assert (lo.start, lo.stop, lo.n_samples, lo.reason) == (900, 1100, 200, "stuck_encoder")
    w = res.wheels[0]
    assert w.n_samples == 1600
    r = np.asarray(w.residual_deg)
    assert np.isnan(r[900:1100]).all() and np.isfinite(np.delete(r, range(900, 1100))).all()
    kept = d.kept[:, 0]
    y = d.angle_deg[:, 0]
    assert w.fit_pct == pytest.approx(fit_percent(y[kept], np.asarray(w.model_angle_deg)[kept]))
    # independent: at the fit's Tm and delay, Km is linear least squares over the kept samples
    # of each part's step response from rest (the parts start at the rests, 3 s, 6 s and 7.5 s)
    # with an encoder offset per part and a fresh one after the stuck stretch
    assert d.parts == ((0, 600), (600, 1200), (1200, 1500), (1500, 1800))
    t, u = d.time_s, d.command_pct[:, 0]

    def ramp(tt: np.ndarray) -> np.ndarray:  # the angle of a unit step of G at tt >= 0
        tt = np.clip(tt, 0.0, None)
        return tt - w.tm_s * -np.expm1(-tt / w.tm_s)

    unit = np.empty(t.size)
    for a, b in d.parts:  # from rest: the sum of the command's steps, each delayed
        tt, uu = t[a:b] - t[a], u[a:b]
        du = np.diff(np.concatenate([[0.0], uu]))
        unit[a:b] = sum(du[k] * ramp(tt - tt[k] - w.delay_s) for k in np.flatnonzero(du))
    blocks = [(0, 600), (600, 900), (1100, 1200), (1200, 1500), (1500, 1800)]
    cols = [unit] + [np.where((np.arange(t.size) >= a) & (np.arange(t.size) < b), 1.0, 0.0)
                     for a, b in blocks]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols)[kept], y[kept], rcond=None)
    assert w.km == pytest.approx(coef[0], rel=1e-6)


def test_a_stuck_stretch_is_left_out_of_the_dead_zone_and_the_account(stuck) -> None:
    d, res = stuck
    rep = explain_mismatch(res)
    dz = rep.item("dead zone (friction vs firmware offset)")
    # the truth: +6 % and +4 %; with the stuck +10 % step's zero speed it was +9.4 %
    assert round(dz.evidence["u0_pct"]["motor"], 1) == 5.0
    per = dz.evidence["per_direction"]
    assert sorted(per["positive"]["abs_levels_pct"]) == [30.0, 50.0]  # no 10 % level
    assert round(per["positive"]["u0_pct"]["motor"], 1) == 6.0
    left = rep.item("samples left out")
    assert left.value == 200.0
    assert left.explanation.startswith("200 of 1800 samples are left out of the fit, this "
                                       "account and the figures (shaded there): motor "
                                       "4.50-5.50 s, 200 samples: encoder stuck at 128 deg")
    assert np.isnan(rep.residual_deg[900:1100]).all()
    assert rep.left_out_s == ((4.5, 5.495),)
    # the per-direction fit leaves out the same samples
    w = analyse_log(d).wheels[0]
    assert np.array_equal(w.used, d.kept[:, 0])


def test_a_stuck_stretch_is_left_out_of_the_figures(stuck) -> None:
    from ev3drive.plots.ident import plot_fit

    d, res = stuck
    fig = plot_fit(res)
    measured = fig.axes[0].lines[0].get_ydata()
    assert np.isnan(measured[900:1100]).all() and np.isfinite(measured[:900]).all()
    assert np.isnan(fig.axes[1].lines[0].get_ydata()[900:1100]).all()


def test_cli_says_how_many_samples_were_dropped_and_why(tmp_path: Path) -> None:
    r = runner.invoke(app, ["identify", "--log", str(DATA / "synthetic_stuck.csv"), "--json",
                            "--no-figures", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["data"]["samples_left_out"] == 200
    assert doc["data"]["left_out"] == [{
        "wheel": "motor", "start_s": 4.5, "stop_s": 5.495, "n_samples": 200,
        "reason": "stuck_encoder", "message": "encoder stuck at 128 deg for 1.00 s at 10 % "
        "while the speed column reads 29 deg/s (mean)"}]
    assert doc["wheels"]["motor"]["n_samples"] == 1600
    assert doc["real"]["wheels"]["motor"]["samples_used"] == 1600
    assert ("motor: 200 of 1800 samples (4.50-5.50 s) left out of every fit, the dead zone, "
            "the mismatch account and the figures: encoder stuck at 128 deg for 1.00 s at "
            "10 % while the speed column reads 29 deg/s (mean)") in doc["data"]["notes"]
    text = runner.invoke(app, ["identify", "--log", str(DATA / "synthetic_stuck.csv"),
                               "--no-figures", "--out", str(tmp_path / "p")])
    assert text.exit_code == 0, text.output
    assert "- samples left out: 200 of 1800 samples are left out of the fit" in text.stdout


# --- what the model misses, honestly ---------------------------------------------------------


# Each log is read, fitted, analysed and accounted for once for the whole file (the results
# are frozen): the tests below assert different things of the same computations.
@functools.cache
def _log(name: str):
    return read_log(DATA / name)


@functools.cache
def _fit(name: str):
    return identify(_log(name))


@functools.cache
def _analysis(name: str):
    return analyse_log(_log(name))


@functools.cache
def _explained(name: str):
    return explain_mismatch(_fit(name))


def _account(name: str):
    return _log(name), _fit(name), _explained(name)


def test_a_residual_within_the_encoder_step_is_the_quantisation_and_nothing_else() -> None:
    # a motor with no friction and no dead time: the linear model is the truth, the residual
    # is the whole-degree rounding (uniform: 1/sqrt(12) = 0.29 deg RMS)
    _, _, rep = _account("synthetic_truth_linear.csv")
    q = rep.item("encoder quantisation")
    assert q.evidence["within_quantisation"] is True
    assert 0.25 <= q.value <= 1 / np.sqrt(12) + 0.01 and q.evidence["p95_abs_residual_deg"] < 0.5
    assert "it is the quantisation" in q.explanation
    text = rep.text()
    assert "Coulomb friction shows" not in text and "Coulomb friction flips sign" not in text
    dz = rep.item("dead zone (friction vs firmware offset)")
    assert "No dead zone shows (positive commands (3 levels) and negative commands (3 " \
        "levels)): u0's interval includes 0, so no friction is named" in dz.explanation
    for side in ("positive", "negative"):
        lo, hi = dz.evidence["per_direction"][side]["u0_ci95_pct"]["motor"]
        assert lo < 0.0 < hi and hi - lo < 0.5


def test_friction_is_named_with_its_numbers_only_where_the_data_show_it() -> None:
    _, _, rep = _account("synthetic_truth_friction_delay.csv")
    assert rep.item("encoder quantisation").evidence["within_quantisation"] is False
    dz = rep.item("dead zone (friction vs firmware offset)")
    assert "Coulomb friction shows as a dead zone (positive commands (3 levels) and " \
        "negative commands (3 levels)): it eats the first 4.0-6.0 % of command" in dz.explanation
    truth = GEN.TRUTH["synthetic_truth_friction_delay.csv"]
    for side, u0 in (("positive", truth["u0_pos"]), ("negative", truth["u0_neg"])):
        lo, hi = dz.evidence["per_direction"][side]["u0_ci95_pct"]["motor"]
        assert lo <= u0 <= hi
    # one reversal, across a rest (measured from the rest's angle): the dead zone lags it as
    # it lags every start that keeps the direction, so no gear play is named
    rev = rep.item("reversals (friction, backlash)")
    assert rev.explanation.startswith("1 reversal;")
    assert rev.evidence["reversal_lag"]["motor"]["verdict"] == "start_lag"
    assert "so it is not gear play: every start lags alike" in rev.explanation


def test_a_reversal_lag_is_named_with_its_number_and_what_the_test_cannot_tell() -> None:
    rep = _explained("ev3dev_sine_1pi.txt")
    rev = rep.item("reversals (friction, backlash)")
    lag = rev.evidence["step_after_reversal_deg"]["motor"]
    assert lag > 1.0  # beyond one encoder count
    assert (f"a lag of {abs(lag):.1f} encoder counts: gear play or friction changing sign, "
            "which this test cannot tell apart (no start that keeps the direction to "
            "compare)") in rev.explanation


def test_each_dead_time_is_labelled_with_its_model(tmp_path: Path) -> None:
    r = runner.invoke(app, ["identify", "--log", str(DATA / "synthetic_truth_linear.csv"),
                            "--no-figures", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "G(s) delay" in r.stdout
    assert "dead time (dead-zone model) 0.0 ms (0.0, 0.6)" in r.stdout
    assert ("NOTE motor delay: no measurable dead time in the dead-zone model: delay = 0.0 ms, "
            "its 95 % profile interval reaches 0 (at most 0.6 ms)") in r.stdout
    doc = json.loads((tmp_path / "o" / "identify.json").read_text())
    assert doc["model"].startswith("G(s) = Km/(s(Tm s+1)) with an input delay")
    assert doc["real"]["model"].startswith("Hammerstein: dead zone per direction")


# --- the headline G(s) against the per-direction fit ----------------------------------------


def test_headline_and_dead_zone_model_disagreeing_is_flagged_with_numbers() -> None:
    from ev3drive.ident.real import headline_flags

    res, a = _fit("synthetic_truth_friction_delay.csv"), _analysis(
        "synthetic_truth_friction_delay.csv")
    lin, dz = res.wheels[0], a.wheels[0]
    # the dead zone makes the linear model's delay wrong: 56 ms against the truth's 15
    assert not (lin.delay_ci95_s[0] <= dz.delay_ci95_s[1]
                and dz.delay_ci95_s[0] <= lin.delay_ci95_s[1])
    flags = [f for f in headline_flags(res, a) if f.reason == "models_disagree"]
    assert [f.subject for f in flags] == ["G(s) vs dead-zone model"]
    assert flags[0].message.startswith(
        f"the G(s) table's dead time = {1000 * lin.delay_s:.1f} ms "
        f"({1000 * lin.delay_ci95_s[0]:.1f}, {1000 * lin.delay_ci95_s[1]:.1f}) and the "
        f"dead-zone model's dead time = {1000 * dz.delay_s:.1f} ms")
    # where both models hold, nothing is flagged
    for name in ("synthetic_truth_linear.csv", "ev3dev_step_m50.txt"):
        assert headline_flags(_fit(name), _analysis(name)) == []


# --- known truth, recovered within the intervals ---------------------------------------------


@pytest.mark.parametrize("name", ["synthetic_truth_friction_delay.csv",
                                  "synthetic_truth_linear.csv"])
def test_known_truth_is_recovered_within_the_intervals(name: str) -> None:
    # the 1-degree rounding alone made the intervals too tight (Tm 70.6 ms (70.2, 71.0) for
    # the truth's 70); its own share is now in them
    truth = GEN.TRUTH[name]
    a = _analysis(name)
    w = a.wheels[0]
    assert w.tm_ci95_s[0] <= truth["tm_s"] <= w.tm_ci95_s[1]
    assert w.delay_ci95_s[0] <= truth["delay_s"] <= w.delay_ci95_s[1]
    for d in w.directions:
        side = "pos" if d.direction == "+" else "neg"
        assert d.km_ci95[0] <= truth[f"km_{side}"] <= d.km_ci95[1]
        assert d.u0_ci95[0] <= truth[f"u0_{side}"] <= d.u0_ci95[1]
        assert d.km_ci95[1] - d.km_ci95[0] < 0.02  # honest, not loose
    assert a.flags == ()


def test_the_linear_truth_is_the_headline_fit_within_its_intervals() -> None:
    w = _fit("synthetic_truth_linear.csv").wheels[0]
    assert w.km_ci95[0] <= 8.0 <= w.km_ci95[1] and w.tm_ci95_s[0] <= 0.07 <= w.tm_ci95_s[1]


def test_a_log_without_dead_time_passes_strict(tmp_path: Path) -> None:
    r = runner.invoke(app, ["identify", "--log", str(DATA / "synthetic_truth_linear.csv"),
                            "--strict", "--no-figures", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "FLAG" not in r.stdout
    assert "every estimate is supported by the data (no flag)" in r.stdout


@pytest.mark.parametrize(("name", "message"), [
    ("synthetic_dead_zone_only.csv",
     "error: angle = 'range 1': the command never leaves the dead zone: |u| <= 6 % and the "
     "angle moves 1 deg (< 5 deg); an EV3 motor needs about 10 % to turn: test at higher "
     "commands"),
    ("synthetic_blocked.csv",
     "error: angle = 'gain 0.129 deg/(s %)': the motor stalls: the angle holds at 18 deg from "
     "synthetic_blocked.csv:126 to synthetic_blocked.csv:801 (3.38 s) while the command is "
     "40 %: a blocked motor, nothing to identify there"),
])
def test_refusals_name_the_real_cause(tmp_path: Path, name: str, message: str) -> None:
    r = runner.invoke(app, ["identify", "--log", str(DATA / name), "--no-figures",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert message in " ".join(r.output.split())


# --- gear play: a lag after reversals only, never the lag every start shares ----------------


def _reversal_note(name: str):
    d = _log(name)
    a = _analysis(name)
    w = a.wheels[0]
    found = [n for n in w.notes if n.subject == "reversals"]
    return d, a, w, found


def test_the_same_lag_after_same_direction_starts_is_not_gear_play() -> None:
    # static friction holds every start from rest (100 ms at 20 %, 50 ms at 40 %): the angle
    # lags after a reversal and after a start that keeps the direction alike
    d, a, w, found = _reversal_note("synthetic_start_lag.csv")
    rl = w.reversal
    assert rl.verdict == "start_lag" and len(rl.after_reversal) == 6 and len(rl.after_same) == 4
    lr, ls = rl.mean("reversal"), rl.mean("same")
    assert lr < -1.0 and ls < -1.0 and abs(rl.excess_deg) < 1.0  # both beyond one count
    assert [n.reason for n in found] == ["not_gear_play"]
    assert found[0].message.startswith(
        f"after the 6 reversals the angle ends {lr:+.1f} deg (along the new direction) from the "
        f"dead-zone model within {rl.window_s:.2f} s, after the 4 starts that keep the "
        f"direction {ls:+.1f} deg: the same lag after both")
    assert "gear_play" not in {n.reason for n in a.notes} | {f.reason for f in a.flags}
    rev = explain_mismatch(_fit("synthetic_start_lag.csv"), analysis=a).item(
        "reversals (friction, backlash)")
    assert "gear play of" not in rev.explanation
    assert rev.evidence["reversal_lag"]["motor"]["gear_play_deg"] is None


@pytest.mark.parametrize("name", ["synthetic_gear_play.csv", "synthetic_friction_play.csv"])
def test_gear_play_is_credited_after_reversals_with_its_number(name: str) -> None:
    truth = GEN.TRUTH[name]
    d, a, w, found = _reversal_note(name)
    rl = w.reversal
    assert rl.verdict == "gear_play"
    # the play: the reversal lag beyond the starts' (the generator's shaft lags by play_deg)
    assert abs(rl.play_deg - truth["play_deg"]) <= 0.75
    assert [n.reason for n in found] == ["gear_play"]
    assert (f"gear play of about {rl.play_deg:.1f} +- {2 * rl.excess_se_deg:.1f} deg, crossed "
            "at each reversal") in found[0].message
    assert a.flags == ()  # a note: no estimate is refused for it
    rev = explain_mismatch(_fit(name), analysis=a).item("reversals (friction, backlash)")
    assert rev.evidence["measured_in"] == "dead-zone model"
    assert f"gear play of about {rl.play_deg:.1f} deg" in rev.explanation


def test_friction_in_both_directions_is_not_credited_as_gear_play() -> None:
    # friction of 6 % and 4 % with 3 degrees of play: the dead zone is identified in each
    # direction despite the play, and only the play is credited to the reversals
    truth = GEN.TRUTH["synthetic_friction_play.csv"]
    _, a, w, _ = _reversal_note("synthetic_friction_play.csv")
    for d in w.directions:
        side = "pos" if d.direction == "+" else "neg"
        assert d.u0_fitted and d.u0_ci95[0] <= truth[f"u0_{side}"] <= d.u0_ci95[1]
        assert abs(d.km - truth[f"km_{side}"]) < 0.1
    assert abs(w.reversal.play_deg - truth["play_deg"]) <= 0.75
    # the G(s) residual has no dead zone: the same test credits more lag there, which the
    # comparison with the starts that keep the direction brings back near the play
    rep = _explained("synthetic_friction_play.csv")
    lin = rep.item("reversals (friction, backlash)").evidence["reversal_lag"]["motor"]
    assert lin["verdict"] == "gear_play" and lin["excess_deg"] < 0
    assert abs(lin["gear_play_deg"] - truth["play_deg"]) <= 1.5


def test_a_motor_without_play_or_friction_credits_no_reversal_lag() -> None:
    _, a, w, found = _reversal_note("synthetic_truth_linear.csv")
    assert w.reversal.verdict == "none"
    assert "gear" not in " ".join(n.reason for n in found)


# --- an estimate at a fitter bound: the bound, never a value with an interval ----------------


def test_a_dead_time_at_its_bound_is_flagged_with_the_bound_and_not_compared() -> None:
    from ev3drive.ident.real import headline_flags

    # the truth's dead time is 15 ms; with the search limited to 10 ms both fits stop there
    d = read_log(DATA / "synthetic_truth_friction_delay.csv")
    res, a = identify(d, max_delay_s=0.01), analyse_log(d, max_delay_s=0.01)
    assert dict(res.wheels[0].at_bound) == {"delay": 0.01}
    assert dict(a.wheels[0].at_bound) == {"delay": 0.01}
    flags = headline_flags(res, a)
    assert [(f.subject, f.reason) for f in flags] == [("G(s) vs dead-zone model", "at_bound")]
    assert flags[0].message == (
        "the G(s) table's dead time sits at the fitter's bound 10 ms (not estimated) and the "
        "dead-zone model's dead time sits at the fitter's bound 10 ms (not estimated): not "
        "compared (an estimate at a bound says only that the data push it there)")
    text = a.text()
    assert "dead time (dead-zone model) at the fitter's bound 10 ms (not estimated)" in text
    assert "dead time (dead-zone model) 10.0 ms" not in text
    assert a.wheels[0].to_dict()["at_bound"] == {"delay": 0.01}
    # a bound that is not reached is no bound: the same log with the default search
    assert _fit("synthetic_truth_friction_delay.csv").wheels[0].at_bound == ()
    assert _analysis("synthetic_truth_friction_delay.csv").wheels[0].at_bound == ()


def test_a_time_constant_at_its_bound_is_named_as_the_bound_in_every_flag() -> None:
    from ev3drive.ident.real import headline_flags

    # one sine: Tm and the dead time share one phase lag, and the dead-zone model's Tm runs
    # to its lower bound (1 ms) while G(s)'s stays at 70 ms
    res, a = _fit("ev3dev_sine_1pi.txt"), _analysis("ev3dev_sine_1pi.txt")
    assert dict(a.wheels[0].at_bound) == {"Tm": 0.001}
    lin = res.wheels[0]
    [hf] = [f for f in headline_flags(res, a) if f.subject == "G(s) vs dead-zone model"]
    assert hf.reason == "at_bound" and hf.message.startswith(
        f"the G(s) table's Tm = {1000 * lin.tm_s:.1f} ms ({1000 * lin.tm_ci95_s[0]:.1f}, "
        f"{1000 * lin.tm_ci95_s[1]:.1f}) and the dead-zone model's Tm sits at the fitter's "
        "bound 1 ms (not estimated): not compared")
    [sep] = [f for f in a.flags if f.subject == "Tm with delay"]
    assert "Tm at the fitter's bound 1.0 ms (not estimated), delay = " in sep.message
    assert "Tm = " not in sep.message
    assert "- motor: Tm at the fitter's bound 1 ms (not estimated), dead time" in a.text()
