"""Fidelity of each preset on the public real logs (tests/data/real_logs).

    PYTHONPATH=src python benchmarks/bench_fidelity.py

Prints, per log and preset, MATLAB ``compare``'s fit figure of the simulated angle and speed
(:func:`ev3drive.ident.fidelity.replay_fidelity`: the log's commands replayed between its own time
stamps), the steady (or peak) speed ratio range over the segments, and the replay's time. The
targets: ``bench`` at least 85 % on every log (the calibrated robot's 95 % is in
``bench_calibrate.py``). Returns the table for ``run.py``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from ev3drive.ident.fidelity import replay_fidelity
from ev3drive.ident.logs import read_log
from ev3drive.model.presets import PRESETS, preset

LOGS = Path(__file__).resolve().parents[1] / "tests" / "data" / "real_logs"
CASES = (("ev3dev_step_m50.txt", None), ("ev3dev_step_p40_ms.txt", 40.0),
         ("ev3dev_sine_1pi.txt", None))
TARGET_BENCH_FIT_PCT = 85.0


def main() -> dict[str, Any]:
    """Print the fidelity table and return it."""
    rows: dict[str, Any] = {}
    print(f"{'log':24} {'preset':6} {'angle fit':>10} {'speed fit':>10} {'speed ratio':>15}"
          f" {'time':>7}")
    for name, command in CASES:
        data = read_log(LOGS / name, command=command)
        for pre in PRESETS:
            t0 = time.perf_counter()
            fid = replay_fidelity(data, preset(pre))
            dt = time.perf_counter() - t0
            ratios = [s.speed_ratio for s in fid.segments if math.isfinite(s.speed_ratio)]
            rng = f"{min(ratios):.3f}-{max(ratios):.3f}" if ratios else "-"
            print(f"{name:24} {pre:6} {fid.angle_fit_pct:9.2f}% {fid.speed_fit_pct:9.2f}% "
                  f"{rng:>15} {dt:6.2f}s")
            rows[f"{name}:{pre}"] = {"angle_fit_pct": fid.angle_fit_pct,
                                     "speed_fit_pct": fid.speed_fit_pct, "time_s": dt}
    worst = min(v["angle_fit_pct"] for k, v in rows.items() if k.endswith(":bench"))
    print(f"bench preset: worst angle fit {worst:.2f} % (target >= {TARGET_BENCH_FIT_PCT:g} %: "
          f"{'met' if worst >= TARGET_BENCH_FIT_PCT else 'missed'})")
    return rows


if __name__ == "__main__":
    main()
