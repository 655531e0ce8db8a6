"""What the proportional loop's fast path for the peak command saves the design.

``peak_command_pct(kc, km, tm_s, specs)`` (:mod:`ev3drive.model.proportional_loop`) computes
``SampledLoop.proportional(...).peak_command_pct(reference_samples(specs))`` with the loop's own
functions but without building the loop object; the design calls it thousands of times. Two
rows: one call of each (median over 1000 gains on the lab plant, interleaved blocks), and
``design --no-figures --json`` in a child process with the fast path and with the loop object in
its place (interleaved, median of 5, timed inside the child so that start-up does not dilute it).
The fast path stays only while it saves at least 5 % of the design's time.

    PYTHONPATH=src python benchmarks/bench_loop.py
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

N_RUNS = 5
GOAL_SAVING = 0.05

# the design in process; argv[1] "object" swaps the fast path for the loop object
_CHILD = """
import json, sys, time
mode = sys.argv.pop(1)
import ev3drive.design.proportional as P
from ev3drive.model.reference import reference_samples
from ev3drive.model.sampled_loop import SampledLoop
calls = [0]
fast = P.peak_command_pct
def counted(kc, km, tm_s, specs):
    calls[0] += 1
    if mode == "object":
        return SampledLoop.proportional(kc, km, tm_s, specs.ts_s, specs.delay_samples
                                        ).peak_command_pct(reference_samples(specs))
    return fast(kc, km, tm_s, specs)
P.peak_command_pct = counted
from ev3drive.apps.cli import main
sys.argv = ["ev3drive", *sys.argv[1:]]
t0 = time.perf_counter()
try:
    main()
except SystemExit:
    pass
print(json.dumps({"seconds": time.perf_counter() - t0, "calls": calls[0]}), file=sys.stderr)
"""


def per_call() -> dict[str, Any]:
    """Median time of one call, fast path and loop object, over the same 1000 gains."""
    from ev3drive.model.params import FeedbackSpecs
    from ev3drive.model.proportional_loop import peak_command_pct
    from ev3drive.model.reference import reference_samples
    from ev3drive.model.sampled_loop import SampledLoop

    sp = FeedbackSpecs()
    ks = [float(k) for k in np.linspace(0.5, 5.0, 1000)]

    def fast() -> None:
        for k in ks:
            peak_command_pct(k, 6.95, 0.095, sp)

    def obj() -> None:
        for k in ks:
            SampledLoop.proportional(k, 6.95, 0.095, sp.ts_s, sp.delay_samples
                                     ).peak_command_pct(reference_samples(sp))

    times: dict[str, list[float]] = {"fast": [], "object": []}
    for _ in range(N_RUNS):
        for name, f in (("fast", fast), ("object", obj)):
            t0 = time.perf_counter()
            f()
            times[name].append((time.perf_counter() - t0) / len(ks))
    f_us, o_us = (statistics.median(times[k]) * 1e6 for k in ("fast", "object"))
    print(f"peak command, one call: fast path {f_us:.1f} us, loop object {o_us:.1f} us")
    return {"case": "peak command per call", "fast_us": f_us, "object_us": o_us,
            "status": "info"}


def in_design() -> dict[str, Any]:
    """``design --no-figures --json`` with the fast path and with the loop object, interleaved."""
    runs: dict[str, list[float]] = {"fast": [], "object": []}
    calls = 0
    with tempfile.TemporaryDirectory() as tmp:
        args = ["design", "--no-figures", "--json", "--out", str(Path(tmp) / "d")]
        env = {**os.environ, "MPLBACKEND": "Agg"}
        for _ in range(N_RUNS):
            for mode in ("fast", "object"):
                res = subprocess.run([sys.executable, "-c", _CHILD, mode, *args],
                                     capture_output=True, text=True, check=True, env=env)
                got = json.loads(res.stderr.splitlines()[-1])
                runs[mode].append(got["seconds"])
                calls = got["calls"]
    with_s, without_s = (statistics.median(runs[k]) for k in ("fast", "object"))
    saving = 1.0 - with_s / without_s
    print(f"design --no-figures --json ({calls} peak-command calls): fast path {with_s:.3f} s, "
          f"loop object {without_s:.3f} s, saves {100 * saving:.1f} %")
    return {"case": "mechanism: peak command fast path in design", "with_s": with_s,
            "without_s": without_s, "calls": calls, "saving": saving,
            "goal_saving": GOAL_SAVING, "status": "PASS" if saving >= GOAL_SAVING else "FAIL"}


def main() -> dict[str, Any]:
    """Both rows; the design row passes when the fast path saves at least 5 %."""
    return {"cases": [per_call(), in_design()]}


if __name__ == "__main__":
    main()
