"""Write the synthetic EV3 logs of this folder: the kinds no public log was found for.

Run from the repository root: ``python tests/data/real_logs/make_synthetic.py`` (rewrites the
``synthetic_*.csv`` files; deterministic, seeded: the same bytes every run, which
``tests/test_synthetic_logs.py`` checks).

Each log is one EV3 Large Motor with a known truth, simulated here without ev3drive (so the
fixtures do not come from the code they test): a running dead zone per direction (Coulomb
friction: no motion while ``|u| <= u0``), then ``Km / (s (Tm s + 1))`` with a dead time ``Td``,
solved exactly on a 0.25 ms grid (the speed's first-order response to a held input, and its
integral), sampled every 5 ms and the angle rounded to whole degrees as the EV3 encoder counts.
Gear play (``play_deg``) sits between the motor and the measured shaft: after a reversal the
motor crosses the play before the shaft moves, while a start that keeps the direction finds the
gears still engaged. ``TRUTH`` holds each log's parameters.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
TS = 0.005  # s, the logging period
FINE = 20  # sub-intervals per sample (0.25 ms): a dead time is a whole number of them

#: The truth of each log: gains deg/(s %), dead zones % (|command|), Tm and Td in s.
TRUTH: dict[str, dict[str, float]] = {
    # steps at two and three levels a direction, from rest, friction and a dead time
    "synthetic_truth_friction_delay.csv": {"km_pos": 8.0, "km_neg": 7.5, "u0_pos": 6.0,
                                           "u0_neg": 4.0, "tm_s": 0.07, "delay_s": 0.015},
    # the same test on a motor with neither friction nor a dead time
    "synthetic_truth_linear.csv": {"km_pos": 8.0, "km_neg": 8.0, "u0_pos": 0.0,
                                   "u0_neg": 0.0, "tm_s": 0.07, "delay_s": 0.0},
    # steps with the encoder stuck during the +10 % step while the speed column moves on
    "synthetic_stuck.csv": {"km_pos": 8.0, "km_neg": 7.0, "u0_pos": 6.0, "u0_neg": 4.0,
                            "tm_s": 0.08, "delay_s": 0.01},
    # commands within the dead zone only: the motor never turns
    "synthetic_dead_zone_only.csv": {"km_pos": 8.0, "km_neg": 8.0, "u0_pos": 8.0,
                                     "u0_neg": 8.0, "tm_s": 0.07, "delay_s": 0.0},
    # a motor that turns, then is blocked while the command stays at 40 %
    "synthetic_blocked.csv": {"km_pos": 8.0, "km_neg": 8.0, "u0_pos": 4.0, "u0_neg": 4.0,
                              "tm_s": 0.07, "delay_s": 0.0},
    # the reversal test below: friction in both directions and static friction that holds
    # each start from rest for stick_pct_s / |u| s (100 ms at 20 %, 50 ms at 40 %), no gear
    # play: every start from rest lags alike, after a reversal or not
    "synthetic_start_lag.csv": {"km_pos": 8.0, "km_neg": 7.5, "u0_pos": 6.0, "u0_neg": 4.0,
                                "tm_s": 0.07, "delay_s": 0.0, "stick_pct_s": 2.0},
    # the reversal test on a motor with 4 degrees of gear play and nothing else
    "synthetic_gear_play.csv": {"km_pos": 8.0, "km_neg": 8.0, "u0_pos": 0.0, "u0_neg": 0.0,
                                "tm_s": 0.07, "delay_s": 0.0, "play_deg": 4.0},
    # the reversal test with friction in both directions and 3 degrees of gear play
    "synthetic_friction_play.csv": {"km_pos": 8.0, "km_neg": 7.5, "u0_pos": 6.0,
                                    "u0_neg": 4.0, "tm_s": 0.07, "delay_s": 0.01,
                                    "play_deg": 3.0},
}

#: The step test of the known-truth logs: (command %, seconds held), each step followed by a
#: rest at 0.
STEPS = [(20.0, 1.0), (40.0, 1.0), (60.0, 1.0), (-20.0, 1.0), (-40.0, 1.0), (-60.0, 1.0)]
REST_S = 0.5
#: The reversal test: every level in each direction both after a reversal and after a start
#: from rest that keeps the direction.
REVERSAL_STEPS = [(20.0, 1.0), (40.0, 1.0), (-20.0, 1.0), (-40.0, 1.0), (20.0, 1.0), (40.0, 1.0),
                  (-40.0, 1.0), (-20.0, 1.0), (40.0, 1.0), (-20.0, 1.0), (20.0, 1.0)]


def steps(levels: list[tuple[float, float]], rest_s: float = REST_S) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """Sample times and the held command of steps, each followed by ``rest_s`` at 0."""
    u: list[float] = []
    for level, on in levels:
        u += [level] * round(on / TS) + [0.0] * round(rest_s / TS)
    return np.arange(len(u)) * TS, np.array(u)


def motor(u: np.ndarray, p: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(angle deg, speed deg/s) at each sample of the motor ``p`` driven by ``u`` held between
    samples, from rest at 0; with ``stick_pct_s`` each start from rest waits ``stick_pct_s / |u|``
    s (static friction); with ``play_deg`` the angle is the shaft's beyond the gear play
    (engaged for positive motion at the start)."""
    ue = np.where(u > p["u0_pos"], p["km_pos"] * (u - p["u0_pos"]), 0.0) + np.where(
        u < -p["u0_neg"], p["km_neg"] * (u + p["u0_neg"]), 0.0)  # the steady speed, deg/s
    stick = p.get("stick_pct_s", 0.0)
    if stick:
        # static friction: a start from rest waits stick / |u| s before the motor turns
        for k in np.flatnonzero((u[1:] != 0) & (u[:-1] == 0)) + 1:
            ue[k:k + round(stick / abs(u[k]) / TS)] = 0.0
    lag = round(p["delay_s"] / (TS / FINE))
    fine = np.concatenate([np.zeros(lag), np.repeat(ue, FINE)])[:u.size * FINE]
    h = TS / FINE
    a = math.exp(-h / p["tm_s"])
    th, w = 0.0, 0.0
    play = p.get("play_deg", 0.0)
    # the measured shaft, within [th - play, th]: pushed only where the motor leans on one side
    # of the play (on the lower side at the start: engaged for positive motion)
    shaft = -play
    angle, speed = np.empty(u.size), np.empty(u.size)
    for k in range(u.size * FINE):
        if k % FINE == 0:
            angle[k // FINE], speed[k // FINE] = (th if not play else shaft + play, w)
        v = fine[k]
        th += v * h + (w - v) * p["tm_s"] * (1.0 - a)
        w = v + (w - v) * a
        if play:
            shaft = min(max(shaft, th - play), th)
    return angle, speed


def write(name: str, cols: dict[str, np.ndarray]) -> None:
    """Write the columns as CSV with a header line (angles and speeds as whole numbers)."""
    lines = [",".join(cols)]
    for k in range(len(cols["time_s"])):
        lines.append(",".join(f"{cols[c][k]:.3f}" if c == "time_s" else f"{cols[c][k]:g}"
                              for c in cols))
    (HERE / name).write_text("\n".join(lines) + "\n")


def main() -> None:
    """Write every ``synthetic_*.csv``."""
    for name in ("synthetic_truth_friction_delay.csv", "synthetic_truth_linear.csv"):
        t, u = steps(STEPS)
        y, _ = motor(u, TRUTH[name])
        write(name, {"time_s": t, "command": u, "angle": np.round(y)})

    for name in ("synthetic_start_lag.csv", "synthetic_gear_play.csv",
                 "synthetic_friction_play.csv"):
        t, u = steps(REVERSAL_STEPS)
        y, _ = motor(u, TRUTH[name])
        write(name, {"time_s": t, "command": u, "angle": np.round(y)})

    name = "synthetic_stuck.csv"
    t, u = steps([(-10.0, 1.0), (-30.0, 1.0), (50.0, 1.0), (10.0, 1.0), (30.0, 1.0),
                  (-50.0, 1.0)])
    y, v = motor(u, TRUTH[name])
    # ev3dev's speed attribute: the tacho's own rate in whole deg/s, with 1 deg/s noise
    v = np.round(v + np.random.default_rng(32).normal(0.0, 1.0, v.size))
    y = np.round(y)
    a, b = round(4.5 / TS), round(5.5 / TS)  # the +10 % step: the encoder stops counting
    y[b:] += y[a] - y[b]
    y[a:b] = y[a]
    write(name, {"time_s": t, "command": u, "angle": y, "speed": v})

    name = "synthetic_dead_zone_only.csv"
    t, u = steps([(3.0, 1.0), (6.0, 1.0), (-3.0, 1.0), (-6.0, 1.0)])
    y, _ = motor(u, TRUTH[name])
    # the motor never turns; the encoder flickers by one count now and then (vibration)
    flick = np.random.default_rng(33).random(u.size) < 0.02
    write(name, {"time_s": t, "command": u, "angle": np.round(y) + flick})

    name = "synthetic_blocked.csv"
    t = np.arange(round(4.0 / TS)) * TS
    u = np.where(t < 0.5, 0.0, 40.0)
    y, _ = motor(u, TRUTH[name])
    y = np.round(y)
    stop = round(0.62 / TS)  # blocked 0.12 s into the step (about 30 deg turned)
    y[stop:] = y[stop]
    write(name, {"time_s": t, "command": u, "angle": y})


if __name__ == "__main__":
    main()
