"""No process of a command outlives it: forked workers end when their parent is killed.

Each test kills a parent with SIGKILL (it can run no handler) while its workers hold the
parent's stdout, a pipe, and reads that pipe to its end: the end comes only once every process
holding it has ended, so the read is the synchronisation, and its timeout only a bound against
a hang. Then none of the workers may still run.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc for the processes left behind")

ROOT = Path(__file__).resolve().parents[1]


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid``, from /proc's parent links."""
    parents: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parents[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parents.items() if pp == p}
        todo += list(kids - found)
        found |= kids
    return found


def _running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie (a zombie has ended; its parent reaps it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _kill_and_drain(proc: subprocess.Popen[bytes], workers: set[int]) -> None:
    assert workers, "no worker process was running when the parent was killed"
    proc.kill()
    proc.wait(timeout=60)
    fd = proc.stdout.fileno()  # type: ignore[union-attr]
    while True:  # the pipe ends only once no worker holds it
        ready, _, _ = select.select([fd], [], [], 120)
        assert ready, "the parent's stdout is still open 120 s after it was killed"
        if not os.read(fd, 1 << 16):
            break
    proc.stdout.close()  # type: ignore[union-attr]
    if proc.stderr is not None:
        proc.stderr.close()
    for _ in range(1000):  # the kernel's signal is sent as the parent dies; reaping follows
        if not any(_running(w) for w in workers):
            return
        os.sched_yield()
    left = sorted(w for w in workers if _running(w))
    assert not left, f"processes left running after their parent was killed: {left}"


_FORKED = """
import os, sys
from ev3drive._children import guard
first_thing = guard()
if os.fork() == 0:
    first_thing()
    print("child", os.getpid(), flush=True)
    r, w = os.pipe()
    os.read(r, 1)  # waits forever: only the parent's death ends this process
    os._exit(0)
os.read(0, 1)  # the parent waits for the test (stdin never sends)
"""


def test_a_guarded_fork_child_ends_with_its_killed_parent() -> None:
    proc = subprocess.Popen([sys.executable, "-c", _FORKED], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE)
    line = proc.stdout.readline().split()  # type: ignore[union-attr]
    assert line[0] == b"child"
    _kill_and_drain(proc, {int(line[1])})
    proc.stdin.close()  # type: ignore[union-attr]


_PIPELINE = """
import os, sys
from ev3drive.plots.parallel import FigurePipeline

def job():
    r, w = os.pipe()
    os.read(r, 1)  # a figure that never finishes
    return []

pipe = FigurePipeline(workers=2)
pipe.submit([job, job])  # two pool processes, forked one after the other
print("submitted", flush=True)
os.read(0, 1)
"""


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(),
                    reason="the figure pool forks")
def test_the_figure_pools_processes_end_with_their_killed_parent() -> None:
    """The second pool's process inherits the first one's pipes: without the parent-death
    signal it would wait on them forever."""
    proc = subprocess.Popen([sys.executable, "-c", _PIPELINE], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE)
    assert proc.stdout.readline() == b"submitted\n"  # type: ignore[union-attr]
    workers = _descendants(proc.pid)
    assert len(workers) >= 2
    _kill_and_drain(proc, workers)
    proc.stdin.close()  # type: ignore[union-attr]


@pytest.mark.slow
def test_a_killed_workshop_leaves_no_process_and_its_pipe_closes(tmp_path: Path) -> None:
    """``ev3drive workshop ... | cat``, killed while its first figures draw (they are submitted
    before the design stage starts): the pipe ends and no process of the workshop is left."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "ev3drive", "workshop", "--robots", "0",
                             "--out", str(tmp_path / "out")], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    lines = []
    for raw in proc.stderr:  # type: ignore[union-attr] - one line per stage on a pipe
        lines.append(raw.decode(errors="replace").strip())
        if lines[-1].endswith("] design"):
            break
    else:
        pytest.fail(f"the workshop ended before its design stage: {lines}")
    workers = _descendants(proc.pid)
    try:
        _kill_and_drain(proc, workers)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever a failure left, not for later tests
        except ProcessLookupError:
            pass
    assert not (tmp_path / "out").exists()  # nothing half-published
