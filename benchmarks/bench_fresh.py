"""`make demo` and `make test` on a fresh clone: how long a new user waits for each.

A fresh clone of this repository's committed state (``git clone``, so nothing of the working
tree's venv, numba cache or formula cache comes along) in a temporary folder, then, timed one
after the other as a new user would run them:

``make demo``
    Creates the venv, installs the package, compiles the simulator and runs the whole lab into
    ``out/``. Goal 3 min.
``make test``
    Adds the test extra to the same venv and runs ruff and the suite (pytest-xdist on every
    core). Goal 4 min for the suite (pytest's own time, with the caches the demo left); the
    wall time with the install is printed beside it. This row is the suite's time the
    documentation quotes.

Takes as long as both commands on a fresh machine; ``EV3DRIVE_BENCH_FRESH=0`` skips it
(``make bench`` then prints the rows as skipped). Run:
``.venv/bin/python benchmarks/bench_fresh.py``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
GOAL_DEMO_S = 180.0
GOAL_SUITE_S = 240.0


def _clean_env() -> dict[str, str]:
    """The environment of a new user's shell: none of this checkout's caches or venv."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "EV3DRIVE_CACHE_DIR", "VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if ".venv" not in p)
    return env


def _timed(cmd: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, int, str]:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    return time.perf_counter() - t0, res.returncode, res.stdout + res.stderr


def main() -> dict[str, Any]:
    """Clone, run ``make demo`` and ``make test``; print and return the two rows."""
    if os.environ.get("EV3DRIVE_BENCH_FRESH", "1") == "0":
        print("fresh clone: skipped (EV3DRIVE_BENCH_FRESH=0)")
        return {"skipped": True}
    tmp = Path(tempfile.mkdtemp(prefix="ev3drive-fresh-"))
    try:
        clone = tmp / "ev3drive"
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        env = _clean_env()
        demo_s, demo_rc, _ = _timed(["make", "demo"], clone, env)
        test_s, test_rc, out = _timed(["make", "test"], clone, env)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    m = re.search(r"(\d+) passed(?:, (\d+) \w+)* in ([\d.]+)s", out)
    suite_s = float(m.group(3)) if m else float("nan")
    passed = int(m.group(1)) if m else 0
    rows = {
        "make_demo": {"seconds": demo_s, "goal_s": GOAL_DEMO_S, "exit": demo_rc,
                      "status": "PASS" if demo_rc == 0 and demo_s <= GOAL_DEMO_S else "FAIL"},
        "make_test": {"seconds": test_s, "suite_s": suite_s, "passed": passed,
                      "goal_suite_s": GOAL_SUITE_S, "exit": test_rc,
                      "status": "PASS" if test_rc == 0 and suite_s <= GOAL_SUITE_S
                      else "FAIL"},
    }
    print(f"{'fresh clone':40s} {'wall':>8s} {'goal':>7s}  result")
    print(f"{'make demo (venv, install, lab)':40s} {demo_s:7.1f}s {GOAL_DEMO_S:6.0f}s  "
          f"{rows['make_demo']['status']}")
    print(f"{'make test: the suite (pytest)':40s} {suite_s:7.1f}s {GOAL_SUITE_S:6.0f}s  "
          f"{rows['make_test']['status']} ({passed} passed; {test_s:.1f} s with the install)")
    return rows


if __name__ == "__main__":
    main()
