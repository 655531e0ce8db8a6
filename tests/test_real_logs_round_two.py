"""Real logs, round two: joined per-step files, sines at several frequencies, refusals by cause.

Fixtures: tests/data/real_logs/SOURCE.md (public ev3dev logs of one EV3 Large Motor, MIT). The
independent check fits each per-step file alone with scipy on the closed-form step response from
rest, ``theta = th0 + v (tau - Tm (1 - exp(-tau/Tm)))``, ``tau = max(t - Td, 0)``.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize

from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import read_log
from ev3drive.ident.real import analyse_log

DATA = Path(__file__).parent / "data" / "real_logs"


@pytest.fixture(scope="module")
def joined() -> tuple[IdentData, object]:
    d = read_log(DATA / "ev3dev_steps_joined.txt")
    return d, analyse_log(d)


def _closed_form_tm(t: np.ndarray, y: np.ndarray) -> float:
    def res(p: np.ndarray) -> np.ndarray:
        th0, v, tm, td = p
        tau = np.clip(t - td, 0.0, None)
        return th0 + v * (tau - tm * -np.expm1(-tau / tm)) - y

    v0 = (y[-1] - y[len(y) // 2]) / (t[-1] - t[len(t) // 2])
    sol = optimize.least_squares(res, [0.0, v0, 0.07, 0.005],
                                 bounds=([-50, -2000, 1e-3, 0.0], [50, 2000, 1.0, 0.1]))
    return float(sol.x[2])


def test_joined_step_files_are_six_experiments_from_rest(joined) -> None:
    d, a = joined
    assert d.restarts == (973, 1942, 2920, 3861, 4835) and len(d.parts) == 6
    assert not d.moving_start.any()  # every file starts from rest: no free initial speed
    w = a.wheels[0]
    # Tm of each file alone by the independent closed-form fit: the joint Tm lies among them
    tms = [_closed_form_tm(d.time_s[p0:p1] - d.time_s[p0], d.angle_deg[p0:p1, 0])
           for p0, p1 in d.parts]
    assert min(tms) - 0.01 <= w.tm_s <= max(tms) + 0.01
    assert w.tm_ci95_s[0] <= float(np.median(tms)) <= w.tm_ci95_s[1]
    # three levels a direction: the dead zone is separable, and the log is supported
    assert [round(x.u0_pct, 1) for x in w.directions] == [3.4, 3.3]
    assert a.flags == ()
    assert [n.reason for n in a.notes] == ["no_measurable_dead_time", "too_few_reversals"]


def test_headline_fit_agrees_with_the_per_direction_fit(joined) -> None:
    d, a = joined
    lin = identify(d).wheels[0]
    w = a.wheels[0]
    # the old fit carried each file's end state into the next: Tm 1.57 s against 0.07 s
    lo, hi = lin.tm_ci95_s
    assert lo <= w.tm_s <= hi and lin.tm_s < 0.2


@functools.cache
def _sine_analysis(name: str):
    """A sine log's per-direction analysis, once for the file (frozen: several tests read it)."""
    return analyse_log(read_log(DATA / name))


@pytest.mark.parametrize("name,f_hz", [("ev3dev_sine_1pi.txt", 0.5), ("ev3dev_sine_2pi.txt", 1.0),
                                       ("ev3dev_sine_3pi.txt", 1.5)])
def test_every_sine_is_judged_alike(name: str, f_hz: float) -> None:
    a = _sine_analysis(name)
    kinds = {(f.subject, f.reason) for f in a.flags}
    # a sine holds no level and has one frequency: the same three pairs, for every such log
    assert {("Km+ with u0+", "not_separable"), ("Km- with u0-", "not_separable"),
            ("Tm with delay", "not_separable")} <= kinds
    assert f"one frequency, {f_hz:.3g} Hz" in a.text()
    assert not a.supported


def test_a_negative_dead_zone_is_flagged_never_supported() -> None:
    a = _sine_analysis("ev3dev_sine_3pi.txt")
    neg = [f for f in a.flags if f.reason == "negative_estimate"]
    assert [f.subject for f in neg] == ["u0+", "u0-"]
    assert neg[0].message.startswith("u0+ = -9.04 % with 95 % interval (-12.")


def _motor(ts: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(600) * ts
    u = np.where((t % 1.0) < 0.5, 30.0, -30.0)
    return t, u


def test_a_command_inside_the_dead_zone_is_refused_as_such() -> None:
    t, _ = _motor()
    u = np.full(t.size, 4.0)
    y = np.round(0.3 * np.sin(t))
    with pytest.raises(ParameterError, match="the command never leaves the dead zone: "
                                             r"\|u\| <= 4 % and the angle moves 0 deg"):
        IdentData(t, u, y)


def test_a_blocked_motor_is_named_with_its_lines(tmp_path: Path) -> None:
    t, u = _motor()
    y = np.minimum(np.round(np.cumsum(np.abs(u)) * 0.005 * 8.0), 12.0)  # turns 12 deg, stops
    p = tmp_path / "blocked.csv"
    p.write_text("time_s,command,angle\n" + "".join(
        f"{float(t[k])!r},{u[k]:g},{y[k]:g}\n" for k in range(t.size)))
    with pytest.raises(ParameterError) as exc:
        read_log(p)
    assert str(exc.value) == (
        "angle = 'gain 0.122 deg/(s %)': the motor stalls: the angle holds at 10 deg from "
        "blocked.csv:9 to blocked.csv:601 (2.96 s) while the command is 30 %: a blocked motor, "
        "nothing to identify there")


def test_a_log_without_a_command_column_points_to_the_option(tmp_path: Path) -> None:
    p = tmp_path / "nocmd.txt"
    p.write_text("position time\n" + "".join(f"{k} {0.01 * k!r}\n" for k in range(50)))
    with pytest.raises(ParameterError, match="give its level with --command"):
        read_log(p)


def test_a_known_motor_without_dead_time_recovers_it_and_notes_none() -> None:
    from ev3drive.ident.response import simulate_model

    t = np.arange(2000) * 0.005
    u = np.zeros_like(t)
    for j, lv in enumerate([20, 40, -20, -40]):
        u[(t >= 2.5 * j) & (t < 2.5 * j + 1.5)] = lv
    y = np.round(simulate_model(t, u, 8.0, 0.09))  # 1-degree encoder, no dead time, no friction
    d = IdentData(t, u, y)
    a = analyse_log(d)
    w = a.wheels[0]
    # the 1-degree rounding biases Tm by 0.1 %, a hair past the tight interval's lower end
    assert w.tm_s == pytest.approx(0.09, rel=2e-3)
    assert w.direction("+").km == pytest.approx(8.0, rel=2e-3)
    assert [n.reason for n in a.notes if n.subject == "delay"] == ["no_measurable_dead_time"]
    assert a.supported
