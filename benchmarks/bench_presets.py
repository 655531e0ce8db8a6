"""The bench figures of each preset's free motors (the table of README's "Presets" section).

    PYTHONPATH=src python benchmarks/bench_presets.py
"""

from __future__ import annotations

from ev3drive.ident.bench import bench_figures
from ev3drive.model.presets import PRESETS, preset


def main() -> None:
    print("preset  motor  time constant (s)  breakaway (%)  gain 10/100  asymmetry  "
          "speed at 100 % (deg/s)")
    for name in PRESETS:
        robot = preset(name)
        for w, side in enumerate(("left", "right")):
            f = bench_figures(robot, wheel=w)
            print(f"{name:7} {side:6} {f.time_constant_s:17.3f} {f.breakaway_pct:14.0f} "
                  f"{f.gain_ratio_10_100:12.3f} {f.asymmetry:10.3f} {f.speed_100_deg_s:12.0f}")


if __name__ == "__main__":
    main()
