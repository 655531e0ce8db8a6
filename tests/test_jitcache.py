"""The compiled-kernel cache's cross-process rule: one compile per kernel, whoever asks first.

``_jitcache.ensure_cached`` compiles a cold kernel in a child process; two processes that find
the cache cold at the same time (pytest's two workers, two commands started together) must not
both compile it: the second waits for the first and then finds the cache warm.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

_CALLER = """
import sys, types
from ev3drive import _jitcache
fake = types.SimpleNamespace(signatures=[])  # a dispatcher with nothing compiled yet
log, go = sys.argv[1], sys.argv[2]
# the "compile": says it started, then holds until the test lets it finish
code = (f"import os, time; open({log!r}, 'a').write('compiling\\\\n')\\n"
        f"while not os.path.exists({go!r}): time.sleep(0.01)\\n"
        f"open({log!r}, 'a').write('compiled\\\\n')")
_jitcache.ensure_cached(fake, "test-kernel", code)
open(log, "a").write("returned\\n")
"""


def _blocked_on_flock(path: Path) -> bool:
    """Whether a process waits for an flock on ``path`` (a ``->`` line of /proc/locks)."""
    ino = os.stat(path).st_ino
    return any(line.split()[1] == "->" and line.split()[6].rsplit(":", 1)[-1] == str(ino)
               for line in Path("/proc/locks").read_text().splitlines())


def _wait_until(cond, what: str, procs: list[subprocess.Popen[str]]) -> None:
    """Poll ``cond`` (a bound against a hang, not a timing assumption)."""
    for _ in range(30_000):
        if cond():
            return
        for p in procs:
            assert p.poll() is None, f"ended before {what}: {p.communicate()}"
        time.sleep(0.01)
    raise AssertionError(f"never {what}")


@pytest.mark.skipif(not Path("/proc/locks").exists(), reason="reads Linux's /proc/locks")
def test_two_processes_compile_a_cold_kernel_once(tmp_path: Path) -> None:
    log, go = tmp_path / "log.txt", tmp_path / "go"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("EV3DRIVE_COMPILING", None)

    def start() -> subprocess.Popen[str]:
        return subprocess.Popen([sys.executable, "-c", _CALLER, str(log), str(go)], env=env,
                                stderr=subprocess.PIPE, text=True)

    procs = [start()]
    _wait_until(lambda: log.exists() and "compiling" in log.read_text(), "compiling", procs)
    procs.append(start())  # finds the cache cold while the first one's child compiles
    lock = next((tmp_path / "cache").glob("ev3drive-*/.warm-test-kernel.lock"))
    _wait_until(lambda: _blocked_on_flock(lock), "waiting on the lock", procs)
    go.touch()
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    # one child compiled; both callers returned after it (the second waited on the lock)
    assert log.read_text().splitlines() == ["compiling", "compiled", "returned", "returned"]
    markers = list((tmp_path / "cache").glob("ev3drive-*/warm-test-kernel"))
    assert len(markers) == 1


# The child of `fork=True`: a fork of the caller when only one thread runs (it has what the
# caller imported; its output is discarded), a new interpreter when another thread runs or
# without `fork` (for code that starts a threading runtime); failing code leaves no
# marker, so the caller compiles in-process.
_FORK_CALLER = """
import sys, threading, time, types
import json  # imported by the caller only: a fork child has it, a new interpreter does not
from ev3drive import _jitcache
log, mode = sys.argv[1], sys.argv[2]
fake = types.SimpleNamespace(signatures=[])
code = (f"import os, sys; print('noise'); open({log!r}, 'a').write("
        f"str('json' in sys.modules) + ' ' + os.environ['EV3DRIVE_COMPILING'] + chr(10))")
held = threading.Event()
if mode == "thread":  # another thread runs while the caller asks (until the caller is done)
    threading.Thread(target=held.wait).start()
if mode == "fails":
    code = "raise RuntimeError('no compile')"
_jitcache.ensure_cached(fake, "k-" + mode, code, fork=mode != "nofork")
held.set()
print("returned", flush=True)
"""


def test_a_single_threaded_caller_forks_its_compile_child(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("EV3DRIVE_COMPILING", None)
    seen = {}
    for mode in ("fork", "thread", "nofork", "fails"):
        log = tmp_path / f"{mode}.txt"
        res = subprocess.run([sys.executable, "-c", _FORK_CALLER, str(log), mode], env=env,
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        assert res.stdout == "returned\n"  # the child's print went nowhere
        seen[mode] = log.read_text() if log.exists() else None
        markers = list((tmp_path / "cache").glob(f"ev3drive-*/warm-k-{mode}"))
        assert len(markers) == (0 if mode == "fails" else 1), mode
    assert seen == {"fork": "True 1\n", "thread": "False 1\n", "nofork": "False 1\n",
                    "fails": None}


def test_the_default_cache_is_the_environments_own(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    # a venv's folder when writable (what `make demo`, an activated shell and a kernel share),
    # else the user's; a variable moves each cache and is used as given
    from ev3drive import _cachedir, _jitcache
    from ev3drive.report.math import default_cache_dir

    for var in ("NUMBA_CACHE_DIR", "EV3DRIVE_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "venv"))
    monkeypatch.setattr(sys, "base_prefix", str(tmp_path / "python"))
    (tmp_path / "venv").mkdir()
    base = tmp_path / "venv" / "var" / "cache" / "ev3drive"
    assert _cachedir.default_cache_base() == base
    assert _jitcache.cache_dir().parent == base and default_cache_dir() == base / "math"
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "python"))  # no virtual environment
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cachedir.default_cache_base() == tmp_path / "xdg" / "ev3drive"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "n"))
    monkeypatch.setenv("EV3DRIVE_CACHE_DIR", str(tmp_path / "e"))
    assert _jitcache.cache_dir().parent == tmp_path / "n"
    assert default_cache_dir() == tmp_path / "e" / "math"
