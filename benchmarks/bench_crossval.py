"""What a calibration predicts: each public sine log of one motor calibrated alone and the
three jointly with leave-one-out, every other log replayed (tests/data/real_logs).

    PYTHONPATH=src python benchmarks/bench_crossval.py

Prints the angle fit figure (MATLAB ``compare``) of each log replayed on the robot calibrated
on each single log (:func:`ev3drive.ident.calibrate.calibrate_logs`), then the leave-one-out
figures of :func:`ev3drive.ident.crossval.calibrate_and_cross_validate` (fitted on the other
two). The table of docs/guide/real-robot.md.
"""

from __future__ import annotations

from pathlib import Path

from ev3drive.ident.calibrate import calibrate_logs
from ev3drive.ident.crossval import calibrate_and_cross_validate, predict_log
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import preset

LOGS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_logs"
SINES = ("ev3dev_sine_1pi.txt", "ev3dev_sine_2pi.txt", "ev3dev_sine_3pi.txt")


def main() -> None:
    data = [read_log(LOGS / n) for n in SINES]
    print(f"{'fitted on':24}" + "".join(f"{n:>22}" for n in SINES))
    for d in data:
        cal = calibrate_logs([d], preset("lab"))
        figs = [predict_log(x, cal.robot, (d.source,)) for x in data]
        print(f"{Path(d.source).name:24}" + "".join(
            f"{p.angle_fit_pct:21.2f}{'*' if not p.held_out else ' '}" for p in figs))
    cv = calibrate_and_cross_validate(data, preset("lab"))
    print(f"{'the other two':24}" + "".join(f"{p.angle_fit_pct:21.2f} " for p in cv.left_out))
    print("(* in-sample: the log the robot was fitted on)")


if __name__ == "__main__":
    main()
