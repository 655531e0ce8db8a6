"""Benchmark of issue 16: how long a user waits for each command, start to finish.

Each row runs a command as a subprocess (the compiled simulator's cache warm), once to warm up,
then ``N_RUNS`` times, and reports the median wall time; ``python -c "import numpy"`` is the
baseline measured in the same run (a command cannot start faster than the stack it needs). For
each command the ten slowest imports (``-X importtime``, cumulative) are printed, so a
regression names its cause.

Run: ``.venv/bin/python benchmarks/bench_cli.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

N_RUNS = 5
EV = [sys.executable, "-m", "ev3drive.apps.cli"]


def _rows(tmp: Path) -> list[tuple[str, list[str], float]]:
    return [
        ("baseline: python -c 'import numpy'", [sys.executable, "-c", "import numpy"], 0.0),
        ("ev3drive --help", [*EV, "--help"], 0.3),
        ("ev3drive --version", [*EV, "--version"], 0.3),
        ("ev3drive simulate --mode closed-loop --out DIR",
         [*EV, "simulate", "--mode", "closed-loop", "--out", str(tmp / "sim")], 1.0),
        ("ev3drive design --no-figures --json",
         [*EV, "design", "--no-figures", "--json", "--out", str(tmp / "design")], 1.0),
    ]


def _time(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True,
                   env={**os.environ, "MPLBACKEND": "Agg"})
    return time.perf_counter() - t0


def _top_imports(cmd: list[str], n: int = 10) -> list[tuple[float, str]]:
    res = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], capture_output=True,
                         text=True, env={**os.environ, "MPLBACKEND": "Agg"})
    rows = []
    for line in res.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            parts = line.split("|")
            try:
                rows.append((int(parts[1]) / 1e6, parts[2].strip()))
            except ValueError:
                continue
    return sorted(rows, reverse=True)[:n]


def main() -> dict[str, Any]:
    """Time each command; print the table and each command's slowest imports."""
    cases = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        for name, cmd, goal in _rows(tmp):
            _time(cmd)  # warm-up: page cache, compiled simulator
            times = [_time(cmd) for _ in range(N_RUNS)]
            med = statistics.median(times)
            cases.append({"case": name, "median_s": med, "goal_s": goal or None,
                          "status": "info" if not goal else ("PASS" if med <= goal else "FAIL")})
            cases[-1]["top_imports"] = [] if not goal else _top_imports(cmd)
    base = cases[0]["median_s"]
    print(f"{'command':52s} {'median':>8s} {'vs numpy':>9s} {'goal':>7s}  result")
    for c in cases:
        goal = f"{c['goal_s']:.1f} s" if c["goal_s"] else "-"
        print(f"{c['case']:52s} {c['median_s']:7.2f}s {c['median_s'] / base:8.1f}x "
              f"{goal:>7s}  {c['status']}")
    for c in cases[1:]:
        print(f"\n{c['case']}: slowest imports (cumulative s)")
        for t, mod in c["top_imports"]:
            print(f"  {t:6.3f}  {mod}")
    return {"cases": cases}


if __name__ == "__main__":
    main()
