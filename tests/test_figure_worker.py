"""The console's figure processes (issue 16, ``ev3drive.apps.figure_worker``).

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
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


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


def test_the_command_is_read_from_the_words_before_parsing(
        monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[tuple[str, ...]] = []
    monkeypatch.setattr(figure_worker, "start", lambda mods: started.append(tuple(mods)) or True)
    assert figure_worker.start_for(["--debug", "simulate", "--out", "x"])
    assert figure_worker.start_for(["identify", "--log", "f.txt"])
    for argv in (["simulate", "--no-figures"], ["simulate", "--help"], ["design"], [],
                 ["--version"], ["verify", "simulate"]):
        assert not figure_worker.start_for(argv), argv
    assert started == [("sim",), ("ident",)]


def test_without_figure_processes_a_drawing_runs_here() -> None:
    assert figure_worker.processes() == 1  # never started in a test process
    assert figure_worker.draw("sim:write_scopes", run=False).result() is None
    with pytest.raises(KeyError):
        figure_worker.draw("ident:write_figure", "nosuch", None, "x.png").result()
