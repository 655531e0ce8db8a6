"""How long a user waits for each command, start to finish, and what each start-up mechanism
saves.

Each row runs a command as a subprocess (the compiled simulator's cache warm), once to warm up,
then ``N_RUNS`` times, and reports the median wall time; ``python -c "import numpy"`` is the
baseline measured in the same run (a command cannot start faster than the stack it needs). For
each command the ten slowest imports (``-X importtime``, cumulative) are printed, so a
regression names its cause.

A second table times each command's **first run on a fresh machine**: the same subprocess with
``NUMBA_CACHE_DIR`` pointed at an empty folder, so every compiled kernel it needs is compiled
there and then. It reports the child's CPU time (user + sys, from ``getrusage``) rather than
wall time, because the machine is shared and wall time moves with the other jobs on it; the
goal is 10 s per command. Set ``EV3DRIVE_BENCH_FIRST_RUN=0`` to skip it.

Between the two, the mechanisms table (:func:`mechanisms`: each start-up mechanism on and off,
interleaved), and an information table: the garbage collector's own time in ``design``, and
what compiling the package's modules costs a start where no bytecode is kept (an environment
with ``PYTHONDONTWRITEBYTECODE``; too little to keep a byte-compiling step in the Makefile).

Run: ``.venv/bin/python benchmarks/bench_cli.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

N_RUNS = 5
EV = [sys.executable, "-m", "ev3drive"]  # what the console command `ev3drive` runs
REAL_LOG = Path(__file__).resolve().parent.parent / "tests" / "data" / "real_logs" / \
    "ev3dev_step_p40_ms.txt"


def _rows(tmp: Path) -> list[tuple[str, list[str], float]]:
    return [
        ("baseline: python -c 'import numpy'", [sys.executable, "-c", "import numpy"], 0.0),
        ("ev3drive --help", [*EV, "--help"], 0.3),
        ("ev3drive --version", [*EV, "--version"], 0.3),
        ("ev3drive simulate --mode closed-loop --out DIR",
         [*EV, "simulate", "--mode", "closed-loop", "--out", str(tmp / "sim")], 1.0),
        ("ev3drive design --no-figures --json",
         [*EV, "design", "--no-figures", "--json", "--out", str(tmp / "design")], 1.0),
        # a real ev3dev log of the repository (tests/data/real_logs, its SOURCE.md)
        ("ev3drive identify --log FILE --json",
         [*EV, "identify", "--log", str(REAL_LOG), "--command", "40", "--json", "--out",
          str(tmp / "ident")], 1.0),
        ("ev3drive identify --log FILE --json --no-figures",
         [*EV, "identify", "--log", str(REAL_LOG), "--command", "40", "--json",
          "--no-figures", "--out", str(tmp / "ident-bare")], 1.0),
    ]


#: Goal for a command's first run on a fresh machine, CPU s.
FIRST_RUN_GOAL_S = 10.0


def _first_run_rows(tmp: Path) -> list[tuple[str, list[str]]]:
    return [
        ("simulate --mode closed-loop --out DIR",
         [*EV, "simulate", "--mode", "closed-loop", "--out", str(tmp / "sim")]),
        ("simulate --preset bench --mode closed-loop --out DIR",
         [*EV, "simulate", "--preset", "bench", "--mode", "closed-loop", "--out",
          str(tmp / "bench")]),
        ("verify --robots 100", [*EV, "verify", "--robots", "100"]),
        # 1007 runs on threads, on the one-run loop (engine.LANES_MIN_RUNS: no four-lane compile)
        ("verify --robots 1000", [*EV, "verify", "--robots", "1000"]),
        # the four-lane loop's first compile (what a first batch of >= LANES_MIN_RUNS pays)
        ("python -c: simulate_batch of 4 runs, parallel=True (the four-lane loop)",
         [sys.executable, "-c", "from ev3drive import SimConfig, simulate_batch; "
          "simulate_batch(SimConfig(mode='closed-loop', duration_s=0.05), "
          "{'battery_v': [7.4] * 4}, traces=False, parallel=True)"]),
        ("design --no-figures --json",
         [*EV, "design", "--no-figures", "--json", "--out", str(tmp / "design")]),
    ]


def _first_run_cpu(cmd: list[str], cache: Path) -> tuple[float, float, int]:
    """CPU (user + sys) and wall time of ``cmd`` with an empty numba cache; its exit code."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, check=False,
                         env={**os.environ, "MPLBACKEND": "Agg", "NUMBA_CACHE_DIR": str(cache)})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, res.returncode


def first_runs() -> list[dict[str, Any]]:
    """Each command of :func:`_first_run_rows` once, each with its own empty numba cache."""
    cases = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        for i, (name, cmd) in enumerate(_first_run_rows(tmp)):
            load = os.getloadavg()[0]
            cpu, wall, rc = _first_run_cpu(cmd, tmp / f"numba-cache-{i}")
            ok = rc == 0 and cpu <= FIRST_RUN_GOAL_S
            label = name if name.startswith("python") else f"ev3drive {name}"
            cases.append({"case": f"first run: {label}", "cpu_s": cpu, "wall_s": wall,
                          "exit_code": rc, "load_average_1min": load,
                          "goal_cpu_s": FIRST_RUN_GOAL_S, "status": "PASS" if ok else "FAIL"})
    print(f"\n{'first run, empty numba cache':66s} {'CPU':>7s} {'wall':>7s} {'goal':>6s} "
          f"{'load':>5s}  result")
    for c in cases:
        print(f"{c['case']:66s} {c['cpu_s']:6.1f}s {c['wall_s']:6.1f}s "
              f"{c['goal_cpu_s']:5.0f}s {c['load_average_1min']:5.2f}  {c['status']}"
              + ("" if c["exit_code"] == 0 else f" (exit {c['exit_code']})"))
    return cases


def _time(cmd: list[str], env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True,
                   env={**os.environ, "MPLBACKEND": "Agg", **(env or {})})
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


# The collector's own time in one command, in process (ev3drive.apps.startup says why it is
# paused for the short commands): a gc.callbacks hook sums each pass, by generation.
_GC_TIMER = """
import gc, json, sys, time
spent, t0 = [0.0, 0.0, 0.0], [0.0]
def hook(phase, info):
    if phase == "start":
        t0[0] = time.perf_counter()
    else:
        spent[info["generation"]] += time.perf_counter() - t0[0]
gc.callbacks.append(hook)
sys.argv = ["ev3drive", *sys.argv[1:]]
from ev3drive.apps.cli import app
try:
    app()
except SystemExit:
    pass
mods = [m.__file__ for n, m in list(sys.modules.items())
        if n.split(".")[0] == "ev3drive" and getattr(m, "__file__", None)]
t = time.perf_counter()
for f in mods:  # what a start pays where no bytecode is kept (PYTHONDONTWRITEBYTECODE)
    with open(f, encoding="utf-8") as fh:
        compile(fh.read(), f, "exec")
print(json.dumps({"seconds": spent, "passes": [s["collections"] for s in gc.get_stats()],
                  "modules": len(mods), "compile_s": time.perf_counter() - t}), file=sys.stderr)
"""


def collector() -> list[dict[str, Any]]:
    """The garbage collector's share of ``design`` (in process, collector on), and what compiling
    its modules costs a start that keeps no bytecode (the paused collector's saving is a row of
    :func:`mechanisms`)."""
    import json

    cases = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        args = ["design", "--no-figures", "--json", "--out", str(tmp / "d")]
        res = subprocess.run([sys.executable, "-c", _GC_TIMER, *args], capture_output=True,
                             text=True, check=True, env={**os.environ, "MPLBACKEND": "Agg"})
        spent = json.loads(res.stderr.splitlines()[-1])
        print(f"\ngarbage collector in `design --no-figures --json`: "
              f"{sum(spent['seconds']):.3f} s in {sum(spent['passes'])} passes "
              f"(young/middle/full: {', '.join(f'{t:.3f}' for t in spent['seconds'])} s; "
              f"{'/'.join(map(str, spent['passes']))} passes)")
        print(f"compiling the {spent['modules']} modules of the package it imports: "
              f"{spent['compile_s']:.3f} s (each start, where no bytecode is kept)")
        cases.append({"case": "collector time in design", "seconds": spent["seconds"],
                      "passes": spent["passes"], "status": "info"})
        cases.append({"case": "compiling design's modules", "modules": spent["modules"],
                      "seconds": spent["compile_s"], "status": "info"})
    return cases


# The lazy command table's peer: the group's help with every command module imported first
# (what an eager command line loads before it can print anything).
_EAGER_HELP = ("import sys; sys.argv = ['ev3drive', '--help']; "
               "from ev3drive.apps.cli import app, load_all; load_all(); app()")


def _paired(cmd_on: list[str], cmd_off: list[str], env_on: dict[str, str],
            env_off: dict[str, str]) -> tuple[float, float]:
    """Medians of ``N_RUNS`` interleaved runs of each (both see the same machine load)."""
    on, off = [], []
    _time(cmd_on, env_on)
    _time(cmd_off, env_off)
    for _ in range(N_RUNS):
        on.append(_time(cmd_on, env_on))
        off.append(_time(cmd_off, env_off))
    return statistics.median(on), statistics.median(off)


def mechanisms() -> list[dict[str, Any]]:
    """What each start-up and speed mechanism of the command line saves, measured on and off.

    A mechanism stays only while its row shows a saving (``PASS``: at least
    :data:`MIN_SAVING` of the command's time without it): the lazy command table and the figure
    processes of ``simulate`` and ``identify`` (:mod:`ev3drive.apps.figure_worker`). The
    workshop's figure pool is measured in ``bench_workshop.py``; what the Makefile's
    byte-compilation saves is the "compiling" row of :func:`collector`. (A paused collector
    measured here saved nothing and was removed.)
    """
    cases = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        rows = [
            ("lazy command table: ev3drive --help", [*EV, "--help"],
             [sys.executable, "-c", _EAGER_HELP], {}, {}),
            ("figure processes: simulate --mode closed-loop",
             [*EV, "simulate", "--mode", "closed-loop", "--out", str(tmp / "s1")],
             [*EV, "simulate", "--mode", "closed-loop", "--out", str(tmp / "s0")],
             {}, {"EV3DRIVE_FIGURE_WORKER": "0"}),
            ("figure processes: identify --log FILE",
             [*EV, "identify", "--log", str(REAL_LOG), "--command", "40", "--out",
              str(tmp / "i1")],
             [*EV, "identify", "--log", str(REAL_LOG), "--command", "40", "--out",
              str(tmp / "i0")], {}, {"EV3DRIVE_FIGURE_WORKER": "0"}),
        ]
        for name, on_cmd, off_cmd, env_on, env_off in rows:
            with_s, without_s = _paired(on_cmd, off_cmd, env_on, env_off)
            saving = (without_s - with_s) / without_s
            cases.append({"case": f"mechanism: {name}", "with_s": with_s,
                          "without_s": without_s, "saving": saving,
                          "goal_saving": MIN_SAVING,
                          "status": "PASS" if saving >= MIN_SAVING else "FAIL"})
    print(f"\n{'mechanism (median of interleaved runs)':50s} {'with':>7s} {'without':>8s} "
          f"{'saves':>6s}  result")
    for c in cases:
        print(f"{c['case'][11:]:50s} {c['with_s']:6.2f}s {c['without_s']:7.2f}s "
              f"{c['saving']:6.1%}  {c['status']}")
    return cases


#: The least share of a command's time a mechanism must save to stay.
MIN_SAVING = 0.05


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
    out: dict[str, Any] = {"cases": cases, "mechanisms": mechanisms(),
                           "collector": collector()}
    if os.environ.get("EV3DRIVE_BENCH_FIRST_RUN", "1") != "0":
        out["first_run"] = first_runs()
    return out


if __name__ == "__main__":
    main()
