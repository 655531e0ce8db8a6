"""The console entry's preparation of the process (``ev3drive.apps.startup``).

The cyclic garbage collector is paused, from the console only, for the short commands of
``COLLECTOR_OFF``; the command is read from the words before any parsing. Its effect on time
is measured by an interleaved A/B (the module's docstring), not here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ev3drive.apps.startup import COLLECTOR_OFF, PAUSE_GC_ENV, command_word, prepare

ROOT = Path(__file__).resolve().parents[1]

_DRIVER = """
import atexit, gc, sys
atexit.register(lambda: print("GC", gc.isenabled(), file=sys.stderr))
sys.argv = ["ev3drive", *{args!r}]
from {entry} import main
main()
"""


@pytest.mark.parametrize(("argv", "word"), [
    (["design", "--json"], "design"),
    (["--debug", "simulate", "--out", "x"], "simulate"),
    (["--version"], None),
    ([], None),
    (["verify", "simulate"], "verify"),
])
def test_the_command_is_the_first_word_that_is_not_an_option(argv: list[str],
                                                              word: str | None) -> None:
    assert command_word(argv) == word


def test_the_figure_processes_start_for_a_command_that_draws(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import gc

    from ev3drive.apps import figure_worker

    started: list[tuple[str, ...]] = []
    monkeypatch.setattr(figure_worker, "start", lambda mods: started.append(tuple(mods)) or True)
    monkeypatch.setattr(gc, "disable", lambda: None)  # this test process keeps its collector
    for argv in (["--debug", "simulate", "--out", "x"], ["identify", "--log", "f.txt"],
                 ["simulate", "--no-figures"], ["simulate", "--help"], ["design"], [],
                 ["--version"], ["verify", "simulate"]):
        prepare(argv)
    assert started == [("sim",), ("ident",)]


def test_the_short_commands_and_only_they_run_without_the_collector() -> None:
    from ev3drive.apps.cli.app import COMMANDS

    assert COLLECTOR_OFF == {"simulate", "identify", "design", "workshop"}
    assert COLLECTOR_OFF <= set(COMMANDS)  # a misspelt name would pause nothing
    assert "studio" not in COLLECTOR_OFF  # the server runs for hours


@pytest.mark.parametrize(("entry", "args", "env", "enabled"), [
    ("ev3drive.__main__", ["design", "--help"], "", False),
    ("ev3drive.apps.cli", ["--debug", "identify", "--help"], "", False),
    ("ev3drive.__main__", ["design", "--help"], "0", True),
    ("ev3drive.__main__", ["studio", "--help"], "", True),
    ("ev3drive.__main__", ["--version"], "", True),
])
def test_the_console_entries_pause_the_collector_for_those_commands(
        entry: str, args: list[str], env: str, enabled: bool) -> None:
    res = subprocess.run([sys.executable, "-c", _DRIVER.format(args=args, entry=entry)],
                         capture_output=True, text=True, timeout=120, cwd=ROOT,
                         env={**os.environ, PAUSE_GC_ENV: env})
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines()[-1] == f"GC {enabled}"


def test_in_process_calls_leave_the_collector_as_it_was() -> None:
    import gc

    from typer.testing import CliRunner

    from ev3drive.apps.cli import app

    for state in (True, False):  # whatever the calling process chose
        was = gc.isenabled()
        (gc.enable if state else gc.disable)()
        try:
            assert CliRunner().invoke(app, ["design", "--help"]).exit_code == 0
            assert gc.isenabled() is state
        finally:
            (gc.enable if was else gc.disable)()
