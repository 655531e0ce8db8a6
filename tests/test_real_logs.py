"""Real EV3 logs in: per-direction Km, dead zone, Tm and dead time, and honest flags.

Fixtures: three ev3dev logs of an EV3 Large Motor (tests/data/real_logs/SOURCE.md: origin and MIT
licence). Synthetic tests drive a known Hammerstein motor (dead zone per direction, then
Km/(s(Tm s+1)) with a dead time), rounded to 1-deg encoder counts with noise, so the truth is known
and each flag can be provoked on purpose.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import read_log
from ev3drive.ident.mismatch import explain_mismatch
from ev3drive.ident.real import TM_BOUNDS_S, analyse_log
from ev3drive.ident.response import simulate_model

DATA = Path(__file__).parent / "data" / "real_logs"
runner = CliRunner()


def _motor(levels: list[float], *, tm: float = 0.08, u0p: float = 6.0, u0m: float = 4.0,
           delay: float = 0.01, on: float = 1.0, off: float = 0.5, ts: float = 0.005
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps at ``levels`` (on s each, then off s at 0) on Km+ 8, Km- 7 with dead zones."""
    t = np.arange(int(round(len(levels) * (on + off) / ts))) * ts
    u = np.zeros_like(t)
    for j, lv in enumerate(levels):
        a = j * (on + off)
        u[(t >= a - 1e-9) & (t < a + on - 1e-9)] = lv
    ue = np.where(u > u0p, 8.0 * (u - u0p), 0.0) + np.where(u < -u0m, 7.0 * (u + u0m), 0.0)
    clean = simulate_model(t, ue, 1.0, tm, delay_s=delay)
    y = np.round(clean + np.random.default_rng(0).normal(0, 0.3, t.size))
    return t, u, y, clean


def _reasons(a) -> list[tuple[str, str]]:
    return [(f.subject, f.reason) for f in a.flags]


# --- the public real logs ---------------------------------------------------------------------


def test_single_step_with_a_command_column() -> None:
    # refused before as "1 level changes"; a step from rest at -50 % for 5 s
    a = analyse_log(read_log(DATA / "ev3dev_step_m50.txt"))
    w = a.wheel("motor")
    (neg,) = w.directions
    assert neg.direction == "-" and round(neg.km, 3) == 8.019
    assert not neg.u0_fitted  # one level cannot separate Km from the dead zone
    assert neg.breakaway_pct == 50.0 and neg.breakaway_starts == 1
    assert round(w.tm_s, 4) == 0.0613 and round(1000 * w.delay_s, 1) == 7.2
    assert w.tm_ci95_s[0] > 0 and round(w.fit_pct, 1) == 99.9
    assert a.flags == () and a.supported


def test_step_without_a_command_column_in_ms() -> None:
    d = read_log(DATA / "ev3dev_step_p40_ms.txt", command=40)
    assert d.n_samples == 184 and round(d.duration_s, 3) == 0.995  # time_ms read as ms
    w = analyse_log(d).wheels[0]
    assert round(w.direction("+").km, 3) == 7.731 and round(w.tm_s, 4) == 0.0652
    with pytest.raises(ParameterError, match="has a command column"):
        read_log(DATA / "ev3dev_step_m50.txt", command=-50)


def test_sine_log_fits_per_direction_and_flags_what_one_frequency_cannot_tell() -> None:
    # one frequency cannot split the phase lag between Tm and a dead time, and a sine holds no
    # command level, so the dead zones cannot be told from the gains: each pair is flagged as
    # not separable by this test, with its profile intervals, whatever the intervals look like
    a = analyse_log(read_log(DATA / "ev3dev_sine_1pi.txt"))
    w = a.wheels[0]
    assert [round(d.km, 3) for d in w.directions] == [8.548, 8.196]
    assert w.n_reversals == 10 and round(w.fit_pct, 1) == 99.1
    assert _reasons(a) == [("Tm", "at_bound"), ("Km+ with u0+", "not_separable"),
                           ("Km- with u0-", "not_separable"), ("Tm with delay", "not_separable")]
    assert "Tm and delay are not separable by this test (one frequency, 0.5 Hz" in a.text()
    # both dead zones are consistent with none while both Km are supported: notes
    assert [(n.subject, n.reason) for n in a.notes] == [("u0+", "interval_changes_sign"),
                                                        ("u0-", "interval_changes_sign")]
    # without the dead time Tm is pinned; the dead zones stay not separable from the gains
    b = analyse_log(read_log(DATA / "ev3dev_sine_1pi.txt"), fit_delay=False)
    assert round(b.wheels[0].tm_s, 3) == 0.060 and b.wheels[0].tm_ci95_s[0] > 0.059
    assert _reasons(b) == [("Km+ with u0+", "not_separable"), ("Km- with u0-", "not_separable")]


# --- known motors -----------------------------------------------------------------------------


def test_step_sequence_recovers_both_directions() -> None:
    t, u, y, _ = _motor([10, 30, 50, -10, -30, -50, 20, -20])
    w = analyse_log(IdentData(t, u, y)).wheels[0]
    pos, neg = w.direction("+"), w.direction("-")
    assert (round(pos.km, 2), round(pos.u0_pct, 1)) == (8.0, 6.0)
    assert (round(neg.km, 2), round(neg.u0_pct, 1)) == (7.0, 4.0)
    assert round(w.tm_s, 3) == 0.080 and round(1000 * w.delay_s) == 10
    assert pos.breakaway_pct == 10.0 and len(w.segments) == 8
    assert w.flags == ()


def test_dead_zone_text_uses_the_command_magnitude_per_direction() -> None:
    # the old text fitted both signs together and printed "8.04 at -50 % to 9.92 at -10 %"
    t, u, y, _ = _motor([-10, -30, -50, 10, 30, 50])
    rep = explain_mismatch(identify(IdentData(t, u, y)))
    text = rep.item("dead zone (friction vs firmware offset)").explanation
    # measured steady speed / |u|; the truth 7 (1 - 4/|u|) is 4.20 and 6.44
    assert ("negative commands u0 = +4.0 % (motor +4.0), Km = speed/|u| rises with |u|: 4.20 "
            "at 10 % to 6.44 at 50 %") in text
    assert "positive commands u0 = +6.0 % (motor +6.0), Km = speed/|u| rises with |u|: 3.22 " \
        "at 10 % to 7.02 at 50 %" in text
    assert "-50 %" not in text and "-10 %" not in text


def test_stuck_encoder_with_moving_speed_column_is_left_out() -> None:
    t, u, y, clean = _motor([-10, -30, 50, 10, 30, -50])
    a, b = int(4.5 / 0.005), int(5.5 / 0.005)  # the +10 % step: the encoder stops counting
    y = y.copy()
    y[b:] += y[a] - y[b]
    y[a:b] = y[a]
    res = analyse_log(IdentData(t, u, y, speed_deg_s=np.gradient(clean, t)))
    w = res.wheels[0]
    assert _reasons(res) == [("segment 3", "stuck_encoder")]
    assert res.flags[0].message == (
        "encoder stuck at 128 deg for 1.00 s at 10 % while the speed column reads 29 deg/s "
        "(mean): its 200 samples are left out of every fit, the dead zone, the mismatch "
        "account and the figures")
    assert w.segments[3].excluded and int(np.count_nonzero(~w.used)) == b - a
    assert round(w.direction("+").km, 2) == 8.0  # the stuck stretch did not bias the gain


def test_saturated_speed_column_is_flagged() -> None:
    t, u, y, clean = _motor([10, 30, 50, -10, -30, -50, 20, -20])
    a = analyse_log(IdentData(t, u, y, speed_deg_s=np.clip(np.gradient(clean, t), -200, 200)))
    assert _reasons(a) == [("speed sensor", "saturated_sensor")]
    assert "extreme 200 deg/s in 388 of 2400 samples" in a.flags[0].message


def test_a_direction_that_never_leaves_the_dead_zone() -> None:
    t, u, y, _ = _motor([10, -3, 30, -3, 50, -3])
    a = analyse_log(IdentData(t, u, y))
    assert [d.direction for d in a.wheels[0].directions] == ["+"]
    assert _reasons(a) == [("direction -", "never_leaves_dead_zone")]
    assert "|u| <= 3 %, travel along it 0 deg < 5 deg" in a.flags[0].message


def test_tm_at_the_fitter_bound_is_flagged() -> None:
    t, u, y, _ = _motor([30, -30, 30, -30], tm=0.0002, u0p=0.0, u0m=0.0, delay=0.0)
    a = analyse_log(IdentData(t, u, y))
    assert a.wheels[0].tm_s == pytest.approx(TM_BOUNDS_S[0], rel=1e-3)
    assert a.flags[0].reason == "at_bound" and a.flags[0].subject == "Tm"
    assert "sits at the fitter's bound 0.001 s" in a.flags[0].message


def test_too_few_reversals_is_a_note_not_a_flag() -> None:
    # the model has no reversal term, so a one-reversal sweep fits as well as any: a note
    t, u, y, _ = _motor([10, 30, 50, -10, -30, -50])  # one reversal
    a = analyse_log(IdentData(t, u, y))
    assert _reasons(a) == [] and a.supported
    assert [(n.subject, n.reason) for n in a.notes] == [("reversals", "too_few_reversals")]
    assert a.notes[0].message.startswith("1 reversal of the command (need >= 2)")
    w = a.wheels[0]
    assert w.direction("+").km == pytest.approx(8.0, rel=1e-3)
    assert w.direction("-").km == pytest.approx(7.0, rel=1e-3)


# --- the command line -------------------------------------------------------------------------


def test_cli_strict_exits_1_on_a_flag_and_writes_the_flags(tmp_path: Path) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, ["identify", "--log", str(DATA / "ev3dev_sine_1pi.txt"), "--strict",
                            "--json", "--out", str(out)])
    assert r.exit_code == 1, r.output
    doc = json.loads(r.stdout)
    assert doc["supported"] is False
    # the headline comparison first: the dead-zone model's Tm at its bound is not compared
    assert [(f["subject"], f["reason"]) for f in doc["flags"]] == [
        ("G(s) vs dead-zone model", "at_bound"), ("Tm", "at_bound"),
        ("Km+ with u0+", "not_separable"), ("Km- with u0-", "not_separable"),
        ("Tm with delay", "not_separable")]
    assert [(n["subject"], n["reason"]) for n in doc["notes"]] == [
        ("u0+", "interval_changes_sign"), ("u0-", "interval_changes_sign")]
    assert json.loads((out / "identify.json").read_text())["flags"] == doc["flags"]
    assert list(doc["real"]["wheels"]["motor"]["directions"]) == ["+", "-"]


def test_cli_strict_exits_0_when_supported(tmp_path: Path) -> None:
    r = runner.invoke(app, ["identify", "--log", str(DATA / "ev3dev_step_p40_ms.txt"),
                            "--command", "40", "--strict", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "every estimate is supported by the data (no flag)" in r.stdout
    assert "motor +: Km 7.731" in r.stdout


@pytest.mark.parametrize("args,match", [
    (["--strict"], "error: --strict needs --log: without it --strict would be ignored; give "
                   "--log as well, or leave --strict out"),
    (["--command", "40"], "error: --command needs --log: without it --command would be "
                          "ignored; give --log as well, or leave --command out"),
    (["--log", str(DATA / "ev3dev_step_m50.txt"), "--command", "-50"],
     "the log has a command column ('duty_cycle_sp')"),
])
def test_cli_bad_log_options_exit_2_and_write_nothing(tmp_path: Path, args: list[str],
                                                      match: str) -> None:
    out = tmp_path / "never"
    r = runner.invoke(app, ["identify", *args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert match in r.stderr
    assert not out.exists()


def test_a_dead_zone_through_zero_stays_a_flag_when_its_km_is_not_supported() -> None:
    from ev3drive.ident.real import Flag
    from ev3drive.ident.real.flags import _dead_zone_notes

    f = Flag("motor", "u0-", "interval_changes_sign", "u0- = +0.50 % ...")
    assert _dead_zone_notes([f], (7.9, 8.1), False) == ([], [f])
    assert _dead_zone_notes([f], (-0.4, 3.0), False) == ([f], [])  # Km includes zero
    assert _dead_zone_notes([f], (7.9, 8.1), True) == ([f], [])  # Km at a bound
    bound = Flag("motor", "u0-", "at_bound", "u0- = 60 % sits at the fitter's bound")
    assert _dead_zone_notes([bound], (7.9, 8.1), False) == ([bound], [])


@pytest.mark.parametrize("args", [
    ["--log", str(DATA / "ev3dev_step_m50.txt")],
    ["--log", str(DATA / "ev3dev_step_p40_ms.txt"), "--command", "40"],
])
def test_cli_strict_passes_the_good_real_logs(tmp_path: Path, args: list[str]) -> None:
    r = runner.invoke(app, ["identify", *args, "--strict", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "every estimate is supported by the data (no flag)" in r.stdout
    assert "FLAG" not in r.stdout


def _write_cols(path: Path, cols: dict[str, np.ndarray]) -> Path:
    rows = [",".join(cols)] + [",".join(repr(float(c[k])) for c in cols.values())
                               for k in range(len(next(iter(cols.values()))))]
    path.write_text("\n".join(rows) + "\n")
    return path


def _stuck_log(path: Path) -> Path:
    t, u, y, clean = _motor([-10, -30, 50, 10, 30, -50])
    a, b = int(4.5 / 0.005), int(5.5 / 0.005)
    y = y.copy()
    y[b:] += y[a] - y[b]
    y[a:b] = y[a]
    return _write_cols(path, {"time_s": t, "command": u, "angle": y,
                              "speed": np.gradient(clean, t)})


def _fast_log(path: Path) -> Path:
    t, u, y, _ = _motor([30, -30, 30, -30], tm=0.0002, u0p=0.0, u0m=0.0, delay=0.0)
    return _write_cols(path, {"time_s": t, "command": u, "angle": y})


@pytest.mark.parametrize(("make", "message"), [
    (lambda p: DATA / "ev3dev_sine_1pi.txt",
     "- FLAG motor Tm with delay: Tm and delay are not separable by this test (one frequency, "
     "0.5 Hz: its phase lag is one number"),
    (_stuck_log, "- FLAG motor segment 3: encoder stuck at 128 deg for 1.00 s at 10 % while "
                     "the speed column reads 29 deg/s (mean): its 200 samples are left out of "
                     "every fit, the dead zone, the mismatch account and the figures"),
    (_fast_log, "- FLAG motor Tm: Tm = 0.001 s sits at the fitter's bound 0.001 s: not "
                    "estimated, no interval"),
])
def test_cli_strict_fails_the_bad_logs_with_exit_1_and_the_message(
        tmp_path: Path, make: Callable[[Path], Path], message: str) -> None:
    log = make(tmp_path / "log.csv")
    r = runner.invoke(app, ["identify", "--log", str(log), "--strict",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 1, r.output
    assert message in r.stdout
    assert (tmp_path / "o" / "identify.json").exists()  # the account is written, then exit 1


def test_cli_no_figures_writes_the_same_numbers_without_plotting(tmp_path: Path) -> None:
    # --no-figures (as design and simulate have it): the same identify.json but for its file
    # list, residuals.csv byte for byte, no PNG, and matplotlib never imported
    import os
    import subprocess
    import sys

    log = str(DATA / "ev3dev_step_p40_ms.txt")
    args = ["identify", "--log", log, "--command", "40", "--json"]
    full = runner.invoke(app, [*args, "--out", str(tmp_path / "full")])
    assert full.exit_code == 0, full.output
    code = ("import sys\nfrom ev3drive.apps.cli import app as main  # no final os._exit\n"
            f"sys.argv = ['ev3drive', *{args!r}, '--no-figures', '--out', "
            f"{str(tmp_path / 'bare')!r}]\n"
            "try:\n    main()\nexcept SystemExit as e:\n    assert e.code in (0, None), e.code\n"
            "print('matplotlib' in sys.modules, file=sys.stderr)\n")
    bare = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"}, timeout=300)
    assert bare.returncode == 0, bare.stderr
    assert bare.stderr.strip().splitlines()[-1] == "False"
    a, b = json.loads(full.stdout), json.loads(bare.stdout)
    assert a.pop("files") == ["identify.json", "residuals.csv", "fit.png", "mismatch.png"]
    assert b.pop("files") == ["identify.json", "residuals.csv"]
    assert a == b
    assert sorted(p.name for p in (tmp_path / "bare").iterdir() if p.name != ".ev3drive") == [
        "identify.json", "residuals.csv"]
    assert ((tmp_path / "bare" / "residuals.csv").read_bytes()
            == (tmp_path / "full" / "residuals.csv").read_bytes())
