"""Grey-box calibration of each preset on the public real logs (tests/data/real_logs).

    PYTHONPATH=src python benchmarks/bench_calibrate.py

Prints, per log and starting preset, the fit figure (MATLAB ``compare``) of the simulated
angle before and after :func:`ev3drive.ident.calibrate.calibrate_log`, the fitted values and
the pairs of estimates the log does not separate. The sine log takes most of the time (its
command takes both signs and many levels: six parameters with stick-slip events).
"""

from __future__ import annotations

import time
from pathlib import Path

from ev3drive.ident.calibrate import calibrate_log
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import PRESETS, preset

LOGS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_logs"
CASES = (("ev3dev_step_m50.txt", None), ("ev3dev_step_p40_ms.txt", 40.0),
         ("ev3dev_sine_1pi.txt", None))


def main() -> None:
    for name, command in CASES:
        data = read_log(LOGS / name, command=command)
        for pre in PRESETS:
            t0 = time.perf_counter()
            cal = calibrate_log(data, preset(pre), preset=pre)
            print(f"{name:24} {pre:6} fit {cal.fit_before_pct:6.2f} % -> "
                  f"{cal.fit_after_pct:6.2f} %  RMS {cal.rms_before_deg:6.2f} -> "
                  f"{cal.rms_after_deg:5.2f} deg  ({time.perf_counter() - t0:.1f} s)")
            for p in cal.parameters:
                print(f"    {p.name:20} {p.start:9.4g} -> {p.value:9.4g}  95 % "
                      f"[{p.ci95[0]:.4g}, {p.ci95[1]:.4g}]{'  at bound' if p.at_bound else ''}")
            for a, b, c in cal.correlated:
                print(f"    not separated: {a} / {b} ({c:+.4f})")


if __name__ == "__main__":
    main()
