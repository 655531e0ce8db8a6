"""What a calibration predicts: each public sine log of one motor calibrated alone and the
three jointly with leave-one-out, every other log replayed (tests/data/real_logs).

    PYTHONPATH=src python benchmarks/bench_crossval.py

Prints the angle fit figure (MATLAB ``compare``) of each log replayed on the robot calibrated
on each single log, then the leave-one-out figures (fitted on the other two), all from
:func:`ev3drive.ident.crossval.calibrate_and_cross_validate`, what each single fit held as
unidentifiable, and where the joint fit of two predicts the third worse than one alone, why.

Targets (the issue's): every prediction of a log the fit did not see at an angle fit of at
least 80 %; a joint fit at least as good as the best single one, or a note saying why.
"""

from __future__ import annotations

import time
from pathlib import Path

from ev3drive.ident.calibrate import calibrate_logs
from ev3drive.ident.crossval import calibrate_and_cross_validate
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import preset

LOGS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_logs"
SINES = ("ev3dev_sine_1pi.txt", "ev3dev_sine_2pi.txt", "ev3dev_sine_3pi.txt")
GOAL_PCT = 80.0


def main() -> None:
    data = [read_log(LOGS / n) for n in SINES]
    t0 = time.process_time()
    cv = calibrate_and_cross_validate(data, preset("lab"))
    cpu = time.process_time() - t0
    names = [d.source for d in data]
    print(f"{'fitted on':24}" + "".join(f"{n:>22}" for n in SINES))
    inside = {p.source: p for p in cv.in_sample}
    for j, src in enumerate(names):
        row = {p.source: p for p in cv.single if p.fitted_on == (src,)}
        cells = []
        for i, x in enumerate(names):
            if i == j:  # in-sample: the single fit on this log
                cells.append(f"{calibrate_logs([data[j]], preset('lab')).fit_after_pct:21.2f}*")
            else:
                cells.append(f"{row[x].angle_fit_pct:21.2f} ")
        print(f"{SINES[j]:24}" + "".join(cells))
    print(f"{'the other two':24}" + "".join(f"{p.angle_fit_pct:21.2f} " for p in cv.left_out))
    print(f"{'all three (in-sample)':24}"
          + "".join(f"{inside[s].angle_fit_pct:21.2f}*" for s in names))
    print("(* in-sample: the log the robot was fitted on)")
    held = [p for p in (*cv.single, *cv.left_out) if p.angle_fit_pct < GOAL_PCT]
    print(f"predictions under the {GOAL_PCT:g} % goal: {len(held)} of "
          f"{len(cv.single) + len(cv.left_out)}")
    for c in cv.joint_against_single:
        print(f"{Path(c.source).name}: joint {c.joint_pct:.2f} %, best single "
              f"{c.best_single_pct:.2f} % ({Path(c.best_single).name})"
              + ("" if c.joint_at_least_as_good else "  <- " + c.note()))
    for j, d in enumerate(data):
        cal = calibrate_logs([d], preset("lab"))
        print(f"{SINES[j]} alone holds as unidentifiable: "
              + (", ".join(f"{u.name} (index {u.gamma:.3g})" for u in cal.unidentifiable)
                 or "nothing") + f"; fitted set's index {cal.collinearity_index:.3g}")
    print(f"cross-validation (4 joint fits and 3 single fits): {cpu:.1f} CPU-s")


if __name__ == "__main__":
    main()
