"""Every option of every command, given a value it cannot use, is refused naming that option.

The walk is built from the commands themselves (a new option is walked without being listed
here) and runs in-process: each bad value is refused while the command line is read or checked,
before any simulation, so the whole walk costs a few seconds. A value is "bad" by the option's
type: a number far outside any range, a whole number likewise, a word that is none of the
choices, a file that does not exist; the few options whose bad value is of another kind say
so in :data:`BAD`.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

from ev3drive.apps.cli.app import COMMANDS, app

runner = CliRunner()

#: Arguments a command needs before its options are read (``{tmp}``: the test's folder).
BASE: dict[str, list[str]] = {
    "analyze": ["closed-loop"], "grade": ["{tmp}/cls", "--seed", "1"],
    "check": ["{tmp}/none.json"], "export": ["--target", "pybricks"],
    "calibrate": ["--log", "{tmp}/log.csv"], "fidelity": ["--log", "{tmp}/log.csv"],
    "report": ["--from", "{tmp}/w/results.json"], "lab set": ["kc", "3"],
    "lab init": ["{tmp}/newlab"],
}
#: Arguments an option needs beside it to be read at all.
WITH: dict[tuple[str, str], list[str]] = {
    **{("identify", o): ["--sweep"] for o in ("--sweep-vm", "--sweep-freq",
                                              "--sweep-battery", "--sweep-mass")},
    ("identify", "--columns"): ["--log", "{tmp}/log.csv"],
    ("identify", "--command"): ["--log", "{tmp}/log.csv"],
    **{("design", o): ["--optimise", "tracking_rms"] for o in ("--min-headroom", "--evals")},
    ("design", "--grid"): ["--region"],
    **{("verify", o): ["--epsilon", "0.1"] for o in ("--delta", "--workers", "--scheduler",
                                                     "--store", "--chunk-size",
                                                     "--population")},
}
#: Bad values that are not of the option's type alone, and why each is bad.
BAD: dict[str, str] = {
    "--out": "{tmp}/afile/sub",  # inside a regular file: no folder can be made there
    "--store": "{tmp}/afile/sub", "--min-fit": "101",
    "--sweep-vm": "10,200", "--sweep-freq": "0", "--sweep-battery": "7400",
    "--sweep-mass": "-1", "--columns": "time_s", "--sync": "nope", "--timing": "nope",
    "--author": "a\nb", "--group": "a\nb", "--date": "nope", "--reset": "nope",
    "--families": "nope", "--scheduler": "nope", "--host": "nope nope", "--reference": "nope",
    "--known-hosts": "{tmp}",  # a folder: a missing file is an empty known_hosts
}
#: (command, option) with no value to refuse here, and why.
SKIP: dict[tuple[str, str], str] = {
    ("report", "--from"): "walked by tests/test_results_schema.py",
}


def _options() -> list[tuple[str, str, str, int, tuple[str, ...]]]:
    group = typer.main.get_command(app)
    out = []

    def walk(cmd, name: str) -> None:
        if getattr(cmd, "commands", None):
            for sub, c in cmd.commands.items():
                walk(c, f"{name} {sub}")
            return
        for p in cmd.params:
            if p.param_type_name != "option" or p.is_flag or p.opts[0] == "--help":
                continue
            ann = repr(p.type_descriptor.annotation)
            parser = getattr(p.type_descriptor.parameter_info, "parser", None)
            kind = ("number" if parser is not None and parser.__name__ == "number"
                    else "int" if "int" in ann else "path" if "Path" in ann else "word")
            out.append((name, p.opts[0], kind, p.nargs, tuple(p.opts + p.secondary_opts)))

    for name in COMMANDS:
        if name != "studio":  # a server: its options are walked by tests/test_studio_api.py
            walk(group.load(name), name)
    return out


OPTIONS = _options()
_VALUES = {"number": "-1e12", "int": "-1000000000000", "path": "{tmp}/missing.json",
           "word": "nope"}


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz")
    (root / "cls").mkdir()
    (root / "cls" / "a.toml").write_text("[lab]\nKc = 3.6\n")
    (root / "afile").write_text("not a folder\n")
    (root / "w").mkdir()
    (root / "w" / "results.json").write_bytes(
        (Path(__file__).parent / "data" / "results" / "workshop.json").read_bytes())
    lines = ["time_s,command,angle"] + [f"{0.01 * k:.2f},{30 if k < 50 else 0},{k}"
                                         for k in range(100)]
    (root / "log.csv").write_text("\n".join(lines) + "\n")
    return root


@pytest.mark.parametrize(("command", "option", "kind", "nargs", "names"), OPTIONS,
                         ids=[f"{c} {o}" for c, o, *_ in OPTIONS])
def test_a_bad_value_is_refused_naming_its_option(tmp: Path, command: str, option: str,
                                                   kind: str, nargs: int,
                                                   names: tuple[str, ...],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp)  # a default output folder lands here if a value were accepted
    if (command, option) in SKIP:
        pytest.skip(SKIP[command, option])
    value = BAD.get(option, _VALUES[kind]).format(tmp=tmp)
    args = [*command.split(), *BASE.get(command, []), *WITH.get((command, option), []),
            option, *[value] * max(1, nargs)]
    args = [a.format(tmp=tmp) for a in args]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, (args, res.output)
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith("error: ") and any(n in line for n in names), (args, line)


def test_the_walk_covers_every_command() -> None:
    walked = {c.split()[0] for c, *_ in OPTIONS}
    assert walked == set(COMMANDS) - {"studio"}


@pytest.mark.parametrize(("value", "why"), [
    ("nope", "not a scheduler address"), ("tcp://host", "not a scheduler address"),
    ("http://host:8786", "unknown scheme 'http'"), ("tcp://host:0", "outside 1..65535"),
    ("tcp://host:70000", "outside 1..65535"), ("tcp://a b:1", "not a scheduler address")])
def test_a_scheduler_address_is_refused_by_its_form_while_the_line_is_read(
        value: str, why: str) -> None:
    res = runner.invoke(app, ["verify", "--epsilon", "0.1", "--scheduler", value])
    assert res.exit_code == 2, res.output
    line = res.stderr.strip().splitlines()[-1]
    assert "--scheduler" in line and why in line, line
    assert "certificate:" not in res.stderr  # refused before the run was planned


def test_a_scheduler_address_of_each_form_is_read() -> None:
    from ev3drive.apps.cli.options import scheduler_address

    for text in ("tcp://127.0.0.1:8786", "host:8786", "tls://h.example:1", "tcp://[::1]:8786",
                 "ucx://10.0.0.2:13337"):
        assert scheduler_address(text) == text
