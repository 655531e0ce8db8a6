"""The console entry's preparation of the process (``ev3drive.apps.startup``): the command
is read from the words before any parsing, and the collector is left as it is."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ev3drive.apps.startup import command_word, prepare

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


@pytest.mark.parametrize(("entry", "args"), [
    ("ev3drive.__main__", ["design", "--help"]),
    ("ev3drive.apps.cli", ["--debug", "identify", "--help"]),
    ("ev3drive.__main__", ["--version"]),
])
def test_the_console_entries_leave_the_collector_on(entry: str, args: list[str]) -> None:
    res = subprocess.run([sys.executable, "-c", _DRIVER.format(args=args, entry=entry)],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines()[-1] == "GC True"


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
