"""Grey-box calibration of each preset on the public real logs (tests/data/real_logs).

    PYTHONPATH=src python benchmarks/bench_calibrate.py

Prints, per log and starting preset, the fit figure (MATLAB ``compare``) of the simulated
angle before and after :func:`ev3drive.ident.calibrate.calibrate_log`, the fitted values and
the pairs of estimates the log does not separate and what it holds as unidentifiable. The
sine log takes most of the time (its command takes both signs and many levels: six parameters
with stick-slip events).

Then the multi-log cases, from :func:`ev3drive.ident.crossval.calibrate_and_cross_validate`:

* **several logs** (the three sines; a step with two sines): the joint fit's figure per log, each
  log's weight and information share, the leave-one-out prediction of each, each log alone
  predicting the others, and the note where a joint fit predicts worse than one log alone;
* **one log of several tests** (the six joined steps): leave-one-part-out.

Targets: every log (or part) a fit did not see predicted at an angle fit of at least 80 %,
or the prediction flagged as extrapolating (a step at one level cannot fit friction, so its
prediction of another level rests on the preset's friction, and says so); a joint fit at least
as good as the best single log on the log left out, or its note saying why. Each case prints
its CPU seconds.
"""

from __future__ import annotations

import time
from pathlib import Path

from ev3drive.ident.calibrate import calibrate_log
from ev3drive.ident.crossval import calibrate_and_cross_validate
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
            for u in cal.unidentifiable:
                print(f"    held as unidentifiable: {u.name} (collinearity index "
                      f"{u.gamma:.3g} > limit)")
    for title, files in (("three sines", ("ev3dev_sine_1pi.txt", "ev3dev_sine_2pi.txt",
                                          "ev3dev_sine_3pi.txt")),
                         ("a step and two sines", ("ev3dev_step_m50.txt", "ev3dev_sine_2pi.txt",
                                                "ev3dev_sine_3pi.txt")),
                         ("one log of six steps", ("ev3dev_steps_joined.txt",))):
        multi([read_log(LOGS / f) for f in files], title)


def multi(datas: list, title: str) -> None:
    """One multi-log case: the joint fit, its cross-validation and the single fits."""
    t0 = time.process_time()
    cv = calibrate_and_cross_validate(datas, preset("lab"))
    cpu = time.process_time() - t0
    cal = cv.calibration
    print(f"\n{title}: {cv.method}, joint fit {cal.fit_after_pct:.2f} % (mean), "
          f"{cpu:.1f} CPU-s; held as unidentifiable: "
          + (", ".join(u.name for u in cal.unidentifiable) or "nothing"))
    shares = {lg.source: lg for lg in cal.logs}
    outs = {p.source: p for p in cv.left_out}
    for p in cv.in_sample:
        lg = shares.get(p.source)
        extra = (f"weight {lg.weight:.3g} information {100 * lg.information_share:4.1f} %  "
                 if lg is not None else "")
        q = outs.get(p.source)
        print(f"    {Path(p.source).name:40} in-sample {p.angle_fit_pct:7.2f} %  {extra}"
              + (f"left out {q.angle_fit_pct:7.2f} %" if q is not None else ""))
    for c in cv.joint_against_single:
        print(f"    {Path(c.source).name:40} joint {c.joint_pct:7.2f} % best single "
              f"{c.best_single_pct:7.2f} % ({Path(c.best_single).name})")
    for line in cv.notes():
        print(f"    note: {line}")
    low = [p for p in (*cv.left_out, *cv.single) if p.angle_fit_pct < 80.0]
    flagged = [p for p in low if p.extrapolation]
    print(f"    predictions under 80 %: {len(low)} of {len(cv.left_out) + len(cv.single)}, "
          f"{len(flagged)} of them flagged as extrapolating"
          + "".join(f"\n      {Path(p.source).name} from "
                    f"{', '.join(Path(f).name for f in p.fitted_on)}: {p.angle_fit_pct:.2f} %"
                    + ("  (flagged)" if p.extrapolation else "  (NOT flagged)")
                    for p in low))


if __name__ == "__main__":
    main()
