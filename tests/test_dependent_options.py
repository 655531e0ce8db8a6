"""An option that only makes sense with another is refused without it, naming both (exit 2).

Every pair of :data:`ev3drive.apps.cli.requires.REQUIRES` is walked in-process: the refusal
comes while the command line is read, before anything runs or is written.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.apps.cli.requires import REQUIRES

runner = CliRunner()

#: A value each dependent option is read with (a flag takes none).
_VALUE = {"--sweep-vm": "10,20", "--sweep-freq": "0.5", "--sweep-battery": "7",
          "--sweep-mass": "1", "--columns": "time_s,command,angle", "--command": "40",
          "--min-headroom": "0.1", "--evals": "10", "--grid": "4", "--delta": "0.01",
          "--bound": "estimate", "--workers": "2", "--scheduler": "tcp://127.0.0.1:8786",
          "--store": "{tmp}/store", "--chunk-size": "100", "--population": "{tmp}/pop.toml",
          "--export": "{tmp}/export.json"}
_BASE = {"simulate": ["--no-figures"]}
PAIRS = [(cmd, dep, need) for cmd, table in REQUIRES.items() for dep, need in table.items()]


@pytest.mark.parametrize(("command", "dep", "need"), PAIRS,
                         ids=[f"{c} {d}" for c, d, _ in PAIRS])
def test_a_dependent_option_without_its_partner_is_refused(tmp_path: Path, command: str,
                                                           dep: str, need: str,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    monkeypatch.chdir(tmp_path)
    value = [_VALUE[dep].format(tmp=tmp_path)] if dep in _VALUE else []
    res = runner.invoke(app, [*command.split(), *_BASE.get(command, []), dep, *value])
    assert res.exit_code == 2, res.output
    off = " (not --no-figures)" if need == "--figures" else ""
    assert res.stderr.strip().splitlines()[-1] == (
        f"error: {dep} needs {need}{off}: without it {dep} would be ignored; give {need} as "
        f"well, or leave {dep} out")
    assert list(tmp_path.iterdir()) == []  # nothing ran, nothing written


def test_every_pair_names_options_of_its_command() -> None:
    group = typer.main.get_command(app)
    for command, table in REQUIRES.items():
        cmd = group.load(command.split()[0])
        for word in command.split()[1:]:
            cmd = cmd.commands[word]
        opts = {o for p in cmd.params for o in p.opts}
        for dep, need in table.items():
            assert dep in opts and need in opts, (command, dep, need)


def test_a_dependent_option_with_its_partner_is_read() -> None:
    # --sweep-vm with --sweep reaches the value's own check (here: out of range)
    res = runner.invoke(app, ["identify", "--sweep", "--sweep-vm", "10,200"])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines()[-1] == "error: --sweep-vm = 200.0: must be <= 100 %"


_LOG = Path(__file__).parent / "data" / "real_logs" / "ev3dev_step_p40_ms.txt"


@pytest.mark.parametrize(("args", "shown"), [
    (["--duration", "3"], "--duration = 3.0"), (["--battery-v", "8"], "--battery-v = 8.0"),
    (["--mass-kg", "1.1"], "--mass-kg = 1.1"), (["--preset", "bench"], "--preset = 'bench'")])
def test_identify_of_a_log_refuses_the_simulated_tests_settings(tmp_path: Path, args: list[str],
                                                                shown: str) -> None:
    """A real log holds its robot and its length: the simulated test's settings are refused
    beside it, not dropped."""
    res = runner.invoke(app, ["identify", "--log", str(_LOG), "--command", "40",
                              "--no-figures", "--out", str(tmp_path / "i"), *args])
    assert res.exit_code == 2
    assert res.stderr == (f"error: {shown}: sets the simulated test; not with --log (the log "
                          "holds the real robot's test)\n")
    assert not (tmp_path / "i").exists()


def test_a_sweep_refuses_duration() -> None:
    res = runner.invoke(app, ["identify", "--sweep", "--duration", "3"])
    assert res.exit_code == 2
    assert res.stderr == ("error: --duration = 3.0: sets the simulated test's length; not with "
                          "--sweep (each run of the sweep lasts its frequency's test)\n")
