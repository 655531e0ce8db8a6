"""The console's figure processes (``ev3drive.apps.figure_worker``).

A command run from the console forks them before its numeric imports and has them draw its
figures; the files must be the bytes the command writes without them, a failure in them must
be the command's failure (exit 3, one line, nothing left in ``--out``), and bad input is refused
as without them. Each case runs the console entry in a subprocess: a pytest worker has threads,
and the figure processes are started only by a single-threaded console process. Timing is
measured in ``benchmarks/bench_cli.py``, not here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ev3drive.apps import figure_worker

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "tests" / "data" / "real_logs" / "ev3dev_step_p40_ms.txt"

# The console entry (`ev3drive` = ev3drive.__main__:main) after an optional patch; at exit it
# says whether this process imported matplotlib (the figure processes import it, not the
# command).
_DRIVER = """
import atexit, sys
{patch}
atexit.register(lambda: print("MPL", "matplotlib" in sys.modules, file=sys.stderr))
sys.argv = ["ev3drive", *{args!r}]
from ev3drive.__main__ import main
main()
"""


def _run(args: list[str], *, worker: bool = True, patch: str = ""
         ) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, EV3DRIVE_FIGURE_WORKER="1" if worker else "0")
    return subprocess.run([sys.executable, "-c", _DRIVER.format(args=args, patch=patch)],
                          capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != ".ev3drive"}


@pytest.mark.parametrize("command", [
    ["simulate", "--mode", "closed-loop", "--duration", "3", "--json"],
    ["identify", "--log", str(LOG), "--command", "40", "--json"],
], ids=["simulate", "identify"])
def test_the_figure_processes_write_the_bytes_of_the_command_alone(
        command: list[str], tmp_path: Path) -> None:
    a, b = tmp_path / "with", tmp_path / "without"
    with_w = _run([*command, "--out", str(a)])
    without = _run([*command, "--out", str(b)], worker=False)
    assert with_w.returncode == 0 and without.returncode == 0, with_w.stderr + without.stderr
    # the figures were drawn elsewhere: this process never imported matplotlib
    assert with_w.stderr.splitlines()[-1] == "MPL False"
    assert without.stderr.splitlines()[-1] == "MPL True"
    files = _files(a)
    assert any(n.endswith(".png") for n in files)
    assert files == _files(b)
    assert with_w.stdout.replace(str(a), "OUT") == without.stdout.replace(str(b), "OUT")


_BOOM = """
import ev3drive.plots.sim as s
def boom(*a, **k):
    raise ValueError("no ink")
s.write_scopes = boom
"""
_DIE = """
import os
import ev3drive.plots.sim as s
s.write_scopes = lambda *a, **k: os._exit(9)
"""


@pytest.mark.parametrize(("patch", "line"), [
    (_BOOM, "error: unexpected ValueError: no ink (run with --debug for the trace)"),
    (_DIE, "error: unexpected RuntimeError: the figure process ended without drawing its "
           "figures (run with --debug for the trace)"),
], ids=["raises", "dies"])
def test_a_failure_in_a_figure_process_is_the_commands_failure(
        patch: str, line: str, tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = _run(["simulate", "--duration", "1", "--out", str(out)], patch=patch)
    assert res.returncode == 3, res.stderr
    assert res.stderr.splitlines()[0] == line
    assert list(tmp_path.iterdir()) == []  # neither the folder nor its staging folder


def test_bad_input_is_refused_as_without_figure_processes(tmp_path: Path) -> None:
    res = _run(["simulate", "--duration", "-1", "--out", str(tmp_path / "o")])
    assert res.returncode == 2
    assert res.stderr.splitlines() == ["error: --duration = -1.0: must be > 0 s", "MPL False"]
    assert res.stdout == "" and list(tmp_path.iterdir()) == []


def test_without_figure_processes_a_drawing_runs_here() -> None:
    assert figure_worker.processes() == 1  # never started in a test process
    assert figure_worker.draw("sim:write_scopes", run=False).result() is None
    with pytest.raises(KeyError):
        figure_worker.draw("ident:write_figure", "nosuch", None, "x.png").result()



# stop() must not return while a figure process can still write: SIGKILL takes effect when the
# process next leaves the kernel, and the second process is the first one's child, not the
# command's, so reaping the first says nothing about it (the failure CI saw in
# tests/test_interrupt.py: a figure written after the staging folder was removed). Here the kill
# is made to do nothing, standing for a slow one; the second process's job ends on its own.
_LATE = """
import os, sys, time, pathlib
import ev3drive.plots.common as c
def quick():
    return os.getpid()
def late(folder):
    time.sleep(0.5)
    (pathlib.Path(folder) / f"late-{os.getpid()}").write_text("")
    return os.getpid()
c.quick, c.late = quick, late
from ev3drive.apps import figure_worker as fw
assert fw.start(("common",))
os.killpg = lambda pgid, sig: None
fw.draw("common:quick").result()
first = fw.draw("common:quick")
second = fw.draw("common:late", sys.argv[1])  # to the other process: the first is busy
fw.stop()
print(len(list(pathlib.Path(sys.argv[1]).iterdir())))
"""


def test_stop_returns_only_when_no_figure_process_can_write(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-c", _LATE, str(tmp_path)], capture_output=True,
                         text=True, timeout=120, cwd=ROOT,
                         env=dict(os.environ, EV3DRIVE_FIGURE_WORKER="1"))
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["1"]  # the second process's file exists when stop() returns


def test_a_failing_block_ends_the_figure_processes_before_its_cleanup(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # what a command's staging block relies on: any failure, an interrupt included, stops the
    # figure processes before staged_output removes the folder (a job a cut-short draw() sent
    # has no Drawing to stop it)
    stopped: list[str] = []
    monkeypatch.setattr(figure_worker, "stop", lambda: stopped.append("stop"))
    with figure_worker.stopped_on_error():
        pass
    assert stopped == []
    with pytest.raises(KeyboardInterrupt), figure_worker.stopped_on_error():
        raise KeyboardInterrupt
    assert stopped == ["stop"]


# A figure process that died before a drawing was sent to it: the send fails. That drawing and
# every later one fail with the error a dead process's reply gives, and none is drawn in the
# command's own process (a drawing that ends its process would end the command there). The
# processes are killed and reaped before the first send, so the order is fixed.
_GONE = """
import os, signal
import ev3drive.plots.common as c
c.here = lambda: os.getpid()
from ev3drive.apps import figure_worker as fw
assert fw.start(("common",))
pgid = fw._GROUP[0]
os.killpg(pgid, signal.SIGKILL)
os.waitpid(pgid, 0)
for w in fw._WORKERS:  # both processes are gone once their reply pipes end
    while os.read(w.from_child, 1 << 16):
        pass
for k in range(3):
    try:
        print("drawn", fw.draw("common:here").result() == os.getpid())
    except RuntimeError as exc:
        print(exc)
"""


def test_a_figure_process_gone_before_a_send_fails_that_drawing_and_every_later_one(
        ) -> None:
    res = subprocess.run([sys.executable, "-c", _GONE], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env=dict(os.environ, EV3DRIVE_FIGURE_WORKER="1"))
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == ["the figure process ended without drawing its figures"
                                       ] * 3
