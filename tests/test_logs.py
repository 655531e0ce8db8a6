"""Tests of the data container's validation and of the EV3 log readers.

The Pybricks layout follows pybricks-micropython's ``DataLog``: ``print(*values, sep=", ")``
after an optional header line of the same form; its documented example logs ``time`` from a
``StopWatch`` in milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ev3drive.errors import ParameterError
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import identify
from ev3drive.ident.logs import read_log, write_log
from ev3drive.ident.response import simulate_model


def _test(km: tuple[float, float] = (6.9, 7.2), ts: float = 0.005, n: int = 2001,
          seed: int = 0) -> IdentData:
    t = np.arange(n) * ts
    u = np.where((t / 6) % 1 < 0.5, 30.0, -30.0)
    rng = np.random.default_rng(seed)
    y = np.column_stack([np.round(simulate_model(t, u, k, 0.095) + rng.normal(0, 0.3, n))
                         for k in km])
    return IdentData(t, u, y)


# --- validation: a clear error naming the problem ---------------------------------------------


def test_nan_is_refused_with_its_row() -> None:
    d = _test()
    y = np.array(d.angle_deg)
    y[17, 1] = np.nan
    with pytest.raises(ParameterError, match=r"angle_deg.*row 17.*NaN"):
        IdentData(d.time_s, d.command_pct, y)


@pytest.mark.parametrize("kind,match", [("repeat", "repeated time stamp"),
                                        ("back", "backwards")])
def test_bad_time_stamps_are_refused(kind: str, match: str) -> None:
    d = _test()
    t = np.array(d.time_s)
    t[100] = t[99] if kind == "repeat" else t[98]
    with pytest.raises(ParameterError, match=match):
        IdentData(t, d.command_pct, d.angle_deg)


def test_a_single_reversal_and_a_constant_step_are_accepted() -> None:
    # real tests: one reversal at 3 s, and a step from rest (the command held from sample 0);
    # whether they support each estimate is ev3drive.ident.real's judgement, not a refusal
    d = _test()
    short = IdentData(d.time_s[:850], d.command_pct[:850], d.angle_deg[:850])
    assert short.n_samples == 850
    t = d.time_s[:400]
    step = IdentData(t, np.full(t.size, 30.0), simulate_model(t, np.full(t.size, 30.0), 7, 0.1))
    assert float(step.command_pct[0, 0]) == 30.0


def test_zero_command_is_refused() -> None:
    d = _test()
    with pytest.raises(ParameterError, match="command is zero throughout"):
        IdentData(d.time_s, np.zeros(d.n_samples), d.angle_deg)


def test_a_constant_command_that_never_moves_the_wheel_is_named() -> None:
    d = _test()
    with pytest.raises(ParameterError,
                       match="the motor does not turn.*command is constant at 30 %"):
        IdentData(d.time_s, np.full(d.n_samples, 30.0), np.zeros_like(d.angle_deg))


def test_angle_that_never_moves_is_refused() -> None:
    d = _test()
    with pytest.raises(ParameterError, match=r"angle_deg\[left\].*the motor does not turn"):
        IdentData(d.time_s, d.command_pct, np.zeros_like(d.angle_deg))


def test_units_that_cannot_be_right_are_refused() -> None:
    d = _test()
    with pytest.raises(ParameterError, match="implausible units"):  # radians
        IdentData(d.time_s, d.command_pct, np.deg2rad(d.angle_deg) * 1.0)
    with pytest.raises(ParameterError, match="implausible units"):  # command as a fraction
        IdentData(d.time_s, d.command_pct / 100, d.angle_deg)
    with pytest.raises(ParameterError, match="implausible units"):  # ms read as s
        IdentData(d.time_s * 1000, d.command_pct, d.angle_deg)
    with pytest.raises(ParameterError, match="polarity"):
        IdentData(d.time_s, d.command_pct, -d.angle_deg)


def test_shapes_must_agree() -> None:
    d = _test()
    with pytest.raises(ParameterError, match="rows"):
        IdentData(d.time_s[:-1], d.command_pct, d.angle_deg)
    with pytest.raises(ParameterError, match="wheels"):
        IdentData(d.time_s, d.command_pct, d.angle_deg, ("left",))


def test_data_are_read_only() -> None:
    d = _test()
    with pytest.raises(ValueError):
        d.angle_deg[0, 0] = 5.0


# --- reading logs -----------------------------------------------------------------------------


def test_pybricks_layout_round_trip(tmp_path: Path) -> None:
    d = _test()
    p = write_log(tmp_path / "log_2020_02_13_10_07_44_431260.csv", d, layout="pybricks")
    text = p.read_text().splitlines()
    assert text[0] == "time, command_left, command_right, angle_left, angle_right"
    assert text[2] == "5, 30, 30, 0, 0" or text[2].startswith("5, 30, 30, ")
    r = read_log(p)
    assert r.wheels == ("left", "right")
    np.testing.assert_allclose(r.time_s, d.time_s, atol=1e-12)  # ms detected from the steps
    np.testing.assert_array_equal(r.angle_deg, d.angle_deg)
    a, b = identify(d), identify(r)
    assert a.wheels[0].km == pytest.approx(b.wheels[0].km, rel=1e-9)


def test_plain_csv_round_trip(tmp_path: Path) -> None:
    d = _test()
    r = read_log(write_log(tmp_path / "run.csv", d, layout="csv"))
    np.testing.assert_array_equal(r.time_s, d.time_s)
    np.testing.assert_array_equal(r.command_pct, d.command_pct)


def test_documented_pybricks_example_plus_command(tmp_path: Path) -> None:
    # Pybricks' documented example logs "time, angle" with ms from a StopWatch; here with the
    # dc() command added, a jittery ~104 ms loop, one motor on port B, CRLF line ends
    rng = np.random.default_rng(1)
    t_ms = np.concatenate([[3], 3 + np.cumsum(rng.integers(100, 109, 400))])
    t = t_ms / 1000
    u = np.where((t / 12) % 1 < 0.5, 50.0, -50.0)
    y = np.round(simulate_model(t, u, 7.5, 0.1))
    lines = ["time, dc, angle"] + [f"{a}, {b:g}, {c:g}" for a, b, c in zip(t_ms, u, y,
                                                                          strict=True)]
    p = tmp_path / "log.csv"
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    r = read_log(p)
    assert r.wheels == ("motor",) and not r.uniform
    assert r.ts_s == pytest.approx(0.104, abs=0.003)
    w = identify(r, fit_delay=False).wheels[0]
    assert w.km == pytest.approx(7.5, rel=0.01) and w.tm_s == pytest.approx(0.1, rel=0.02)


@pytest.mark.parametrize("header,scale", [
    ("t;u;angleB;angleC", 1.0),
    ("Time (ms);Command (%);Angle L [deg];Angle R [deg]", 1000.0),
    ("time_s;cmd;theta_left;theta_right", 1.0),
    ("elapsed_ms;power;enc_l;enc_r", 1000.0),
])
def test_header_names_and_units_are_recognised(tmp_path: Path, header: str,
                                               scale: float) -> None:
    d = _test()
    rows = [header] + [";".join(f"{v:.10g}" for v in (d.time_s[k] * scale, d.command_pct[k, 0],
                                                     *d.angle_deg[k]))
                       for k in range(d.n_samples)]
    p = tmp_path / "x.csv"
    p.write_text("# logged on an EV3\n" + "\n".join(rows) + "\n")
    r = read_log(p)
    assert r.wheels == ("left", "right")
    np.testing.assert_allclose(r.time_s, d.time_s, atol=1e-9)
    np.testing.assert_array_equal(r.angle_deg, d.angle_deg)


def test_ms_detected_without_a_unit_tag_and_overridable(tmp_path: Path) -> None:
    d = _test(ts=0.01, n=1001)
    rows = ["time,command,angle_left,angle_right"] + [
        f"{round(d.time_s[k] * 1000)},{d.command_pct[k, 0]:g},{d.angle_deg[k, 0]:g},"
        f"{d.angle_deg[k, 1]:g}" for k in range(d.n_samples)]
    p = tmp_path / "x.csv"
    p.write_text("\n".join(rows))
    assert read_log(p).ts_s == pytest.approx(0.01)
    with pytest.raises(ParameterError, match="implausible units"):
        read_log(p, time_unit="s")  # 10 "s" steps: the motor would be far too slow


def test_radian_angles_are_converted(tmp_path: Path) -> None:
    d = _test()
    rows = ["time_s,command,angle_rad"] + [
        f"{float(d.time_s[k])!r},{d.command_pct[k, 0]:g},{float(np.deg2rad(d.angle_deg[k, 0]))!r}"
        for k in range(d.n_samples)]
    p = tmp_path / "x.csv"
    p.write_text("\n".join(rows))
    np.testing.assert_allclose(read_log(p).angle_deg[:, 0], d.angle_deg[:, 0], atol=1e-9)


def test_headerless_log_needs_column_names(tmp_path: Path) -> None:
    d = _test()
    p = tmp_path / "x.txt"
    p.write_text("\n".join(f"{round(d.time_s[k] * 1000)}, {d.command_pct[k, 0]:g}, "
                           f"{d.angle_deg[k, 0]:g}" for k in range(d.n_samples)))
    with pytest.raises(ParameterError, match="no header"):
        read_log(p)
    r = read_log(p, columns=["time_ms", "command", "angle"])
    assert r.wheels == ("motor",)


@pytest.mark.parametrize("content,match", [
    ("", "no data lines"),
    ("time,command,angle\n", "no data rows"),
    ("time,command,angle\n0,30,0\n1,30,x\n", "non-numeric"),
    ("time,command,angle\n0,30,0\n1,30\n", "cells"),
    ("time,command\n0,30\n", "no angle column"),
    ("time,speed,angle\n0,30,0\n", "no command column"),
    ("time,voltage_v,angle\n0,3,0\n", "no command column"),
    ("t,command_left,command_right,angle\n0,1,1,0\n", "command columns must match"),
])
def test_bad_log_files_name_the_problem(tmp_path: Path, content: str, match: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(ParameterError, match=match):
        read_log(p)


def test_missing_file_is_a_parameter_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"^--log = .*nope.csv.: no such file$"):
        read_log(tmp_path / "nope.csv")
