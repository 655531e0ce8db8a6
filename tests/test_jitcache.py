"""The compiled-kernel cache's cross-process rule: one compile per kernel, whoever asks first.

``_jitcache.ensure_cached`` compiles a cold kernel in a child process; two processes that find
the cache cold at the same time (pytest's two workers, two commands started together) must not
both compile it: the second waits for the first and then finds the cache warm.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

_CALLER = """
import sys, types
from ev3drive import _jitcache
fake = types.SimpleNamespace(signatures=[])  # a dispatcher with nothing compiled yet
log = sys.argv[1]
# the "compile": slow enough that the other process asks while it runs
code = f"import time; time.sleep(1.5); open({log!r}, 'a').write('compiled\\\\n')"
_jitcache.ensure_cached(fake, "test-kernel", code)
open(log, "a").write("returned\\n")
"""


def test_two_processes_compile_a_cold_kernel_once(tmp_path: Path) -> None:
    log = tmp_path / "log.txt"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("EV3DRIVE_COMPILING", None)
    procs = [subprocess.Popen([sys.executable, "-c", _CALLER, str(log)], env=env,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    lines = log.read_text().splitlines()
    # one child compiled; both callers returned after it (the second waited on the lock)
    assert sorted(lines) == ["compiled", "returned", "returned"], lines
    assert lines[0] == "compiled"
    markers = list((tmp_path / "cache").glob("ev3drive-*/warm-test-kernel"))
    assert len(markers) == 1
